"""The metadata database: tables, and engines for SQLite and PostgreSQL.

One schema serves both back ends (SQLAlchemy Core, portable types). The tables here are
what the code reads and writes; moc.server.migrations (Alembic) brings a database to them.
"""

from __future__ import annotations

import fcntl
import json
import threading
import weakref
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import (
    BigInteger,
    Boolean,
    Column,
    DateTime,
    Engine,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Table,
    Text,
    UniqueConstraint,
    create_engine,
    event,
)
from sqlalchemy.engine import Connection
from sqlalchemy.pool import QueuePool
from sqlalchemy.types import TypeDecorator

from moc.errors import ConfigError, MocError


class DatabaseError(MocError):
    """The metadata database is unreachable, or its schema is not one this moc can use."""


class UtcDateTime(TypeDecorator[datetime]):
    """A timezone-aware UTC datetime on both back ends (SQLite stores naive text)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime given to a UTC column")
        value = value.astimezone(UTC)
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


class JsonText(TypeDecorator[Any]):
    """JSON kept as text: the same bytes on SQLite and PostgreSQL, parsed on read."""

    impl = Text
    cache_ok = True

    def process_bind_param(self, value: Any, dialect: Any) -> str | None:
        return None if value is None else json.dumps(value, sort_keys=True, allow_nan=False)

    def process_result_value(self, value: str | None, dialect: Any) -> Any:
        return None if value is None else json.loads(value)


# A change to these tables needs a revision in moc/server/migrations/versions: the tests
# compare the schema the revisions build with these tables.
metadata = MetaData()

labs = Table(
    "labs",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("name", String(64), nullable=False, unique=True),
    Column("created_at", UtcDateTime, nullable=False),
)

tokens = Table(
    "tokens",
    metadata,
    Column("id", Integer, primary_key=True, autoincrement=True),
    Column("lab_id", Integer, ForeignKey("labs.id"), nullable=False),
    # sha256 of the token: the token itself is shown once and never stored.
    Column("token_sha256", String(64), nullable=False, unique=True),
    Column("label", String(200), nullable=False, default=""),
    Column("created_at", UtcDateTime, nullable=False),
    Column("revoked_at", UtcDateTime, nullable=True),
)

objects = Table(
    "objects",
    metadata,
    # An object is named by the model id of its first version.
    Column("id", String(64), primary_key=True),
    Column("lab_id", Integer, ForeignKey("labs.id"), nullable=False),
    Column("created_at", UtcDateTime, nullable=False),
    Column("version_count", Integer, nullable=False),
    Column("latest_seq", BigInteger, nullable=True),
)

versions = Table(
    "versions",
    metadata,
    # seq: the upload order (a compact key for files and terms, a watermark for indexes).
    Column("seq", Integer, primary_key=True, autoincrement=True),
    Column("model_id", String(64), nullable=False, unique=True),
    Column("object_id", String(64), ForeignKey("objects.id"), nullable=False),
    Column("version", Integer, nullable=False),
    Column("lab_id", Integer, ForeignKey("labs.id"), nullable=False),
    Column("name", String(200), nullable=False),
    Column("robot", String(200), nullable=False),
    Column("site", String(200), nullable=False),
    Column("scan_kind", String(16), nullable=False),
    Column("tags", JsonText, nullable=False),
    Column("description", Text, nullable=False),
    Column("format_version", String(16), nullable=False),
    Column("created_at", UtcDateTime, nullable=False),  # when the robot scanned it
    Column("uploaded_at", UtcDateTime, nullable=False),
    Column("robot_time_s", Float, nullable=False),
    Column("human_time_s", Float, nullable=False),
    Column("crop_count", Integer, nullable=False),
    Column("grasp_attempts", Integer, nullable=False),
    Column("grasp_successes", Integer, nullable=False),
    Column("has_depth", Boolean, nullable=False),
    Column("file_count", Integer, nullable=False),
    Column("size_bytes", BigInteger, nullable=False),
    Column("thumbnail_path", String(255), nullable=True),
    Column("summary", JsonText, nullable=False),  # what the object page shows
    Column("is_latest", Boolean, nullable=False),
    Column("deleted_at", UtcDateTime, nullable=True),
    UniqueConstraint("object_id", "version", name="uq_versions_object_version"),
)
Index("ix_versions_latest_uploaded", versions.c.is_latest, versions.c.uploaded_at, versions.c.seq)
# Revision 0002: a lab's (or robot's) latest versions, newest first, as one index range.
Index(
    "ix_versions_lab_latest",
    versions.c.lab_id,
    versions.c.is_latest,
    versions.c.uploaded_at,
    versions.c.seq,
)
Index(
    "ix_versions_robot_latest",
    versions.c.robot,
    versions.c.is_latest,
    versions.c.uploaded_at,
    versions.c.seq,
)
Index("ix_versions_object", versions.c.object_id, versions.c.version)

files = Table(
    "files",
    metadata,
    Column("version_seq", Integer, ForeignKey("versions.seq"), primary_key=True),
    Column("path", String(255), primary_key=True),
    Column("sha256", String(64), nullable=False),
    Column("size_bytes", BigInteger, nullable=False),
)
# Revision 0003: which versions name a blob (the collector keeps every blob a live version names).
Index("ix_files_sha256", files.c.sha256)

# Words of the latest versions' names and tags; (term, uploaded_at) walks one word's
# objects newest first, so a text search reads only the page it returns.
terms = Table(
    "terms",
    metadata,
    Column("term", String(64), primary_key=True),
    Column("version_seq", Integer, ForeignKey("versions.seq"), primary_key=True),
    Column("uploaded_at", UtcDateTime, nullable=False),
)
Index("ix_terms_term_uploaded", terms.c.term, terms.c.uploaded_at, terms.c.version_seq)

uploads = Table(
    "uploads",
    metadata,
    Column("id", String(32), primary_key=True),
    Column("lab_id", Integer, ForeignKey("labs.id"), nullable=False),
    Column("model_id", String(64), nullable=False),
    Column("manifest", JsonText, nullable=False),  # [{path, sha256, size_bytes}]
    Column("created_at", UtcDateTime, nullable=False),
    Column("committed_seq", Integer, nullable=True),
    # Revision 0003: when the upload was last opened (the collector drops stale uploads).
    Column("touched_at", UtcDateTime, nullable=True),
    UniqueConstraint("lab_id", "model_id", name="uq_uploads_lab_model"),
)


def normalise_url(url: str) -> str:
    """The SQLAlchemy URL of a database URL (postgresql:// uses the psycopg 3 driver)."""
    scheme, sep, rest = url.partition("://")
    if not sep:
        raise ConfigError(f"database URL {url!r} has no scheme; use sqlite:///… or postgresql://…")
    if scheme in ("postgresql", "postgres"):
        return f"postgresql+psycopg://{rest}"
    return url


def make_engine(url: str, *, pool_size: int = 16) -> Engine:
    """An engine for url with the settings moc relies on (WAL and full fsync on SQLite)."""
    sa_url = normalise_url(url)
    if sa_url.startswith("sqlite"):
        # Kept-open connections: opening one (and its PRAGMAs) cost a fifth of an upload.
        engine = create_engine(
            sa_url,
            connect_args={"check_same_thread": False, "timeout": 60},
            poolclass=QueuePool,
            pool_size=pool_size,
            max_overflow=pool_size,
        )

        @event.listens_for(engine, "connect")
        def _sqlite_connect(dbapi_conn: Any, _record: Any) -> None:
            # Let SQLAlchemy's "begin" below decide how a transaction starts.
            dbapi_conn.isolation_level = None
            cursor = dbapi_conn.cursor()
            cursor.execute("PRAGMA journal_mode=WAL")
            # FULL: a committed upload survives a power cut, not only a crash.
            cursor.execute("PRAGMA synchronous=FULL")
            cursor.execute("PRAGMA foreign_keys=ON")
            cursor.execute("PRAGMA busy_timeout=60000")
            cursor.close()

        @event.listens_for(engine, "begin")
        def _sqlite_begin(conn: Connection) -> None:
            # Writers take the write lock up front; a deferred transaction that upgrades
            # later can fail with "database is locked" instead of waiting.
            immediate = conn.get_execution_options().get("sqlite_immediate", False)
            conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

        return engine
    if sa_url.startswith("postgresql"):
        return create_engine(
            sa_url,
            pool_size=pool_size,
            max_overflow=pool_size,
            pool_pre_ping=True,
            connect_args={"connect_timeout": 10},
        )
    raise ConfigError(f"database URL {url!r} is not supported; use sqlite:///… or postgresql://…")


class _WriterLock:
    """This process's SQLite writers queue on a thread lock, processes on a file lock."""

    def __init__(self, database: str | None) -> None:
        self._thread_lock = threading.Lock()
        self._file = None if database is None else open(database + ".write-lock", "a+b")  # noqa: SIM115

    @contextmanager
    def held(self) -> Iterator[None]:
        with self._thread_lock:
            if self._file is None:
                yield
                return
            fcntl.flock(self._file.fileno(), fcntl.LOCK_EX)  # blocks without holding the GIL
            try:
                yield
            finally:
                fcntl.flock(self._file.fileno(), fcntl.LOCK_UN)


_WRITE_LOCKS: weakref.WeakKeyDictionary[Engine, _WriterLock] = weakref.WeakKeyDictionary()
_LOCKS_GUARD = threading.Lock()


@contextmanager
def write_transaction(engine: Engine) -> Iterator[Connection]:
    """One write transaction; on SQLite, writers queue on a lock first.

    SQLite lets one writer in at a time and makes the others retry after sleeps of up to
    100 ms; queueing writers (threads on a lock, server processes on a lock file beside
    the database) hands the database straight to the next one.
    """
    if engine.dialect.name != "sqlite":
        with engine.begin() as conn:
            yield conn
        return
    with _LOCKS_GUARD:
        lock = _WRITE_LOCKS.get(engine)
        if lock is None:
            database = engine.url.database
            in_memory = not database or database == ":memory:"
            lock = _WRITE_LOCKS[engine] = _WriterLock(None if in_memory else database)
    with lock.held(), engine.execution_options(sqlite_immediate=True).begin() as conn:
        yield conn
