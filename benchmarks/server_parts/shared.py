"""What the server benchmark's parts share: paths, latency statistics, ports, CPU, machine."""

from __future__ import annotations

import math
import os
import socket
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np

from common import machine_info, package_versions, results_path

from .postgres import postgres_facts

BENCHMARKS = Path(__file__).resolve().parent.parent
ENTRY = BENCHMARKS / "server.py"  # the entry point (also the server subprocess: --serve)
SRC = BENCHMARKS.parent / "src"
RESULTS = results_path("server")
SEARCH_P99_TARGET_MS = 50.0
INGEST_TARGET_MODELS_S = 50.0


def size_label(n: int) -> str:
    """'1e6' for 10^6 (powers of ten), else the number."""
    exp = round(math.log10(n)) if n > 0 else 0
    return f"1e{exp}" if 10**exp == n else str(n)


def parse_sizes(text: str) -> list[int]:
    """'1e4,1e5' -> [10000, 100000]."""
    return [int(float(part)) for part in text.split(",") if part.strip()]


def stats_ms(samples_s: list[float]) -> dict[str, Any]:
    """n, p50, p90, p99, mean and max in milliseconds of latencies in seconds."""
    if not samples_s:
        return {"n": 0}
    ms = np.asarray(samples_s, dtype=np.float64) * 1000.0
    return {
        "n": len(ms),
        "p50_ms": round(float(np.percentile(ms, 50)), 2),
        "p90_ms": round(float(np.percentile(ms, 90)), 2),
        "p99_ms": round(float(np.percentile(ms, 99)), 2),
        "mean_ms": round(float(ms.mean()), 2),
        "max_ms": round(float(ms.max()), 2),
    }


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def process_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process and its live descendants (worker processes)."""
    tick = os.sysconf("SC_CLK_TCK")
    parents: dict[int, int] = {}
    cpu: dict[int, float] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # the process ended meanwhile
        child = int(stat.parent.name)
        parents[child] = int(fields[1])
        cpu[child] = (int(fields[11]) + int(fields[12])) / tick
    if pid not in cpu:
        return float("nan")
    total = 0.0
    for candidate, seconds in cpu.items():
        walk = candidate
        while walk not in (pid, 0, 1) and walk in parents:
            walk = parents[walk]
        if walk == pid:
            total += seconds
    return total


def write_folder(files: dict[str, bytes], folder: Path) -> None:
    """Write a model's files into folder (a plain copy; the writer's fsyncs are not needed)."""
    for rel, data in files.items():
        target = folder / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)


def server_machine_info(pg_admin_url: str | None) -> dict[str, Any]:
    """Cores, CPU model, memory, Python, SQLite and PostgreSQL versions."""
    info: dict[str, Any] = {
        **machine_info("platform", "cpu", "cpus", "memory_gb", "python"),
        "sqlite": sqlite3.sqlite_version,
        "postgresql": None,
    }
    if pg_admin_url:
        info.update(postgres_facts(pg_admin_url))
    info["packages"] = package_versions(
        required=("sqlalchemy", "uvicorn", "numpy"), optional=("fastapi", "psycopg")
    )
    return info


def migrate(url: str, *labs: str) -> list[str]:
    """Create the catalog's tables in the database at url; a token for each lab named."""
    from moc.server.catalog import Catalog
    from moc.server.db import make_engine

    catalog = Catalog(make_engine(url))
    catalog.migrate()
    tokens = [catalog.create_token(lab) for lab in labs]
    catalog.engine.dispose()
    return tokens
