"""The search part: a seeded query mix timed through the HTTP API and Catalog.search.

One database per back end is grown through the sizes (synthetic.BulkLoader); at each size
the mix (first page, one common word, one rare word, two words, a filter, a word and a
filter, pages followed by cursor) is timed through GET /api/v1/models of a real server
subprocess (one request at a time over a kept-alive connection) and through Catalog.search
in this process; every page is checked against its query; at the largest size the slowest
search of each kind is explained.
"""

from __future__ import annotations

import argparse
import random
import time
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np

from common import load_average, log

from .postgres import PG_DATABASES, pg_drop, pg_recreate
from .process import served
from .shared import migrate, stats_ms
from .synthetic import (
    COLOURS,
    MATERIALS,
    NOUNS,
    SCAN_KIND_WEIGHTS,
    TAGS,
    BulkLoader,
    World,
)

DEEP_PAGES = 5  # cursors followed after the first page

QUERY_KINDS = (
    "first_page",
    "common_word",
    "rare_word",
    "two_words",
    "filter",
    "word_filter",
    "deep_page",
)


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


def migrated_database(args: argparse.Namespace, backend: str, data_dir: Path) -> str:
    """The URL of a new, migrated, empty catalog database for the search part."""
    if backend == "sqlite":
        url = f"sqlite:///{data_dir / 'moc.sqlite3'}"
    else:
        url = pg_recreate(args.pg_url, PG_DATABASES["search"])
    migrate(url)
    return url


def measure_size(
    args: argparse.Namespace,
    world: World,
    backend: str,
    data_dir: Path,
    url: str,
    loader: BulkLoader,
    size: int,
) -> dict[str, Any]:
    """Grow the database to size objects, then time the query mix over HTTP and in-process."""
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
    log(
        f"search/{backend} {size}: http p50 {entry['http']['overall']['p50_ms']} ms "
        f"p99 {entry['http']['overall']['p99_ms']} ms; catalog p99 "
        f"{entry['catalog_search']['overall']['p99_ms']} ms"
    )
    return entry


def run_search(args: argparse.Namespace, world: World, backend: str, work: Path) -> dict[str, Any]:
    """Grow one database through args.sizes, timing the query mix at each size."""
    data_dir = work / f"search-{backend}"
    data_dir.mkdir(parents=True, exist_ok=True)
    url = migrated_database(args, backend, data_dir)
    loader = BulkLoader(url, world, args.seed)
    per_size = []
    try:
        for size in args.sizes:
            per_size.append(measure_size(args, world, backend, data_dir, url, loader, size))
    finally:
        loader.close()
        if backend == "postgresql" and not args.keep:
            pg_drop(args.pg_url, PG_DATABASES["search"])
    return {"backend": backend, "sizes": per_size}
