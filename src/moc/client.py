"""The object database client: push, pull and search models; retries and an offline queue.

Only the standard library is used, so a robot needs nothing beyond moc itself. Requests
that fail for a transient reason (no connection, a timeout, 429 or 5xx) are retried with
exponential backoff; a push that is cut off resumes where it stopped, because the server
keeps every file it has received and says which ones are still missing. A robot that
cannot reach the server at all puts the model folder in an OfflineQueue and sends it later.
"""

from __future__ import annotations

import hashlib
import http.client
import io
import json
import os
import random
import shutil
import tarfile
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote, urlencode, urlsplit

from moc.errors import ConfigError, MocError
from moc.fileio import atomic_write_bytes
from moc.model import validate_model
from moc.model.files import list_folder
from moc.model.limits import ModelLimits
from moc.transfer import (
    JSON_BODY_BYTES,
    MODEL_BYTES,
    Accept,
    PullRecord,
    Response,
    ServerError,
    StagedFile,
    UntrustedResponseError,
    asked_for,
    byte_count,
    check_record,
    checked_record,
    expect_fields,
    make_parents,
    move_into_place,
    open_staged,
    read_body,
    read_reason,
    reason_of,
    remove_made,
)

__all__ = [
    "Client",
    "DrainResult",
    "OfflineQueue",
    "QueueEntry",
    "RetryPolicy",
    "ServerError",
    "ServerUnavailableError",
    "UntrustedResponseError",
    "default_queue_dir",
    "folder_manifest",
]

Progress = Callable[[str, int, int], None]
RETRY_STATUSES = frozenset({408, 429, 500, 502, 503, 504})
CHUNK_BYTES = 8 * 1024 * 1024  # files above this go in resumable chunks
BUNDLE_FILE_BYTES = 1024 * 1024  # files up to this size travel in bundles
BUNDLE_FILES = 512  # at most this many files per bundle
MAX_RESTARTS = 3  # a chunked file whose server offset goes back more often than this fails


class ServerUnavailableError(MocError):
    """The server could not be reached (or kept failing) after every retry."""


@dataclass(frozen=True, kw_only=True)
class RetryPolicy:
    """How often and how patiently transient failures are retried."""

    attempts: int = 6
    backoff_s: float = 0.5  # first wait; doubles each retry
    max_backoff_s: float = 30.0
    jitter: float = 0.25  # each wait is scaled by a random factor in [1 - jitter, 1 + jitter]

    def __post_init__(self) -> None:
        if self.attempts < 1:
            raise ConfigError(f"retry attempts must be >= 1, got {self.attempts}")
        if self.backoff_s < 0 or self.max_backoff_s < 0 or not 0 <= self.jitter < 1:
            raise ConfigError("retry backoff must be >= 0 and jitter in [0, 1)")

    def waits_s(self, rng: random.Random) -> Iterator[float]:
        """The waits before retry 1, 2, … (attempts - 1 of them)."""
        for k in range(self.attempts - 1):
            base = min(self.max_backoff_s, self.backoff_s * 2**k)
            yield base * rng.uniform(1 - self.jitter, 1 + self.jitter)


def folder_manifest(folder: Path) -> list[dict[str, Any]]:
    """Every file of a model folder as {path, sha256, size_bytes}, sorted by path."""
    out = []
    for rel, path in sorted(list_folder(folder).items()):
        digest = hashlib.sha256()
        size = 0
        with path.open("rb") as handle:
            while block := handle.read(1 << 20):
                digest.update(block)
                size += len(block)
        out.append({"path": rel, "sha256": digest.hexdigest(), "size_bytes": size})
    return out


class Client:
    """One server, one lab token; not thread-safe (give each thread its own client)."""

    def __init__(
        self,
        server_url: str,
        *,
        token: str | None = None,
        timeout_s: float = 60.0,
        retry: RetryPolicy | None = None,
        progress: Progress | None = None,
        chunk_bytes: int = CHUNK_BYTES,
        seed: int | None = None,
        max_model_bytes: int = MODEL_BYTES,
        max_json_bytes: int = JSON_BODY_BYTES,
    ) -> None:
        """A client of the server at server_url (http:// or https://)."""
        parts = urlsplit(server_url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ConfigError(
                f"server URL must be http://host[:port] or https://…, got {server_url!r}"
            )
        if chunk_bytes < 1:
            raise ConfigError(f"chunk_bytes must be >= 1, got {chunk_bytes}")
        if max_model_bytes < 1 or max_json_bytes < 1:
            raise ConfigError("max_model_bytes and max_json_bytes must be >= 1")
        self.server_url = server_url.rstrip("/")
        self._scheme = parts.scheme
        self._host = parts.hostname
        self._port = parts.port
        self._prefix = parts.path.rstrip("/")
        self.token = token
        self.timeout_s = timeout_s
        self.retry = retry or RetryPolicy()
        self.progress = progress
        self.chunk_bytes = chunk_bytes
        self.max_model_bytes = max_model_bytes  # the most a pulled model's files may add up to
        self.max_json_bytes = max_json_bytes  # the most a JSON answer may be
        self._rng = random.Random(seed)
        self._conn: http.client.HTTPConnection | None = None

    # ------------------------------------------------------------------ transport
    def close(self) -> None:
        """Close the kept-alive connection (a later request opens a new one)."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def _connection(self) -> http.client.HTTPConnection:
        if self._conn is None:
            cls = (
                http.client.HTTPSConnection
                if self._scheme == "https"
                else http.client.HTTPConnection
            )
            self._conn = cls(self._host, self._port, timeout=self.timeout_s)
        return self._conn

    def _once(
        self,
        method: str,
        target: str,
        body: bytes | None,
        headers: dict[str, str],
        *,
        accept: Accept,
    ) -> Response:
        conn = self._connection()
        try:
            conn.request(method, target, body=body, headers=headers)
            raw = conn.getresponse()
            got = {k.lower(): v for k, v in raw.getheaders()}
            if raw.status in accept.ok:
                data = read_body(raw, cap=accept.cap, what=accept.what, sink=accept.sink)
                whole = True
            else:
                data, whole = read_reason(raw)
        except BaseException:
            # Whatever is left of a body (a refused one too) must not be read as the next
            # answer on this connection: drop it.
            self.close()
            raise
        if not whole or got.get("connection", "").lower() == "close":
            self.close()
        return Response(raw.status, got, data, accept.what)

    def request(
        self,
        method: str,
        path: str,
        *,
        body: bytes | None = None,
        json_body: Any = None,
        query: Mapping[str, Any] | None = None,
        headers: Mapping[str, str] | None = None,
        ok: tuple[int, ...] = (200, 201),
        max_body_bytes: int | None = None,
        sink: StagedFile | None = None,
    ) -> Response:
        """One API request with retries; ServerError for a refusal, ServerUnavailableError when
        the server cannot be reached after every retry.

        An accepted answer's body may be at most max_body_bytes (default max_json_bytes);
        a longer one is an UntrustedResponseError, raised before the excess is read. With
        sink, the body is streamed into it (restarted on a retry) instead of returned.
        """
        send = {"Accept": "application/json", **(headers or {})}
        if self.token:
            send["Authorization"] = f"Bearer {self.token}"
        if json_body is not None:
            body = json.dumps(json_body).encode("utf-8")
            send["Content-Type"] = "application/json"
        target = self._prefix + path
        if query:
            clean = {k: v for k, v in query.items() if v is not None}
            target += "?" + urlencode(clean)
        cap = self.max_json_bytes if max_body_bytes is None else max_body_bytes
        accept = Accept(ok=ok, cap=cap, what=f"{method} {path}", sink=sink)
        waits = self.retry.waits_s(self._rng)
        last = ""
        while True:
            try:
                response = self._once(method, target, body, send, accept=accept)
                if response.status in ok:
                    return response
                detail = reason_of(response)
                if response.status not in RETRY_STATUSES:
                    raise ServerError(
                        f"{method} {path}: {response.status}: {detail}", status=response.status
                    )
                last = f"{response.status}: {detail}"
            except (TimeoutError, OSError, http.client.HTTPException) as exc:
                last = f"{type(exc).__name__}: {exc}"
            wait = next(waits, None)
            if wait is None:
                raise ServerUnavailableError(
                    f"{self.server_url}: {method} {path} failed {self.retry.attempts} times; "
                    f"last: {last}"
                )
            time.sleep(wait)

    # ------------------------------------------------------------------ the API
    def push(self, folder: Path | str) -> dict[str, Any]:
        """Upload a model folder (validated here first); the server's record of the model.

        Files the server already has are not sent again, so calling push again after an
        interruption finishes the upload.
        """
        root = Path(folder)
        summary = validate_model(root)
        manifest = folder_manifest(root)
        opened = self._open_upload(summary.id, manifest)
        try:
            return self._send_upload(root, opened, summary.id, manifest)
        except ServerError as exc:
            if exc.status != 404 or isinstance(exc, UntrustedResponseError):
                raise
        # The server no longer knows the upload: its garbage collector swept it (a long
        # outage between two requests). Open it again, once, and send what it lacks now.
        again = self._open_upload(summary.id, manifest)
        return self._send_upload(root, again, summary.id, manifest)

    def _open_upload(self, model_id: str, manifest: list[dict[str, Any]]) -> dict[str, Any]:
        """The server's answer to opening (or resuming) an upload, checked for its fields."""
        what = "POST /api/v1/uploads"
        answer = self.request(
            "POST", "/api/v1/uploads", json_body={"model_id": model_id, "files": manifest}
        ).json()
        opened = expect_fields(answer, what, state=str)
        if opened["state"] == "committed":
            checked_record(expect_fields(opened, what, model=dict)["model"], what)
            return opened
        return expect_fields(opened, what, upload_id=str, missing=list)

    def _send_upload(
        self,
        root: Path,
        opened: dict[str, Any],
        model_id: str,
        manifest: list[dict[str, Any]],
    ) -> dict[str, Any]:
        """Send an opened upload's missing files and commit it; the model's record."""
        if opened["state"] == "committed":
            record: dict[str, Any] = opened["model"]
            return record
        upload_id = quote(opened["upload_id"], safe="")
        missing = asked_for(opened["missing"], manifest)
        total = sum(f["size_bytes"] for f in missing)
        done = 0
        self._report("upload", done, total)
        # Small files travel together (one request per bundle), the others one by one.
        small = [
            e for e in missing if e["size_bytes"] <= BUNDLE_FILE_BYTES and not e["received_bytes"]
        ]
        large = [e for e in missing if e not in small]
        for entry in large:
            self._send_file(upload_id, root / entry["path"], entry)
            done += entry["size_bytes"]
            self._report("upload", done, total)
        bundles = list(_bundles(small, self.chunk_bytes))
        for k, bundle in enumerate(bundles):
            # The last bundle also commits: a small model is then two requests in all.
            last = k == len(bundles) - 1
            answer = self._send_bundle(
                upload_id, root, bundle, commit_as=(model_id, manifest) if last else None
            )
            done += sum(e["size_bytes"] for e in bundle)
            self._report("upload", done, total)
            if last:
                return answer
        return self._commit(upload_id, model_id, manifest)

    def _commit(
        self, upload_id: str, model_id: str, manifest: list[dict[str, Any]]
    ) -> dict[str, Any]:
        what = f"POST /api/v1/uploads/{upload_id}/commit"
        try:
            answer = self.request("POST", f"/api/v1/uploads/{upload_id}/commit").json()
        except ServerError as exc:
            return self._committed_after(exc, model_id, manifest)
        return checked_record(answer, what)

    def _committed_after(
        self, exc: ServerError, model_id: str, manifest: list[dict[str, Any]]
    ) -> dict[str, Any]:
        """The record of a commit whose answer was lost (a retry found no upload): or raise exc."""
        if exc.status != 404 or isinstance(exc, UntrustedResponseError):
            raise exc
        again = self._open_upload(model_id, manifest)
        if again["state"] != "committed":
            raise exc
        record: dict[str, Any] = again["model"]
        return record

    def _send_bundle(
        self,
        upload_id: str,
        root: Path,
        entries: list[dict[str, Any]],
        *,
        commit_as: tuple[str, list[dict[str, Any]]] | None = None,
    ) -> dict[str, Any]:
        """Send entries as one tar; with commit_as (model id, manifest) also commit the upload."""
        buffer = io.BytesIO()
        with tarfile.open(fileobj=buffer, mode="w", format=tarfile.USTAR_FORMAT) as tar:
            for entry in entries:
                info = tarfile.TarInfo(entry["sha256"])
                info.size = int(entry["size_bytes"])
                with (root / entry["path"]).open("rb") as handle:
                    tar.addfile(info, handle)
        what = f"POST /api/v1/uploads/{upload_id}/bundle"
        try:
            answer = self.request(
                "POST",
                f"/api/v1/uploads/{upload_id}/bundle",
                body=buffer.getvalue(),
                query={"commit": "true"} if commit_as else None,
                headers={"Content-Type": "application/x-tar"},
            ).json()
        except ServerError as exc:
            if commit_as is None:
                raise
            return self._committed_after(exc, *commit_as)
        return checked_record(answer, what) if commit_as else expect_fields(answer, what)

    def _send_file(self, upload_id: str, path: Path, entry: Mapping[str, Any]) -> None:
        url = f"/api/v1/uploads/{upload_id}/blobs/{entry['sha256']}"
        size = int(entry["size_bytes"])
        if size <= self.chunk_bytes and not entry["received_bytes"]:
            self.request(
                "PUT",
                url,
                body=path.read_bytes(),
                headers={"Content-Type": "application/octet-stream"},
            )
            return
        offset = int(entry["received_bytes"])
        restarts = 0
        with path.open("rb") as handle:
            while offset < size:
                handle.seek(offset)
                chunk = handle.read(self.chunk_bytes)
                try:
                    answer = self.request(
                        "PATCH",
                        url,
                        body=chunk,
                        headers={
                            "Upload-Offset": str(offset),
                            "Content-Type": "application/offset+octet-stream",
                        },
                    ).json()
                except ServerError as exc:
                    if exc.status != 400 or "does not fit" not in str(exc):
                        raise
                    # A retried chunk may have landed before its answer was lost: ask where
                    # the server is and go on from there.
                    answer = self._received(upload_id, entry["sha256"])
                if expect_fields(answer, f"PATCH {url}", complete=bool)["complete"]:
                    return
                where = byte_count(
                    answer.get("received_bytes") or 0, f"PATCH {url}: received_bytes", most=size
                )
                if where <= offset:
                    # A server may lose a partial file once (swept after an outage), but one
                    # that never moves on would keep this loop going for ever.
                    restarts += 1
                    if restarts > MAX_RESTARTS:
                        raise UntrustedResponseError(
                            f"{entry['path']}: the server's upload offset does not advance "
                            f"(at {where} of {size} bytes)"
                        )
                offset = where

    def _received(self, upload_id: str, digest: str) -> dict[str, Any]:
        what = f"GET /api/v1/uploads/{upload_id}"
        answer = self.request("GET", f"/api/v1/uploads/{upload_id}").json()
        for entry in expect_fields(answer, what, missing=list)["missing"]:
            if isinstance(entry, dict) and entry.get("sha256") == digest:
                return {"complete": False, "received_bytes": entry.get("received_bytes")}
        return {"complete": True, "received_bytes": None}

    def model(self, model_id: str) -> dict[str, Any]:
        """The server's record of a model version (files, versions, summary)."""
        path = f"/api/v1/models/{quote(model_id, safe='')}"
        answer = self.request("GET", path).json()
        return expect_fields(answer, f"GET {path}", model_id=str, files=list)

    def pull(self, ident: str, out: Path | str, *, overwrite: bool = False) -> Path:
        """Download a model version (or an object's latest) into out, checked and atomic.

        Whatever the server answers, files are written only inside a new staging folder next
        to out, which becomes out only once the record, every file and the model are checked.
        A failed pull leaves nothing behind, and an existing out as it was.
        """
        target = Path(out).absolute()
        if os.path.lexists(target) and not overwrite:
            raise ConfigError(f"{target} already exists; choose another --out or overwrite it")
        record = self._pull_record(ident)
        made = make_parents(target.parent)
        staging: Path | None = None
        try:
            staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.pull-", dir=target.parent))
            self._download(record, staging)
            summary = validate_model(staging)
            if summary.id != record.model_id:
                raise UntrustedResponseError(
                    f"the server sent the files of model {summary.id} for {record.model_id}"
                )
            move_into_place(staging, target)
        except BaseException:
            if staging is not None:
                shutil.rmtree(staging, ignore_errors=True)
            remove_made(made)
            raise
        return target

    def _pull_record(self, ident: str) -> PullRecord:
        """The checked record of model version ident, or else of object ident's latest."""
        limits = {"max_files": ModelLimits().max_files, "max_model_bytes": self.max_model_bytes}
        try:
            answer = self.request("GET", f"/api/v1/models/{quote(ident, safe='')}").json()
            return check_record(answer, want=("model_id", ident), **limits)
        except ServerError as exc:
            if exc.status != 404 or isinstance(exc, UntrustedResponseError):
                raise
        answer = self.request("GET", f"/api/v1/objects/{quote(ident, safe='')}").json()
        return check_record(answer, want=("object_id", ident), **limits)

    def _download(self, record: PullRecord, staging: Path) -> None:
        """Every file of a checked record into staging, each streamed, capped and verified."""
        done = 0
        self._report("download", done, record.total_bytes)
        for entry in record.files:
            with open_staged(staging, entry.path) as sink:
                # The record's size is the cap: a server sending more is cut off, not hashed.
                self.request(
                    "GET",
                    f"/api/v1/models/{record.model_id}/files/{quote(entry.path)}",
                    headers={"Accept": "*/*"},
                    max_body_bytes=entry.size_bytes,
                    sink=sink,
                )
                sink.check(entry.sha256, entry.size_bytes)
            done += entry.size_bytes
            self._report("download", done, record.total_bytes)

    def search(self, query: str = "", **filters: Any) -> dict[str, Any]:
        """{items, next_cursor}: objects matching every word and filter, newest first."""
        params = {"q": query, **{k: _query_value(v) for k, v in filters.items()}}
        found = self.request("GET", "/api/v1/models", query=params).json()
        return expect_fields(found, "GET /api/v1/models", items=list)

    def search_photo(self, image: bytes | Path | str, *, top: int = 10) -> dict[str, Any]:
        """{results}: objects ranked for a photo (PNG or JPEG bytes or file)."""
        data = image if isinstance(image, bytes) else Path(image).read_bytes()
        found = self.request(
            "POST",
            "/api/v1/search/photo",
            body=data,
            query={"top": top},
            headers={"Content-Type": "application/octet-stream"},
        ).json()
        return expect_fields(found, "POST /api/v1/search/photo", results=list)

    def stats(self) -> dict[str, Any]:
        """Objects, versions, labs and robot time on the server."""
        return expect_fields(self.request("GET", "/api/v1/stats").json(), "GET /api/v1/stats")

    def _report(self, phase: str, done: int, total: int) -> None:
        if self.progress is not None:
            self.progress(phase, done, total)


def _bundles(entries: list[dict[str, Any]], max_bytes: int) -> Iterator[list[dict[str, Any]]]:
    """entries in groups of at most max_bytes (and at most BUNDLE_FILES files) each."""
    group: list[dict[str, Any]] = []
    size = 0
    for entry in entries:
        if group and (size + entry["size_bytes"] > max_bytes or len(group) >= BUNDLE_FILES):
            yield group
            group, size = [], 0
        group.append(entry)
        size += int(entry["size_bytes"])
    if group:
        yield group


def _query_value(value: Any) -> Any:
    if isinstance(value, bool):
        return "true" if value else "false"
    return value


# ---------------------------------------------------------------------- offline queue
@dataclass(frozen=True, kw_only=True)
class QueueEntry:
    """A model folder waiting to be pushed to a server."""

    path: Path  # the queue file
    folder: Path
    server_url: str
    queued_at: float
    last_error: str = ""


@dataclass(frozen=True, kw_only=True)
class DrainResult:
    """What one drain of the queue did."""

    pushed: list[str] = field(default_factory=list)  # model ids
    failed: list[str] = field(default_factory=list)  # "folder: reason" refused by the server
    remaining: int = 0  # entries still queued (the server was unreachable)


def default_queue_dir() -> Path:
    """$MOC_QUEUE_DIR, else $XDG_STATE_HOME/moc/push-queue, else ~/.local/state/moc/push-queue.

    State, not cache: deleting a cache must not drop models waiting to be shared.
    """
    configured = os.environ.get("MOC_QUEUE_DIR")
    if configured:
        return Path(configured).expanduser()
    state = os.environ.get("XDG_STATE_HOME")
    base = Path(state).expanduser() if state else Path.home() / ".local" / "state"
    return base / "moc" / "push-queue"


class OfflineQueue:
    """Model folders to push later, one small JSON file each (written atomically)."""

    def __init__(self, root: Path | str | None = None) -> None:
        """A queue in root (default_queue_dir() when None)."""
        self.root = Path(root) if root is not None else default_queue_dir()

    def add(self, folder: Path | str, server_url: str, *, error: str = "") -> QueueEntry:
        """Queue folder for server_url (a folder already queued for it is not added twice)."""
        resolved = Path(folder).resolve()
        for entry in self.entries():
            if entry.folder == resolved and entry.server_url == server_url.rstrip("/"):
                return entry
        self.root.mkdir(parents=True, exist_ok=True)
        now = time.time()
        path = self.root / f"{now:017.6f}-{uuid.uuid4().hex[:8]}.json"
        record = {
            "folder": str(resolved),
            "server_url": server_url.rstrip("/"),
            "queued_at": now,
            "last_error": error,
        }
        atomic_write_bytes(path, json.dumps(record, indent=1).encode())
        return QueueEntry(
            path=path,
            folder=resolved,
            server_url=server_url.rstrip("/"),
            queued_at=now,
            last_error=error,
        )

    def entries(self, server_url: str | None = None) -> list[QueueEntry]:
        """Queued entries, oldest first (only server_url's when given)."""
        if not self.root.is_dir():
            return []
        out = []
        for path in sorted(self.root.glob("*.json")):
            try:
                record = json.loads(path.read_text())
                entry = QueueEntry(
                    path=path,
                    folder=Path(record["folder"]),
                    server_url=str(record["server_url"]),
                    queued_at=float(record["queued_at"]),
                    last_error=str(record.get("last_error", "")),
                )
            except (OSError, ValueError, KeyError, TypeError):
                continue  # a damaged entry is skipped, not fatal
            if server_url is None or entry.server_url == server_url.rstrip("/"):
                out.append(entry)
        return out

    def _set_aside(self, entry: QueueEntry, error: str) -> None:
        aside = self.root / "failed"
        aside.mkdir(parents=True, exist_ok=True)
        record = {
            "folder": str(entry.folder),
            "server_url": entry.server_url,
            "queued_at": entry.queued_at,
            "last_error": error,
        }
        atomic_write_bytes(aside / entry.path.name, json.dumps(record, indent=1).encode())
        entry.path.unlink(missing_ok=True)

    def drain(self, client: Client) -> DrainResult:
        """Push every entry queued for client's server, oldest first, until one cannot reach it."""
        pushed: list[str] = []
        failed: list[str] = []
        entries = self.entries(client.server_url)
        for k, entry in enumerate(entries):
            try:
                record = client.push(entry.folder)
            except ServerUnavailableError:
                return DrainResult(pushed=pushed, failed=failed, remaining=len(entries) - k)
            except (ServerError, MocError) as exc:
                # Refused for good (invalid model, another lab's object): retrying cannot
                # help, so the entry moves aside with the reason; the folder is untouched.
                failed.append(f"{entry.folder}: {exc}")
                self._set_aside(entry, str(exc))
                continue
            pushed.append(str(record["model_id"]))
            entry.path.unlink(missing_ok=True)
        return DrainResult(pushed=pushed, failed=failed, remaining=0)
