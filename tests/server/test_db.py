"""Schema migrations and the search planner, on SQLite and PostgreSQL (backend_url)."""

from __future__ import annotations

import threading
from datetime import UTC, datetime

import pytest
from sqlalchemy import inspect, text

from moc.server import db
from moc.server.catalog import Catalog
from moc.server.db import MIGRATIONS, SCHEMA_VERSION, DatabaseError, make_engine, migrate
from moc.server.examples import example_model, model_files
from moc.server.ingest import UploadLimits, check_manifest, describe_model
from tests.server.conftest import manifest_of


def _indexes(engine: object) -> set[str]:
    return {i["name"] for i in inspect(engine).get_indexes("versions")}  # type: ignore[arg-type]


def test_a_schema_1_database_is_migrated_and_a_newer_one_refused(backend_url: str) -> None:
    engine = make_engine(backend_url)
    with db.write_transaction(engine) as conn:  # a database as schema 1 left it
        db.schema_migrations.create(conn)
        MIGRATIONS[0].upgrade(conn)
        conn.execute(
            db.schema_migrations.insert().values(
                version=1, description="v1", applied_at=datetime.now(UTC)
            )
        )
    assert "ix_versions_lab_uploaded" in _indexes(engine)
    assert migrate(engine) == 1
    found = _indexes(engine)
    assert {"ix_versions_lab_latest", "ix_versions_robot_latest"} <= found
    assert "ix_versions_lab_uploaded" not in found
    assert migrate(engine) == SCHEMA_VERSION  # idempotent
    with engine.begin() as conn:
        conn.execute(
            db.schema_migrations.insert().values(
                version=SCHEMA_VERSION + 1, description="future", applied_at=datetime.now(UTC)
            )
        )
    with pytest.raises(DatabaseError, match=f"schema version {SCHEMA_VERSION + 1}, this moc"):
        migrate(engine)
    engine.dispose()


def test_servers_starting_together_migrate_once(backend_url: str) -> None:
    errors: list[BaseException] = []

    def start() -> None:
        engine = make_engine(backend_url)
        try:
            migrate(engine)
        except BaseException as exc:  # collected: the assertion below names it
            errors.append(exc)
        finally:
            engine.dispose()

    threads = [threading.Thread(target=start) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    engine = make_engine(backend_url)
    with engine.connect() as conn:
        applied = conn.execute(text("SELECT version FROM schema_migrations")).scalars().all()
    assert sorted(applied) == [m.version for m in MIGRATIONS]
    engine.dispose()


def test_unreachable_postgresql_is_a_clear_error() -> None:
    engine = make_engine("postgresql://nobody@127.0.0.1:1/none")
    with pytest.raises(DatabaseError, match="cannot reach the metadata database"):
        migrate(engine)


def test_the_planner_gives_the_same_answers_whichever_index_drives(backend_url: str) -> None:
    catalog = Catalog(make_engine(backend_url))
    catalog.migrate()
    tokens = {lab: catalog.create_token(lab) for lab in ("big-lab", "small-lab")}
    labs = {lab: catalog.lab_for_token(t) for lab, t in tokens.items()}
    expected: dict[tuple[str, str], set[str]] = {}
    for k in range(40):
        lab = "small-lab" if k % 10 == 0 else "big-lab"
        words = "red mug" if k % 4 == 0 else ("red plate" if k % 4 == 1 else "blue bowl")
        if k == 7:
            words = "rare teapot"
        model = example_model(k, name=words, robot=f"robot-{k % 3}")
        files = model_files(model)
        info = describe_model(model, "1.2", sorted(files))
        manifest = check_manifest(
            manifest_of(files),
            UploadLimits(max_files=4096, max_blob_bytes=1 << 30, max_model_bytes=1 << 30),
        )
        lab_record = labs[lab]
        assert lab_record is not None
        catalog.commit(lab_record, None, info, manifest)
        for word in words.split():
            expected.setdefault((word, lab), set()).add(model.metadata.id)
            expected.setdefault((word, f"robot-{k % 3}"), set()).add(model.metadata.id)
    catalog.analyze()

    def ids(**kwargs: object) -> set[str]:
        return {i["model_id"] for i in catalog.search(limit=200, **kwargs)["items"]}  # type: ignore[arg-type]

    # Common word + rare lab, rare word + common lab, two words, word + robot.
    assert ids(query="red", lab="small-lab") == expected[("red", "small-lab")]
    assert ids(query="teapot", lab="big-lab") == expected[("teapot", "big-lab")]
    assert ids(query="red mug") == expected[("mug", "small-lab")] | expected[("mug", "big-lab")]
    assert ids(query="blue", robot="robot-1") == expected[("blue", "robot-1")]
    assert ids(lab="nobody") == set()
    # Paging through a lab-driven search visits every match once.
    seen: list[str] = []
    cursor = None
    while True:
        page = catalog.search(lab="big-lab", limit=7, cursor=cursor)
        seen += [i["model_id"] for i in page["items"]]
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert len(seen) == len(set(seen)) == 36
    catalog.engine.dispose()
