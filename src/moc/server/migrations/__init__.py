"""Schema migrations by Alembic: moc's revisions (versions/), applied under a lock at start.

Revisions 0001-0003 are the hand-written migrations 1-3 of earlier moc versions (table
schema_migrations), so a database those left at version N is stamped at revision 000N and
upgraded from there, in place. Revision 0004 records version 4 in schema_migrations, a
version those earlier mocs refuse as newer than they know. An upgrade is one transaction
under the SQLite writers' lock or a PostgreSQL advisory lock: servers that start together
migrate once, one after another. A database at a revision this moc does not know is refused.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine, inspect, text
from sqlalchemy.engine import Connection
from sqlalchemy.exc import OperationalError

from moc.server import db
from moc.server.db import DatabaseError

LEGACY_TABLE = "schema_migrations"
# The hand-written migrations' versions and the revisions that build the same schema.
LEGACY_REVISIONS = {1: "0001", 2: "0002", 3: "0003"}
_PG_LOCK_KEY = 0x6D6F63  # "moc": the advisory lock serialising migrations (as before Alembic)
_HERE = Path(__file__).resolve().parent
# Alembic's `context` and `op` are module-wide proxies: one run at a time in a process.
_ALEMBIC_GUARD = threading.Lock()


def alembic_config(connection: Connection | None = None) -> Config:
    """Alembic's configuration of moc's revisions (no alembic.ini), to run on connection."""
    config = Config()
    config.set_main_option("script_location", str(_HERE))
    config.set_main_option("path_separator", "os")
    config.attributes["connection"] = connection
    return config


def include_name(name: str | None, type_: str, _parents: Any) -> bool:
    """Whether autogenerate compares a database object with moc.server.db's tables."""
    # The hand-written migrations' table is kept (see revision 0004), not one of db's tables.
    return not (type_ == "table" and name == LEGACY_TABLE)


@functools.cache
def _scripts() -> ScriptDirectory:
    return ScriptDirectory.from_config(alembic_config())


def head_revision() -> str:
    """The newest revision this moc knows."""
    head = _scripts().get_current_head()
    if head is None:  # only a broken install has no revisions
        raise DatabaseError(f"no schema revisions found in {_HERE / 'versions'}")
    return head


def current_revision(conn: Connection) -> str | None:
    """The Alembic revision of the database conn is on (None before Alembic touched it)."""
    return MigrationContext.configure(conn).get_current_revision()


@contextmanager
def locked_connection(engine: Engine) -> Iterator[Connection]:
    """A write transaction holding the migration lock: one migrating server at a time."""
    with db.write_transaction(engine) as conn:
        if conn.dialect.name == "postgresql":
            # Held until the transaction ends; SQLite's writers' lock is held already.
            conn.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": _PG_LOCK_KEY})
        yield conn


def migrate(engine: Engine) -> str | None:
    """Bring the database to the head revision; the revision it was at (None: a new one).

    A database of the hand-written migrations is reported at (and stamped with) the
    revision of its version.
    """
    try:
        with locked_connection(engine) as conn:
            before = _starting_revision(conn)
            with _ALEMBIC_GUARD:
                if before is not None and current_revision(conn) is None:
                    MigrationContext.configure(conn).stamp(_scripts(), before)
                command.upgrade(alembic_config(conn), "head")
            return before
    except OperationalError as exc:
        raise DatabaseError(
            f"cannot reach the metadata database {engine.url.render_as_string(hide_password=True)}: "
            f"{str(exc.orig).strip().splitlines()[0] if exc.orig else exc}"
        ) from exc


def downgrade(engine: Engine, revision: str) -> None:
    """Take the database back to revision ("base": no tables) under the migration lock."""
    with locked_connection(engine) as conn, _ALEMBIC_GUARD:
        command.downgrade(alembic_config(conn), revision)


def _starting_revision(conn: Connection) -> str | None:
    """The revision the database is at, its hand-written version's one, or None if new."""
    current = current_revision(conn)
    if current is not None:
        known = {script.revision for script in _scripts().walk_revisions()}
        if current not in known:
            raise DatabaseError(
                f"the database has schema revision {current}, this moc knows up to "
                f"{head_revision()}: upgrade moc before serving this database"
            )
        return current
    tables = set(inspect(conn).get_table_names())
    if LEGACY_TABLE in tables:
        version = conn.execute(text(f"SELECT MAX(version) FROM {LEGACY_TABLE}")).scalar()
        if version in LEGACY_REVISIONS:
            return LEGACY_REVISIONS[version]
        if version is not None:
            raise DatabaseError(
                f"the database has schema version {version} in {LEGACY_TABLE} and no "
                f"Alembic revision (table alembic_version); this moc upgrades versions "
                f"{min(LEGACY_REVISIONS)}-{max(LEGACY_REVISIONS)} only"
            )
    ours = sorted(tables & set(db.metadata.tables))
    if ours:
        # Building the schema over them could mix two schemas; the operator must decide.
        raise DatabaseError(
            f"the database has moc's tables ({', '.join(ours)}) but no schema version "
            f"(no alembic_version or {LEGACY_TABLE} table): restore it from a backup "
            "or give moc an empty database"
        )
    return None
