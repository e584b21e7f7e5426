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
import contextlib
import hashlib
import io
import json
import math
import multiprocessing as mp
import os
import platform
import random
import shutil
import socket
import sqlite3
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np

from server_hostile import hostile_summary, print_hostile, run_hostile

RESULTS = Path(__file__).resolve().parent / "results" / "server.json"
SRC = Path(__file__).resolve().parent.parent / "src"
PG_ADMIN_URL = "postgresql://postgres@127.0.0.1:5432/test"
PG_DATABASES = {
    "search": "moc_bench_search",
    "ingest": "moc_bench_ingest",
    "photo": "moc_bench_photo",
    "hostile": "moc_bench_hostile",
}
SEARCH_P99_TARGET_MS = 50.0
INGEST_TARGET_MODELS_S = 50.0
BATCH_OBJECTS = 50_000
DEEP_PAGES = 5  # cursors followed after the first page
PHOTO_VIEWS = 4  # crops per example object (example_model's default)
PHOTO_NOISE = 4.0  # grey levels of pixel noise on query views
SQLITE_STAMP = "%Y-%m-%d %H:%M:%S.%f"  # how SQLAlchemy stores a naive DATETIME on SQLite

COLOURS = (
    "red", "blue", "green", "yellow", "black", "white", "grey", "orange",
    "purple", "pink", "brown", "silver", "gold", "beige", "teal", "navy",
)  # fmt: skip
MATERIALS = (
    "plastic", "ceramic", "steel", "wooden", "glass", "rubber", "aluminium",
    "paper", "cardboard", "foam", "fabric", "copper", "silicone", "bamboo",
)  # fmt: skip
NOUNS = (
    "mug", "cup", "bowl", "plate", "spoon", "fork", "knife", "bottle", "can", "box",
    "screwdriver", "hammer", "wrench", "pliers", "scissors", "marker", "pen", "pencil",
    "stapler", "tape", "sponge", "brush", "ball", "block", "toy car", "duck", "banana",
    "apple", "orange", "lemon", "pear", "peach", "plum", "strawberry", "jar", "lid",
    "pitcher", "kettle", "pan", "pot", "spatula", "ladle", "whisk", "tongs", "colander",
    "funnel", "clamp", "drill", "saw", "chisel", "file", "level", "tape measure", "glove",
    "shoe", "hat", "sock", "towel", "cloth", "remote", "phone", "mouse", "keyboard",
    "charger", "cable", "battery", "flashlight", "candle", "vase", "frame", "clock",
    "timer", "dice", "cube", "cylinder", "cone", "ring", "bracelet", "watch", "wallet",
    "key", "lock", "padlock", "bolt", "nut", "screw", "nail", "hook", "hanger", "clip",
    "binder", "folder", "notebook", "book", "magazine", "envelope", "card", "coin",
    "tennis ball", "golf ball", "baseball", "puck", "frisbee", "yo-yo", "top", "whistle",
    "bell", "horn", "drum", "flute", "harmonica", "bucket", "spray bottle", "soap",
    "toothbrush", "comb", "mirror", "razor", "sponge cloth", "cork", "thermos",
)  # fmt: skip
TAGS = (
    "kitchen", "tool", "toy", "office", "container", "fragile", "food", "ycb", "bathroom",
    "garage", "heavy", "light", "deformable", "transparent", "reflective", "small",
    "large", "round", "flat", "tall", "utensil", "electronics", "cleaning", "sports",
    "garden", "medical", "packaging", "workshop", "lab-equipment", "clothing",
)  # fmt: skip
ROBOT_KINDS = ("baxter", "ur5", "franka", "sawyer", "kinova", "fetch")
SCAN_KIND_WEIGHTS = {"basic": 0.80, "minimal": 0.15, "other": 0.05}
N_LABS = 100
QUERY_KINDS = (
    "first_page",
    "common_word",
    "rare_word",
    "two_words",
    "filter",
    "word_filter",
    "deep_page",
)


# ---------------------------------------------------------------------- small helpers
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


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages (the machine is shared: context for the numbers)."""
    return [round(x, 2) for x in os.getloadavg()]


def log(message: str) -> None:
    """A progress line on stderr."""
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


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


def machine_info(pg_admin_url: str | None) -> dict[str, Any]:
    """Cores, CPU model, memory, Python, SQLite and PostgreSQL versions."""
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    info: dict[str, Any] = {
        "platform": platform.platform(),
        "cpu": cpu,
        "cpus": os.cpu_count(),
        "memory_gb": round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1),
        "python": platform.python_version(),
        "sqlite": sqlite3.sqlite_version,
        "postgresql": None,
    }
    if pg_admin_url:
        try:
            import psycopg

            with psycopg.connect(pg_admin_url, connect_timeout=5) as conn:
                row = conn.execute("SELECT version()").fetchone()
                info["postgresql"] = row[0] if row else None
                info["postgresql_settings"] = {
                    name: conn.execute(f"SHOW {name}").fetchone()[0]  # type: ignore[index]
                    for name in ("shared_buffers", "work_mem", "autovacuum", "max_connections")
                }
        except Exception as exc:  # reported, not fatal: PostgreSQL parts are then skipped
            info["postgresql_error"] = str(exc).splitlines()[0]
    import sqlalchemy
    import uvicorn

    info["packages"] = {
        "sqlalchemy": sqlalchemy.__version__,
        "uvicorn": uvicorn.__version__,
        "numpy": np.__version__,
    }
    with contextlib.suppress(ImportError):
        import fastapi

        info["packages"]["fastapi"] = fastapi.__version__
    with contextlib.suppress(ImportError):
        import psycopg

        info["packages"]["psycopg"] = psycopg.__version__
    return info


# ---------------------------------------------------------------------- PostgreSQL admin
def pg_url_for(admin_url: str, database: str) -> str:
    """The admin URL with its database replaced."""
    base = admin_url.rsplit("/", 1)[0]
    return f"{base}/{database}"


def pg_recreate(admin_url: str, database: str) -> str:
    """Drop (if there) and create one of the benchmark's own databases; its URL."""
    import psycopg

    if database not in PG_DATABASES.values():
        raise ValueError(f"refusing to recreate {database!r}: not a benchmark database")
    with psycopg.connect(admin_url, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{database}" WITH (FORCE)')
        conn.execute(f'CREATE DATABASE "{database}"')
    return pg_url_for(admin_url, database)


def pg_drop(admin_url: str, database: str) -> None:
    """Drop one of the benchmark's own databases."""
    import psycopg

    if database not in PG_DATABASES.values():
        raise ValueError(f"refusing to drop {database!r}: not a benchmark database")
    with psycopg.connect(admin_url, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{database}" WITH (FORCE)')


# ---------------------------------------------------------------------- synthetic catalog
@dataclass(frozen=True, kw_only=True)
class World:
    """The fixed population synthetic objects are drawn from: labs, robots, word weights."""

    labs: list[str]
    lab_weights: np.ndarray
    robots: list[list[str]]  # per lab
    colour_weights: np.ndarray
    material_weights: np.ndarray
    noun_weights: np.ndarray
    tag_weights: np.ndarray
    start: datetime  # uploads are uniform over [start, end)
    end: datetime


def zipf(n: int, s: float) -> np.ndarray:
    """Normalised weights 1/rank^s for n items."""
    w = 1.0 / np.arange(1, n + 1, dtype=np.float64) ** s
    return np.asarray(w / w.sum())


def make_world(seed: int) -> World:
    """Labs (Zipf-sized), their robots, word frequencies and the one-year upload window."""
    rng = random.Random(seed)
    labs = [f"lab-{i:03d}" for i in range(N_LABS)]
    robots = [
        [f"{rng.choice(ROBOT_KINDS)}-{i:03d}-{k}" for k in range(rng.randint(1, 4))]
        for i in range(N_LABS)
    ]
    end = datetime(2026, 12, 1, tzinfo=UTC)
    return World(
        labs=labs,
        lab_weights=zipf(N_LABS, 1.0),
        robots=robots,
        colour_weights=zipf(len(COLOURS), 0.7),
        material_weights=zipf(len(MATERIALS), 0.7),
        noun_weights=zipf(len(NOUNS), 1.0),
        tag_weights=zipf(len(TAGS), 1.0),
        start=end - timedelta(days=365),
        end=end,
    )


@dataclass(kw_only=True)
class Batch:
    """Rows for the objects, versions, files and terms tables, in insert order."""

    objects: list[tuple[Any, ...]] = field(default_factory=list)
    versions: list[tuple[Any, ...]] = field(default_factory=list)
    files: list[tuple[Any, ...]] = field(default_factory=list)
    terms: list[tuple[Any, ...]] = field(default_factory=list)
    latest: list[tuple[str, int]] = field(default_factory=list)  # (object id, latest seq)


OBJECT_COLUMNS = ("id", "lab_id", "created_at", "version_count", "latest_seq")
VERSION_COLUMNS = (
    "seq", "model_id", "object_id", "version", "lab_id", "name", "robot", "site",
    "scan_kind", "tags", "description", "format_version", "created_at", "uploaded_at",
    "robot_time_s", "human_time_s", "crop_count", "grasp_attempts", "grasp_successes",
    "has_depth", "file_count", "size_bytes", "thumbnail_path", "summary", "is_latest",
    "deleted_at",
)  # fmt: skip
FILE_COLUMNS = ("version_seq", "path", "sha256", "size_bytes")
TERM_COLUMNS = ("term", "version_seq", "uploaded_at")


def check_schema() -> None:
    """Fail clearly when moc.server.db's tables no longer have the columns written here."""
    from moc.server import db

    for table, columns in (
        (db.objects, OBJECT_COLUMNS),
        (db.versions, VERSION_COLUMNS),
        (db.files, FILE_COLUMNS),
        (db.terms, TERM_COLUMNS),
    ):
        have = tuple(c.name for c in table.c)
        if set(have) != set(columns):
            raise SystemExit(
                f"benchmark out of date: table {table.name} has columns {have}, the bulk "
                f"loader writes {columns}"
            )


def synth_batch(
    world: World,
    seed: int,
    start: int,
    count: int,
    seq0: int,
    *,
    stamp: Callable[[datetime], Any],
    flag: Callable[[bool], Any],
) -> Batch:
    """Synthetic objects start..start+count (deterministic per seed and start), seqs from seq0.

    stamp and flag turn datetimes and booleans into what the back end's bulk path takes.
    """
    from moc.server.ingest import MAX_TERMS, terms_of

    rng = np.random.default_rng([seed, start])
    lab = rng.choice(N_LABS, count, p=world.lab_weights)
    colour = rng.choice(len(COLOURS), count, p=world.colour_weights)
    material = rng.choice(len(MATERIALS), count, p=world.material_weights)
    has_material = rng.random(count) < 0.7
    noun = rng.choice(len(NOUNS), count, p=world.noun_weights)
    number = rng.integers(0, 10_000, count)
    n_tags = rng.choice(4, count, p=[0.2, 0.4, 0.3, 0.1])
    tag_idx = rng.choice(len(TAGS), (count, 3), p=world.tag_weights)
    kinds = list(SCAN_KIND_WEIGHTS)
    kind = rng.choice(len(kinds), count, p=list(SCAN_KIND_WEIGHTS.values()))
    tried = rng.random(count) < 0.3
    attempts = np.where(tried, rng.integers(1, 41, count), 0)
    successes = rng.binomial(attempts, 0.6)
    span_us = int((world.end - world.start).total_seconds() * 1e6)
    uploaded_us = rng.integers(0, span_us, count)
    two_versions = rng.random(count) < 0.05
    earlier_us = rng.integers(3_600_000_000, 60 * 86_400_000_000, count)
    robot_pick = rng.random(count)
    robot_s = rng.uniform(200.0, 900.0, count)
    human_s = rng.uniform(0.0, 60.0, count)
    raw_ids = rng.bytes(16 * 2 * count)
    out = Batch()
    seq = seq0
    for i in range(count):
        lab_no = int(lab[i])
        lab_id = lab_no + 1
        robots = world.robots[lab_no]
        robot = robots[int(robot_pick[i] * len(robots))]
        words = [COLOURS[colour[i]]]
        if has_material[i]:
            words.append(MATERIALS[material[i]])
        words += [NOUNS[noun[i]], f"{int(number[i]):04d}"]
        name = " ".join(words)
        tags = sorted({TAGS[t] for t in tag_idx[i, : n_tags[i]]})
        tags_text = json.dumps(tags, sort_keys=True, allow_nan=False)
        scan_kind = kinds[int(kind[i])]
        crops = {"basic": 144, "minimal": 24, "other": 8}[scan_kind]
        n_att, n_ok = int(attempts[i]), int(successes[i])
        summary = json.dumps(
            {
                "crops": crops,
                "depth": None,
                "detector": None,
                "grasps": {
                    "attempts": n_att,
                    "best_estimates": [],
                    "chosen_index": 0,
                    "proposals": 12,
                    "successes": n_ok,
                    "tried": [],
                },
                "phases": {"scan": {"human_time_s": 10.0, "robot_time_s": 300.0}},
                "registration": [],
            },
            sort_keys=True,
        )
        up = world.start + timedelta(microseconds=int(uploaded_us[i]))
        times = [up]
        if two_versions[i]:
            times.insert(0, max(world.start, up - timedelta(microseconds=int(earlier_us[i]))))
        ids = [
            str(uuid.UUID(bytes=raw_ids[32 * i + 16 * k : 32 * i + 16 * k + 16], version=4))
            for k in range(len(times))
        ]
        object_id = ids[0]
        for k, when in enumerate(times):
            latest = k == len(times) - 1
            when_s = stamp(when)
            out.versions.append(
                (
                    seq,
                    ids[k],
                    object_id,
                    k + 1,
                    lab_id,
                    name,
                    robot,
                    f"{world.labs[lab_no]}-site",
                    scan_kind,
                    tags_text,
                    "",
                    "1.2",
                    stamp(when - timedelta(hours=2)),
                    when_s,
                    float(robot_s[i]),
                    float(human_s[i]),
                    crops,
                    n_att,
                    n_ok,
                    flag(scan_kind == "basic"),
                    3,
                    120_000 + crops * 9_000,
                    "crops/072.png",
                    summary,
                    flag(latest),
                    None,
                )
            )
            for path, size in (
                ("crops/072.png", 9_000),
                ("grasps.yaml", 2_000),
                ("model.yaml", 4_000),
            ):
                digest = hashlib.sha256(f"{ids[k]}/{path}".encode()).hexdigest()
                out.files.append((seq, path, digest, size))
            if latest:
                for term in terms_of(name, *tags)[:MAX_TERMS]:
                    out.terms.append((term, seq, when_s))
                out.objects.append((object_id, lab_id, stamp(times[0]), len(times), seq))
                out.latest.append((object_id, seq))
            seq += 1
    return out


def lab_rows(world: World, stamp: Callable[[datetime], Any]) -> list[tuple[Any, ...]]:
    """(id, name, created_at) of every lab."""
    return [(i + 1, name, stamp(world.start)) for i, name in enumerate(world.labs)]


def _ddl(engine: Any, create: bool) -> list[str]:
    """CREATE (or DROP) statements of the secondary indexes of versions and terms."""
    from sqlalchemy.schema import CreateIndex, DropIndex

    from moc.server import db

    out = []
    for table in (db.versions, db.terms):
        for ix in sorted(table.indexes, key=lambda i: str(i.name)):
            ddl = CreateIndex(ix) if create else DropIndex(ix)
            out.append(str(ddl.compile(dialect=engine.dialect)))
    return out


class BulkLoader:
    """Grows a migrated catalog database with synthetic objects, as fast as the back end allows."""

    def __init__(self, url: str, world: World, seed: int) -> None:
        """A loader for the database at url (already migrated, labs not yet inserted)."""
        from moc.server.db import make_engine

        self.url = url
        self.world = world
        self.seed = seed
        self.engine = make_engine(url)
        self.backend = self.engine.dialect.name
        self.count = 0
        self.seq = 1
        self.latest: list[tuple[str, int]] = []

    def _stamp(self) -> Callable[[datetime], Any]:
        if self.backend == "sqlite":
            return lambda d: d.strftime(SQLITE_STAMP)
        return lambda d: d

    def _flag(self) -> Callable[[bool], Any]:
        return (lambda b: int(b)) if self.backend == "sqlite" else (lambda b: b)

    def grow(self, target: int) -> dict[str, float]:
        """Add objects until there are target; seconds spent generating, inserting, indexing."""
        t0 = time.perf_counter()
        timing = {"generate_s": 0.0, "insert_s": 0.0, "index_s": 0.0, "analyze_s": 0.0}
        if self.backend == "sqlite":
            self._grow_sqlite(target, timing)
        else:
            self._grow_postgres(target, timing)
        timing["total_s"] = time.perf_counter() - t0
        return {k: round(v, 1) for k, v in timing.items()}

    def _batches(self, target: int, timing: dict[str, float]) -> Iterator[Batch]:
        stamp, flag = self._stamp(), self._flag()
        while self.count < target:
            n = min(BATCH_OBJECTS, target - self.count)
            t = time.perf_counter()
            batch = synth_batch(
                self.world, self.seed, self.count, n, self.seq, stamp=stamp, flag=flag
            )
            timing["generate_s"] += time.perf_counter() - t
            self.count += n
            self.seq += len(batch.versions)
            self.latest.extend(batch.latest)
            yield batch

    def _grow_sqlite(self, target: int, timing: dict[str, float]) -> None:
        path = self.url.removeprefix("sqlite:///")
        conn = sqlite3.connect(path, isolation_level=None)
        try:
            conn.execute("PRAGMA synchronous=OFF")
            conn.execute("PRAGMA cache_size=-1048576")  # 1 GiB for this loading connection
            conn.execute("PRAGMA temp_store=MEMORY")
            conn.execute("BEGIN IMMEDIATE")
            if self.count == 0:
                conn.executemany(
                    "INSERT INTO labs (id, name, created_at) VALUES (?, ?, ?)",
                    lab_rows(self.world, self._stamp()),
                )
            t = time.perf_counter()
            for statement in _ddl(self.engine, create=False):
                conn.execute(statement)
            timing["index_s"] += time.perf_counter() - t
            inserts = {
                name: f"INSERT INTO {name} ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})"
                for name, cols in (
                    ("objects", OBJECT_COLUMNS),
                    ("versions", VERSION_COLUMNS),
                    ("files", FILE_COLUMNS),
                    ("terms", TERM_COLUMNS),
                )
            }
            for batch in self._batches(target, timing):
                t = time.perf_counter()
                # Objects first: versions refer to them (foreign keys are off while loading).
                conn.executemany(inserts["objects"], batch.objects)
                conn.executemany(inserts["versions"], batch.versions)
                conn.executemany(inserts["files"], batch.files)
                conn.executemany(inserts["terms"], batch.terms)
                timing["insert_s"] += time.perf_counter() - t
            t = time.perf_counter()
            for statement in _ddl(self.engine, create=True):
                conn.execute(statement)
            timing["index_s"] += time.perf_counter() - t
            conn.execute("COMMIT")
            # Planner statistics: the server runs Catalog.analyze() when it starts.
        finally:
            conn.close()

    def _grow_postgres(self, target: int, timing: dict[str, float]) -> None:
        import psycopg

        with psycopg.connect(self.url) as conn:
            conn.execute("SET maintenance_work_mem = '512MB'")
            with conn.transaction():
                if self.count == 0:
                    with conn.cursor().copy("COPY labs (id, name, created_at) FROM STDIN") as cp:
                        for row in lab_rows(self.world, self._stamp()):
                            cp.write_row(row)
                t = time.perf_counter()
                for statement in _ddl(self.engine, create=False):
                    conn.execute(statement)
                timing["index_s"] += time.perf_counter() - t
                for batch in self._batches(target, timing):
                    t = time.perf_counter()
                    for name, cols, rows in (
                        ("objects", OBJECT_COLUMNS, batch.objects),
                        ("versions", VERSION_COLUMNS, batch.versions),
                        ("files", FILE_COLUMNS, batch.files),
                        ("terms", TERM_COLUMNS, batch.terms),
                    ):
                        with conn.cursor().copy(
                            f"COPY {name} ({', '.join(cols)}) FROM STDIN"
                        ) as cp:
                            for row in rows:
                                cp.write_row(row)
                    timing["insert_s"] += time.perf_counter() - t
                t = time.perf_counter()
                for statement in _ddl(self.engine, create=True):
                    conn.execute(statement)
                timing["index_s"] += time.perf_counter() - t
                # Explicit seqs were written: move the sequences past them for later commits.
                conn.execute(
                    "SELECT setval(pg_get_serial_sequence('versions', 'seq'), max(seq)) FROM versions"
                )
                conn.execute(
                    "SELECT setval(pg_get_serial_sequence('labs', 'id'), max(id)) FROM labs"
                )
        # Autovacuum would analyze the new rows eventually (it is off on some servers):
        # do it now so every size is measured with fresh statistics and a visibility map.
        t = time.perf_counter()
        with psycopg.connect(self.url, autocommit=True) as conn:
            conn.execute("VACUUM ANALYZE")
        timing["analyze_s"] += time.perf_counter() - t

    def database_bytes(self) -> int:
        """The database's size on disk."""
        if self.backend == "sqlite":
            path = Path(self.url.removeprefix("sqlite:///"))
            return sum(p.stat().st_size for p in path.parent.glob(path.name + "*"))
        import psycopg

        with psycopg.connect(self.url) as conn:
            row = conn.execute("SELECT pg_database_size(current_database())").fetchone()
        return int(row[0]) if row else 0

    def close(self) -> None:
        """Release the engine."""
        self.engine.dispose()


# ---------------------------------------------------------------------- the server process
def serve(data_dir: str, database_url: str, port: int, photo_vectors: str) -> None:
    """Run the object database server (the benchmark's subprocess) until terminated."""
    from moc.server.app import ServerSettings, create_app

    settings = ServerSettings(data_dir=Path(data_dir), database_url=database_url or None)
    app = create_app(settings)
    if photo_vectors:
        loaded = np.load(photo_vectors, allow_pickle=False)
        photos = app.state.photos
        for object_id, seq, vectors in zip(
            loaded["ids"].tolist(), loaded["seqs"].tolist(), loaded["vectors"], strict=True
        ):
            photos.add_vectors(str(object_id), int(seq), vectors)
    # As `moc serve` runs it (its HTTP protocol, timeouts and connection limit).
    from moc.server.app import SETTINGS_ENV
    from moc.server.serve import run

    run(settings, host="127.0.0.1", port=port, workers=1, app=app, settings_env=SETTINGS_ENV)


@dataclass(frozen=True, kw_only=True)
class Server:
    """A running server subprocess."""

    url: str
    process: subprocess.Popen[bytes]
    log_path: Path


@contextlib.contextmanager
def served(
    data_dir: Path,
    database_url: str | None,
    *,
    photo_vectors: Path | None = None,
    workers: int | None = None,
) -> Iterator[Server]:
    """A uvicorn server subprocess on a free localhost port, stopped on exit.

    With workers, it is `moc serve --workers N` itself (as a lab would deploy it).
    """
    import httpx2

    port = free_port()
    log_path = data_dir.parent / f"server-{port}.log"
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--serve",
        str(data_dir),
        "--serve-port",
        str(port),
        "--serve-database-url",
        database_url or "",
        "--serve-photo-vectors",
        str(photo_vectors or ""),
    ]
    if workers is not None:
        cmd = [sys.executable, "-m", "moc", "serve", "--data", str(data_dir)]
        cmd += ["--port", str(port), "--workers", str(workers)]
        cmd += ["--database", database_url] if database_url else []
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]),
    }
    with log_path.open("wb") as log_file:
        process = subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.STDOUT, env=env)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 300.0
        while True:
            if process.poll() is not None:
                raise RuntimeError(f"server exited early: {log_path.read_text()[-2000:]}")
            try:
                if httpx2.get(f"{url}/healthz", timeout=2.0).status_code == 200:
                    break
            except httpx2.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"server did not start: {log_path.read_text()[-2000:]}")
            time.sleep(0.2)
        yield Server(url=url, process=process, log_path=log_path)
    finally:
        process.terminate()
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


# ---------------------------------------------------------------------- search
@dataclass(frozen=True, kw_only=True)
class Query:
    """One search of the mix: its kind, a readable description and Catalog.search arguments."""

    kind: str
    detail: str
    kwargs: dict[str, Any]
    pages: int = 1  # > 1: follow next_cursor pages - 1 times


def weighted(rng: random.Random, items: tuple[str, ...], weights: np.ndarray) -> str:
    """One item drawn with the given weights."""
    return rng.choices(items, weights=weights.tolist(), k=1)[0]


def make_queries(world: World, seed: int, n: int) -> list[Query]:
    """n searches, the kinds in turn (shuffled), words and filters drawn with a seeded RNG."""
    rng = random.Random(seed)
    common = [*COLOURS[:3], *NOUNS[:3], *TAGS[:3]]
    tail_nouns = [w for w in NOUNS[-30:] if " " not in w and "-" not in w]
    robots = [r for lab in world.robots for r in lab]

    def rare() -> str:
        return f"{rng.randrange(10_000):04d}" if rng.random() < 0.5 else rng.choice(tail_nouns)

    def noun() -> str:
        return weighted(rng, NOUNS, world.noun_weights).split()[-1]

    def a_filter() -> dict[str, Any]:
        pick = rng.choice(("lab", "robot", "scan_kind", "has_experiences", "window"))
        if pick == "lab":
            return {"lab": rng.choice(world.labs)}
        if pick == "robot":
            return {"robot": rng.choice(robots)}
        if pick == "scan_kind":
            return {"scan_kind": rng.choice(list(SCAN_KIND_WEIGHTS))}
        if pick == "has_experiences":
            return {"has_experiences": rng.random() < 0.5}
        since = world.start + timedelta(days=rng.uniform(0, 335))
        return {"since": since, "until": since + timedelta(days=30)}

    kinds = [QUERY_KINDS[i % len(QUERY_KINDS)] for i in range(n)]
    rng.shuffle(kinds)
    out = []
    for kind in kinds:
        kwargs: dict[str, Any] = {}
        pages = 1
        if kind == "common_word":
            kwargs["query"] = rng.choice(common)
        elif kind == "rare_word":
            kwargs["query"] = rare()
        elif kind == "two_words":
            pick = rng.randrange(3)
            if pick == 0:
                kwargs["query"] = f"{weighted(rng, COLOURS, world.colour_weights)} {noun()}"
            elif pick == 1:
                kwargs["query"] = f"{weighted(rng, MATERIALS, world.material_weights)} {noun()}"
            else:  # a label read off the object: its noun and number
                kwargs["query"] = f"{noun()} {rng.randrange(10_000):04d}"
        elif kind == "filter":
            kwargs.update(a_filter())
        elif kind == "word_filter":
            kwargs["query"] = rng.choice(common)
            kwargs.update(a_filter())
        elif kind == "deep_page":
            if rng.random() < 0.5:
                kwargs["query"] = rng.choice(common)
            pages = DEEP_PAGES + 1
        detail = ", ".join(
            f"{k}={v.isoformat()[:10] if isinstance(v, datetime) else v}" for k, v in kwargs.items()
        )
        out.append(Query(kind=kind, detail=detail or "(none)", kwargs=kwargs, pages=pages))
    return out


def http_params(kwargs: dict[str, Any]) -> dict[str, str]:
    """Catalog.search arguments as the API's query parameters."""
    out: dict[str, str] = {}
    for key, value in kwargs.items():
        name = "q" if key == "query" else key
        if isinstance(value, bool):
            out[name] = "true" if value else "false"
        elif isinstance(value, datetime):
            out[name] = value.isoformat().replace("+00:00", "Z")
        else:
            out[name] = str(value)
    return out


@dataclass(kw_only=True)
class Timed:
    """Latency samples of a query mix, per kind, plus what the checks found."""

    samples: dict[str, list[float]] = field(default_factory=lambda: {k: [] for k in QUERY_KINDS})
    slowest: list[tuple[float, Query, int]] = field(default_factory=list)  # (s, query, page)
    empty_first_pages: int = 0
    wrong_items: int = 0  # an item that does not match the query's words or filters
    order_errors: int = 0  # pages out of newest-first order or repeating an item

    def add(self, query: Query, page: int, seconds: float) -> None:
        """Record one request."""
        self.samples[query.kind].append(seconds)
        self.slowest.append((seconds, query, page))

    def summary(self) -> dict[str, Any]:
        """Per-kind and overall latency statistics, the slowest requests, the check counts."""
        every = [s for v in self.samples.values() for s in v]
        worst = sorted(self.slowest, key=lambda t: -t[0])[:8]
        return {
            "overall": stats_ms(every),
            "per_kind": {k: stats_ms(v) for k, v in self.samples.items()},
            "slowest": [
                {"ms": round(s * 1000, 1), "kind": q.kind, "query": q.detail, "page": p}
                for s, q, p in worst
            ],
            "checks": {
                "empty_first_pages": self.empty_first_pages,
                "wrong_items": self.wrong_items,
                "order_errors": self.order_errors,
            },
        }


def parse_stamp(text: str) -> datetime:
    """A record's '...Z' timestamp as an aware datetime."""
    return datetime.fromisoformat(text.replace("Z", "+00:00"))


def check_page(query: Query, items: list[dict[str, Any]], seen: set[str], timed: Timed) -> None:
    """Count items not matching the query and pages not in keyset order."""
    from moc.server.ingest import terms_of

    words = set(terms_of(query.kwargs.get("query", "")))
    kw = query.kwargs
    keys = [(parse_stamp(i["uploaded_at"]), i["seq"]) for i in items]
    if keys != sorted(keys, reverse=True):
        timed.order_errors += 1
    for item in items:
        if item["object_id"] in seen:
            timed.order_errors += 1
        seen.add(item["object_id"])
        ok = words <= set(terms_of(item["name"], *item["tags"]))
        ok &= kw.get("lab", item["lab"]) == item["lab"]
        ok &= kw.get("robot", item["robot"]) == item["robot"]
        ok &= kw.get("scan_kind", item["scan_kind"]) == item["scan_kind"]
        ok &= kw.get("has_experiences", item["has_experiences"]) == item["has_experiences"]
        ok &= bool(item["is_latest"])
        if "since" in kw:
            ok &= kw["since"] <= parse_stamp(item["uploaded_at"]) < kw["until"]
        timed.wrong_items += not ok


def time_http(url: str, queries: list[Query], warmup: list[Query]) -> tuple[Timed, dict[str, Any]]:
    """Run the mix through GET /api/v1/models, one request at a time; also /healthz's floor."""
    import httpx2

    timed = Timed()
    with httpx2.Client(base_url=url, timeout=300.0) as client:
        for query in warmup:
            client.get("/api/v1/models", params=http_params(query.kwargs)).raise_for_status()
        floor = []
        for _ in range(50):
            t = time.perf_counter()
            client.get("/healthz").raise_for_status()
            floor.append(time.perf_counter() - t)
        for query in queries:
            cursor: str | None = None
            seen: set[str] = set()
            for page in range(query.pages):
                params = http_params(query.kwargs)
                if cursor:
                    params["cursor"] = cursor
                t = time.perf_counter()
                response = client.get("/api/v1/models", params=params)
                seconds = time.perf_counter() - t
                response.raise_for_status()
                found = response.json()
                if query.kind != "deep_page" or page > 0:
                    timed.add(query, page, seconds)
                if page == 0 and not found["items"]:
                    timed.empty_first_pages += 1
                check_page(query, found["items"], seen, timed)
                cursor = found["next_cursor"]
                if cursor is None:
                    break
    return timed, stats_ms(floor)


def time_catalog(url: str, queries: list[Query], warmup: list[Query]) -> tuple[Timed, Any]:
    """Run the mix through Catalog.search in this process (no web stack); the catalog."""
    from moc.server.catalog import Catalog
    from moc.server.db import make_engine

    catalog = Catalog(make_engine(url))
    timed = Timed()
    for query in warmup:
        catalog.search(**query.kwargs)
    for query in queries:
        cursor: str | None = None
        seen: set[str] = set()
        for page in range(query.pages):
            t = time.perf_counter()
            found = catalog.search(**query.kwargs, cursor=cursor)
            seconds = time.perf_counter() - t
            if query.kind != "deep_page" or page > 0:
                timed.add(query, page, seconds)
            check_page(query, found["items"], seen, timed)
            cursor = found["next_cursor"]
            if cursor is None:
                break
    return timed, catalog


def captured_sql(catalog: Any, kwargs: dict[str, Any], cursor: str | None) -> list[tuple[str, Any]]:
    """The (statement, parameters) pairs one Catalog.search sends to the database."""
    from sqlalchemy import event

    captured: list[tuple[str, Any]] = []

    def capture(_c: Any, _cur: Any, statement: str, params: Any, _ctx: Any, _many: bool) -> None:
        captured.append((statement, params))

    event.listen(catalog.engine, "before_cursor_execute", capture)
    try:
        catalog.search(**kwargs, cursor=cursor)
    finally:
        event.remove(catalog.engine, "before_cursor_execute", capture)
    return captured


def explain_slowest(catalog: Any, timed: Timed) -> list[dict[str, Any]]:
    """The query plan (PostgreSQL: EXPLAIN ANALYZE; SQLite: EXPLAIN QUERY PLAN) of each kind's
    slowest search, captured from the SQL Catalog.search sends."""
    worst: dict[str, tuple[float, Query, int]] = {}
    for entry in timed.slowest:
        kind = entry[1].kind
        if kind not in worst or entry[0] > worst[kind][0]:
            worst[kind] = entry
    out = []
    for kind in QUERY_KINDS:
        if kind not in worst:
            continue
        seconds, query, page = worst[kind]
        cursor = None
        for _ in range(page):  # walk to the page that was slow
            cursor = catalog.search(**query.kwargs, cursor=cursor)["next_cursor"]
        captured = captured_sql(catalog, query.kwargs, cursor)
        selects = [c for c in captured if c[0].lstrip().upper().startswith("SELECT")]
        if not selects:
            continue
        statement, params = selects[-1]
        with catalog.engine.connect() as conn:
            if catalog.backend == "postgresql":
                rows = conn.exec_driver_sql("EXPLAIN (ANALYZE, BUFFERS) " + statement, params)
                plan = [r[0] for r in rows]
            else:
                rows = conn.exec_driver_sql("EXPLAIN QUERY PLAN " + statement, params)
                plan = [str(r[-1]) for r in rows]
        out.append(
            {
                "kind": kind,
                "query": query.detail,
                "page": page,
                "http_ms": round(seconds * 1000, 1),
                "plan": plan,
            }
        )
    return out


def run_search(args: argparse.Namespace, world: World, backend: str, work: Path) -> dict[str, Any]:
    """Grow one database through args.sizes, timing the query mix at each size."""
    from moc.server.catalog import Catalog
    from moc.server.db import make_engine

    data_dir = work / f"search-{backend}"
    data_dir.mkdir(parents=True, exist_ok=True)
    if backend == "sqlite":
        url = f"sqlite:///{data_dir / 'moc.sqlite3'}"
    else:
        url = pg_recreate(args.pg_url, PG_DATABASES["search"])
    engine = make_engine(url)
    Catalog(engine).migrate()
    engine.dispose()
    loader = BulkLoader(url, world, args.seed)
    per_size = []
    try:
        for size in args.sizes:
            log(f"search/{backend}: growing to {size} objects")
            build = loader.grow(size)
            log(f"search/{backend}: {size} objects built ({build})")
            queries = make_queries(world, args.seed * 1000 + size, args.queries)
            warmup = make_queries(world, args.seed * 1000 + size + 1, 30)
            with served(data_dir, None if backend == "sqlite" else url) as server:
                http, floor = time_http(server.url, queries, warmup)
            alone, catalog = time_catalog(url, queries, warmup)
            entry: dict[str, Any] = {
                "objects": size,
                "versions": loader.seq - 1,
                "build": build,
                "database_bytes": loader.database_bytes(),
                "queries": len(queries),
                "http": http.summary(),
                "healthz_floor": floor,
                "catalog_search": alone.summary(),
                "load_average": load_average(),
            }
            if size == max(args.sizes):
                entry["plans"] = explain_slowest(catalog, http)
            catalog.engine.dispose()
            per_size.append(entry)
            log(
                f"search/{backend} {size}: http p50 {entry['http']['overall']['p50_ms']} ms "
                f"p99 {entry['http']['overall']['p99_ms']} ms; catalog p99 "
                f"{entry['catalog_search']['overall']['p99_ms']} ms"
            )
    finally:
        loader.close()
        if backend == "postgresql" and not args.keep:
            pg_drop(args.pg_url, PG_DATABASES["search"])
    return {"backend": backend, "sizes": per_size}


# ---------------------------------------------------------------------- ingest
def write_folder(files: dict[str, bytes], folder: Path) -> None:
    """Write a model's files into folder (a plain copy; the writer's fsyncs are not needed)."""
    for rel, data in files.items():
        target = folder / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)


def make_ingest_models(
    seed: int, count: int, root: Path, *, first_seed: int = 0
) -> list[tuple[Path, str, dict[str, str]]]:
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


def verify_models(
    url: str, models: list[tuple[Path, str, dict[str, str]]], failed: set[str]
) -> dict[str, Any]:
    """Every model present with exactly its files; every file's bytes hash to its sha256."""
    import httpx2

    def check(model: tuple[Path, str, dict[str, str]]) -> str:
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

    return push, client.close, "POST /api/v1/models (one .tar per model)"


Pusher = Callable[[str, str], tuple[Callable[[Path], dict[str, Any]], Callable[[], None], str]]


def _client_process(
    url: str,
    shares: list[tuple[int, list[tuple[Path, str, dict[str, str]]]]],
    tokens: list[str],
    make_pusher: Pusher,
    start: Any,
    out: Any,
) -> None:
    """One client process: a thread per client in shares, pushing its models after start."""
    results: list[dict[str, Any]] = []
    lock = threading.Lock()
    ready = threading.Barrier(len(shares) + 1)

    def client_thread(index: int, mine: list[tuple[Path, str, dict[str, str]]]) -> None:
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
    models: list[tuple[Path, str, dict[str, str]]],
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


def run_ingest(args: argparse.Namespace, backend: str, work: Path, workers: int) -> dict[str, Any]:
    """N concurrent clients pushing example models to a fresh `moc serve --workers`; verify."""
    import httpx2

    from moc.server.catalog import Catalog
    from moc.server.db import make_engine

    data_dir = work / f"ingest-{backend}-{workers}" / "data"
    data_dir.mkdir(parents=True, exist_ok=True)
    if backend == "sqlite":
        database_url = None
        url = f"sqlite:///{data_dir / 'moc.sqlite3'}"  # the server's embedded default
    else:
        database_url = url = pg_recreate(args.pg_url, PG_DATABASES["ingest"])
    catalog = Catalog(make_engine(url))
    catalog.migrate()
    labs = 10
    tokens = [catalog.create_token(f"ingest-lab-{k}") for k in range(labs)]
    catalog.engine.dispose()
    clients, per_client, alone_n = args.clients, args.models_per_client, args.baseline_models
    archive_n = clients if args.archive_diagnostic else 0
    single_n = clients * per_client if args.client_processes > 1 else 0
    t = time.perf_counter()
    models = make_ingest_models(
        args.seed,
        clients * per_client + alone_n + archive_n + single_n,
        work / f"ingest-{backend}-{workers}" / "models",
    )
    generate_s = time.perf_counter() - t
    log(f"ingest/{backend}: {len(models)} example models written in {generate_s:.0f} s")
    baseline_models = models[:alone_n]
    archive_models = models[alone_n : alone_n + archive_n]
    single_models = models[alone_n + archive_n : alone_n + archive_n + single_n]
    models = models[alone_n + archive_n + single_n :]
    load_before = load_average()
    with served(data_dir, database_url, workers=workers) as server:
        # Baseline: one client alone, one model after another.
        push, close, uploader = pusher(server.url, tokens[0])
        t = time.perf_counter()
        for folder, _model_id, _d in baseline_models:
            push(folder)
        close()
        baseline_s = time.perf_counter() - t
        log(f"ingest/{backend}: 1 client: {alone_n / baseline_s:.1f} models/s")
        single: dict[str, Any] | None = None
        if single_models:
            # The same load from one client process (as this benchmark measured it before),
            # first: the headline run below then meets the larger database.
            single = concurrent_push(server, single_models, tokens, clients, pusher, 1)
            single["verify"] = verify_models(
                server.url, single_models, set(single.pop("failed_ids"))
            )
            log(f"ingest/{backend}: clients in one process: {single['models_per_s']}/s")
        main = concurrent_push(server, models, tokens, clients, pusher, args.client_processes)
        log(
            f"ingest/{backend}: {len(models)} models by {clients} clients: {main['models_per_s']}/s"
        )
        verified = verify_models(server.url, models + baseline_models, set(main.pop("failed_ids")))
        archive: dict[str, Any] | None = None
        if archive_models:
            archive = concurrent_push(
                server, archive_models, tokens, clients, archive_pusher, args.client_processes
            )
            archive["uploader"] = "POST /api/v1/models (one .tar per model)"
            archive["verify"] = verify_models(
                server.url, archive_models, set(archive.pop("failed_ids"))
            )
            log(f"ingest/{backend}: archive diagnostic {archive['models_per_s']}/s")
        stats = httpx2.get(f"{server.url}/api/v1/stats", timeout=60).json()
    return {
        "backend": backend,
        "server_workers": workers,
        "database": "embedded SQLite (ServerSettings default)"
        if backend == "sqlite"
        else "PostgreSQL",
        "uploader": uploader,
        "models_per_client": per_client,
        "labs": labs,
        "model_files": {
            "files_mean": round(float(np.mean([len(m[2]) for m in models])), 1),
            "bytes_mean": round(
                float(np.mean([sum((m[0] / p).stat().st_size for p in m[2]) for m in models]))
            ),
        },
        "generate_s": round(generate_s, 1),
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


# ---------------------------------------------------------------------- photo search
def _describe_views(seeds: list[int]) -> np.ndarray:
    """Detector vectors (len(seeds), PHOTO_VIEWS, D) of example objects' scan views."""
    import cv2

    from moc.perception.detector import Detector
    from moc.server.examples import object_view

    cv2.setNumThreads(1)  # one process per core: OpenCV's own threads would oversubscribe
    detector = Detector()
    out = np.zeros((len(seeds), PHOTO_VIEWS, detector.dim), dtype=np.float32)
    for i, seed in enumerate(seeds):
        for v in range(PHOTO_VIEWS):
            # Exactly example_model's crops: object_view at 360 v / views, 48 px.
            out[i, v] = detector.describe(object_view(seed, 360.0 * v / PHOTO_VIEWS, size_px=48))
    return out


def describe_example_views(count: int, workers: int) -> np.ndarray:
    """_describe_views of seeds 0..count-1, in worker processes."""
    seeds = list(range(count))
    if workers <= 1:
        return _describe_views(seeds)
    chunks = [seeds[i : i + 500] for i in range(0, count, 500)]
    with mp.get_context("spawn").Pool(workers) as pool:
        parts = pool.map(_describe_views, chunks)
    return np.concatenate(parts)


def photo_queries(seed: int, n: int, objects: int) -> list[tuple[int, bytes, np.ndarray]]:
    """n (object seed, PNG bytes, RGB) new views: a random yaw with pixel noise."""
    import cv2

    from moc.server.examples import object_view

    rng = random.Random(seed)
    out = []
    for k in range(n):
        obj = rng.randrange(objects)
        rgb = object_view(obj, rng.uniform(0.0, 360.0), noise=PHOTO_NOISE, rng_seed=seed + k)
        ok, png = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        if not ok:
            raise RuntimeError("PNG encoding failed")
        out.append((obj, png.tobytes(), rgb))
    return out


def time_photo(
    url: str,
    queries: list[tuple[int, bytes, np.ndarray]],
    ids: list[str],
    *,
    warmup: int,
    token: str,
) -> dict[str, Any]:
    """POST each query photo; top-1/top-5 accuracy and latency (after warmup requests).

    The queries carry a lab's token, as a robot's do: anonymous photo searches are rate
    limited (ServerLimits.anonymous_rate_per_s), and the limiter is not what is measured.
    """
    import httpx2

    headers = {"Authorization": f"Bearer {token}"}
    with httpx2.Client(base_url=url, timeout=600.0, headers=headers) as client:
        t = time.perf_counter()
        first = client.post("/api/v1/search/photo", params={"top": 5}, content=queries[0][1])
        first.raise_for_status()
        first_s = time.perf_counter() - t
        for _obj, png, _rgb in queries[1:warmup]:
            client.post("/api/v1/search/photo", params={"top": 5}, content=png).raise_for_status()
        samples, top1, top5 = [], 0, 0
        indexed = 0
        for obj, png, _rgb in queries:
            t = time.perf_counter()
            response = client.post("/api/v1/search/photo", params={"top": 5}, content=png)
            samples.append(time.perf_counter() - t)
            response.raise_for_status()
            body = response.json()
            ranked = [r["object_id"] for r in body["results"]]
            indexed = body["indexed_objects"]
            top1 += bool(ranked) and ranked[0] == ids[obj]
            top5 += ids[obj] in ranked
    return {
        "queries": len(queries),
        "indexed_objects": indexed,
        "top1": round(top1 / len(queries), 4),
        "top5": round(top5 / len(queries), 4),
        "latency": stats_ms(samples),
        "first_query_s": round(first_s, 2),
        "warmup_queries": warmup,
    }


def predict_alone(
    vectors: np.ndarray, queries: list[tuple[int, bytes, np.ndarray]]
) -> dict[str, Any]:
    """Detector.predict in-process on the same vectors: accuracy and latency (the baseline)."""
    from moc.perception.detector import Detector

    detector = Detector()
    for i in range(len(vectors)):
        detector.add_vectors(f"obj-{i}", vectors[i])
    samples, top1 = [], 0
    for obj, _png, rgb in queries:
        t = time.perf_counter()
        matches = detector.predict(rgb, top=5)
        samples.append(time.perf_counter() - t)
        top1 += matches[0].label == f"obj-{obj}"
    return {"top1": round(top1 / len(queries), 4), "latency": stats_ms(samples)}


def refresh_cost(url: str) -> dict[str, Any]:
    """What every photo query's PhotoIndex.refresh reads when nothing is new: latest_since."""
    from sqlalchemy import func, select

    from moc.server.catalog import Catalog
    from moc.server.db import make_engine, versions

    catalog = Catalog(make_engine(url))
    with catalog.engine.connect() as conn:
        top = int(conn.execute(select(func.max(versions.c.seq))).scalar_one())
    samples, rows = [], 0
    for _ in range(20):
        t = time.perf_counter()
        rows = len(catalog.latest_since(max(0, top - 512)))
        samples.append(time.perf_counter() - t)
    catalog.engine.dispose()
    return {"rows_read": rows, "latency": stats_ms(samples)}


def run_photo_uploaded(args: argparse.Namespace, count: int, work: Path) -> dict[str, Any]:
    """Photo search over count real example models pushed to a server and indexed by it."""
    from moc.server.catalog import Catalog
    from moc.server.db import make_engine

    data_dir = work / f"photo-{count}" / "data"
    data_dir.mkdir(parents=True, exist_ok=True)
    url = f"sqlite:///{data_dir / 'moc.sqlite3'}"
    catalog = Catalog(make_engine(url))
    catalog.migrate()
    token = catalog.create_token("photo-lab")
    catalog.engine.dispose()
    from moc.perception.detector import Detector
    from moc.server.examples import example_model, model_files

    detector = Detector()
    t = time.perf_counter()
    folders, ids, vectors = [], [], []
    for obj in range(count):
        model = example_model(obj, views=PHOTO_VIEWS, detector=detector, name=f"photo object {obj}")
        folder = work / f"photo-{count}" / "models" / model.metadata.id
        write_folder(model_files(model), folder)
        folders.append(folder)
        ids.append(model.metadata.id)
        assert model.detector is not None
        vectors.append(model.detector.arrays["vectors"])
    generate_s = time.perf_counter() - t
    queries = photo_queries(args.seed + count, args.photo_queries, count)
    with served(data_dir, None) as server:
        t = time.perf_counter()

        def push_all(part: list[Path]) -> None:
            push, close, _ = pusher(server.url, token)
            for folder in part:
                push(folder)
            close()

        with ThreadPoolExecutor(max_workers=8) as pool:
            list(pool.map(push_all, [folders[i::8] for i in range(8)]))
        upload_s = time.perf_counter() - t
        measured = time_photo(server.url, queries, ids, warmup=5, token=token)
    return {
        "objects": count,
        "indexing": "real example models pushed through the upload API (8 clients); the "
        "server's PhotoIndex indexes them (their cached detector vectors) on the first query",
        "views_per_object": PHOTO_VIEWS,
        "generate_s": round(generate_s, 1),
        "upload_s": round(upload_s, 1),
        **measured,
        "refresh_per_query": refresh_cost(url),
        "detector_alone": predict_alone(np.stack(vectors), queries),
        "load_average": load_average(),
    }


def run_photo_vectors(
    args: argparse.Namespace, count: int, world: World, work: Path
) -> dict[str, Any]:
    """Photo search over count objects: synthetic catalog rows plus precomputed vectors."""
    from moc.server.catalog import Catalog
    from moc.server.db import make_engine

    data_dir = work / f"photo-{count}" / "data"
    data_dir.mkdir(parents=True, exist_ok=True)
    url = f"sqlite:///{data_dir / 'moc.sqlite3'}"
    catalog = Catalog(make_engine(url))
    catalog.migrate()
    token = catalog.create_token("photo-lab")
    catalog.engine.dispose()
    loader = BulkLoader(url, world, args.seed + 17)
    loader.grow(count)
    loader.close()
    t = time.perf_counter()
    vectors = describe_example_views(count, args.workers)
    describe_s = time.perf_counter() - t
    log(f"photo {count}: {count * PHOTO_VIEWS} views described in {describe_s:.0f} s")
    ids = [object_id for object_id, _seq in loader.latest]
    vector_file = work / f"photo-{count}" / "vectors.npz"
    np.savez(
        vector_file,
        ids=np.asarray(ids),
        seqs=np.asarray([seq for _id, seq in loader.latest], dtype=np.int64),
        vectors=vectors,
    )
    queries = photo_queries(args.seed + count, args.photo_queries, count)
    with served(data_dir, None, photo_vectors=vector_file) as server:
        # PhotoIndex.refresh starts from seq 0 and advances ~512 versions a query when
        # nothing is new: warm-up queries bring it to the end of the catalog first.
        warmup = 10 + (loader.seq // 500)
        measured = time_photo(server.url, queries, ids, warmup=warmup, token=token)
    return {
        "objects": count,
        "indexing": "synthetic catalog rows (bulk-inserted as in the search benchmark) and "
        "detector vectors of each example object's scan views (object_view at 0/90/180/270 "
        f"deg, 48 px, as example_model makes them) computed here with Detector.describe in "
        f"{args.workers} processes and loaded with PhotoIndex.add_vectors at server start",
        "views_per_object": PHOTO_VIEWS,
        "describe_s": round(describe_s, 1),
        **measured,
        "refresh_per_query": refresh_cost(url),
        "detector_alone": predict_alone(vectors, queries),
        "load_average": load_average(),
    }


# ---------------------------------------------------------------------- report
def print_tables(result: dict[str, Any]) -> None:
    """The human-readable tables."""
    for run in result.get("search", []):
        print(f"\nsearch on {run['backend']} (HTTP, ms; catalog = Catalog.search alone)")
        head = f"{'objects':>9} {'build s':>8} {'kind':>12} {'n':>4} {'p50':>7} {'p99':>7} {'cat p50':>8} {'cat p99':>8}"
        print(head)
        for entry in run["sizes"]:
            for kind in ("overall", *QUERY_KINDS):
                h = (
                    entry["http"]["overall"]
                    if kind == "overall"
                    else entry["http"]["per_kind"][kind]
                )
                c = (
                    entry["catalog_search"]["overall"]
                    if kind == "overall"
                    else entry["catalog_search"]["per_kind"][kind]
                )
                build = f"{entry['build']['total_s']:>8.1f}" if kind == "overall" else " " * 8
                objects = f"{entry['objects']:>9}" if kind == "overall" else " " * 9
                print(
                    f"{objects} {build} {kind:>12} {h.get('n', 0):>4} {h.get('p50_ms', 0):>7.1f} "
                    f"{h.get('p99_ms', 0):>7.1f} {c.get('p50_ms', 0):>8.1f} {c.get('p99_ms', 0):>8.1f}"
                )
    if result.get("ingest"):
        print(
            f"\n{'ingest':>10} {'workers':>8} {'clients':>8} {'models':>7} {'models/s':>9} {'1 client':>9} {'lost':>5} {'corrupt':>8} {'errors':>7}"
        )
        for run in result["ingest"]:
            v = run["verify"]
            print(
                f"{run['backend']:>10} {run['server_workers']:>8} {run['clients']:>8} {run['models']:>7} {run['models_per_s']:>9.1f} "
                f"{run['baseline_one_client']['models_per_s']:>9.1f} {v['lost_models']:>5} "
                f"{v['corrupted_models']:>8} {run['push_errors']:>7}"
            )
            one = run.get("clients_in_one_process")
            if one:
                vo = one["verify"]
                print(
                    f"{'  (1 proc)':>10} {'':>8} {one['clients']:>8} {one['models']:>7} "
                    f"{one['models_per_s']:>9.1f} {'':>9} {vo['lost_models']:>5} "
                    f"{vo['corrupted_models']:>8} {one['push_errors']:>7}"
                )
            arc = run.get("archive_diagnostic")
            if arc:
                va = arc["verify"]
                print(
                    f"{'  (.tar)':>10} {'':>8} {arc['clients']:>8} {arc['models']:>7} "
                    f"{arc['models_per_s']:>9.1f} {'':>9} {va['lost_models']:>5} "
                    f"{va['corrupted_models']:>8} {arc['push_errors']:>7}"
                )
    if result.get("photo"):
        print(
            f"\n{'photo':>8} {'top1':>6} {'top5':>6} {'p50 ms':>7} {'p99 ms':>7} {'alone top1':>10} {'alone p50':>9}"
        )
        for run in result["photo"]:
            print(
                f"{run['objects']:>8} {run['top1']:>6.3f} {run['top5']:>6.3f} "
                f"{run['latency']['p50_ms']:>7.1f} {run['latency']['p99_ms']:>7.1f} "
                f"{run['detector_alone']['top1']:>10.3f} {run['detector_alone']['latency']['p50_ms']:>9.1f}"
            )
    if result.get("hostile"):
        print_hostile(result["hostile"])
    print("\nsummary:", json.dumps(result["summary"], indent=1))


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
    most = max((run["server_workers"] for run in result.get("ingest", [])), default=1)
    for run in result.get("ingest", []):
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
    for run in result.get("search", []):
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
    for run in result.get("photo", []):
        label = size_label(run["objects"])
        summary[f"photo_top1_{label}"] = run["top1"]
        summary[f"photo_p50_ms_{label}"] = run["latency"]["p50_ms"]
        summary[f"photo_p99_ms_{label}"] = run["latency"]["p99_ms"]
        summary[f"photo_indexing_{label}"] = (
            "uploaded" if "pushed" in run["indexing"] else "add_vectors"
        )
    if result.get("hostile"):
        summary.update(hostile_summary(result["hostile"]))
    p99 = summary.get("search_p99_ms_1e6_postgres")
    rate = summary.get("ingest_models_per_s")
    summary["targets"] = {
        "search_p99_le_50ms_1e6_postgres": None if p99 is None else p99 <= SEARCH_P99_TARGET_MS,
        "ingest_ge_50_models_per_s": None if rate is None else rate >= INGEST_TARGET_MODELS_S,
        "zero_lost_or_corrupted": None
        if summary["lost_models"] is None
        else summary["lost_models"] == 0 and summary["corrupted_models"] == 0,
    }
    if result.get("hostile"):
        runs = result["hostile"]
        summary["targets"].update(
            {
                "hostile_at_least_100_kinds": all(r["kinds"] >= 100 for r in runs),
                "hostile_no_5xx": all(r["server_errors_5xx"] == 0 for r in runs),
                "hostile_every_kind_handled": all(not r["unhandled"] for r in runs),
                "hostile_rss_within_bound": all(
                    r["peak_rss_mib_over_idle"] <= summary["peak_rss_bound_mib_over_idle"]
                    for r in runs
                ),
                "hostile_nothing_left_by_refused": all(
                    r["left_after_collection"]["unreferenced_blob_bytes"]
                    + r["left_after_collection"]["staged_bytes"]
                    == 0
                    for r in runs
                ),
            }
        )
    return summary


PARTS = ("search", "ingest", "photo", "hostile")


def git_commit() -> str:
    """The checkout's commit (with -dirty when files differ from it)."""

    def git(*words: str) -> str:
        return subprocess.run(
            ["git", *words], capture_output=True, text=True, check=False, cwd=SRC.parent
        ).stdout.strip()

    commit = git("rev-parse", "--short", "HEAD") or "unknown"
    return commit + ("-dirty" if git("status", "--porcelain", "--", "src", "benchmarks") else "")


def merge_results(previous: dict[str, Any], out: dict[str, Any], ran: set[str]) -> dict[str, Any]:
    """out with the parts not run now kept from previous; runs says which run gave which."""
    merged = {**previous, **{k: v for k, v in out.items() if k not in PARTS}}
    for part in PARTS:
        if part in ran and part in out:
            merged[part] = out[part]
    runs = dict(previous.get("runs", {}))
    for part in sorted(ran & set(PARTS)):
        runs[part] = {
            "commit": git_commit(),
            "wall_time_s": out["wall_time_s"],
            "command": "PYTHONPATH=src .venv/bin/python benchmarks/server.py "
            + " ".join(sys.argv[1:]),
            "machine": out["machine"],
        }
    merged["runs"] = runs
    merged["summary"] = make_summary({p: merged[p] for p in PARTS if p in merged})
    return merged


def main(argv: list[str] | None = None) -> int:
    """Run the chosen parts, print tables, write benchmarks/results/server.json."""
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
    args = parser.parse_args(argv)
    if args.serve:
        serve(args.serve, args.serve_database_url, args.serve_port, args.serve_photo_vectors)
        return 0
    if args.quick:
        args.sizes, args.queries = "2e3,1e4", 70
        args.clients, args.models_per_client, args.baseline_models = 20, 2, 5
        args.photo_sizes, args.photo_queries = "200,2000", 40
    args.sizes = sorted(parse_sizes(args.sizes))
    args.server_workers = sorted({int(w) for w in str(args.server_workers).split(",") if w})
    photo_sizes = sorted(parse_sizes(args.photo_sizes))
    parts = {p.strip() for p in args.parts.split(",") if p.strip()}
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    check_schema()
    machine = machine_info(args.pg_url if "postgresql" in backends else None)
    if "postgresql" in backends and machine["postgresql"] is None:
        log(f"PostgreSQL unavailable ({machine.get('postgresql_error')}): skipped")
        backends.remove("postgresql")
    world = make_world(args.seed)
    machine["load_average_at_start"] = load_average()
    work = Path(tempfile.mkdtemp(prefix="moc-bench-server-"))
    wall0 = time.perf_counter()
    result: dict[str, Any] = {}
    try:
        if "search" in parts:
            result["search"] = [run_search(args, world, b, work) for b in backends]
        if "ingest" in parts:
            result["ingest"] = []
            for backend in backends:
                for workers in args.server_workers:
                    result["ingest"].append(run_ingest(args, backend, work, workers))
                    if backend == "postgresql" and not args.keep:
                        pg_drop(args.pg_url, PG_DATABASES["ingest"])
        if "hostile" in parts:
            result["hostile"] = []
            for backend in backends:
                url = None
                if backend == "postgresql":
                    url = pg_recreate(args.pg_url, PG_DATABASES["hostile"])
                result["hostile"].append(
                    run_hostile(backend, work, url, log=log, process_cpu_s=process_cpu_s)
                )
                if backend == "postgresql" and not args.keep:
                    pg_drop(args.pg_url, PG_DATABASES["hostile"])
        if "photo" in parts:
            result["photo"] = []
            for count in photo_sizes:
                log(f"photo: {count} objects")
                if count <= 1000:
                    result["photo"].append(run_photo_uploaded(args, count, work))
                else:
                    result["photo"].append(run_photo_vectors(args, count, world, work))
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
        else:
            log(f"data kept in {work}")
    out = {
        "summary": make_summary(result),
        "quick": args.quick,
        "seed": args.seed,
        "machine": machine,
        "measured": {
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
        },
        "baseline": {
            "search": "Catalog.search in-process (no web stack) and GET /healthz (the web "
            "stack's floor), same run",
            "ingest": "one client pushing alone, same server, same run",
            "photo": "Detector.predict in-process on the same vectors and queries",
            "targets": {
                "search_p99_ms_1e6_postgres": SEARCH_P99_TARGET_MS,
                "ingest_models_per_s": INGEST_TARGET_MODELS_S,
            },
        },
        **result,
        "wall_time_s": round(time.perf_counter() - wall0, 1),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if args.out.is_file() and not args.quick and not args.replace:
        # Parts not run now keep their last measurement (named in runs).
        out = merge_results(json.loads(args.out.read_text()), out, parts)
    args.out.write_text(json.dumps(out, indent=2, default=str) + "\n")
    print_tables(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
