"""The server survives crashes and crowds: SIGKILL mid-upload, 300 concurrent robots."""

from __future__ import annotations

import hashlib
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

from moc.client import Client, RetryPolicy, folder_manifest
from moc.model import write_model
from moc.server.examples import example_model
from tests.server.conftest import ServerProcess, server_token


@pytest.mark.slow
def test_sigkill_during_an_upload_leaves_no_partial_model_and_the_push_resumes(
    tmp_path: Path, backend_url: str
) -> None:
    server = ServerProcess(tmp_path / "data", backend_url).start()
    token = server_token(server, "lab-a")
    model = example_model(1, views=24, view_px=64)
    folder = write_model(model, tmp_path / "m")
    total = sum(f["size_bytes"] for f in folder_manifest(folder))
    killed = threading.Event()

    def kill_halfway(phase: str, done: int, whole: int) -> None:
        if phase == "upload" and done > whole // 2 and not killed.is_set():
            killed.set()
            server.kill()

    try:
        # Small bundles, so the upload takes many requests and the kill lands amid them.
        first = Client(
            server.url,
            token=token,
            progress=kill_halfway,
            chunk_bytes=16384,
            retry=RetryPolicy(attempts=2, backoff_s=0.05),
        )
        with first, pytest.raises(Exception, match="failed 2 times"):
            first.push(folder)
        assert killed.is_set()

        server.start()  # same data folder and database
        with Client(server.url) as reader:
            assert reader.search()["items"] == []  # nothing half-published
            assert reader.stats()["versions"] == 0

        sent: list[tuple[str, int, int]] = []
        second = Client(
            server.url, token=token, progress=lambda *a: sent.append(a), chunk_bytes=16384
        )
        with second:
            record = second.push(folder)
        assert record["model_id"] == model.metadata.id
        resent = max(s[2] for s in sent)
        assert 0 < resent < total  # only what the killed server had not stored
        _check_intact(server.url, folder, model.metadata.id)

        # A crash while the client waits: the server comes back during the retries.
        other = write_model(example_model(2, views=24), tmp_path / "m2")
        restarted = threading.Event()

        def kill_and_restart(phase: str, done: int, whole: int) -> None:
            if phase == "upload" and done > whole // 3 and not restarted.is_set():
                restarted.set()
                server.kill()
                threading.Thread(target=server.start, daemon=True).start()

        patient = RetryPolicy(attempts=12, backoff_s=0.25, max_backoff_s=2.0)
        third = Client(
            server.url, token=token, progress=kill_and_restart, retry=patient, chunk_bytes=16384
        )
        with third:
            record = third.push(other)
        assert restarted.is_set()
        _check_intact(server.url, other, record["model_id"])
    finally:
        server.stop()


def _check_intact(url: str, folder: Path, model_id: str) -> None:
    """Every file of folder is on the server under model_id with the same bytes."""
    with Client(url) as reader:
        record = reader.model(model_id)
        stored = {f["path"]: f["sha256"] for f in record["files"]}
        local = {f["path"]: f["sha256"] for f in folder_manifest(folder)}
        assert stored == local
        for path, digest in local.items():
            body = reader.request("GET", f"/api/v1/models/{model_id}/files/{path}").body
            assert hashlib.sha256(body).hexdigest() == digest


@pytest.mark.slow
def test_300_concurrent_robots_upload_and_nothing_is_lost_or_corrupted(
    tmp_path: Path, backend_url: str
) -> None:
    server = ServerProcess(tmp_path / "data", backend_url).start()
    clients = 300
    try:
        tokens = [server_token(server, f"lab-{k}") for k in range(3)]
        folders = [
            write_model(example_model(1000 + k, views=2, view_px=32), tmp_path / "models" / str(k))
            for k in range(clients)
        ]
        start = threading.Barrier(clients)

        def robot(k: int) -> dict[str, Any]:
            patient = RetryPolicy(attempts=10, backoff_s=0.2, max_backoff_s=3.0)
            with Client(server.url, token=tokens[k % 3], retry=patient, timeout_s=120) as client:
                start.wait(timeout=120)
                return client.push(folders[k])

        started = time.monotonic()
        with ThreadPoolExecutor(max_workers=clients) as pool:
            records = list(pool.map(robot, range(clients)))
        elapsed = time.monotonic() - started
        assert len({r["model_id"] for r in records}) == clients
        with Client(server.url) as reader:
            assert reader.stats()["objects"] == clients
            for k, record in enumerate(records):
                stored = {f["path"]: f["sha256"] for f in reader.model(record["model_id"])["files"]}
                assert stored == {f["path"]: f["sha256"] for f in folder_manifest(folders[k])}
        for k in (0, clients // 2, clients - 1):  # and the bytes, for a sample
            _check_intact(server.url, folders[k], records[k]["model_id"])
        print(f"{clients} concurrent pushes in {elapsed:.1f} s ({clients / elapsed:.0f} models/s)")
    finally:
        server.stop()
