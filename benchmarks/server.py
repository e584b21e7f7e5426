"""Object database server benchmark: search latency, ingest with many clients, photo search.

1. Search: one database per back end (embedded SQLite, PostgreSQL) grown 10^4 -> 10^5 -> 10^6
   objects of synthetic metadata (100 labs of Zipf-like sizes, 1-4 robots each, names like
   "red ceramic mug 0421" from word lists, 0-3 tags, three scan kinds, 30 % with grasp
   attempts, 5 % with a second version, uploaded_at uniform over the last year, three
   files rows per version), bulk-inserted straight into the tables (SQLite executemany,
   PostgreSQL COPY; the secondary indexes are dropped and rebuilt from moc.server.db's own
   definitions around each load; terms rows exactly as the catalog makes them:
   moc.server.ingest.terms_of(name, *tags)[:MAX_TERMS] for the latest version). At each size
   a seeded mix of queries (first page, one common word, one rare word, two words, a filter,
   a word and a filter, pages followed by cursor) is timed through the HTTP API of a real
   uvicorn server (a subprocess on a free localhost port, one request at a time over a
   kept-alive connection) and through Catalog.search in this process.
2. Ingest: a uvicorn server on the embedded SQLite default (and on PostgreSQL), N client
   threads (spread over --client-processes processes, as robots are separate machines; all
   on this box's cores with the server) each pushing a few small example models
   (example_model, views 2-4, with their detector cache) with moc.client.Client.push;
   afterwards every model is fetched (GET /api/v1/models/{id}) and every file downloaded
   and hashed against the pushed bytes. Baselines: one client pushing alone, and the same
   N clients all in one process.
3. Photo search: example objects indexed (10^3: real example models pushed and indexed by
   the server's PhotoIndex; 10^4: detector vectors of the same example views computed here
   and loaded with PhotoIndex.add_vectors over synthetic catalog rows), queried over HTTP
   with new views (object_view at a random yaw with pixel noise); top-1 = the best result is
   the object photographed. Baseline: Detector.predict on the same vectors in-process.
4. Hostile: the catalogue of bad input of tests/server/hostile_cases.py at the review's sizes
   against `moc serve` (benchmarks/server_hostile.py): statuses, the server's peak memory over
   idle, what refused uploads leave once the collector ran.

    PYTHONPATH=src .venv/bin/python benchmarks/server.py [--quick] [--sizes 1e4,1e5]
        [--parts search,ingest,photo,hostile] [--backends sqlite,postgresql]

PostgreSQL: --pg-url names a database to connect to for administration (default the local
`test` database); the benchmark creates its own databases (moc_bench_search,
moc_bench_ingest, moc_bench_photo), drops them before each run and after it (--keep leaves
them). Writes benchmarks/results/server.json.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

from common import Stopwatch, load_average, log, write_results
from server_hostile import run_hostile
from server_parts.ingest import run_ingest
from server_parts.photo import run_photo_uploaded, run_photo_vectors
from server_parts.postgres import PG_ADMIN_URL, PG_DATABASES, pg_drop, pg_recreate
from server_parts.process import serve
from server_parts.report import (
    BASELINE,
    MEASURED,
    make_summary,
    merge_results,
    print_tables,
    record_runs,
)
from server_parts.search import run_search
from server_parts.shared import RESULTS, parse_sizes, process_cpu_s, server_machine_info
from server_parts.synthetic import World, check_schema, make_world


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The command line (--serve and its options: this file as the server subprocess)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", default="search,ingest,photo,hostile")
    parser.add_argument("--backends", default="sqlite,postgresql")
    parser.add_argument("--sizes", default="1e4,1e5,1e6", help="search database sizes (objects)")
    parser.add_argument("--queries", type=int, default=300, help="searches per size")
    parser.add_argument("--clients", type=int, default=300)
    parser.add_argument("--models-per-client", type=int, default=3)
    parser.add_argument(
        "--client-processes",
        type=int,
        default=4,
        help="processes the client threads are spread over (1: all in this one)",
    )
    parser.add_argument(
        "--baseline-models", type=int, default=30, help="pushed by one client alone"
    )
    parser.add_argument(
        "--no-archive-diagnostic",
        dest="archive_diagnostic",
        action="store_false",
        help="skip the extra ingest run with one .tar request per model",
    )
    parser.add_argument(
        "--server-workers",
        default="1,2",
        help="moc serve --workers counts to measure ingest with (the summary's figure: the most)",
    )
    parser.add_argument("--photo-sizes", default="1e3,1e4")
    parser.add_argument("--photo-queries", type=int, default=200)
    parser.add_argument("--workers", type=int, default=2, help="processes describing views")
    parser.add_argument("--pg-url", default=PG_ADMIN_URL, help="PostgreSQL admin connection")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="small sizes and counts (smoke run)")
    parser.add_argument("--keep", action="store_true", help="keep the data folders and databases")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument(
        "--replace",
        action="store_true",
        help="write only this run's parts (default: keep the other parts' last results)",
    )
    parser.add_argument("--serve", default="", help=argparse.SUPPRESS)
    parser.add_argument("--serve-port", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--serve-database-url", default="", help=argparse.SUPPRESS)
    parser.add_argument("--serve-photo-vectors", default="", help=argparse.SUPPRESS)
    return parser.parse_args(argv)


def settle(args: argparse.Namespace) -> None:
    """--quick's small sizes and counts; the size and worker lists parsed and sorted."""
    if args.quick:
        args.sizes, args.queries = "2e3,1e4", 70
        args.clients, args.models_per_client, args.baseline_models = 20, 2, 5
        args.photo_sizes, args.photo_queries = "200,2000", 40
    args.sizes = sorted(parse_sizes(args.sizes))
    args.server_workers = sorted({int(w) for w in str(args.server_workers).split(",") if w})
    args.photo_sizes = sorted(parse_sizes(args.photo_sizes))


def listed(text: str) -> list[str]:
    """'a, b,' -> ['a', 'b']."""
    return [p.strip() for p in text.split(",") if p.strip()]


# ---------------------------------------------------------------------- the parts
def ingest_runs(args: argparse.Namespace, backends: list[str], work: Path) -> list[dict[str, Any]]:
    """The ingest part on each back end, with each server worker count."""
    runs = []
    for backend in backends:
        for workers in args.server_workers:
            runs.append(run_ingest(args, backend, work, workers))
            if backend == "postgresql" and not args.keep:
                pg_drop(args.pg_url, PG_DATABASES["ingest"])
    return runs


def hostile_runs(args: argparse.Namespace, backends: list[str], work: Path) -> list[dict[str, Any]]:
    """The hostile part (benchmarks/server_hostile.py) on each back end."""
    runs = []
    for backend in backends:
        url = None
        if backend == "postgresql":
            url = pg_recreate(args.pg_url, PG_DATABASES["hostile"])
        runs.append(run_hostile(backend, work, url, log=log, process_cpu_s=process_cpu_s))
        if backend == "postgresql" and not args.keep:
            pg_drop(args.pg_url, PG_DATABASES["hostile"])
    return runs


def photo_runs(args: argparse.Namespace, world: World, work: Path) -> list[dict[str, Any]]:
    """The photo part at each size: uploaded models up to 10^3 objects, vectors beyond."""
    runs = []
    for count in args.photo_sizes:
        log(f"photo: {count} objects")
        if count <= 1000:
            runs.append(run_photo_uploaded(args, count, work))
        else:
            runs.append(run_photo_vectors(args, count, world, work))
    return runs


def run_parts(
    args: argparse.Namespace, parts: set[str], backends: list[str], world: World, work: Path
) -> dict[str, Any]:
    """The chosen parts, in this order: search, ingest, hostile, photo."""
    result: dict[str, Any] = {}
    if "search" in parts:
        result["search"] = [run_search(args, world, b, work) for b in backends]
    if "ingest" in parts:
        result["ingest"] = ingest_runs(args, backends, work)
    if "hostile" in parts:
        result["hostile"] = hostile_runs(args, backends, work)
    if "photo" in parts:
        result["photo"] = photo_runs(args, world, work)
    return result


# ---------------------------------------------------------------------- the protocol
def main(argv: list[str] | None = None) -> int:
    """Run the chosen parts, print tables, write benchmarks/results/server.json."""
    args = parse_args(argv)
    if args.serve:
        serve(args.serve, args.serve_database_url, args.serve_port, args.serve_photo_vectors)
        return 0
    settle(args)
    parts, backends = set(listed(args.parts)), listed(args.backends)
    # 1. The machine, and which back ends are there (PostgreSQL may not be).
    check_schema()
    machine = server_machine_info(args.pg_url if "postgresql" in backends else None)
    if "postgresql" in backends and machine["postgresql"] is None:
        log(f"PostgreSQL unavailable ({machine.get('postgresql_error')}): skipped")
        backends.remove("postgresql")
    world = make_world(args.seed)
    machine["load_average_at_start"] = load_average()
    # 2. The parts, in a scratch folder removed afterwards (unless --keep).
    work = Path(tempfile.mkdtemp(prefix="moc-bench-server-"))
    wall = Stopwatch()
    try:
        result = run_parts(args, parts, backends, world, work)
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
        else:
            log(f"data kept in {work}")
    # 3. The results file (merged into the last one's other parts unless --quick or
    # --replace) and the tables.
    out = {
        "summary": make_summary(result),
        "quick": args.quick,
        "seed": args.seed,
        "machine": machine,
        "measured": MEASURED,
        "baseline": BASELINE,
        **result,
        "wall_time_s": wall.wall_time_s(),
    }
    if args.out.is_file() and not args.quick and not args.replace:
        # Parts not run now keep their last measurement (named in runs).
        out = merge_results(json.loads(args.out.read_text()), out, parts)
    else:
        out = record_runs(out, parts)
    write_results(args.out, out, indent=2, default=str)
    print_tables(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
