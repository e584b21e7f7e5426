"""The server benchmark's report: the summary, what was measured, the tables, merged runs."""

from __future__ import annotations

import json
import sys
from typing import Any

from common import git_commit, print_table
from server_hostile import hostile_summary, print_hostile

from .photo import PHOTO_NOISE
from .search import DEEP_PAGES, QUERY_KINDS
from .shared import INGEST_TARGET_MODELS_S, SEARCH_P99_TARGET_MS, size_label

PARTS = ("search", "ingest", "photo", "hostile")

MEASURED = {
    "search": "latency of GET /api/v1/models (HTTP/1.1 keep-alive, one request at a time, "
    "uvicorn subprocess with access log off, public reads) and of Catalog.search "
    "called in this process, per query kind; deep_page samples are pages 2-"
    f"{DEEP_PAGES + 1} reached by next_cursor; 30 warm-up searches first",
    "search_data": "synthetic metadata bulk-inserted (see module docstring); terms as "
    "Catalog makes them; uploaded_at uniform over one year, independent of seq; "
    "PostgreSQL VACUUM ANALYZE after each load (autovacuum may be off); the server "
    "runs Catalog.analyze() when it starts (SQLite ANALYZE with analysis_limit=1000, "
    "PostgreSQL ANALYZE), as every moc server does",
    "query_mix": {
        "first_page": "no words, no filter",
        "common_word": "one of the 3 most frequent colours, nouns or tags",
        "rare_word": "a 4-digit label number (1 in 10^4 objects) or a rare noun",
        "two_words": "colour + noun, material + noun, or noun + label number",
        "filter": "one of lab (uniform over 100 Zipf-sized labs), robot, scan_kind, "
        "has_experiences, a 30-day since/until window",
        "word_filter": "a common word and one such filter",
        "deep_page": f"no words or a common word, {DEEP_PAGES} cursors followed",
    },
    "ingest": "wall time from releasing all client threads to the last push returning; "
    "models/s = models / that time; afterwards every model fetched and every file "
    "downloaded and hashed",
    "photo": f"query = object_view(seed, random yaw, 64 px, noise {PHOTO_NOISE}) PNG "
    "posted to /api/v1/search/photo?top=5; top-1 = best result is that object",
}
BASELINE = {
    "search": "Catalog.search in-process (no web stack) and GET /healthz (the web "
    "stack's floor), same run",
    "ingest": "one client pushing alone, same server, same run",
    "photo": "Detector.predict in-process on the same vectors and queries",
    "targets": {
        "search_p99_ms_1e6_postgres": SEARCH_P99_TARGET_MS,
        "ingest_models_per_s": INGEST_TARGET_MODELS_S,
    },
}


# ---------------------------------------------------------------------- summary
def ingest_summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The ingest headline (the server with the most workers); the other workers' rates."""
    summary: dict[str, Any] = {}
    most = max((run["server_workers"] for run in runs), default=1)
    for run in runs:
        suffix = "" if run["backend"] == "sqlite" else "_postgres"
        if run["server_workers"] != most:
            # The headline is the server with one worker per core; the others are kept too.
            summary[f"ingest_models_per_s{suffix}_{run['server_workers']}_workers"] = run[
                "models_per_s"
            ]
            continue
        summary[f"server_workers{suffix}"] = run["server_workers"]
        summary[f"ingest_models_per_s{suffix}"] = run["models_per_s"]
        summary[f"clients{suffix}"] = run["clients"]
        summary[f"lost_models{suffix}"] = run["verify"]["lost_models"]
        summary[f"corrupted_models{suffix}"] = run["verify"]["corrupted_models"]
        summary[f"push_errors{suffix}"] = run["push_errors"]
        summary[f"client_processes{suffix}"] = run["client_processes"]
        if run.get("clients_in_one_process"):
            one = run["clients_in_one_process"]
            summary[f"ingest_models_per_s_clients_in_one_process{suffix}"] = one["models_per_s"]
            summary[f"lost_models{suffix}"] += one["verify"]["lost_models"]
            summary[f"corrupted_models{suffix}"] += one["verify"]["corrupted_models"]
        summary[f"ingest_one_client_models_per_s{suffix}"] = run["baseline_one_client"][
            "models_per_s"
        ]
    return summary


def search_summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Latency and build time per back end and size."""
    summary: dict[str, Any] = {}
    for run in runs:
        short = "postgres" if run["backend"] == "postgresql" else "sqlite"
        for entry in run["sizes"]:
            label = size_label(entry["objects"])
            summary[f"search_p50_ms_{label}_{short}"] = entry["http"]["overall"]["p50_ms"]
            summary[f"search_p99_ms_{label}_{short}"] = entry["http"]["overall"]["p99_ms"]
            summary[f"catalog_search_p99_ms_{label}_{short}"] = entry["catalog_search"]["overall"][
                "p99_ms"
            ]
            summary[f"build_s_{label}_{short}"] = entry["build"]["total_s"]
            summary[f"search_p99_ms_{label}_{short}_by_kind"] = {
                kind: entry["http"]["per_kind"][kind].get("p99_ms") for kind in QUERY_KINDS
            }
    return summary


def photo_summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Accuracy, latency and how the index was filled, per size."""
    summary: dict[str, Any] = {}
    for run in runs:
        label = size_label(run["objects"])
        summary[f"photo_top1_{label}"] = run["top1"]
        summary[f"photo_p50_ms_{label}"] = run["latency"]["p50_ms"]
        summary[f"photo_p99_ms_{label}"] = run["latency"]["p99_ms"]
        summary[f"photo_indexing_{label}"] = (
            "uploaded" if "pushed" in run["indexing"] else "add_vectors"
        )
    return summary


def targets(summary: dict[str, Any], hostile: list[dict[str, Any]] | None) -> dict[str, Any]:
    """Which targets the summary meets (None: its part was not run)."""
    p99 = summary.get("search_p99_ms_1e6_postgres")
    rate = summary.get("ingest_models_per_s")
    met: dict[str, Any] = {
        "search_p99_le_50ms_1e6_postgres": None if p99 is None else p99 <= SEARCH_P99_TARGET_MS,
        "ingest_ge_50_models_per_s": None if rate is None else rate >= INGEST_TARGET_MODELS_S,
        "zero_lost_or_corrupted": None
        if summary["lost_models"] is None
        else summary["lost_models"] == 0 and summary["corrupted_models"] == 0,
    }
    if hostile:
        met.update(
            {
                "hostile_at_least_100_kinds": all(r["kinds"] >= 100 for r in hostile),
                "hostile_no_5xx": all(r["server_errors_5xx"] == 0 for r in hostile),
                "hostile_every_kind_handled": all(not r["unhandled"] for r in hostile),
                "hostile_rss_within_bound": all(
                    r["peak_rss_mib_over_idle"] <= summary["peak_rss_bound_mib_over_idle"]
                    for r in hostile
                ),
                "hostile_nothing_left_by_refused": all(
                    r["left_after_collection"]["unreferenced_blob_bytes"]
                    + r["left_after_collection"]["staged_bytes"]
                    == 0
                    for r in hostile
                ),
            }
        )
    return met


def make_summary(result: dict[str, Any]) -> dict[str, Any]:
    """The headline numbers (None for a part not run)."""
    summary: dict[str, Any] = {
        "ingest_models_per_s": None,
        "clients": None,
        "lost_models": None,
        "corrupted_models": None,
        "search_p50_ms_1e6_postgres": None,
        "search_p99_ms_1e6_postgres": None,
        "search_p99_ms_1e6_sqlite": None,
        "photo_top1_1e3": None,
    }
    summary.update(ingest_summary(result.get("ingest", [])))
    summary.update(search_summary(result.get("search", [])))
    summary.update(photo_summary(result.get("photo", [])))
    if result.get("hostile"):
        summary.update(hostile_summary(result["hostile"]))
    summary["targets"] = targets(summary, result.get("hostile"))
    return summary


# ---------------------------------------------------------------------- tables
def print_search(runs: list[dict[str, Any]]) -> None:
    """Per back end, size and query kind: HTTP and Catalog.search latency."""
    columns = (
        ("objects", ">9"),
        ("build s", ">8.1f"),
        ("kind", ">12"),
        ("n", ">4"),
        ("p50", ">7.1f"),
        ("p99", ">7.1f"),
        ("cat p50", ">8.1f"),
        ("cat p99", ">8.1f"),
    )
    for run in runs:
        print(f"\nsearch on {run['backend']} (HTTP, ms; catalog = Catalog.search alone)")
        rows = []
        for entry in run["sizes"]:
            for kind in ("overall", *QUERY_KINDS):
                first = kind == "overall"  # the size's first row: its objects and build time
                h = entry["http"]["overall"] if first else entry["http"]["per_kind"][kind]
                c = (
                    entry["catalog_search"]["overall"]
                    if first
                    else entry["catalog_search"]["per_kind"][kind]
                )
                rows.append(
                    (
                        entry["objects"] if first else None,
                        entry["build"]["total_s"] if first else None,
                        kind,
                        h.get("n", 0),
                        h.get("p50_ms", 0),
                        h.get("p99_ms", 0),
                        c.get("p50_ms", 0),
                        c.get("p99_ms", 0),
                    )
                )
        print_table(columns, rows)


def ingest_row(label: str, run: dict[str, Any], workers: Any, one_client: Any) -> tuple[Any, ...]:
    """A row of the ingest table: one run of concurrent pushes and what verifying found."""
    v = run["verify"]
    return (
        label,
        workers,
        run["clients"],
        run["models"],
        run["models_per_s"],
        one_client,
        v["lost_models"],
        v["corrupted_models"],
        run["push_errors"],
    )


def print_ingest(runs: list[dict[str, Any]]) -> None:
    """Per run: rate, the one-client baseline, what verifying found; the other pushes below."""
    columns = (
        ("ingest", ">10"),
        ("workers", ">8"),
        ("clients", ">8"),
        ("models", ">7"),
        ("models/s", ">9.1f"),
        ("1 client", ">9.1f"),
        ("lost", ">5"),
        ("corrupt", ">8"),
        ("errors", ">7"),
    )
    rows = []
    for run in runs:
        one_client = run["baseline_one_client"]["models_per_s"]
        rows.append(ingest_row(run["backend"], run, run["server_workers"], one_client))
        if run.get("clients_in_one_process"):
            rows.append(ingest_row("  (1 proc)", run["clients_in_one_process"], None, None))
        if run.get("archive_diagnostic"):
            rows.append(ingest_row("  (.tar)", run["archive_diagnostic"], None, None))
    print()
    print_table(columns, rows)


def print_photo(runs: list[dict[str, Any]]) -> None:
    """Per size: accuracy and latency, and the detector's alone."""
    columns = (
        ("photo", ">8"),
        ("top1", ">6.3f"),
        ("top5", ">6.3f"),
        ("p50 ms", ">7.1f"),
        ("p99 ms", ">7.1f"),
        ("alone top1", ">10.3f"),
        ("alone p50", ">9.1f"),
    )
    print()
    print_table(
        columns,
        (
            (
                run["objects"],
                run["top1"],
                run["top5"],
                run["latency"]["p50_ms"],
                run["latency"]["p99_ms"],
                run["detector_alone"]["top1"],
                run["detector_alone"]["latency"]["p50_ms"],
            )
            for run in runs
        ),
    )


def print_tables(result: dict[str, Any]) -> None:
    """The human-readable tables, then the summary."""
    print_search(result.get("search", []))
    if result.get("ingest"):
        print_ingest(result["ingest"])
    if result.get("photo"):
        print_photo(result["photo"])
    if result.get("hostile"):
        print_hostile(result["hostile"])
    print("\nsummary:", json.dumps(result["summary"], indent=1))


# ---------------------------------------------------------------------- merged runs
def merge_results(previous: dict[str, Any], out: dict[str, Any], ran: set[str]) -> dict[str, Any]:
    """out with the parts not run now kept from previous; runs says which run gave which."""
    merged = {**previous, **{k: v for k, v in out.items() if k not in PARTS}}
    for part in PARTS:
        if part in ran and part in out:
            merged[part] = out[part]
    merged["runs"] = dict(previous.get("runs", {}))
    merged["summary"] = make_summary({p: merged[p] for p in PARTS if p in merged})
    return record_runs(merged, ran)


# The server benchmark drives no robot: the lab/ideal world profiles do not apply to it.
WORLD = "none (server only: no robot, so no lab/ideal world profile)"


def record_runs(out: dict[str, Any], ran: set[str]) -> dict[str, Any]:
    """out with runs (and its summary) naming the commit and command of each part run now."""
    runs = dict(out.get("runs", {}))
    for part in sorted(ran & set(PARTS)):
        runs[part] = {
            "commit": git_commit(),
            "wall_time_s": out["wall_time_s"],
            "command": "PYTHONPATH=src .venv/bin/python benchmarks/server.py "
            + " ".join(sys.argv[1:]),
            "machine": out["machine"],
        }
    out["runs"] = runs
    out["summary"]["world"] = WORLD
    out["summary"]["runs"] = {
        part: {"commit": run["commit"], "command": run.get("command", "")}
        for part, run in runs.items()
    }
    return out
