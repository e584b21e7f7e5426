"""The object database API, run on the embedded SQLite and on PostgreSQL (backend_url)."""

from __future__ import annotations

import gzip
import hashlib
import io
import tarfile
from datetime import UTC, datetime, timedelta
from typing import Any

import cv2
import pytest
import yaml
from fastapi.testclient import TestClient

from moc.perception.detector import Detector
from moc.server.app import ServerSettings, create_app
from moc.server.examples import example_model, model_files, object_view
from moc.server.policy import ServerLimits
from tests.server.conftest import (
    auth,
    manifest_of,
    reindexed,
    tar_of,
    token_for,
    upload,
    upload_files,
)


def _open(api: TestClient, token: str, files: dict[str, bytes]) -> dict[str, Any]:
    model_id = yaml.safe_load(files["model.yaml"])["id"]
    response = api.post(
        "/api/v1/uploads",
        json={"model_id": model_id, "files": manifest_of(files)},
        headers=auth(token),
    )
    assert response.status_code == 201, response.text
    body: dict[str, Any] = response.json()
    return body


def _put(api: TestClient, token: str, upload_id: str, data: bytes) -> Any:
    digest = hashlib.sha256(data).hexdigest()
    return api.put(f"/api/v1/uploads/{upload_id}/blobs/{digest}", content=data, headers=auth(token))


def test_upload_file_by_file_then_download_every_file_and_the_archive(api: TestClient) -> None:
    token = token_for(api, "lab-a")
    model = example_model(1, tags=("mug", "kitchen"), attempts=3)
    files = model_files(model)
    record = upload(api, token, model)
    assert record["model_id"] == model.metadata.id
    assert record["object_id"] == model.metadata.id
    assert record["version"] == 1 and record["lab"] == "lab-a"
    assert record["crop_count"] == 4 and record["has_experiences"] is True
    assert {f["path"] for f in record["files"]} == set(files)

    got = api.get(f"/api/v1/models/{model.metadata.id}").json()
    assert got["summary"]["grasps"]["attempts"] == 3
    assert [r["height_m"] for r in got["summary"]["registration"]] == [0.25, 0.45]
    for path, data in files.items():
        response = api.get(f"/api/v1/models/{model.metadata.id}/files/{path}")
        assert response.status_code == 200
        assert response.content == data
        assert response.headers["x-checksum-sha256"] == hashlib.sha256(data).hexdigest()

    archive = api.get(f"/api/v1/models/{model.metadata.id}/archive")
    assert archive.status_code == 200
    with tarfile.open(fileobj=io.BytesIO(archive.content)) as tar:
        unpacked = {
            m.name.split("/", 1)[1]: tar.extractfile(m).read()  # type: ignore[union-attr]
            for m in tar.getmembers()
        }
    assert unpacked == files


def _bundle(files: dict[str, bytes]) -> bytes:
    """An upload bundle: an uncompressed tar whose members are named by their sha256."""
    return tar_of({hashlib.sha256(b).hexdigest(): b for b in files.values()}, gz=False)


def test_bundles_then_a_last_bundle_that_commits(api: TestClient) -> None:
    token = token_for(api, "lab-a")
    model = example_model(5, name="green bowl", attempts=2)
    files = model_files(model)
    opened = _open(api, token, files)
    url = f"/api/v1/uploads/{opened['upload_id']}/bundle"
    paths = sorted(files)
    first = api.post(url, content=_bundle({p: files[p] for p in paths[:6]}), headers=auth(token))
    assert first.status_code == 201, first.text
    assert sorted(first.json()["stored"]) == sorted(
        hashlib.sha256(files[p]).hexdigest() for p in paths[:6]
    )
    assert api.get(f"/api/v1/models/{model.metadata.id}").status_code == 404
    stray = api.post(url, content=_bundle({"x": b"not a file of this upload"}), headers=auth(token))
    assert stray.status_code == 404 and "not the sha256 of a file" in stray.json()["detail"]
    early = api.post(
        url,
        params={"commit": "true"},
        content=_bundle({p: files[p] for p in paths[6:-1]}),
        headers=auth(token),
    )
    assert early.status_code == 409 and "not uploaded yet" in early.json()["detail"]
    assert api.get(f"/api/v1/models/{model.metadata.id}").status_code == 404
    last = api.post(
        url,
        params={"commit": "true"},
        content=_bundle({paths[-1]: files[paths[-1]]}),
        headers=auth(token),
    )
    assert last.status_code == 201, last.text
    record = last.json()
    assert record.pop("stored") == [hashlib.sha256(files[paths[-1]]).hexdigest()]
    assert record == api.get(f"/api/v1/models/{model.metadata.id}").json()


def test_the_commit_answer_is_the_stored_record(api: TestClient) -> None:
    """The record a commit answers with (built without reading it back, for a new object)
    is exactly what GET returns, for a first version and for a re-scan."""
    token = token_for(api, "lab-a")
    first = example_model(6, name="Red Mug", tags=("kitchen", "ycb"), attempts=5)
    record = upload(api, token, first)
    assert record == api.get(f"/api/v1/models/{first.metadata.id}").json()
    assert [f["path"] for f in record["files"]] == sorted(model_files(first))
    second = example_model(6, name="red mug", supersedes=first.metadata.id)
    again = upload(api, token, second)
    assert again == api.get(f"/api/v1/models/{second.metadata.id}").json()
    assert again["version"] == 2


def test_archive_upload_in_a_top_folder(api: TestClient) -> None:
    token = token_for(api, "lab-a")
    model = example_model(2)
    body = tar_of(model_files(model), folder="some-folder")
    response = api.post("/api/v1/models", content=body, headers=auth(token))
    assert response.status_code == 201, response.text
    assert response.json()["model_id"] == model.metadata.id


def test_a_model_is_invisible_until_its_upload_commits_and_resumes(api: TestClient) -> None:
    token = token_for(api, "lab-a")
    model = example_model(3)
    files = model_files(model)
    opened = _open(api, token, files)
    assert len(opened["missing"]) == len(files)
    paths = sorted(files)
    for path in paths[:5]:
        assert _put(api, token, opened["upload_id"], files[path]).status_code == 201
    assert api.get(f"/api/v1/models/{model.metadata.id}").status_code == 404
    assert api.get("/api/v1/models").json()["items"] == []
    early = api.post(f"/api/v1/uploads/{opened['upload_id']}/commit", headers=auth(token))
    assert early.status_code == 409
    assert "not uploaded yet" in early.json()["detail"]

    again = _open(api, token, files)  # the client lost track: it asks again
    assert again["upload_id"] == opened["upload_id"]
    assert sorted(m["path"] for m in again["missing"]) == paths[5:]
    status = api.get(f"/api/v1/uploads/{opened['upload_id']}", headers=auth(token)).json()
    assert sorted(m["path"] for m in status["missing"]) == paths[5:]
    for path in paths[5:]:
        assert _put(api, token, opened["upload_id"], files[path]).status_code == 201
    done = api.post(f"/api/v1/uploads/{opened['upload_id']}/commit", headers=auth(token))
    assert done.status_code == 201, done.text
    assert api.get(f"/api/v1/models/{model.metadata.id}").status_code == 200


def test_chunked_upload_at_offsets(api: TestClient) -> None:
    token = token_for(api, "lab-a")
    files = model_files(example_model(4))
    opened = _open(api, token, files)
    upload_id = opened["upload_id"]
    big = max(files, key=lambda p: len(files[p]))
    data = files[big]
    digest = hashlib.sha256(data).hexdigest()
    url = f"/api/v1/uploads/{upload_id}/blobs/{digest}"
    first = api.patch(url, content=data[:1000], headers={**auth(token), "Upload-Offset": "0"})
    assert first.json() == {"sha256": digest, "received_bytes": 1000, "complete": False}
    resent = api.patch(url, content=data[:1000], headers={**auth(token), "Upload-Offset": "0"})
    assert resent.status_code == 400 and "is at byte 1000" in resent.json()["detail"]
    status = api.get(f"/api/v1/uploads/{upload_id}", headers=auth(token)).json()
    assert {m["path"]: m["received_bytes"] for m in status["missing"]}[big] == 1000
    past = api.patch(
        url, content=data[1000:] + b"x", headers={**auth(token), "Upload-Offset": "1000"}
    )
    assert past.status_code == 400 and "past the announced" in past.json()["detail"]
    rest = api.patch(url, content=data[1000:], headers={**auth(token), "Upload-Offset": "1000"})
    assert rest.json()["complete"] is True
    for path, body in files.items():
        if path != big:
            assert _put(api, token, upload_id, body).status_code == 201
    assert api.post(f"/api/v1/uploads/{upload_id}/commit", headers=auth(token)).status_code == 201


def test_wrong_bytes_for_a_digest_are_refused(api: TestClient) -> None:
    token = token_for(api, "lab-a")
    files = model_files(example_model(5))
    opened = _open(api, token, files)
    digest = hashlib.sha256(files["model.yaml"]).hexdigest()
    forged = bytearray(files["model.yaml"])
    forged[-2] ^= 1
    response = api.put(
        f"/api/v1/uploads/{opened['upload_id']}/blobs/{digest}",
        content=bytes(forged),
        headers=auth(token),
    )
    assert response.status_code == 422
    assert "not the announced" in response.json()["detail"]


def test_pushing_again_is_idempotent_and_a_version_is_never_overwritten(api: TestClient) -> None:
    token = token_for(api, "lab-a")
    model = example_model(6)
    upload(api, token, model)
    again = upload_files(api, token, model_files(model))
    assert again.status_code == 200 and again.json()["state"] == "committed"
    changed = reindexed(
        model_files(model), **{"crops/000.png": model_files(example_model(7))["crops/000.png"]}
    )
    response = api.post(
        "/api/v1/uploads",
        json={"model_id": model.metadata.id, "files": manifest_of(changed)},
        headers=auth(token),
    )
    assert response.status_code == 409
    assert "never overwritten" in response.json()["detail"]
    assert api.get("/api/v1/stats").json()["versions"] == 1


def test_a_rescan_is_a_new_version_of_the_object(api: TestClient) -> None:
    token = token_for(api, "lab-a")
    first = example_model(8, name="blue mug")
    second = example_model(8, name="blue mug", supersedes=first.metadata.id, attempts=2)
    upload(api, token, first)
    record = upload(api, token, second)
    assert record["version"] == 2 and record["object_id"] == first.metadata.id
    assert [v["version"] for v in record["versions"]] == [2, 1]
    found = api.get("/api/v1/models", params={"q": "mug"}).json()["items"]
    assert [i["model_id"] for i in found] == [second.metadata.id]  # one object, its latest
    latest = api.get(f"/api/v1/objects/{first.metadata.id}").json()
    assert latest["model_id"] == second.metadata.id
    old = api.get(f"/api/v1/models/{first.metadata.id}").json()
    assert old["is_latest"] is False and old["version"] == 1

    other = token_for(api, "lab-b")
    intruder = example_model(8, supersedes=first.metadata.id)
    refused = upload_files(api, other, model_files(intruder))
    assert refused.status_code == 403
    assert "belongs to another lab" in refused.json()["detail"]
    orphan = example_model(9, supersedes="00000000-0000-4000-8000-000000000000")
    missing = upload_files(api, token, model_files(orphan))
    assert (
        missing.status_code == 422 and "push the earlier version first" in missing.json()["detail"]
    )


def test_tokens_and_ownership(api: TestClient) -> None:
    token_a = token_for(api, "lab-a")
    token_b = token_for(api, "lab-b")
    model = example_model(10)
    files = model_files(model)
    body = {"model_id": model.metadata.id, "files": manifest_of(files)}
    no_token = api.post("/api/v1/uploads", json=body)
    assert no_token.status_code == 401 and "needs a lab's API token" in no_token.json()["detail"]
    assert no_token.headers["www-authenticate"] == "Bearer"
    bad = api.post("/api/v1/uploads", json=body, headers=auth("moc_not-a-real-token"))
    assert bad.status_code == 401 and "not valid" in bad.json()["detail"]
    basic = api.post("/api/v1/uploads", json=body, headers={"Authorization": "Basic abc"})
    assert basic.status_code == 401
    assert api.post("/api/v1/models", content=b"x").status_code == 401

    first = example_model(11)
    upload(api, token_a, first)
    upload(api, token_a, example_model(11, supersedes=first.metadata.id))
    opened = _open(api, token_a, files)
    stolen = api.get(f"/api/v1/uploads/{opened['upload_id']}", headers=auth(token_b))
    assert stolen.status_code == 404
    assert (
        api.delete(f"/api/v1/models/{first.metadata.id}", headers=auth(token_b)).status_code == 403
    )
    latest = api.get(f"/api/v1/objects/{first.metadata.id}").json()
    deleted = api.delete(f"/api/v1/models/{latest['model_id']}", headers=auth(token_a))
    assert deleted.status_code == 200
    # The previous version is the object's latest again, and found by search again.
    assert api.get(f"/api/v1/objects/{first.metadata.id}").json()["model_id"] == first.metadata.id
    assert [i["model_id"] for i in api.get("/api/v1/models").json()["items"]] == [first.metadata.id]
    assert api.get(f"/api/v1/models/{latest['model_id']}").status_code == 404

    api.app.state.catalog.revoke_tokens("lab-a")  # type: ignore[attr-defined]
    revoked = api.post("/api/v1/uploads", json=body, headers=auth(token_a))
    assert revoked.status_code == 401 and "revoked" in revoked.json()["detail"]


def test_private_reads_need_a_token(settings: ServerSettings) -> None:
    private = ServerSettings(
        data_dir=settings.data_dir, database_url=settings.database_url, public_reads=False
    )
    with TestClient(create_app(private)) as api:
        token = token_for(api, "lab-a")
        assert api.get("/api/v1/models").status_code == 401
        assert api.get("/api/v1/stats").status_code == 401
        assert api.get("/api/v1/models", headers=auth(token)).status_code == 200


def test_search_words_filters_and_pages(api: TestClient) -> None:
    token_a = token_for(api, "lab-a")
    token_b = token_for(api, "lab-b")
    names = ["red mug", "blue mug", "red bowl", "steel fork", "Ünïcode Spoon"]
    ids = {}
    for k, name in enumerate(names):
        model = example_model(
            20 + k,
            name=name,
            tags=("kitchen",) if k % 2 else ("ycb", "kitchen"),
            robot="baxter-1" if k < 3 else "baxter-2",
            scan_kind="basic" if k != 1 else "minimal",
            attempts=2 if k in (0, 3) else 0,
        )
        ids[name] = upload(api, token_a if k < 4 else token_b, model)["model_id"]

    def found(**params: Any) -> list[str]:
        response = api.get("/api/v1/models", params=params)
        assert response.status_code == 200, response.text
        by_id = {v: k for k, v in ids.items()}
        return sorted(by_id[i["model_id"]] for i in response.json()["items"])

    assert found(q="mug") == ["blue mug", "red mug"]
    assert found(q="RED") == ["red bowl", "red mug"]
    assert found(q="red mug") == ["red mug"]
    assert found(q="ycb") == ["red bowl", "red mug", "Ünïcode Spoon"]
    assert found(q="spoon") == ["Ünïcode Spoon"]
    assert found(q="ünïcode") == ["Ünïcode Spoon"]
    assert found(q="cup") == []
    assert found(lab="lab-b") == ["Ünïcode Spoon"]
    assert found(robot="baxter-2") == ["steel fork", "Ünïcode Spoon"]
    assert found(scan_kind="minimal") == ["blue mug"]
    assert found(has_experiences="true") == ["red mug", "steel fork"]
    assert found(q="kitchen", has_experiences="false", robot="baxter-1") == ["blue mug", "red bowl"]
    soon = (datetime.now(UTC) + timedelta(hours=1)).isoformat()
    assert found(since=soon) == []
    assert len(found(until=soon)) == 5

    seen: list[str] = []
    cursor = None
    while True:
        params: dict[str, Any] = {"limit": 2, **({"cursor": cursor} if cursor else {})}
        page = api.get("/api/v1/models", params=params).json()
        seen += [i["model_id"] for i in page["items"]]
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert len(seen) == 5 and set(seen) == set(ids.values())  # every object once, in order
    uploaded = [api.get(f"/api/v1/models/{m}").json()["uploaded_at"] for m in seen]
    assert uploaded == sorted(uploaded, reverse=True)


@pytest.mark.parametrize(
    "q",
    [
        "' OR 1=1 --",
        "%",
        "_",
        "mug%' UNION SELECT * FROM tokens --",
        "\\x00",
        "🙂 mug",
        "a" * 499,
    ],
)
def test_hostile_query_strings_are_only_words(api: TestClient, q: str) -> None:
    token = token_for(api, "lab-a")
    upload(api, token, example_model(30, name="mug"))
    response = api.get("/api/v1/models", params={"q": q})
    assert response.status_code == 200, response.text
    expected = 1 if q in ("🙂 mug", "%", "_") else 0  # no words at all: every object
    assert len(response.json()["items"]) == expected


@pytest.mark.parametrize(
    ("params", "status", "message"),
    [
        ({"q": "a" * 501}, 422, "at most 500 characters"),
        ({"q": " ".join(f"w{k}" for k in range(17))}, 400, "at most 16 words"),
        ({"limit": 0}, 422, "greater than or equal to 1"),
        ({"limit": 10_000}, 422, "less than or equal to 200"),
        ({"scan_kind": "full"}, 400, "scan_kind must be one of basic, minimal"),
        ({"since": "yesterday"}, 422, "since"),
        ({"since": "2026-01-01T00:00:00"}, 400, "must carry a time zone"),
        ({"cursor": "not-a-cursor"}, 400, "not one this server gave out"),
        ({"has_experiences": "maybe"}, 422, "has_experiences"),
    ],
)
def test_bad_search_parameters_are_named(
    api: TestClient, params: dict[str, Any], status: int, message: str
) -> None:
    response = api.get("/api/v1/models", params=params)
    assert response.status_code == status, response.text
    assert message in str(response.json()["detail"])


def test_stats_count_objects_labs_and_robot_time(api: TestClient) -> None:
    token_a = token_for(api, "lab-a")
    token_b = token_for(api, "lab-b")
    first = example_model(40)
    upload(api, token_a, first)
    upload(api, token_a, example_model(40, supersedes=first.metadata.id))
    upload(api, token_b, example_model(41))
    stats = api.get("/api/v1/stats").json()
    assert stats["objects"] == 2 and stats["versions"] == 3 and stats["labs"] == 2
    assert stats["robot_time_s"] == pytest.approx(340.0 + 340.0 + 341.0)


def test_search_by_photo_ranks_the_photographed_object_first(api: TestClient) -> None:
    token = token_for(api, "lab-a")
    detector = Detector()
    ids = {}
    for seed in range(6):
        # Half carry the scan's cached vectors, half are described by the server.
        model = example_model(50 + seed, views=6, detector=detector if seed % 2 else None)
        ids[50 + seed] = upload(api, token, model)["object_id"]
    for seed, object_id in ids.items():
        view = object_view(seed, 37.0, size_px=64, noise=3.0, rng_seed=seed)
        ok, png = cv2.imencode(".png", cv2.cvtColor(view, cv2.COLOR_RGB2BGR))
        assert ok
        response = api.post("/api/v1/search/photo", content=png.tobytes(), params={"top": 3})
        assert response.status_code == 200, response.text
        results = response.json()["results"]
        assert results[0]["object_id"] == object_id
        assert results[0]["score"] >= results[-1]["score"]
        assert response.json()["indexed_objects"] == 6


def test_bad_photos_are_refused_with_a_reason(api: TestClient) -> None:
    def post(data: bytes) -> Any:
        return api.post("/api/v1/search/photo", content=data)

    assert post(b"GIF89a....").status_code == 415
    damaged = post(b"\x89PNG\r\n\x1a\n" + bytes(100))
    assert damaged.status_code == 400 and "IHDR" in damaged.json()["detail"]
    _ok, png = cv2.imencode(".png", object_view(1, 0.0, size_px=64))
    huge = bytearray(png.tobytes())
    huge[16:24] = (60_000).to_bytes(4, "big") * 2
    refused = post(bytes(huge))
    assert (
        refused.status_code == 413 and "over the 16777216-pixel limit" in refused.json()["detail"]
    )
    _ok, tiny = cv2.imencode(".png", object_view(1, 0.0, size_px=64)[:8, :8])
    assert post(tiny.tobytes()).status_code == 400
    assert api.get("/healthz").json()["status"] == "ok"


def _gzip_bomb() -> bytes:
    """A .tar.gz of a few kB that unpacks to 64 MiB of zeros."""
    raw = io.BytesIO()
    with tarfile.open(fileobj=raw, mode="w") as tar:
        info = tarfile.TarInfo("crops/000.png")
        info.size = 64 << 20
        tar.addfile(info, io.BytesIO(bytes(info.size)))
    return gzip.compress(raw.getvalue(), compresslevel=9)


def _evil_tar(name: str, *, kind: bytes = tarfile.REGTYPE) -> bytes:
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w") as tar:
        info = tarfile.TarInfo(name)
        info.type = kind
        if kind == tarfile.SYMTYPE:
            info.linkname = "/etc/passwd"
        else:
            info.size = 4
        tar.addfile(info, io.BytesIO(b"evil") if kind == tarfile.REGTYPE else None)
    return buffer.getvalue()


def _model_yaml_edit(files: dict[str, bytes], **fields: Any) -> dict[str, bytes]:
    top = yaml.safe_load(files["model.yaml"])
    top.update(fields)
    return {**files, "model.yaml": yaml.safe_dump(top, sort_keys=False).encode()}


BAD_ARCHIVES: list[tuple[str, Any, int, str]] = [
    ("truncated", lambda f: tar_of(f)[:-300], 400, "damaged or truncated"),
    ("not an archive", lambda f: b"hello, this is not a tar", 400, "not a readable .tar"),
    ("path traversal", lambda f: _evil_tar("../../etc/cron.d/x"), 400, "escapes the model folder"),
    ("absolute path", lambda f: _evil_tar("/etc/passwd"), 400, "absolute path"),
    (
        "symlink",
        lambda f: _evil_tar("crops/000.png", kind=tarfile.SYMTYPE),
        400,
        "not a plain file",
    ),
    ("hidden name", lambda f: _evil_tar(".hidden"), 400, "must not start with '.'"),
    ("archive bomb", lambda f: _gzip_bomb(), 413, "byte file limit"),
    (
        "invalid YAML",
        lambda f: tar_of({**f, "model.yaml": b"id: [unclosed\n  - : :"}),
        422,
        "model.yaml",
    ),
    (
        "wrong version",
        lambda f: tar_of(_model_yaml_edit(f, format_version="9.0")),
        422,
        "format_version",
    ),
    (
        "wrong schema",
        lambda f: tar_of(_model_yaml_edit(f, scan_kind="full")),
        422,
        "'scan_kind' must be one of basic, minimal",
    ),
    (
        "non-image PNG",
        lambda f: tar_of(reindexed(f, **{"crops/001.png": b"\x89PNG\r\n\x1a\n" + b"junk" * 50})),
        422,
        "crops/001.png",
    ),
    (
        "unindexed file",
        lambda f: tar_of({**f, "extra.txt": b"surprise"}),
        422,
        "not listed in the model.yaml file index",
    ),
    (
        "giant field",
        lambda f: tar_of(_model_yaml_edit(f, name="x" * 300_000)),
        422,
        "name has 300000 characters, the limit is 200",
    ),
]


@pytest.mark.parametrize(
    ("case", "make", "status", "message"), BAD_ARCHIVES, ids=[c[0] for c in BAD_ARCHIVES]
)
def test_bad_uploads_get_a_4xx_naming_the_problem(
    settings: ServerSettings, case: str, make: Any, status: int, message: str
) -> None:
    small = ServerSettings(
        data_dir=settings.data_dir,
        database_url=settings.database_url,
        limits=ServerLimits(
            max_request_bytes=4 << 20, max_model_bytes=16 << 20, max_blob_bytes=16 << 20
        ),
    )
    with TestClient(create_app(small)) as api:
        token = token_for(api, "lab-a")
        body = make(model_files(example_model(60)))
        response = api.post("/api/v1/models", content=body, headers=auth(token))
        assert response.status_code == status, response.text
        assert message in response.json()["detail"], response.json()["detail"]
        assert api.get("/healthz").json()["status"] == "ok"
        assert api.get("/api/v1/stats").json()["versions"] == 0
        good = api.post(
            "/api/v1/models", content=tar_of(model_files(example_model(61))), headers=auth(token)
        )
        assert good.status_code == 201, good.text  # and it keeps serving


@pytest.mark.parametrize(
    ("files", "status", "message"),
    [
        ([], 400, "non-empty list"),
        ([{"path": "../x", "sha256": "a" * 64, "size_bytes": 1}], 400, "escapes the model folder"),
        ([{"path": "a/b.png", "sha256": "xyz", "size_bytes": 1}], 400, "not a sha256 digest"),
        ([{"path": "a.png", "sha256": "a" * 64, "size_bytes": -1}], 400, "size_bytes must be"),
        ([{"path": "a.png", "sha256": "a" * 64, "size_bytes": 1}], 400, "must include model.yaml"),
        ([{"path": "model.yaml", "sha256": "a" * 64, "size_bytes": 1 << 40}], 413, "file limit"),
        (
            [{"path": "model.yaml", "sha256": "a" * 64, "size_bytes": 1, "evil": 1}],
            400,
            "unknown field",
        ),
        (
            [{"path": "model.yaml", "sha256": "a" * 64, "size_bytes": 1}] * 2,
            400,
            "listed twice",
        ),
        ([{"path": "p" * 300, "sha256": "a" * 64, "size_bytes": 1}], 400, "longer than 255"),
    ],
)
def test_bad_manifests_are_refused(
    api: TestClient, files: list[dict[str, Any]], status: int, message: str
) -> None:
    token = token_for(api, "lab-a")
    response = api.post(
        "/api/v1/uploads",
        json={"model_id": "00000000-0000-4000-8000-000000000001", "files": files},
        headers=auth(token),
    )
    assert response.status_code == status, response.text
    assert message in str(response.json()["detail"])


def test_a_giant_model_id_or_body_is_refused(api: TestClient) -> None:
    token = token_for(api, "lab-a")
    files = [{"path": "model.yaml", "sha256": "a" * 64, "size_bytes": 1}]
    response = api.post(
        "/api/v1/uploads", json={"model_id": "m" * 10_000, "files": files}, headers=auth(token)
    )
    assert response.status_code == 422 and "model_id" in str(response.json()["detail"])
    assert api.get("/api/v1/models/" + "x" * 5000).status_code == 400
    assert api.get("/api/v1/models/nope/files/../../etc/passwd").status_code in (400, 404)
    opened = _open(api, token, model_files(example_model(70)))
    unknown = api.put(
        f"/api/v1/uploads/{opened['upload_id']}/blobs/{'b' * 64}", content=b"x", headers=auth(token)
    )
    assert unknown.status_code == 404 and "is not a file of upload" in unknown.json()["detail"]
