"""The synthetic catalog the search and photo parts measure: its population, rows, bulk loader.

Objects are drawn from a fixed World (100 labs of Zipf-like sizes, 1-4 robots each, names
like "red ceramic mug 0421" from word lists, 0-3 tags, three scan kinds, 30 % with grasp
attempts, 5 % with a second version, uploaded_at uniform over the last year, three files
rows per version) and bulk-inserted straight into moc.server.db's tables.
"""

from __future__ import annotations

import hashlib
import json
import random
import sqlite3
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np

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
SCAN_KINDS = tuple(SCAN_KIND_WEIGHTS)

N_LABS = 100

BATCH_OBJECTS = 50_000

SQLITE_STAMP = "%Y-%m-%d %H:%M:%S.%f"  # how SQLAlchemy stores a naive DATETIME on SQLite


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


@dataclass(frozen=True, kw_only=True)
class Draws:
    """The random columns of one batch of objects, in the order they are drawn."""

    lab: np.ndarray
    colour: np.ndarray
    material: np.ndarray
    has_material: np.ndarray
    noun: np.ndarray
    number: np.ndarray
    n_tags: np.ndarray
    tag_idx: np.ndarray
    kind: np.ndarray
    attempts: np.ndarray
    successes: np.ndarray
    uploaded_us: np.ndarray
    two_versions: np.ndarray
    earlier_us: np.ndarray
    robot_pick: np.ndarray
    robot_s: np.ndarray
    human_s: np.ndarray
    raw_ids: bytes


def draw_batch(world: World, rng: np.random.Generator, count: int) -> Draws:
    """Every random column of count objects (the draw order fixes the catalog per seed)."""
    lab = rng.choice(N_LABS, count, p=world.lab_weights)
    colour = rng.choice(len(COLOURS), count, p=world.colour_weights)
    material = rng.choice(len(MATERIALS), count, p=world.material_weights)
    has_material = rng.random(count) < 0.7
    noun = rng.choice(len(NOUNS), count, p=world.noun_weights)
    number = rng.integers(0, 10_000, count)
    n_tags = rng.choice(4, count, p=[0.2, 0.4, 0.3, 0.1])
    tag_idx = rng.choice(len(TAGS), (count, 3), p=world.tag_weights)
    kind = rng.choice(len(SCAN_KIND_WEIGHTS), count, p=list(SCAN_KIND_WEIGHTS.values()))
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
    return Draws(
        lab=lab,
        colour=colour,
        material=material,
        has_material=has_material,
        noun=noun,
        number=number,
        n_tags=n_tags,
        tag_idx=tag_idx,
        kind=kind,
        attempts=attempts,
        successes=successes,
        uploaded_us=uploaded_us,
        two_versions=two_versions,
        earlier_us=earlier_us,
        robot_pick=robot_pick,
        robot_s=robot_s,
        human_s=human_s,
        raw_ids=raw_ids,
    )


@dataclass(frozen=True, kw_only=True, slots=True)
class SynthObject:
    """One synthetic object: what its version rows say, and its versions' times and ids."""

    lab_no: int
    name: str
    tags: list[str]
    robot: str
    scan_kind: str
    crops: int
    attempts: int
    successes: int
    summary: str  # the versions' summary JSON
    robot_s: float
    human_s: float
    times: list[datetime]  # uploaded_at of each version, oldest first
    ids: list[str]  # model id of each version; the first is the object's id


def model_summary(crops: int, attempts: int, successes: int) -> str:
    """The summary JSON a version row carries (as the catalog stores it)."""
    return json.dumps(
        {
            "crops": crops,
            "depth": None,
            "detector": None,
            "grasps": {
                "attempts": attempts,
                "best_estimates": [],
                "chosen_index": 0,
                "proposals": 12,
                "successes": successes,
                "tried": [],
            },
            "phases": {"scan": {"human_time_s": 10.0, "robot_time_s": 300.0}},
            "registration": [],
        },
        sort_keys=True,
    )


def synth_object(world: World, d: Draws, i: int) -> SynthObject:
    """Object i of a batch, read off its draws."""
    lab_no = int(d.lab[i])
    robots = world.robots[lab_no]
    words = [COLOURS[d.colour[i]]]
    if d.has_material[i]:
        words.append(MATERIALS[d.material[i]])
    words += [NOUNS[d.noun[i]], f"{int(d.number[i]):04d}"]
    scan_kind = SCAN_KINDS[int(d.kind[i])]
    crops = {"basic": 144, "minimal": 24, "other": 8}[scan_kind]
    n_att, n_ok = int(d.attempts[i]), int(d.successes[i])
    up = world.start + timedelta(microseconds=int(d.uploaded_us[i]))
    times = [up]
    if d.two_versions[i]:
        times.insert(0, max(world.start, up - timedelta(microseconds=int(d.earlier_us[i]))))
    ids = [
        str(uuid.UUID(bytes=d.raw_ids[32 * i + 16 * k : 32 * i + 16 * k + 16], version=4))
        for k in range(len(times))
    ]
    return SynthObject(
        lab_no=lab_no,
        name=" ".join(words),
        tags=sorted({TAGS[t] for t in d.tag_idx[i, : d.n_tags[i]]}),
        robot=robots[int(d.robot_pick[i] * len(robots))],
        scan_kind=scan_kind,
        crops=crops,
        attempts=n_att,
        successes=n_ok,
        summary=model_summary(crops, n_att, n_ok),
        robot_s=float(d.robot_s[i]),
        human_s=float(d.human_s[i]),
        times=times,
        ids=ids,
    )


def version_row(
    world: World,
    obj: SynthObject,
    k: int,
    seq: int,
    tags_text: str,
    when_s: Any,
    *,
    stamp: Callable[[datetime], Any],
    flag: Callable[[bool], Any],
) -> tuple[Any, ...]:
    """The versions row of obj's version k (VERSION_COLUMNS), stored as seq; when_s is its
    uploaded_at as stamped."""
    return (
        seq,
        obj.ids[k],
        obj.ids[0],
        k + 1,
        obj.lab_no + 1,
        obj.name,
        obj.robot,
        f"{world.labs[obj.lab_no]}-site",
        obj.scan_kind,
        tags_text,
        "",
        "1.2",
        stamp(obj.times[k] - timedelta(hours=2)),
        when_s,
        obj.robot_s,
        obj.human_s,
        obj.crops,
        obj.attempts,
        obj.successes,
        flag(obj.scan_kind == "basic"),
        3,
        120_000 + obj.crops * 9_000,
        "crops/072.png",
        obj.summary,
        flag(k == len(obj.times) - 1),
        None,
    )


def add_object(
    out: Batch,
    world: World,
    obj: SynthObject,
    terms: list[str],
    seq: int,
    *,
    stamp: Callable[[datetime], Any],
    flag: Callable[[bool], Any],
) -> int:
    """Append obj's rows (versions, their files; terms and objects row of the latest) to out;
    the next free seq."""
    tags_text = json.dumps(obj.tags, sort_keys=True, allow_nan=False)
    for k, when in enumerate(obj.times):
        when_s = stamp(when)
        out.versions.append(
            version_row(world, obj, k, seq, tags_text, when_s, stamp=stamp, flag=flag)
        )
        for path, size in (
            ("crops/072.png", 9_000),
            ("grasps.yaml", 2_000),
            ("model.yaml", 4_000),
        ):
            digest = hashlib.sha256(f"{obj.ids[k]}/{path}".encode()).hexdigest()
            out.files.append((seq, path, digest, size))
        if k == len(obj.times) - 1:  # the latest version
            for term in terms:
                out.terms.append((term, seq, when_s))
            out.objects.append(
                (obj.ids[0], obj.lab_no + 1, stamp(obj.times[0]), len(obj.times), seq)
            )
            out.latest.append((obj.ids[0], seq))
        seq += 1
    return seq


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

    stamp and flag turn datetimes and booleans into what the back end's bulk path takes;
    terms rows are exactly as the catalog makes them (terms_of(name, *tags)[:MAX_TERMS]).
    """
    from moc.server.ingest import MAX_TERMS, terms_of

    draws = draw_batch(world, np.random.default_rng([seed, start]), count)
    out = Batch()
    seq = seq0
    for i in range(count):
        obj = synth_object(world, draws, i)
        terms = terms_of(obj.name, *obj.tags)[:MAX_TERMS]
        seq = add_object(out, world, obj, terms, seq, stamp=stamp, flag=flag)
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
