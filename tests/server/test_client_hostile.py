"""The client against a hostile server: whatever it answers, nothing is written outside the
staging folder, nothing is left behind, and an existing target stays as it was."""

from __future__ import annotations

import copy
import hashlib
import json
import os
import threading
import time
import tracemalloc
from collections.abc import Callable, Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

import pytest
import yaml

from moc.client import (
    Client,
    OfflineQueue,
    RetryPolicy,
    ServerError,
    ServerUnavailableError,
    UntrustedResponseError,
    folder_manifest,
)
from moc.errors import ModelFormatError
from moc.model import ObjectModel, read_model, write_model
from moc.server.examples import example_model, model_files
from moc.transfer import move_into_place, open_staged
from tests.server.conftest import ServerProcess, server_token

MIB = 1024 * 1024
FAST_RETRY = RetryPolicy(attempts=3, backoff_s=0.01, max_backoff_s=0.02)
PWNED = b"pwned"  # what the hostile server sends for a file it was not scripted for
Reply = Callable[[BaseHTTPRequestHandler], None]


# ---------------------------------------------------------------------- the hostile server
def send_bytes(
    h: BaseHTTPRequestHandler,
    data: bytes,
    *,
    status: int = 200,
    content_type: str = "application/octet-stream",
    length: int | None = None,
) -> None:
    """Answer data, announcing length bytes (len(data) when None)."""
    h.send_response(status)
    h.send_header("Content-Type", content_type)
    h.send_header("Content-Length", str(len(data) if length is None else length))
    h.end_headers()
    h.wfile.write(data)


def send_json(h: BaseHTTPRequestHandler, value: object, *, status: int = 200) -> None:
    """Answer value as JSON."""
    send_bytes(h, json.dumps(value).encode(), status=status, content_type="application/json")


def streamer(server: HostileServer, total: int, *, announce: bool, status: int = 200) -> Reply:
    """A reply of total bytes of JSON-looking filler, with or without a Content-Length."""

    def reply(h: BaseHTTPRequestHandler) -> None:
        h.send_response(status)
        h.send_header("Content-Type", "application/json")
        if announce:
            h.send_header("Content-Length", str(total))
        else:
            h.send_header("Connection", "close")  # the body ends when the connection does
            h.close_connection = True
        h.end_headers()
        block = b" " * MIB
        try:
            while server.sent < total:
                h.wfile.write(block)
                server.sent += len(block)
        except OSError:
            pass  # the client hung up: what it refused was not sent
        finally:
            server.done.set()

    return reply


class HostileServer:
    """An HTTP server in a thread on 127.0.0.1 that answers what a test scripts.

    GET /api/v1/models/{id} answers `record` (404 when None) or `record_reply`; GET
    /api/v1/objects/{id} answers `object_record`; GET .../files/{path} answers `file_replies`
    [path], else `files`[path], else PWNED; any other request goes to `other` (404 if None).
    """

    def __init__(self, files: dict[str, bytes], record: dict[str, Any]) -> None:
        """A server of files under record; started."""
        self.files = files
        self.asked: str = record["model_id"]  # the id a test pulls
        self.record: object = record
        self.record_reply: Reply | None = None
        self.object_record: object = None
        self.file_replies: dict[str, Reply] = {}
        self.other: Callable[[BaseHTTPRequestHandler, str, str, bytes], None] | None = None
        self.requests: list[tuple[str, str]] = []
        self.sent = 0
        self.done = threading.Event()
        hostile = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"
            disable_nagle_algorithm = True  # else each answer waits for a delayed ACK

            def log_message(self, *_args: Any) -> None:
                pass

            def do_GET(self) -> None:
                hostile.dispatch(self)

            do_POST = do_PUT = do_PATCH = do_GET

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        self.thread = threading.Thread(target=self.httpd.serve_forever, args=(0.02,), daemon=True)
        self.thread.start()

    def dispatch(self, h: BaseHTTPRequestHandler) -> None:
        """Answer one request."""
        path = urlsplit(h.path).path
        length = int(h.headers.get("Content-Length") or 0)
        body = h.rfile.read(length) if length else b""
        self.requests.append((h.command, h.path))
        parts = path.split("/", 6)  # '', api, v1, models, id, files, rest
        if h.command == "GET" and len(parts) == 7 and parts[3] == "models" and parts[5] == "files":
            rel = unquote(parts[6])
            if rel in self.file_replies:
                self.file_replies[rel](h)
            else:
                send_bytes(h, self.files.get(rel, PWNED))
        elif h.command == "GET" and len(parts) == 5 and parts[3] in ("models", "objects"):
            if parts[3] == "models" and self.record_reply is not None:
                self.record_reply(h)
                return
            found = self.record if parts[3] == "models" else self.object_record
            if found is None:
                send_json(h, {"detail": f"no {parts[3][:-1]} {parts[4]}"}, status=404)
            else:
                send_json(h, found)
        elif self.other is not None:
            self.other(h, h.command, h.path, body)
        else:
            send_json(h, {"detail": "not scripted"}, status=404)

    def stop(self) -> None:
        """Stop serving and close the socket."""
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(timeout=10)


def record_of(files: dict[str, bytes]) -> dict[str, Any]:
    """The server record of a model's files (what an honest server answers)."""
    model_id = yaml.safe_load(files["model.yaml"])["id"]
    return {
        "model_id": model_id,
        "object_id": model_id,
        "version": 1,
        "files": [
            {"path": p, "sha256": hashlib.sha256(b).hexdigest(), "size_bytes": len(b)}
            for p, b in sorted(files.items())
        ],
    }


def entry(path: str, data: bytes = PWNED, **changes: Any) -> dict[str, Any]:
    """A record's file entry for data (that the hostile server sends for an unknown path)."""
    return {
        "path": path,
        "sha256": hashlib.sha256(data).hexdigest(),
        "size_bytes": len(data),
        **changes,
    }


@pytest.fixture(scope="module")
def example() -> ObjectModel:
    """A valid example model."""
    return example_model(1)


@pytest.fixture(scope="module")
def model_bytes(example: ObjectModel) -> dict[str, bytes]:
    """The files of the example model."""
    return model_files(example)


@pytest.fixture
def hostile(model_bytes: dict[str, bytes]) -> Iterator[HostileServer]:
    """A hostile server that (unless a test changes it) honestly serves the example model."""
    server = HostileServer(dict(model_bytes), record_of(model_bytes))
    try:
        yield server
    finally:
        server.stop()


# ---------------------------------------------------------------------- the checks
def tree(root: Path) -> dict[str, bytes | None]:
    """Every path under root with its bytes (None for a folder or a symlink)."""
    out: dict[str, bytes | None] = {}
    for path in sorted(root.rglob("*")):
        is_file = path.is_file() and not path.is_symlink()
        out[path.relative_to(root).as_posix()] = path.read_bytes() if is_file else None
    return out


class Scene:
    """A tmp folder with an 'outside' sentinel folder and a 'work' folder to pull into."""

    def __init__(self, tmp_path: Path, *, overwrite: bool) -> None:
        """Make the folders (and an old target when overwrite)."""
        self.root = tmp_path
        self.outside = tmp_path / "outside"
        self.outside.mkdir()
        (self.outside / "sentinel.txt").write_bytes(b"keep me")
        self.work = tmp_path / "work" / "deeper"
        self.work.mkdir(parents=True)
        self.target = self.work / "pulled"
        self.overwrite = overwrite
        if overwrite:
            (self.target / "crops").mkdir(parents=True)
            (self.target / "model.yaml").write_bytes(b"old model")
            (self.target / "crops" / "000.png").write_bytes(b"old crop")
        self.before = tree(tmp_path)

    def assert_untouched(self) -> None:
        """Nothing written anywhere, staging gone, the target absent or as it was."""
        assert tree(self.root) == self.before
        assert tree(self.outside) == {"sentinel.txt": b"keep me"}
        assert [p.name for p in self.work.iterdir()] == (["pulled"] if self.overwrite else [])
        assert not Path("/abs/path").exists()


def pull_into(server: HostileServer, scene: Scene, **client_args: Any) -> Path:
    """Pull the served model's id into the scene's target."""
    with Client(server.url, retry=FAST_RETRY, **client_args) as client:
        return client.pull(server.asked, scene.target, overwrite=scene.overwrite)


def with_files(*extra: dict[str, Any]) -> Callable[[dict[str, Any], Path], object]:
    """A record change: extra file entries appended."""

    def change(record: dict[str, Any], _outside: Path) -> object:
        record["files"] += list(extra)
        return record

    return change


def edit_entry(path: str, **changes: Any) -> Callable[[dict[str, Any], Path], object]:
    """A record change: the entry of path changed."""

    def change(record: dict[str, Any], _outside: Path) -> object:
        for item in record["files"]:
            if item["path"] == path:
                item.update(changes)
        return record

    return change


def _absolute(record: dict[str, Any], outside: Path) -> object:
    record["files"].append(entry(str(outside / "written.txt")))
    return record


def _too_many(record: dict[str, Any], _outside: Path) -> object:
    record["files"] += [entry(f"extra/{k:05d}.bin") for k in range(4097)]
    return record


def _no_model_yaml(record: dict[str, Any], _outside: Path) -> object:
    record["files"] = [f for f in record["files"] if f["path"] != "model.yaml"]
    return record


HUGE = 10**30
RECORD_CASES: dict[str, tuple[Callable[[dict[str, Any], Path], object], str]] = {
    "dot-dot": (with_files(entry("../../outside/x")), r"'\.\.' component"),
    "deep dot-dot": (with_files(entry("a/../../b")), r"'\.\.' component"),
    "absolute": (_absolute, "absolute path"),
    "abs path": (with_files(entry("/abs/path")), "absolute path"),
    "hidden": (with_files(entry(".hidden")), "must not start with '.'"),
    "dash": (with_files(entry("-rf")), "must not start with '.' or '-'"),
    "backslash": (with_files(entry("..\\..\\outside\\x")), "backslash"),
    "nul": (with_files(entry("a\x00b")), "control character"),
    "space": (with_files(entry("a b")), "must be letters, digits"),
    "long": (with_files(entry("a" * 256)), "longer than 255"),
    "not a string": (with_files(entry(["model.yaml"])), "non-empty string"),
    "duplicate": (with_files(entry("model.yaml")), "listed twice"),
    "file then folder": (with_files(entry("grasps.yaml/x")), "lists as a file"),
    "folder then file": (with_files(entry("crops")), "lists as a file"),
    "non-hex sha": (edit_entry("grasps.yaml", sha256="z" * 64), "sha256 must be 64"),
    "upper-case sha": (edit_entry("grasps.yaml", sha256="A" * 64), "sha256 must be 64"),
    "short sha": (edit_entry("grasps.yaml", sha256="ab"), "sha256 must be 64"),
    "negative size": (edit_entry("grasps.yaml", size_bytes=-1), "size_bytes must be an integer"),
    "huge size": (edit_entry("grasps.yaml", size_bytes=HUGE), "size_bytes must be an integer"),
    "bool size": (edit_entry("grasps.yaml", size_bytes=True), "size_bytes must be an integer"),
    "float size": (edit_entry("grasps.yaml", size_bytes=3.0), "size_bytes must be an integer"),
    "string size": (edit_entry("grasps.yaml", size_bytes="3"), "size_bytes must be an integer"),
    "too large in all": (
        with_files(*(entry(f"big/{k}.bin", size_bytes=2**30) for k in range(3))),
        "add up to",
    ),
    "too many files": (_too_many, "over the 4096-file model limit"),
    "no model.yaml": (_no_model_yaml, "lists no model.yaml"),
    "entry not an object": (with_files("model.yaml"), r"files\[14\] must be an object"),
    "files not a list": (lambda r, _o: {**r, "files": {"model.yaml": {}}}, "non-empty list"),
    "no files": (lambda r, _o: {**r, "files": []}, "non-empty list"),
    "record is a list": (lambda r, _o: [r], "is a list, not a JSON object"),
    "record is null": (lambda r, _o: None, "is a NoneType, not a JSON object"),
    "model_id not canonical": (
        lambda r, _o: {**r, "model_id": r["model_id"].upper()},
        "canonical lowercase",
    ),
    "model_id a path": (lambda r, _o: {**r, "model_id": "../../outside"}, "canonical"),
    "another model": (
        lambda r, _o: {**r, "model_id": "00000000-0000-4000-8000-000000000000"},
        "was asked for",
    ),
}


@pytest.mark.parametrize("overwrite", [False, True], ids=["new", "overwrite"])
@pytest.mark.parametrize("case", sorted(RECORD_CASES))
def test_a_bad_record_is_refused_before_anything_is_written(
    hostile: HostileServer, tmp_path: Path, case: str, overwrite: bool
) -> None:
    change, message = RECORD_CASES[case]
    changed = change(copy.deepcopy(hostile.record), tmp_path / "outside")
    hostile.record_reply = lambda h: send_json(h, changed)
    scene = Scene(tmp_path, overwrite=overwrite)
    with pytest.raises(UntrustedResponseError, match=message) as refused:
        pull_into(hostile, scene)
    assert refused.value.status == 502
    scene.assert_untouched()
    # Refused from the record alone: no file was even asked for.
    assert not any("/files/" in target for _method, target in hostile.requests)


def _longer(h: BaseHTTPRequestHandler, data: bytes) -> None:
    send_bytes(h, data + b"# and more\n")


def _longer_unannounced(h: BaseHTTPRequestHandler, data: bytes) -> None:
    h.send_response(200)
    h.send_header("Connection", "close")
    h.close_connection = True
    h.end_headers()
    h.wfile.write(data + b"# and more\n")


def _shorter(h: BaseHTTPRequestHandler, data: bytes) -> None:
    send_bytes(h, data[:-1])


def _flipped(h: BaseHTTPRequestHandler, data: bytes) -> None:
    send_bytes(h, data[:-1] + bytes([data[-1] ^ 1]))


def _cut_off(h: BaseHTTPRequestHandler, data: bytes) -> None:
    send_bytes(h, data[:10], length=len(data))  # the connection drops mid-body
    h.close_connection = True


BODY_CASES: dict[str, tuple[Callable[[BaseHTTPRequestHandler, bytes], None], type, str]] = {
    "longer, announced": (_longer, UntrustedResponseError, "announces a .*-byte answer, over"),
    "longer, unannounced": (_longer_unannounced, UntrustedResponseError, "longer than the"),
    "shorter": (_shorter, UntrustedResponseError, "bytes, its record says"),
    "wrong sha256": (_flipped, UntrustedResponseError, "downloaded sha256 .* is not"),
    "cut off every time": (
        _cut_off,
        ServerUnavailableError,
        "failed 3 times; last: ConnectionError: .* dropped",
    ),
}


@pytest.mark.parametrize("overwrite", [False, True], ids=["new", "overwrite"])
@pytest.mark.parametrize("case", sorted(BODY_CASES))
@pytest.mark.parametrize("path", ["model.yaml", "grasps.yaml", "depth/heightmap.npy"])
def test_a_bad_file_body_fails_the_pull_and_leaves_nothing(
    hostile: HostileServer, tmp_path: Path, case: str, path: str, overwrite: bool
) -> None:
    reply, error, message = BODY_CASES[case]
    data = hostile.files[path]
    hostile.file_replies[path] = lambda h: reply(h, data)
    scene = Scene(tmp_path, overwrite=overwrite)
    with pytest.raises(error, match=message):
        pull_into(hostile, scene)
    scene.assert_untouched()


def test_an_honest_answer_is_pulled_by_model_and_by_object(
    hostile: HostileServer, tmp_path: Path, example: ObjectModel
) -> None:
    """The harness itself: the unchanged hostile server serves a model that pulls fine."""
    scene = Scene(tmp_path, overwrite=True)
    pulled = pull_into(hostile, scene)
    assert read_model(pulled) == example
    assert [p.name for p in scene.work.iterdir()] == ["pulled"]  # no staging, no old target
    hostile.record, hostile.object_record = None, hostile.record
    with Client(hostile.url, retry=FAST_RETRY) as client:
        again = client.pull(hostile.asked, tmp_path / "a" / "b" / "by-object")
    assert tree(again) == tree(pulled)


def test_an_object_record_must_be_of_the_object_asked_for(
    hostile: HostileServer, tmp_path: Path
) -> None:
    record = record_of(hostile.files)
    hostile.record = None  # not a model id: the client asks for an object's latest
    hostile.object_record = {**record, "object_id": "00000000-0000-4000-8000-000000000000"}
    scene = Scene(tmp_path, overwrite=False)
    with pytest.raises(UntrustedResponseError, match=r"object_id is .* but .* was asked for"):
        pull_into(hostile, scene)
    scene.assert_untouched()


@pytest.mark.parametrize("overwrite", [False, True], ids=["new", "overwrite"])
def test_files_of_another_model_are_refused(
    hostile: HostileServer, tmp_path: Path, overwrite: bool
) -> None:
    other = model_files(example_model(2))
    hostile.files = other
    hostile.record = {**record_of(other), "model_id": hostile.asked, "object_id": hostile.asked}
    scene = Scene(tmp_path, overwrite=overwrite)
    with pytest.raises(UntrustedResponseError, match="sent the files of model"):
        pull_into(hostile, scene)
    scene.assert_untouched()


@pytest.mark.parametrize("overwrite", [False, True], ids=["new", "overwrite"])
def test_an_invalid_model_is_refused_by_the_model_reader(
    hostile: HostileServer, tmp_path: Path, overwrite: bool
) -> None:
    broken = dict(hostile.files)
    broken["grasps.yaml"] = b"proposals: [1, 2"
    hostile.files = broken
    hostile.record = record_of(broken)
    scene = Scene(tmp_path, overwrite=overwrite)
    with pytest.raises(ModelFormatError):
        pull_into(hostile, scene)
    scene.assert_untouched()


# ---------------------------------------------------------------------- big and garbled answers
@pytest.mark.parametrize("announce", [True, False], ids=["announced", "unannounced"])
def test_a_100_mib_json_answer_is_refused_without_reading_it(
    hostile: HostileServer, tmp_path: Path, announce: bool
) -> None:
    hostile.record_reply = streamer(hostile, 100 * MIB, announce=announce)
    scene = Scene(tmp_path, overwrite=False)
    message = "announces a 104857600-byte answer" if announce else "longer than the 67108864-byte"
    tracemalloc.start()
    try:
        with pytest.raises(UntrustedResponseError, match=message):
            pull_into(hostile, scene)
        _now, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert hostile.done.wait(10.0)
    # Announced: refused before the body is read; unannounced: cut off just past the cap.
    assert peak < (4 * MIB if announce else 80 * MIB), peak
    assert hostile.sent < 100 * MIB
    scene.assert_untouched()


def test_the_json_cap_is_a_client_setting(hostile: HostileServer, tmp_path: Path) -> None:
    hostile.record_reply = streamer(hostile, 100 * MIB, announce=False)
    scene = Scene(tmp_path, overwrite=True)
    started = time.monotonic()
    with pytest.raises(UntrustedResponseError, match="longer than the 65536-byte limit"):
        pull_into(hostile, scene, max_json_bytes=64 * 1024)
    assert time.monotonic() - started < 10.0
    scene.assert_untouched()


def test_a_refusal_with_a_huge_body_is_read_only_in_part(
    hostile: HostileServer, tmp_path: Path
) -> None:
    hostile.record_reply = streamer(hostile, 100 * MIB, announce=True, status=400)
    scene = Scene(tmp_path, overwrite=False)
    with pytest.raises(ServerError, match="400") as refused:
        pull_into(hostile, scene)
    assert refused.value.status == 400
    assert hostile.done.wait(10.0) and hostile.sent < 100 * MIB
    scene.assert_untouched()


GARBLED: dict[str, bytes] = {
    "html": b"<html><body>a captive portal</body></html>",
    "not utf-8": b'{"model_id": "\xff\xfe"}',
    "truncated": b'{"model_id": "cb3f',
    "nested": b"[" * 100_000 + b"]" * 100_000,
    "huge number": b'{"files": ' + b"9" * 5000 + b"}",
}


@pytest.mark.parametrize("case", sorted(GARBLED))
def test_an_answer_that_is_not_json_is_refused(
    hostile: HostileServer, tmp_path: Path, case: str
) -> None:
    hostile.record_reply = lambda h: send_bytes(h, GARBLED[case], content_type="application/json")
    scene = Scene(tmp_path, overwrite=True)
    with pytest.raises(UntrustedResponseError, match="not JSON"):
        pull_into(hostile, scene)
    scene.assert_untouched()


# ---------------------------------------------------------------------- defence in depth
def test_a_staged_file_never_follows_a_symlink(tmp_path: Path) -> None:
    staging = tmp_path / "staging"
    outside = tmp_path / "outside"
    staging.mkdir()
    outside.mkdir()
    (staging / "real").mkdir()
    (staging / "crops").symlink_to(outside, target_is_directory=True)
    (staging / "depth").symlink_to("real", target_is_directory=True)
    (staging / "model.yaml").symlink_to("inner.yaml")  # dangling, inside staging
    with pytest.raises(UntrustedResponseError, match="resolves outside the staging folder"):
        open_staged(staging, "crops/000.png")
    with pytest.raises(UntrustedResponseError, match="'depth' is not a plain folder"):
        open_staged(staging, "depth/heightmap.npy")
    with pytest.raises(UntrustedResponseError, match="already staged"):
        open_staged(staging, "model.yaml")  # O_EXCL: a symlink is not followed
    assert list(outside.iterdir()) == []
    assert sorted(p.name for p in staging.iterdir()) == ["crops", "depth", "model.yaml", "real"]
    assert list((staging / "real").iterdir()) == []
    with open_staged(staging, "grasps/x.npy") as staged:
        staged.write(b"data")
    assert (staging / "grasps" / "x.npy").read_bytes() == b"data"


def test_a_failed_swap_puts_the_old_target_back(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    target = tmp_path / "model"
    target.mkdir()
    (target / "model.yaml").write_bytes(b"old")
    staging = tmp_path / ".model.pull-x"
    staging.mkdir()
    (staging / "model.yaml").write_bytes(b"new")
    real_rename = os.rename

    def rename(src: Any, dst: Any) -> None:
        if Path(src) == staging:
            raise OSError("disk gone")
        real_rename(src, dst)

    monkeypatch.setattr(os, "rename", rename)
    with pytest.raises(OSError, match="disk gone"):
        move_into_place(staging, target)
    monkeypatch.undo()
    assert tree(tmp_path) == {
        ".model.pull-x": None,
        ".model.pull-x/model.yaml": b"new",
        "model": None,
        "model/model.yaml": b"old",
    }
    move_into_place(staging, target)
    assert tree(tmp_path) == {"model": None, "model/model.yaml": b"new"}


def test_created_parent_folders_are_removed_when_a_pull_fails(
    hostile: HostileServer, tmp_path: Path
) -> None:
    hostile.file_replies["model.yaml"] = lambda h: send_bytes(h, b"x" * 10)
    with Client(hostile.url, retry=FAST_RETRY) as client, pytest.raises(UntrustedResponseError):
        client.pull(hostile.asked, tmp_path / "new" / "deeper" / "pulled")
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- push
def _push_server(
    hostile: HostileServer, manifest: list[dict[str, Any]], *, gone: int, **opened: Any
) -> list[str]:
    """Script a push: the first `gone` requests on an upload answer 404; the opens are listed."""
    model_id = yaml.safe_load(hostile.files["model.yaml"])["id"]
    opens: list[str] = []
    state = {"gone": gone}

    def other(h: BaseHTTPRequestHandler, method: str, target: str, _body: bytes) -> None:
        path = urlsplit(target).path
        if method == "POST" and path == "/api/v1/uploads":
            opens.append(f"u{len(opens) + 1}")
            answer = {"upload_id": opens[-1], "state": "open", "model_id": model_id}
            answer["missing"] = [{**e, "received_bytes": 0} for e in manifest]
            send_json(h, {**answer, **opened}, status=201)
        elif path.startswith("/api/v1/uploads/") and state["gone"] > 0:
            state["gone"] -= 1
            send_json(h, {"detail": f"no upload {path.split('/')[4]!r} of lab a"}, status=404)
        elif path.endswith("/bundle") and "commit=true" in target:
            send_json(h, {"model_id": model_id, "version": 1, "stored": 1}, status=201)
        elif path.endswith("/bundle"):
            send_json(h, {"stored": 1}, status=201)
        elif path.endswith("/commit"):
            send_json(h, {"model_id": model_id, "version": 1}, status=201)
        else:
            send_json(h, {"detail": "not scripted"}, status=404)

    hostile.other = other
    return opens


@pytest.mark.parametrize("chunk_bytes", [4096, 8 * MIB], ids=["bundles", "one bundle"])
def test_a_push_reopens_an_upload_the_server_swept(
    hostile: HostileServer, tmp_path: Path, chunk_bytes: int, example: ObjectModel
) -> None:
    folder = write_model(example, tmp_path / "m")
    opens = _push_server(hostile, folder_manifest(folder), gone=1)
    with Client(hostile.url, token="moc_x", retry=FAST_RETRY, chunk_bytes=chunk_bytes) as client:
        record = client.push(folder)
    assert record["model_id"] == example.metadata.id
    assert opens[0] == "u1" and len(opens) in (2, 3)  # the lost commit's lookup opens too


def test_a_push_reopens_only_once(
    hostile: HostileServer, tmp_path: Path, example: ObjectModel
) -> None:
    folder = write_model(example, tmp_path / "m")
    opens = _push_server(hostile, folder_manifest(folder), gone=100)
    queue = OfflineQueue(tmp_path / "queue")
    queue.add(folder, hostile.url)
    with Client(hostile.url, token="moc_x", retry=FAST_RETRY, chunk_bytes=4096) as client:
        with pytest.raises(ServerError, match="404: no upload") as refused:
            client.push(folder)
        assert refused.value.status == 404 and len(opens) == 2
        result = queue.drain(client)
    assert result.failed and "no upload" in result.failed[0]


def test_a_push_sends_only_files_of_the_model(
    hostile: HostileServer, tmp_path: Path, example: ObjectModel
) -> None:
    """A server asking for '../../secret' does not get a file outside the model folder."""
    (tmp_path / "secret").write_bytes(b"secret")
    folder = write_model(example, tmp_path / "m")
    asked = [entry("../secret", b"secret"), entry("grasps.yaml", b"other bytes")]
    for bad in asked:
        hostile.requests.clear()
        _push_server(hostile, [bad], gone=0)
        with (
            Client(hostile.url, token="moc_x", retry=FAST_RETRY) as client,
            pytest.raises(UntrustedResponseError, match="which is not a file of this model"),
        ):
            client.push(folder)
        assert [m for m, _t in hostile.requests] == ["POST"]  # the open, nothing sent


@pytest.mark.parametrize(
    ("opened", "message"),
    [
        ({"state": None}, "'state' must be str"),
        ({"upload_id": 5}, "'upload_id' must be str"),
        ({"missing": "all"}, "'missing' must be list"),
        ({"missing": [7]}, r"missing\[0\]: the server answered int"),
        ({"state": "committed"}, "has no 'model'"),
        ({"state": "committed", "model": {"version": 1}}, "has no 'model_id'"),
    ],
)
def test_a_malformed_upload_answer_is_refused(
    hostile: HostileServer,
    tmp_path: Path,
    opened: dict[str, Any],
    message: str,
    example: ObjectModel,
) -> None:
    folder = write_model(example, tmp_path / "m")
    manifest = folder_manifest(folder)
    _push_server(hostile, manifest, gone=0, **opened)
    with (
        Client(hostile.url, token="moc_x", retry=FAST_RETRY) as client,
        pytest.raises(UntrustedResponseError, match=message) as refused,
    ):
        client.push(folder)
    assert refused.value.status == 502


def test_a_chunk_offset_that_never_advances_fails(
    hostile: HostileServer, tmp_path: Path, example: ObjectModel
) -> None:
    folder = write_model(example, tmp_path / "m")
    manifest = folder_manifest(folder)
    big = next(e for e in manifest if e["size_bytes"] > 100)
    patches: list[str] = []
    model_id = example.metadata.id

    def other(h: BaseHTTPRequestHandler, method: str, target: str, _body: bytes) -> None:
        if method == "POST" and target == "/api/v1/uploads":
            missing = [{**big, "received_bytes": 1}]  # a partial file: resumed in chunks
            send_json(
                h, {"upload_id": "u1", "state": "open", "model_id": model_id, "missing": missing}
            )
        else:
            patches.append(method)
            send_json(h, {"sha256": big["sha256"], "received_bytes": 1, "complete": False})

    hostile.other = other
    with (
        Client(hostile.url, token="moc_x", retry=FAST_RETRY, chunk_bytes=64) as client,
        pytest.raises(UntrustedResponseError, match="offset does not advance"),
    ):
        client.push(folder)
    assert patches == ["PATCH"] * 4


@pytest.mark.parametrize(
    ("call", "answer", "message"),
    [
        ("search", {"results": []}, "has no 'items'"),
        ("search", [], "answered list, not a JSON object"),
        ("stats", "objects", "answered str"),
        ("photo", {"items": []}, "has no 'results'"),
        ("model", {"model_id": 1, "files": []}, "'model_id' must be str"),
    ],
)
def test_search_answers_are_checked(
    hostile: HostileServer, call: str, answer: object, message: str
) -> None:
    def other(h: BaseHTTPRequestHandler, _method: str, _target: str, _body: bytes) -> None:
        send_json(h, answer)

    hostile.other = other
    hostile.record_reply = lambda h: send_json(h, answer)
    with Client(hostile.url, retry=FAST_RETRY) as client:
        run: dict[str, Callable[[], object]] = {
            "search": lambda: client.search("mug"),
            "stats": client.stats,
            "photo": lambda: client.search_photo(b"\x89PNG"),
            "model": lambda: client.model("00000000-0000-4000-8000-000000000000"),
        }
        with pytest.raises(UntrustedResponseError, match=message):
            run[call]()


# ---------------------------------------------------------------------- the real server
@pytest.mark.parametrize("chunk_bytes", [4096, 8 * MIB], ids=["bundles", "one bundle"])
def test_a_push_whose_upload_was_swept_is_reopened(
    server: ServerProcess, tmp_path: Path, chunk_bytes: int
) -> None:
    """The server's collector drops the upload mid-push (its row is deleted here): the client
    opens it again and finishes instead of failing."""
    from sqlalchemy import text

    from moc.server.db import make_engine

    token = server_token(server, "lab-a")
    model = example_model(5, views=3, view_px=96)
    folder = write_model(model, tmp_path / "m")
    assert server.database_url is not None
    engine = make_engine(server.database_url)
    swept: list[int] = []

    def sweep(phase: str, done: int, _total: int) -> None:
        if phase == "upload" and done == 0 and not swept:
            with engine.begin() as conn:
                swept.append(conn.execute(text("DELETE FROM uploads")).rowcount)

    try:
        with Client(
            server.url, token=token, retry=FAST_RETRY, chunk_bytes=chunk_bytes, progress=sweep
        ) as client:
            record = client.push(folder)
            assert record["model_id"] == model.metadata.id
            assert swept == [1]
            assert read_model(client.pull(model.metadata.id, tmp_path / "back")) == model
    finally:
        engine.dispose()
