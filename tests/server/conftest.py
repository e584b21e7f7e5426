"""Server test fixtures: a fresh catalog per test on every metadata back end, and uploads.

`backend_url` runs a test once on the embedded SQLite and once on the PostgreSQL of this
machine (a fresh schema per test). PostgreSQL tests skip with a message when it cannot be
reached, except under CI=true, where they fail: CI must not pass without them.
"""

from __future__ import annotations

import hashlib
import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from fastapi.testclient import TestClient

from moc.model import ObjectModel
from moc.server.app import ServerSettings, create_app
from moc.server.examples import model_files
from moc.server.local import free_port
from tests.server.modelfiles import manifest_of, reindexed, tar_of

POSTGRES_URL = os.environ.get("MOC_TEST_POSTGRES_URL", "postgresql://postgres@127.0.0.1:5432/test")
BACKENDS = ("sqlite", "postgresql")
__all__ = ["manifest_of", "reindexed", "tar_of"]


def _postgres_admin() -> Any:
    import psycopg

    conninfo = POSTGRES_URL.replace("postgresql+psycopg://", "postgresql://")
    try:
        return psycopg.connect(conninfo, autocommit=True, connect_timeout=5)
    except psycopg.OperationalError as exc:
        message = (
            f"PostgreSQL is not reachable at {POSTGRES_URL} ({str(exc).strip().splitlines()[0]}); "
            "start it (pg_ctlcluster <version> main start) or set MOC_TEST_POSTGRES_URL"
        )
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(message + " — under CI=true the PostgreSQL tests must run")
        pytest.skip(message)


@pytest.fixture(params=BACKENDS)
def backend_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """A database URL for an empty catalog: SQLite in tmp_path, or a new PostgreSQL schema."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'catalog.sqlite3'}"
        return
    admin = _postgres_admin()
    schema = f"moc_test_{uuid.uuid4().hex[:12]}"
    admin.execute(f'CREATE SCHEMA "{schema}"')
    try:
        yield f"{POSTGRES_URL}?options=-csearch_path%3D{schema}"
    finally:
        admin.execute(f'DROP SCHEMA "{schema}" CASCADE')
        admin.close()


@pytest.fixture
def settings(tmp_path: Path, backend_url: str) -> ServerSettings:
    """Server settings with data in tmp_path and metadata on the test's back end."""
    return ServerSettings(data_dir=tmp_path / "data", database_url=backend_url)


@pytest.fixture
def api(settings: ServerSettings) -> Iterator[TestClient]:
    """An HTTP client of a fresh server app."""
    with TestClient(create_app(settings)) as client:
        yield client


def auth(token: str) -> dict[str, str]:
    """The header a lab's token goes in."""
    return {"Authorization": f"Bearer {token}"}


def token_for(api: TestClient, lab: str) -> str:
    """A new write token of lab on api's server."""
    token: str = api.app.state.catalog.create_token(lab)  # type: ignore[attr-defined]
    return token


def upload_files(api: TestClient, token: str, files: dict[str, bytes]) -> Any:
    """Upload a model's files one by one and commit; the commit response."""
    model_id = yaml.safe_load(files["model.yaml"])["id"]
    opened = api.post(
        "/api/v1/uploads",
        json={"model_id": model_id, "files": manifest_of(files)},
        headers=auth(token),
    )
    assert opened.status_code in (200, 201), opened.text
    if opened.json()["state"] == "committed":
        return opened
    upload_id = opened.json()["upload_id"]
    by_digest = {hashlib.sha256(b).hexdigest(): b for b in files.values()}
    for entry in opened.json()["missing"]:
        sent = api.put(
            f"/api/v1/uploads/{upload_id}/blobs/{entry['sha256']}",
            content=by_digest[entry["sha256"]],
            headers=auth(token),
        )
        assert sent.status_code == 201, sent.text
    return api.post(f"/api/v1/uploads/{upload_id}/commit", headers=auth(token))


def upload(api: TestClient, token: str, model: ObjectModel) -> dict[str, Any]:
    """Upload a model through the API; its record (the test fails if the server refuses)."""
    response = upload_files(api, token, model_files(model))
    assert response.status_code in (200, 201), response.text
    record: dict[str, Any] = response.json()
    return record.get("model", record)


class ServerProcess:
    """`moc serve` in a child process (so a test can SIGKILL it and start it again)."""

    def __init__(
        self,
        data_dir: Path,
        database_url: str | None = None,
        port: int | None = None,
        workers: int = 1,
        extra_args: list[str] | None = None,
    ):
        """A server on data_dir (and database_url) at a free port; not started yet."""
        self.data_dir = data_dir
        self.database_url = database_url
        self.workers = workers
        self.extra_args = list(extra_args or [])
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.process: Any = None

    def start(self, timeout_s: float = 60.0) -> ServerProcess:
        """Start the server and wait until /healthz answers."""
        import subprocess
        import sys
        import time
        import urllib.request

        command = [
            sys.executable,
            "-m",
            "moc",
            "serve",
            "--data",
            str(self.data_dir),
            "--port",
            str(self.port),
        ]
        if self.database_url:
            command += ["--database", self.database_url]
        if self.workers > 1:
            command += ["--workers", str(self.workers)]
        command += self.extra_args
        self.process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"moc serve exited: {self.process.stderr.read().decode()}")
            try:
                with urllib.request.urlopen(self.url + "/healthz", timeout=2) as response:
                    if response.status == 200:
                        return self
            except OSError:
                time.sleep(0.1)
        raise RuntimeError(f"moc serve did not answer on {self.url} within {timeout_s} s")

    def kill(self) -> None:
        """SIGKILL the server (no clean shutdown) and wait for it to be gone."""
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait(timeout=30)

    def stop(self) -> None:
        """Stop the server if it runs."""
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=30)
            except Exception:
                self.process.kill()
                self.process.wait(timeout=30)


@pytest.fixture
def server(tmp_path: Path, backend_url: str) -> Iterator[ServerProcess]:
    """A running `moc serve` on the test's back end."""
    process = ServerProcess(tmp_path / "served", backend_url).start()
    try:
        yield process
    finally:
        process.stop()


def server_token(server: ServerProcess, lab: str) -> str:
    """A write token for lab, made by `moc token create` on the server's database."""
    import subprocess
    import sys

    command = [
        sys.executable,
        "-m",
        "moc",
        "token",
        "create",
        "--lab",
        lab,
        "--data",
        str(server.data_dir),
    ]
    if server.database_url:
        command += ["--database", server.database_url]
    result = subprocess.run(command, capture_output=True, text=True, check=True, timeout=60)
    return result.stdout.strip()
