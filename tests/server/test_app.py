"""The server application: settings, the app factory, health and the OpenAPI docs."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from moc.errors import ConfigError
from moc.server.app import ServerSettings, create_app
from moc.server.policy import ServerLimits, limit_names, model_limit_names


def test_healthz_and_docs(tmp_path: Path) -> None:
    client = TestClient(create_app(ServerSettings(data_dir=tmp_path)))
    response = client.get("/healthz")
    assert response.status_code == 200
    assert response.json() == {"status": "ok", "database": "sqlite"}
    assert (tmp_path / "blobs" / "sha256").is_dir()
    schema = client.get("/openapi.json").json()
    assert "/healthz" in schema["paths"]
    assert client.get("/docs").status_code == 200


def test_database_url_must_be_a_known_back_end(tmp_path: Path) -> None:
    settings = ServerSettings(data_dir=tmp_path)
    assert settings.resolved_database_url == f"sqlite:///{tmp_path / 'moc.sqlite3'}"
    assert ServerSettings(data_dir=tmp_path, database_url="postgresql://127.0.0.1/test")
    with pytest.raises(ConfigError, match=r"'mysql://x' is not supported; use one of: sqlite://"):
        ServerSettings(data_dir=tmp_path, database_url="mysql://x")
    with pytest.raises(ConfigError, match="not supported"):
        ServerSettings(data_dir=tmp_path, database_url="sqlite")
    with pytest.raises(ConfigError, match="max_blob_bytes"):
        ServerSettings(data_dir=tmp_path, limits=ServerLimits(max_blob_bytes=0))
    with pytest.raises(ConfigError, match="must not exceed max_model_bytes"):
        ServerLimits(max_blob_bytes=2, max_model_bytes=1)


def test_limits_are_one_policy_set_by_name_and_documented() -> None:
    limits = ServerLimits().with_settings(
        ["max_request_bytes=1024", "gc_grace_s=0.5", "model.max_image_pixels=4096"]
    )
    assert limits.max_request_bytes == 1024 and limits.gc_grace_s == 0.5
    assert limits.model.max_image_pixels == 4096
    assert ServerLimits.from_dict(limits.to_dict()) == limits
    with pytest.raises(ConfigError, match="unknown limit 'max_everything'; known: "):
        ServerLimits().with_settings(["max_everything=1"])
    with pytest.raises(ConfigError, match="NAME=VALUE"):
        ServerLimits().with_settings(["max_request_bytes"])
    with pytest.raises(ConfigError, match="must be a whole number"):
        ServerLimits().with_settings(["max_files=2.5"])
    with pytest.raises(ConfigError, match="must be a number > 0"):
        ServerLimits().with_settings(["gc_interval_s=-1"])
    settings = ServerSettings(data_dir=Path("/tmp/x"), limits=limits)
    assert ServerSettings.from_json(settings.to_json()).limits == limits
    docs = (Path(__file__).resolve().parents[2] / "docs" / "server.md").read_text()
    for name in limit_names():
        assert f"`{name}`" in docs, name
    for name in model_limit_names():
        assert f"`model.{name}`" in docs, name
