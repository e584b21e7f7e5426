"""The garbage collector: what it deletes, what it must keep, and that uploads running
beside it never lose a file (SQLite and PostgreSQL)."""

from __future__ import annotations

import hashlib
import json
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from fastapi.testclient import TestClient

from moc.cli import main
from moc.server.app import ServerSettings, create_app
from moc.server.examples import example_model, model_files
from moc.server.gc import collect
from moc.server.policy import ServerLimits
from tests.server.conftest import auth, manifest_of, tar_of, token_for, upload_files


def _state(api: TestClient) -> Any:
    return api.app.state  # type: ignore[attr-defined]


def _stored(api: TestClient) -> set[str]:
    return {d for d, _, _ in _state(api).blobs.stored()}


def _later(hours: float = 2.0) -> float:
    """A time hours from now: a collection as if that much time had passed."""
    return time.time() + hours * 3600


def _twins(seed: int) -> tuple[dict[str, bytes], dict[str, bytes]]:
    """Two models of the same object views: every file shared but model.yaml."""
    first = model_files(example_model(seed))
    second = model_files(example_model(seed))
    return first, second


def test_unreferenced_blobs_go_and_live_ones_stay(api: TestClient) -> None:
    token = token_for(api, "lab-a")
    first, second = _twins(1)
    one = upload_files(api, token, first).json()
    upload_files(api, token, second)
    assert api.delete(f"/api/v1/models/{one['model_id']}", headers=auth(token)).status_code == 200
    digest = {p: hashlib.sha256(b).hexdigest() for p, b in first.items()}
    catalog, store = _state(api).catalog, _state(api).blobs
    young = collect(catalog, store, grace_s=3600, stale_upload_s=3600)
    assert young.blobs_deleted == 0  # younger than the grace period: kept
    report = collect(catalog, store, grace_s=3600, stale_upload_s=1e9, now=_later())
    assert report.blobs_deleted == 1  # only the deleted model's own model.yaml
    assert digest["model.yaml"] not in _stored(api)
    assert digest["crops/000.png"] in _stored(api)  # shared with the live twin
    assert collect(catalog, store, grace_s=0, stale_upload_s=1e9).blobs_deleted == 0


def test_an_open_upload_keeps_the_stored_files_it_was_told_not_to_send(api: TestClient) -> None:
    """A deleted model's blobs, about to be referenced by a new upload, survive a collection."""
    token = token_for(api, "lab-a")
    first, second = _twins(2)
    one = upload_files(api, token, first).json()
    api.delete(f"/api/v1/models/{one['model_id']}", headers=auth(token))
    model_id = yaml.safe_load(second["model.yaml"])["id"]
    opened = api.post(
        "/api/v1/uploads",
        json={"model_id": model_id, "files": manifest_of(second)},
        headers=auth(token),
    ).json()
    assert [m["path"] for m in opened["missing"]] == ["model.yaml"]  # the rest is stored
    collect(_state(api).catalog, _state(api).blobs, grace_s=3600, stale_upload_s=1e9, now=_later())
    sent = api.put(
        f"/api/v1/uploads/{opened['upload_id']}/blobs/{opened['missing'][0]['sha256']}",
        content=second["model.yaml"],
        headers=auth(token),
    )
    assert sent.status_code == 201
    committed = api.post(f"/api/v1/uploads/{opened['upload_id']}/commit", headers=auth(token))
    assert committed.status_code == 201, committed.text
    for path, data in second.items():
        assert api.get(f"/api/v1/models/{model_id}/files/{path}").content == data


def test_abandoned_uploads_are_dropped_with_their_files(api: TestClient) -> None:
    token = token_for(api, "lab-a")
    files = model_files(example_model(3))
    model_id = yaml.safe_load(files["model.yaml"])["id"]
    opened = api.post(
        "/api/v1/uploads",
        json={"model_id": model_id, "files": manifest_of(files)},
        headers=auth(token),
    ).json()
    entry = opened["missing"][0]
    data = files[entry["path"]]
    api.patch(
        f"/api/v1/uploads/{opened['upload_id']}/blobs/{entry['sha256']}",
        content=data[:100],
        headers={**auth(token), "Upload-Offset": "0"},
    )
    staging = _state(api).services.staging
    assert staging.bytes_held() == 100
    report = collect(_state(api).catalog, _state(api).blobs, grace_s=3600, stale_upload_s=3600)
    assert report.stale_uploads == 0  # fresh: kept
    report = collect(
        _state(api).catalog, _state(api).blobs, grace_s=3600, stale_upload_s=3600, now=_later()
    )
    assert report.stale_uploads == 1 and report.staged_bytes_freed == 100
    assert staging.bytes_held() == 0
    gone = api.get(f"/api/v1/uploads/{opened['upload_id']}", headers=auth(token))
    assert gone.status_code == 404


def test_files_of_an_archive_cut_off_by_a_crash_are_collected(api: TestClient) -> None:
    staging = _state(api).services.staging
    orphan = staging.folder("archive-0123456789abcdef01234567-1")
    orphan.mkdir()
    (orphan / ("a" * 64)).write_bytes(b"half an archive")
    report = collect(
        _state(api).catalog, _state(api).blobs, grace_s=3600, stale_upload_s=1e9, now=_later()
    )
    assert report.staged_bytes_freed == len(b"half an archive") and not orphan.exists()


def test_pushes_racing_the_collector_lose_nothing(api: TestClient) -> None:
    """Models sharing blobs with deleted ones are pushed while the collector runs flat out."""
    token = token_for(api, "lab-a")
    pairs = [_twins(100 + k) for k in range(6)]
    for first, _ in pairs:
        one = upload_files(api, token, first).json()
        api.delete(f"/api/v1/models/{one['model_id']}", headers=auth(token))
    stop = threading.Event()
    runs = [0]

    def collector() -> None:
        while not stop.is_set():
            collect(_state(api).catalog, _state(api).blobs, grace_s=0.0, stale_upload_s=1e9)
            runs[0] += 1

    thread = threading.Thread(target=collector)
    thread.start()
    try:
        for _, second in pairs:
            response = upload_files(api, token, second)
            assert response.status_code in (200, 201), response.text
    finally:
        stop.set()
        thread.join()
    assert runs[0] >= 2
    for _, second in pairs:
        model_id = yaml.safe_load(second["model.yaml"])["id"]
        for path, data in second.items():
            got = api.get(f"/api/v1/models/{model_id}/files/{path}")
            assert got.status_code == 200 and got.content == data, path


def test_moc_serve_collects_periodically(tmp_path: Path, backend_url: str) -> None:
    limits = ServerLimits(gc_interval_s=0.2, gc_grace_s=0.5, stale_upload_s=0.5)
    settings = ServerSettings(data_dir=tmp_path / "data", database_url=backend_url, limits=limits)
    with TestClient(create_app(settings)) as api:
        token = token_for(api, "lab-a")
        refused = tar_of({"model.yaml": b"not: [a model"})
        assert api.post("/api/v1/models", content=refused, headers=auth(token)).status_code == 422
        files = model_files(example_model(4))
        model_id = yaml.safe_load(files["model.yaml"])["id"]
        api.post(
            "/api/v1/uploads",
            json={"model_id": model_id, "files": manifest_of(files)},
            headers=auth(token),
        )
        collector = _state(api).services.collector
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (collector.last and collector.last.stale_uploads):
            time.sleep(0.1)
        assert collector.last is not None and collector.last.stale_uploads == 1
    assert not list((tmp_path / "data" / "blobs" / "sha256").rglob("*/*/*"))


def test_moc_serve_gc_runs_once_from_the_command_line(
    tmp_path: Path, backend_url: str, capsys: pytest.CaptureFixture[str]
) -> None:
    settings = ServerSettings(data_dir=tmp_path / "data", database_url=backend_url)
    with TestClient(create_app(settings)) as api:
        token = token_for(api, "lab-a")
        record = upload_files(api, token, model_files(example_model(5))).json()
        api.delete(f"/api/v1/models/{record['model_id']}", headers=auth(token))
    args = ["serve", "gc", "--data", str(tmp_path / "data"), "--database", backend_url]
    assert main([*args, "--grace-s", "0", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    distinct = {hashlib.sha256(b).hexdigest() for b in model_files(example_model(5)).values()}
    assert report["blobs_deleted"] == len(distinct)
    assert main([*args, "--grace-s", "-1"]) == 2
    assert "--grace-s must be >= 0" in capsys.readouterr().err
    assert main(["serve", "gc", "--data", str(tmp_path / "nothing")]) == 2


def test_an_upload_folder_committed_while_it_is_listed_is_skipped(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from moc.server import staging as staging_module
    from moc.server.blobs import BlobStore

    staging = staging_module.Staging(BlobStore(tmp_path / "blobs"))
    gone, kept = "a" * 32, "b" * 32
    for upload_id in (gone, kept):
        (staging.pending_root / upload_id).mkdir()
        (staging.pending_root / upload_id / "f").write_bytes(b"x")
    real_scandir = staging_module.os.scandir

    def listing_then_commit(path: Any) -> Any:
        if Path(path) != staging.pending_root:
            return real_scandir(path)
        with real_scandir(path) as listing:
            entries = list(listing)
        # A commit empties one of the listed folders just after the listing.
        (staging.pending_root / gone / "f").unlink()
        (staging.pending_root / gone).rmdir()
        return iter(entries)

    monkeypatch.setattr(staging_module.os, "scandir", listing_then_commit)
    assert set(staging.uploads()) == {kept}
