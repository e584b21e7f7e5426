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
from moc.fileio import atomic_write_bytes, fsync_dir
from moc.model import validate_model
from moc.model.files import list_folder

Progress = Callable[[str, int, int], None]
RETRY_STATUSES = frozenset({408, 429, 500, 502, 503, 504})
CHUNK_BYTES = 8 * 1024 * 1024  # files above this go in resumable chunks
BUNDLE_FILE_BYTES = 1024 * 1024  # files up to this size travel in bundles
BUNDLE_FILES = 512  # at most this many files per bundle


class ServerError(MocError):
    """The server refused a request; status is its HTTP status, the message its reason."""

    def __init__(self, message: str, *, status: int) -> None:
        super().__init__(message)
        self.status = status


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


@dataclass(frozen=True)
class _Response:
    status: int
    headers: Mapping[str, str]
    body: bytes

    def json(self) -> Any:
        return json.loads(self.body.decode("utf-8")) if self.body else None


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
    ) -> None:
        """A client of the server at server_url (http:// or https://)."""
        parts = urlsplit(server_url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ConfigError(
                f"server URL must be http://host[:port] or https://…, got {server_url!r}"
            )
        if chunk_bytes < 1:
            raise ConfigError(f"chunk_bytes must be >= 1, got {chunk_bytes}")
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
        self, method: str, target: str, body: bytes | None, headers: dict[str, str]
    ) -> _Response:
        conn = self._connection()
        try:
            conn.request(method, target, body=body, headers=headers)
            raw = conn.getresponse()
            data = raw.read()
            response = _Response(raw.status, {k.lower(): v for k, v in raw.getheaders()}, data)
        except BaseException:
            self.close()
            raise
        if response.headers.get("connection", "").lower() == "close":
            self.close()
        return response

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
    ) -> _Response:
        """One API request with retries; ServerError for a refusal, ServerUnavailableError when
        the server cannot be reached after every retry."""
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
        waits = self.retry.waits_s(self._rng)
        last = ""
        while True:
            try:
                response = self._once(method, target, body, send)
                if response.status in ok:
                    return response
                detail = _detail(response)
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
        opened = self.request(
            "POST", "/api/v1/uploads", json_body={"model_id": summary.id, "files": manifest}
        ).json()
        if opened["state"] == "committed":
            record: dict[str, Any] = opened["model"]
            return record
        upload_id = opened["upload_id"]
        missing = opened["missing"]
        total = sum(f["size_bytes"] for f in missing)
        done = 0
        self._report("upload", done, total)
        # Small files travel together (one request per bundle), the others one by one.
        small = [
            e
            for e in missing
            if e["size_bytes"] <= BUNDLE_FILE_BYTES and not e.get("received_bytes")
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
                upload_id, root, bundle, commit_as=(summary.id, manifest) if last else None
            )
            done += sum(e["size_bytes"] for e in bundle)
            self._report("upload", done, total)
            if last:
                return answer
        return self._commit(upload_id, summary.id, manifest)

    def _commit(
        self, upload_id: str, model_id: str, manifest: list[dict[str, Any]]
    ) -> dict[str, Any]:
        try:
            record: dict[str, Any] = self.request(
                "POST", f"/api/v1/uploads/{upload_id}/commit"
            ).json()
        except ServerError as exc:
            return self._committed_after(exc, model_id, manifest)
        return record

    def _committed_after(
        self, exc: ServerError, model_id: str, manifest: list[dict[str, Any]]
    ) -> dict[str, Any]:
        """The record of a commit whose answer was lost (a retry found no upload): or raise exc."""
        if exc.status != 404:
            raise exc
        again = self.request(
            "POST", "/api/v1/uploads", json_body={"model_id": model_id, "files": manifest}
        ).json()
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
        try:
            answer: dict[str, Any] = self.request(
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
        return answer

    def _send_file(self, upload_id: str, path: Path, entry: Mapping[str, Any]) -> None:
        url = f"/api/v1/uploads/{upload_id}/blobs/{entry['sha256']}"
        size = int(entry["size_bytes"])
        if size <= self.chunk_bytes and not entry.get("received_bytes"):
            self.request(
                "PUT",
                url,
                body=path.read_bytes(),
                headers={"Content-Type": "application/octet-stream"},
            )
            return
        offset = int(entry.get("received_bytes") or 0)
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
                if answer["complete"]:
                    return
                offset = int(answer["received_bytes"])

    def _received(self, upload_id: str, digest: str) -> dict[str, Any]:
        status = self.request("GET", f"/api/v1/uploads/{upload_id}").json()
        for entry in status["missing"]:
            if entry["sha256"] == digest:
                return {"complete": False, "received_bytes": entry["received_bytes"]}
        return {"complete": True, "received_bytes": None}

    def model(self, model_id: str) -> dict[str, Any]:
        """The server's record of a model version (files, versions, summary)."""
        record: dict[str, Any] = self.request("GET", f"/api/v1/models/{quote(model_id)}").json()
        return record

    def pull(self, ident: str, out: Path | str, *, overwrite: bool = False) -> Path:
        """Download a model version (or an object's latest) into out, checked and atomic."""
        try:
            record = self.model(ident)
        except ServerError as exc:
            if exc.status != 404:
                raise
            record = self.request("GET", f"/api/v1/objects/{quote(ident)}").json()
        target = Path(out).absolute()
        if target.exists() and not overwrite:
            raise ConfigError(f"{target} already exists; choose another --out or overwrite it")
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.pull-", dir=target.parent))
        try:
            total = sum(int(f["size_bytes"]) for f in record["files"])
            done = 0
            self._report("download", done, total)
            for entry in record["files"]:
                response = self.request(
                    "GET",
                    f"/api/v1/models/{quote(record['model_id'])}/files/{quote(entry['path'])}",
                    headers={"Accept": "*/*"},
                )
                actual = hashlib.sha256(response.body).hexdigest()
                if actual != entry["sha256"]:
                    raise ServerError(
                        f"{entry['path']}: downloaded sha256 {actual} is not {entry['sha256']}",
                        status=502,
                    )
                file = staging / entry["path"]
                file.parent.mkdir(parents=True, exist_ok=True)
                file.write_bytes(response.body)
                done += len(response.body)
                self._report("download", done, total)
            validate_model(staging)
            if target.exists():
                shutil.rmtree(target)
            os.replace(staging, target)
            fsync_dir(target.parent)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        return target

    def search(self, query: str = "", **filters: Any) -> dict[str, Any]:
        """{items, next_cursor}: objects matching every word and filter, newest first."""
        params = {"q": query, **{k: _query_value(v) for k, v in filters.items()}}
        found: dict[str, Any] = self.request("GET", "/api/v1/models", query=params).json()
        return found

    def search_photo(self, image: bytes | Path | str, *, top: int = 10) -> dict[str, Any]:
        """{results}: objects ranked for a photo (PNG or JPEG bytes or file)."""
        data = image if isinstance(image, bytes) else Path(image).read_bytes()
        found: dict[str, Any] = self.request(
            "POST",
            "/api/v1/search/photo",
            body=data,
            query={"top": top},
            headers={"Content-Type": "application/octet-stream"},
        ).json()
        return found

    def stats(self) -> dict[str, Any]:
        """Objects, versions, labs and robot time on the server."""
        found: dict[str, Any] = self.request("GET", "/api/v1/stats").json()
        return found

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


def _detail(response: _Response) -> str:
    try:
        body = response.json()
    except (ValueError, UnicodeDecodeError):
        return response.body[:200].decode("utf-8", "replace")
    if isinstance(body, dict) and "detail" in body:
        detail = body["detail"]
        if isinstance(detail, list):  # FastAPI's validation errors
            return "; ".join(
                f"{'.'.join(str(p) for p in d.get('loc', []))}: {d.get('msg', '')}" for d in detail
            )
        return str(detail)
    return str(body)[:200]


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
