"""The ingest part: many clients pushing example models to `moc serve` at once, then verified.

N client threads (spread over --client-processes processes, as robots are separate
machines; all on this box's cores with the server) each push a few small example models
(example_model, views 2-4, with their detector cache) with moc.client.Client.push;
afterwards every model is fetched and every file downloaded and hashed against the pushed
bytes. Baselines: one client pushing alone, and the same N clients all in one process;
a diagnostic run pushes one .tar per model instead.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import math
import multiprocessing as mp
import os
import random
import tarfile
import threading
import time
import uuid
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from common import load_average, log

from .postgres import PG_DATABASES, pg_recreate
from .process import Server, served
from .shared import migrate, process_cpu_s, stats_ms, write_folder
from .synthetic import COLOURS, MATERIALS, NOUNS, ROBOT_KINDS, TAGS

INGEST_LABS = 10  # labs (tokens) the clients push as
ARCHIVE_UPLOADER = "POST /api/v1/models (one .tar per model)"
Model = tuple[Path, str, dict[str, str]]  # (folder, model id, {path: sha256})


def make_ingest_models(seed: int, count: int, root: Path, *, first_seed: int = 0) -> list[Model]:
    """count small example models written under root: (folder, model id, {path: sha256})."""
    from moc.perception.detector import Detector
    from moc.server.examples import example_model, model_files

    detector = Detector()
    rng = random.Random(seed)
    out = []
    for k in range(count):
        obj = first_seed + k
        name = f"{rng.choice(COLOURS)} {rng.choice(MATERIALS)} {rng.choice(NOUNS)} {obj:04d}"
        scan_kind = "basic" if rng.random() < 0.8 else "minimal"
        model = example_model(
            obj,
            name=name,
            tags=tuple(sorted(set(rng.sample(TAGS, rng.randint(0, 3))))),
            robot=f"{rng.choice(ROBOT_KINDS)}-{rng.randrange(50):03d}-0",
            scan_kind=scan_kind,
            views=rng.randint(2, 4),
            attempts=rng.choice((0, 0, 0, 4, 12)),
            detector=detector,
            model_id=str(uuid.UUID(int=rng.getrandbits(128), version=4)),
        )
        files = model_files(model)
        folder = root / model.metadata.id
        write_folder(files, folder)
        digests = {rel: hashlib.sha256(data).hexdigest() for rel, data in files.items()}
        out.append((folder, model.metadata.id, digests))
    return out


def pusher(
    url: str, token: str
) -> tuple[Callable[[Path], dict[str, Any]], Callable[[], None], str]:
    """(push folder, close, which uploader): moc.client.Client, as `moc push` uses it."""
    from moc.client import Client

    client = Client(url, token=token)
    return client.push, client.close, "moc.client.Client.push"


def verify_models(url: str, models: list[Model], failed: set[str]) -> dict[str, Any]:
    """Every model present with exactly its files; every file's bytes hash to its sha256."""
    import httpx2

    def check(model: Model) -> str:
        _folder, model_id, digests = model
        with httpx2.Client(base_url=url, timeout=300.0) as client:
            record = client.get(f"/api/v1/models/{model_id}")
            if record.status_code == 404:
                return "lost"
            record.raise_for_status()
            listed = {f["path"]: f["sha256"] for f in record.json()["files"]}
            if listed != digests:
                return "corrupted"
            for rel, digest in digests.items():
                got = client.get(f"/api/v1/models/{model_id}/files/{rel}")
                if got.status_code != 200 or hashlib.sha256(got.content).hexdigest() != digest:
                    return "corrupted"
        return "ok"

    t = time.perf_counter()
    with ThreadPoolExecutor(max_workers=8) as pool:
        verdicts = list(pool.map(check, models))
    lost = sum(v == "lost" for v in verdicts)
    corrupted = sum(v == "corrupted" for v in verdicts)
    return {
        "models_checked": len(models),
        "files_checked": sum(len(m[2]) for m in models),
        "lost_models": lost,
        "corrupted_models": corrupted,
        "push_failed_but_stored": sum(
            v == "ok" and m[1] in failed for v, m in zip(verdicts, models, strict=True)
        ),
        "verify_s": round(time.perf_counter() - t, 1),
    }


def archive_pusher(
    url: str, token: str
) -> tuple[Callable[[Path], dict[str, Any]], Callable[[], None], str]:
    """(push folder, close, name): the folder as one .tar POSTed to /api/v1/models."""
    import httpx2

    client = httpx2.Client(
        base_url=url, timeout=300.0, headers={"Authorization": f"Bearer {token}"}
    )

    def push(folder: Path) -> dict[str, Any]:
        buffer = io.BytesIO()
        with tarfile.open(fileobj=buffer, mode="w") as tar:
            for path in sorted(folder.rglob("*")):
                if path.is_file():
                    tar.add(path, arcname=path.relative_to(folder).as_posix())
        response = client.post("/api/v1/models", content=buffer.getvalue())
        response.raise_for_status()
        return dict(response.json())

    return push, client.close, ARCHIVE_UPLOADER


Pusher = Callable[[str, str], tuple[Callable[[Path], dict[str, Any]], Callable[[], None], str]]


def _client_process(
    url: str,
    shares: list[tuple[int, list[Model]]],
    tokens: list[str],
    make_pusher: Pusher,
    start: Any,
    out: Any,
) -> None:
    """One client process: a thread per client in shares, pushing its models after start."""
    results: list[dict[str, Any]] = []
    lock = threading.Lock()
    ready = threading.Barrier(len(shares) + 1)

    def client_thread(index: int, mine: list[Model]) -> None:
        push, close, _ = make_pusher(url, tokens[index % len(tokens)])
        ready.wait()
        for folder, model_id, _d in mine:
            t0 = time.perf_counter()
            error = ""
            try:
                push(folder)
            except Exception as exc:  # counted and reported: a lost model, not a crash
                error = f"{type(exc).__name__}: {exc}"[:300]
            with lock:
                results.append(
                    {"model_id": model_id, "s": time.perf_counter() - t0, "error": error}
                )
        close()

    threads = [threading.Thread(target=client_thread, args=share, daemon=True) for share in shares]
    for thread in threads:
        thread.start()
    start.wait()
    own0 = os.times()
    ready.wait()
    for thread in threads:
        thread.join()
    own1 = os.times()
    out.put((results, (own1.user + own1.system) - (own0.user + own0.system)))


def concurrent_push(
    server: Server,
    models: list[Model],
    tokens: list[str],
    clients: int,
    make_pusher: Pusher,
    processes: int,
) -> dict[str, Any]:
    """clients concurrent clients (threads spread over processes), each pushing its share of
    models; rate, latency, errors, CPU.

    Robots are separate machines: one Python process with hundreds of client threads would
    measure its own GIL more than the server, so the clients run in several processes (on
    the same cores as the server, which makes the figure conservative).
    """
    per_client = math.ceil(len(models) / clients)
    shares = [(i, models[i * per_client : (i + 1) * per_client]) for i in range(clients)]
    processes = max(1, min(processes, clients))
    ctx = mp.get_context("fork")  # the children inherit the models and the pusher as they are
    start = ctx.Barrier(processes + 1)
    out = ctx.Queue()
    workers = [
        ctx.Process(
            target=_client_process,
            args=(server.url, shares[k::processes], tokens, make_pusher, start, out),
            daemon=True,
        )
        for k in range(processes)
    ]
    for worker in workers:
        worker.start()
    server_cpu0 = process_cpu_s(server.process.pid)
    start.wait()
    t = time.perf_counter()
    parts = [out.get() for _ in workers]
    wall_s = time.perf_counter() - t
    for worker in workers:
        worker.join()
    server_cpu = process_cpu_s(server.process.pid) - server_cpu0
    results = [r for part, _cpu in parts for r in part]
    errors = [r["error"] for r in results if r["error"]]
    return {
        "clients": clients,
        "client_processes": processes,
        "models": len(models),
        "wall_s": round(wall_s, 2),
        "models_per_s": round(len(models) / wall_s, 1),
        "push_latency": stats_ms([r["s"] for r in results]),
        "push_errors": len(errors),
        "push_error_examples": errors[:5],
        "failed_ids": sorted(r["model_id"] for r in results if r["error"]),
        "server_cpu_s": round(server_cpu, 1),
        "server_cpu_cores": round(server_cpu / wall_s, 2),
        "clients_cpu_s": round(sum(cpu for _part, cpu in parts), 1),
        "load_average_after": load_average(),
    }


@dataclass(frozen=True, kw_only=True)
class IngestModels:
    """The example models of one ingest run, by who pushes them."""

    baseline: list[Model]  # one client alone
    archive: list[Model]  # the .tar diagnostic
    single: list[Model]  # all clients in one process
    main: list[Model]  # all clients in --client-processes processes (the headline)
    generate_s: float


def ingest_models(args: argparse.Namespace, backend: str, root: Path) -> IngestModels:
    """Write the run's example models under root (timed), split by who pushes them."""
    clients, per_client, alone_n = args.clients, args.models_per_client, args.baseline_models
    archive_n = clients if args.archive_diagnostic else 0
    single_n = clients * per_client if args.client_processes > 1 else 0
    t = time.perf_counter()
    models = make_ingest_models(
        args.seed, clients * per_client + alone_n + archive_n + single_n, root
    )
    generate_s = time.perf_counter() - t
    log(f"ingest/{backend}: {len(models)} example models written in {generate_s:.0f} s")
    return IngestModels(
        baseline=models[:alone_n],
        archive=models[alone_n : alone_n + archive_n],
        single=models[alone_n + archive_n : alone_n + archive_n + single_n],
        main=models[alone_n + archive_n + single_n :],
        generate_s=generate_s,
    )


def ingest_database(
    args: argparse.Namespace, backend: str, data_dir: Path
) -> tuple[str | None, list[str]]:
    """A fresh migrated catalog: (the server's --database, None for its embedded SQLite
    default; a token for each of INGEST_LABS labs)."""
    if backend == "sqlite":
        database_url = None
        url = f"sqlite:///{data_dir / 'moc.sqlite3'}"  # the server's embedded default
    else:
        database_url = url = pg_recreate(args.pg_url, PG_DATABASES["ingest"])
    tokens = migrate(url, *(f"ingest-lab-{k}" for k in range(INGEST_LABS)))
    return database_url, tokens


def push_alone(url: str, token: str, models: list[Model]) -> tuple[float, str]:
    """The baseline: one client pushing models one after another; (seconds, uploader)."""
    push, close, uploader = pusher(url, token)
    t = time.perf_counter()
    for folder, _model_id, _d in models:
        push(folder)
    close()
    return time.perf_counter() - t, uploader


def push_in_one_process(
    server: Server, models: list[Model], tokens: list[str], clients: int
) -> dict[str, Any] | None:
    """The same load from one client process (as this benchmark measured it before), verified;
    None without models."""
    if not models:
        return None
    single = concurrent_push(server, models, tokens, clients, pusher, 1)
    single["verify"] = verify_models(server.url, models, set(single.pop("failed_ids")))
    return single


def push_archives(
    server: Server, models: list[Model], tokens: list[str], args: argparse.Namespace
) -> dict[str, Any] | None:
    """The diagnostic: every client pushing one .tar per model, verified; None without models."""
    if not models:
        return None
    archive = concurrent_push(
        server, models, tokens, args.clients, archive_pusher, args.client_processes
    )
    archive["uploader"] = ARCHIVE_UPLOADER
    archive["verify"] = verify_models(server.url, models, set(archive.pop("failed_ids")))
    return archive


def model_file_sizes(models: list[Model]) -> dict[str, Any]:
    """Mean files and bytes per pushed model."""
    return {
        "files_mean": round(float(np.mean([len(m[2]) for m in models])), 1),
        "bytes_mean": round(
            float(np.mean([sum((m[0] / p).stat().st_size for p in m[2]) for m in models]))
        ),
    }


def run_ingest(args: argparse.Namespace, backend: str, work: Path, workers: int) -> dict[str, Any]:
    """N concurrent clients pushing example models to a fresh `moc serve --workers`; verify."""
    import httpx2

    root = work / f"ingest-{backend}-{workers}"
    data_dir = root / "data"
    data_dir.mkdir(parents=True, exist_ok=True)
    database_url, tokens = ingest_database(args, backend, data_dir)
    models = ingest_models(args, backend, root / "models")
    alone_n, clients = args.baseline_models, args.clients
    load_before = load_average()
    with served(data_dir, database_url, workers=workers) as server:
        baseline_s, uploader = push_alone(server.url, tokens[0], models.baseline)
        log(f"ingest/{backend}: 1 client: {alone_n / baseline_s:.1f} models/s")
        # Before the headline run, which then meets the larger database.
        single = push_in_one_process(server, models.single, tokens, clients)
        if single:
            log(f"ingest/{backend}: clients in one process: {single['models_per_s']}/s")
        main = concurrent_push(server, models.main, tokens, clients, pusher, args.client_processes)
        log(
            f"ingest/{backend}: {len(models.main)} models by {clients} clients: "
            f"{main['models_per_s']}/s"
        )
        verified = verify_models(
            server.url, models.main + models.baseline, set(main.pop("failed_ids"))
        )
        archive = push_archives(server, models.archive, tokens, args)
        if archive:
            log(f"ingest/{backend}: archive diagnostic {archive['models_per_s']}/s")
        stats = httpx2.get(f"{server.url}/api/v1/stats", timeout=60).json()
    return {
        "backend": backend,
        "server_workers": workers,
        "database": "embedded SQLite (ServerSettings default)"
        if backend == "sqlite"
        else "PostgreSQL",
        "uploader": uploader,
        "models_per_client": args.models_per_client,
        "labs": INGEST_LABS,
        "model_files": model_file_sizes(models.main),
        "generate_s": round(models.generate_s, 1),
        "load_average_before": load_before,
        **main,
        "baseline_one_client": {
            "models": alone_n,
            "wall_s": round(baseline_s, 2),
            "models_per_s": round(alone_n / baseline_s, 1),
        },
        "verify": verified,
        "archive_diagnostic": archive,
        "clients_in_one_process": single,
        "server_stats": stats,
    }
