"""Hostile and careless input to the object database, on SQLite and PostgreSQL (issue 15).

The catalogue (tests/server/hostile_cases.py) reproduces each attack of the review against
a server with small limits (so every attack is cheap to send here), and each kind must be
refused with its documented 4xx — never a 5xx, never accepted. Then: what refused uploads
left on disk, the collector, the pages one lab could break, private caching, and the
OpenAPI schema documenting every error status a route gives.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update

from moc.model.limits import ModelLimits
from moc.server.app import ServerSettings, create_app
from moc.server.db import versions
from moc.server.gc import collect, live_references
from moc.server.policy import ServerLimits
from tests.server.conftest import POSTGRES_URL, _postgres_admin
from tests.server.hostile_cases import ATTACKS, Attack, Ctx, Outcome, run_attack, setup
from tests.server.hostile_transport import AppTarget

KIB, MIB = 1024, 1024 * 1024
# Small limits: every attack of the review is sent at a size just over them.
TEST_LIMITS = ServerLimits(
    max_request_bytes=2 * MIB,
    max_manifest_bytes=256 * KIB,
    max_files=300,
    max_blob_bytes=1 * MIB,
    max_model_bytes=4 * MIB,
    model=ModelLimits(
        max_files=300,
        max_yaml_bytes=256 * KIB,
        max_image_pixels=256 * 256,
        max_model_pixels=1 * MIB,
        max_points=20_000,
        max_ply_bytes=512 * KIB,
        max_array_bytes=1 * MIB,
        max_model_array_bytes=2 * MIB,
    ),
    validation_budget_bytes=16 * MIB,
    max_photo_bytes=2 * MIB,
    max_photo_pixels=1 * MIB,
    photo_side_px=320,
    anonymous_rate_per_s=0.2,
    anonymous_burst=3,
)


class Served:
    """One server app for the whole module on one back end, and the catalogue's results."""

    def __init__(self, client: TestClient, ctx: Ctx, data_dir: Path) -> None:
        self.client = client
        self.ctx = ctx
        self.data_dir = data_dir
        self.outcomes: dict[str, Outcome] = {}


@pytest.fixture(scope="module", params=("sqlite", "postgresql"))
def served(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Served]:
    """A server with TEST_LIMITS on a back end, two labs' tokens and one stored model."""
    root = tmp_path_factory.mktemp(f"hostile-{request.param}")
    admin = schema = None
    url = f"sqlite:///{root / 'catalog.sqlite3'}"
    if request.param == "postgresql":
        admin = _postgres_admin()
        schema = f"moc_hostile_{uuid.uuid4().hex[:12]}"
        admin.execute(f'CREATE SCHEMA "{schema}"')
        url = f"{POSTGRES_URL}?options=-csearch_path%3D{schema}"
    settings = ServerSettings(
        data_dir=root / "data", database_url=url, limits=TEST_LIMITS, collect_garbage=False
    )
    try:
        with TestClient(create_app(settings)) as client:
            catalog = client.app.state.catalog  # type: ignore[attr-defined]
            ctx = Ctx(
                target=AppTarget(client),
                token=catalog.create_token("lab-a"),
                other_token=catalog.create_token("lab-b"),
                limits=TEST_LIMITS,
            )
            setup(ctx)
            yield Served(client, ctx, root / "data")
    finally:
        if admin is not None:
            admin.execute(f'DROP SCHEMA "{schema}" CASCADE')
            admin.close()


def _held_bytes(data_dir: Path) -> tuple[int, int]:
    """(bytes of stored blobs, bytes staged for uploads) under a server's data folder."""
    blobs = data_dir / "blobs"
    stored = sum(p.stat().st_size for p in (blobs / "sha256").rglob("*") if p.is_file())
    staged = sum(
        p.stat().st_size
        for folder in ("pending", "partial")
        for p in (blobs / folder).rglob("*")
        if p.is_file()
    )
    return stored, staged


def test_the_catalogue_has_more_than_100_kinds_covering_every_item() -> None:
    kinds = [a.kind for a in ATTACKS]
    assert len(kinds) == len(set(kinds)) >= 100
    assert {a.item for a in ATTACKS} >= {0, 1, 3, 4, 5, 6, 8, 9, 10, 11}


@pytest.mark.parametrize("attack", ATTACKS, ids=[a.kind for a in ATTACKS])
def test_each_kind_is_refused_as_documented(served: Served, attack: Attack) -> None:
    before = _held_bytes(served.data_dir)
    outcome = run_attack(served.ctx, attack)
    served.outcomes[attack.kind] = outcome
    assert outcome.handled, f"{attack.kind}: got {outcome.status}: {outcome.detail}"
    assert 0 < outcome.status < 500
    if attack.item in (3, 4, 5) and outcome.status in (400, 413, 422):
        # Refused as a model or archive: nothing it sent is kept, not even for a moment.
        assert _held_bytes(served.data_dir) == before, attack.kind
    assert served.client.get("/healthz").json()["status"] == "ok"


def test_pages_and_stats_still_work_for_everyone(served: Served) -> None:
    client = served.client
    assert client.get("/", headers={"Accept": "text/html"}).status_code == 200
    stats = client.get("/api/v1/stats")
    assert stats.status_code == 200 and stats.json()["robot_time_s"] < 1e9
    assert client.get("/api/v1/models?q=example").status_code == 200


def test_after_collection_only_live_models_are_on_disk(served: Served) -> None:
    """Everything refused or abandoned is gone once the collector ran (no upload running)."""
    app_state: Any = served.client.app.state  # type: ignore[attr-defined]
    catalog, store = app_state.catalog, app_state.blobs
    report = collect(catalog, store, grace_s=0.0, stale_upload_s=0.0)
    assert report.stale_uploads >= 1  # the catalogue leaves abandoned uploads behind
    stored = [d for d, _, _ in store.stored()]
    assert set(live_references(catalog, stored)) == set(stored)  # every blob a live model's
    assert _held_bytes(served.data_dir)[1] == 0  # and nothing staged is left
    assert served.client.get(f"/api/v1/models/{served.ctx.stored_id}").status_code == 200


def test_a_row_stored_before_the_limits_cannot_break_the_pages(
    tmp_path: Path, backend_url: str
) -> None:
    """A robot time of 1e308 already in the database (an older server took it): pages work."""
    settings = ServerSettings(data_dir=tmp_path / "data", database_url=backend_url)
    with TestClient(create_app(settings)) as client:
        catalog = client.app.state.catalog  # type: ignore[attr-defined]
        ctx = Ctx(AppTarget(client), catalog.create_token("lab-a"), "", ServerLimits())
        setup(ctx)
        setup(ctx)  # two of them: their sum would overflow
        with catalog.engine.begin() as conn:
            conn.execute(update(versions).values(robot_time_s=1.0e308, human_time_s=1.0e308))
        catalog._stats = None  # as after a restart
        for path in ("/", "/api/v1/stats", "/api/v1/models", f"/api/v1/models/{ctx.stored_id}"):
            assert client.get(path, headers={"Accept": "text/html"}).status_code == 200, path
        assert client.get("/api/v1/stats").json()["robot_time_s"] < 1e12


def test_private_files_are_not_cached_publicly(tmp_path: Path, backend_url: str) -> None:
    settings = ServerSettings(
        data_dir=tmp_path / "data", database_url=backend_url, public_reads=False
    )
    with TestClient(create_app(settings)) as client:
        catalog = client.app.state.catalog  # type: ignore[attr-defined]
        ctx = Ctx(AppTarget(client), catalog.create_token("lab-a"), "", ServerLimits())
        setup(ctx)
        path = f"/api/v1/models/{ctx.stored_id}/files/crops/000.png"
        assert client.get(path).status_code == 401
        got = client.get(path, headers=ctx.auth())
        assert got.status_code == 200
        assert got.headers["cache-control"].startswith("private")
        assert "authorization" in got.headers["vary"].lower()
        archive = client.get(f"/api/v1/models/{ctx.stored_id}/archive", headers=ctx.auth())
        assert "no-store" in archive.headers["cache-control"]
    public = ServerSettings(data_dir=tmp_path / "public", database_url=backend_url)
    with TestClient(create_app(public)) as client:
        catalog = client.app.state.catalog  # type: ignore[attr-defined]
        ctx = Ctx(AppTarget(client), catalog.create_token("lab-a"), "", ServerLimits())
        setup(ctx)
        got = client.get(f"/api/v1/models/{ctx.stored_id}/files/crops/000.png")
        assert "immutable" in got.headers["cache-control"] and "vary" not in got.headers


def test_every_route_documents_its_error_statuses() -> None:
    app = create_app(ServerSettings(data_dir=Path("/tmp") / f"moc-openapi-{uuid.uuid4().hex}"))
    schema = app.openapi()
    for path, methods in schema["paths"].items():
        for method, operation in methods.items():
            codes = set(operation["responses"])
            assert {"400", "413", "422"} <= codes, (method, path, sorted(codes))
            for code, answer in operation["responses"].items():
                if code.startswith(("4", "5")):
                    ref = answer["content"]["application/json"]["schema"]["$ref"]
                    assert ref.endswith("/ErrorBody"), (method, path, code)
