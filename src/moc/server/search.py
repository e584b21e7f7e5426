"""Text and filter search over the catalog's latest versions: a planned index walk, keyset pages.

A query's rarest condition (one of its words, its lab, its robot; each counted up to a cap
on its own index) drives a newest-first walk, every other condition is a check on the
rows it yields, and a page ends at a cursor (upload time, seq) the next page starts
after, so page 1000 costs what page 1 does. Everything a client sends is checked before it
reaches SQL: a cursor this server did not give out, or a time that leaves the calendar
once in UTC, is a 400, never a database error.
"""

from __future__ import annotations

import base64
import binascii
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import and_, exists, func, or_, select
from sqlalchemy.engine import Connection, RowMapping

from moc.server.db import labs, terms, versions
from moc.server.ingest import RequestError, terms_of

MAX_PAGE = 200
MAX_QUERY_WORDS = 16
MAX_CURSOR_CHARS = 200
PLAN_CAP = 20_000  # rows counted per candidate index when planning a search
MAX_SEQ = 2**63 - 1  # seq is a 64-bit integer on every back end


@dataclass(frozen=True, kw_only=True)
class SearchQuery:
    """One search: words, filters, page size and the cursor of the page to read."""

    query: str = ""
    lab: str | None = None
    robot: str | None = None
    scan_kind: str | None = None
    has_experiences: bool | None = None
    since: datetime | None = None
    until: datetime | None = None
    limit: int = 20
    cursor: str | None = None


def utc_time(when: datetime, name: str) -> datetime:
    """when in UTC (it must carry a zone); a 400 naming name when it leaves the calendar."""
    if when.tzinfo is None or when.utcoffset() is None:
        raise RequestError(f"{name} must carry a time zone, e.g. 2026-01-01T00:00:00Z")
    try:
        return when.astimezone(UTC)
    except OverflowError:
        raise RequestError(
            f"{name} is outside the calendar once in UTC: {when.isoformat()}"
        ) from None


def encode_cursor(uploaded_at: datetime, seq: int) -> str:
    """The cursor of the page after the row (uploaded_at, seq)."""
    raw = f"{uploaded_at.astimezone(UTC).isoformat()}|{seq}".encode()
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


def decode_cursor(cursor: str) -> tuple[datetime, int]:
    """(uploaded_at, seq) of a cursor encode_cursor made; a 400 for anything else."""
    refused = RequestError(f"cursor {cursor[:40]!r} is not one this server gave out")
    if len(cursor) > MAX_CURSOR_CHARS:
        raise refused
    try:
        raw = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)).decode()
        when, seq_text = raw.split("|")
        stamp = datetime.fromisoformat(when)
        seq = int(seq_text) if seq_text.isascii() and seq_text.isdigit() else -1
    except (ValueError, UnicodeDecodeError, binascii.Error):
        raise refused from None
    if stamp.tzinfo is None or not 0 <= seq <= MAX_SEQ:
        raise refused
    try:
        return stamp.astimezone(UTC), seq
    except OverflowError:
        raise refused from None


def _checked(q: SearchQuery) -> tuple[list[str], datetime | None, datetime | None]:
    if not 1 <= q.limit <= MAX_PAGE:
        raise RequestError(f"limit must be 1..{MAX_PAGE}, got {q.limit}")
    words = terms_of(q.query)
    if len(words) > MAX_QUERY_WORDS:
        raise RequestError(f"a query may have at most {MAX_QUERY_WORDS} words, got {len(words)}")
    for name, value in (("lab", q.lab), ("robot", q.robot)):
        if value is not None and any(ord(ch) < 32 or ord(ch) == 127 for ch in value):
            raise RequestError(f"{name} must not contain control characters")
    since = None if q.since is None else utc_time(q.since, "since")
    until = None if q.until is None else utc_time(q.until, "until")
    return words, since, until


def search_rows(
    conn: Connection, columns: Sequence[Any], q: SearchQuery
) -> tuple[list[RowMapping], str | None]:
    """One page of rows (the given columns) matching q, newest first; the next page's cursor."""
    words, since, until = _checked(q)
    at_seq = None if not q.cursor else decode_cursor(q.cursor)
    lab_id = None
    if q.lab is not None:
        lab_id = conn.execute(select(labs.c.id).where(labs.c.name == q.lab)).scalar()
        if lab_id is None:
            return [], None
    stmt, key_time, key_seq = _plan(conn, columns, words, lab_id, q.robot)
    stmt = stmt.where(versions.c.is_latest.is_(True), versions.c.deleted_at.is_(None))
    if lab_id is not None:
        stmt = stmt.where(versions.c.lab_id == lab_id)
    if q.robot is not None:
        stmt = stmt.where(versions.c.robot == q.robot)
    if q.scan_kind is not None:
        stmt = stmt.where(versions.c.scan_kind == q.scan_kind)
    if q.has_experiences is not None:
        stmt = stmt.where(
            versions.c.grasp_attempts > 0 if q.has_experiences else versions.c.grasp_attempts == 0
        )
    if since is not None:
        stmt = stmt.where(key_time >= since)
    if until is not None:
        stmt = stmt.where(key_time < until)
    if at_seq is not None:
        at, seq = at_seq
        stmt = stmt.where(or_(key_time < at, and_(key_time == at, key_seq < seq)))
    stmt = stmt.order_by(key_time.desc(), key_seq.desc()).limit(q.limit + 1)
    rows = list(conn.execute(stmt).mappings())
    next_cursor = None
    if len(rows) > q.limit:
        last = rows[q.limit - 1]
        next_cursor = encode_cursor(last["uploaded_at"], int(last["seq"]))
    return rows[: q.limit], next_cursor


def _plan(
    conn: Connection,
    columns: Sequence[Any],
    words: list[str],
    lab_id: int | None,
    robot: str | None,
) -> tuple[Any, Any, Any]:
    """The search's driving index: the rarest of its words, its lab and its robot.

    Each candidate's rows are counted up to PLAN_CAP on its own index; the smallest
    drives the walk newest-first (it already is in upload order) and every other
    condition is a check on the rows it yields. A page then reads about page-size rows
    divided by the other conditions' selectivity, never a common word's whole list.
    """
    counts: list[tuple[int, int, str]] = []  # (capped rows, order, candidate)
    for k, word in enumerate(words):
        inner = select(terms.c.version_seq).where(terms.c.term == word).limit(PLAN_CAP)
        counts.append((_count(conn, inner), k, f"word:{word}"))
    if lab_id is not None:
        inner = (
            select(versions.c.seq)
            .where(versions.c.lab_id == lab_id, versions.c.is_latest.is_(True))
            .limit(PLAN_CAP)
        )
        counts.append((_count(conn, inner), len(counts), "lab"))
    if robot is not None:
        inner = (
            select(versions.c.seq)
            .where(versions.c.robot == robot, versions.c.is_latest.is_(True))
            .limit(PLAN_CAP)
        )
        counts.append((_count(conn, inner), len(counts), "robot"))
    driver = min(counts)[2] if counts else "latest"
    joined = versions.join(labs, labs.c.id == versions.c.lab_id)
    if driver.startswith("word:"):
        first = terms.alias("t0")
        stmt = select(*columns).select_from(
            first.join(versions, versions.c.seq == first.c.version_seq).join(
                labs, labs.c.id == versions.c.lab_id
            )
        )
        stmt = stmt.where(first.c.term == driver[5:])
        probe_seq, key_time, key_seq = first.c.version_seq, first.c.uploaded_at, first.c.version_seq
    else:
        stmt = select(*columns).select_from(joined)
        probe_seq, key_time, key_seq = versions.c.seq, versions.c.uploaded_at, versions.c.seq
    for word in words:
        if driver == f"word:{word}":
            continue
        other = terms.alias()
        stmt = stmt.where(exists().where(other.c.term == word, other.c.version_seq == probe_seq))
    return stmt, key_time, key_seq


def _count(conn: Connection, inner: Any) -> int:
    return int(conn.execute(select(func.count()).select_from(inner.subquery())).scalar_one())
