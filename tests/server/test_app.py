"""The server application: settings, the app factory, health and the OpenAPI docs."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from moc.errors import ConfigError
from moc.server.app import ServerSettings, create_app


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
        ServerSettings(data_dir=tmp_path, max_blob_bytes=0)
