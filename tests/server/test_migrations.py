"""Schema migrations by Alembic, on SQLite and PostgreSQL (backend_url).

A new database gets the head revision; databases the hand-written migrations of earlier
mocs left at versions 1-3 are upgraded in place with their rows; servers starting together
migrate once; databases this moc cannot serve are refused with a message saying why.
"""

from __future__ import annotations

import multiprocessing
from typing import Any

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import Engine, inspect, text

from moc.server import db
from moc.server.catalog import Catalog
from moc.server.db import DatabaseError, make_engine
from moc.server.migrations import (
    LEGACY_REVISIONS,
    LEGACY_TABLE,
    current_revision,
    downgrade,
    head_revision,
    include_name,
    migrate,
)
from tests.server import legacy_schema


def _differences(engine: Engine) -> list[Any]:
    """What Alembic's autogenerate finds between the database and moc.server.db's tables."""
    with engine.connect() as conn:
        options = {"compare_type": True, "include_name": include_name}
        context = MigrationContext.configure(conn, opts=options)
        return list(compare_metadata(context, db.metadata))


def _state(engine: Engine) -> tuple[str | None, list[int]]:
    """The database's Alembic revision and the versions in the hand-written migrations' table."""
    with engine.connect() as conn:
        legacy = conn.execute(text(f"SELECT version FROM {LEGACY_TABLE} ORDER BY version"))
        return current_revision(conn), list(legacy.scalars())


def test_the_head_is_the_newest_revision_and_the_old_versions_map_onto_revisions() -> None:
    assert head_revision() == "0004"
    assert LEGACY_REVISIONS == {1: "0001", 2: "0002", 3: "0003"}


def test_a_new_database_gets_the_head_revision_and_exactly_the_tables(backend_url: str) -> None:
    engine = make_engine(backend_url)
    assert migrate(engine) is None
    assert _differences(engine) == []
    # Version 4 makes the mocs from before Alembic refuse the database.
    assert _state(engine) == (head_revision(), [4])
    assert migrate(engine) == head_revision()  # nothing left to do
    assert _state(engine) == (head_revision(), [4])
    engine.dispose()


@pytest.mark.parametrize("version", sorted(LEGACY_REVISIONS))
def test_a_database_of_the_hand_written_migrations_is_upgraded_in_place(
    backend_url: str, version: int
) -> None:
    engine = make_engine(backend_url)
    legacy_schema.build(engine, version)
    rows = legacy_schema.fill(engine, version)
    assert migrate(engine) == LEGACY_REVISIONS[version]
    assert _differences(engine) == []
    assert _state(engine) == (head_revision(), [*range(1, version + 1), 4])
    assert legacy_schema.read(engine, rows) == rows
    # Today's code serves the old rows and writes new ones next to them.
    catalog = Catalog(engine)
    lab = catalog.lab_for_token(legacy_schema.TOKEN)
    assert lab is not None and lab.name == "old-lab"
    assert [i["model_id"] for i in catalog.search(query="mug")["items"]] == [legacy_schema.MODEL_ID]
    assert catalog.lab_for_token(catalog.create_token("new-lab")) is not None
    engine.dispose()


def test_databases_this_moc_cannot_serve_are_refused(backend_url: str) -> None:
    engine = make_engine(backend_url)
    migrate(engine)
    with db.write_transaction(engine) as conn:  # as a newer moc would leave it
        conn.execute(text("UPDATE alembic_version SET version_num = '9999'"))
    with pytest.raises(DatabaseError, match="schema revision 9999, this moc knows up to 0004"):
        migrate(engine)
    with db.write_transaction(engine) as conn:  # the Alembic revision lost: only version 4
        conn.execute(text("DROP TABLE alembic_version"))
    with pytest.raises(DatabaseError, match="schema version 4 in schema_migrations and no"):
        migrate(engine)
    with db.write_transaction(engine) as conn:  # moc's tables without any version
        conn.execute(text(f"DROP TABLE {LEGACY_TABLE}"))
    with pytest.raises(DatabaseError, match=r"moc's tables \(files, labs, .*no schema version"):
        migrate(engine)
    engine.dispose()


def test_a_downgrade_to_base_removes_everything_and_the_upgrade_rebuilds_it(
    backend_url: str,
) -> None:
    engine = make_engine(backend_url)
    migrate(engine)
    downgrade(engine, "base")
    assert set(inspect(engine).get_table_names()) == {"alembic_version"}
    assert migrate(engine) is None
    assert _differences(engine) == []
    engine.dispose()


def _start(url: str, errors: Any) -> None:
    """One server's start: migrate (in a child process, as each `moc serve` worker does)."""
    engine = make_engine(url)
    try:
        migrate(engine)
    except BaseException as exc:  # reported to the test, which names it
        errors.put(repr(exc))
    finally:
        engine.dispose()


@pytest.mark.parametrize("start", ["new", "version 1"])
def test_servers_starting_together_migrate_once(backend_url: str, start: str) -> None:
    if start == "version 1":
        engine = make_engine(backend_url)
        legacy_schema.build(engine, 1)
        engine.dispose()
    # Forked processes share nothing Alembic or the locks keep in memory, as workers do.
    context = multiprocessing.get_context("fork")
    errors = context.Queue()
    starts = [context.Process(target=_start, args=(backend_url, errors)) for _ in range(4)]
    for process in starts:
        process.start()
    for process in starts:
        process.join(timeout=120)
    assert [p.exitcode for p in starts] == [0] * 4
    assert errors.empty(), errors.get()
    engine = make_engine(backend_url)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT version_num FROM alembic_version")).scalars().all() == [
            head_revision()
        ]
    assert _state(engine)[1] == ([1, 4] if start == "version 1" else [4])
    engine.dispose()


def test_unreachable_postgresql_is_a_clear_error() -> None:
    engine = make_engine("postgresql://nobody@127.0.0.1:1/none")
    with pytest.raises(DatabaseError, match="cannot reach the metadata database"):
        migrate(engine)
