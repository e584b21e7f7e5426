"""What the client takes from a server it does not trust: checked answers and staged files.

A server (or anyone in the middle of plain HTTP) can answer anything: a record whose file
paths escape the folder being written, a body far larger than announced, a JSON answer
of the wrong shape. Everything here assumes the worst. A pulled model's record is checked
whole before a byte is written (the same path rules as the server's archive members), a
body is read only up to a cap, a download streams into a new file that can only be inside
its staging folder, and the staging folder replaces the target only once it is checked.
"""

from __future__ import annotations

import hashlib
import http.client
import json
import os
import re
import secrets
import shutil
import stat
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from moc.errors import MocError, ModelFormatError
from moc.fileio import fsync_dir
from moc.model.files import check_model_path
from moc.model.schema import check_model_id

MIB = 1024 * 1024
JSON_BODY_BYTES = 64 * MIB  # the most a JSON answer may be (a model record is some kB)
ERROR_BODY_BYTES = 64 * 1024  # of a refusal's body, only this much is read for its reason
MODEL_BYTES = 2 * 1024 * MIB  # a pulled model's files together (the server's default limit)
READ_BLOCK = 1 * MIB  # a body is read (and a download written) in blocks of this size
MODEL_YAML = "model.yaml"
_SHA256 = re.compile(r"^[0-9a-f]{64}$")
# O_NOFOLLOW and O_BINARY exist only on some systems; 0 leaves a flag out where it is missing.
_NEW_FILE = (
    os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_BINARY", 0)
)


class ServerError(MocError):
    """The server refused a request; status is its HTTP status, the message its reason."""

    def __init__(self, message: str, *, status: int) -> None:
        super().__init__(message)
        self.status = status


class UntrustedResponseError(ServerError):
    """The server's answer is malformed, too large or unsafe; refused (status 502)."""

    def __init__(self, message: str, *, status: int = 502) -> None:
        super().__init__(message, status=status)


# ---------------------------------------------------------------------- bodies
class StagedFile:
    """A new file in a staging folder that a download streams into, hashed as it goes."""

    def __init__(self, handle: BinaryIO, path: str) -> None:
        """Write into handle (a new, empty file) for the model file at path."""
        self.path = path
        self._handle = handle
        self._digest = hashlib.sha256()
        self.size = 0

    def reset(self) -> None:
        """Start the file again (a retried request sends the whole body again)."""
        with self._local():
            self._handle.seek(0)
            self._handle.truncate()
        self._digest = hashlib.sha256()
        self.size = 0

    def write(self, block: bytes) -> None:
        """Append a block of the body."""
        with self._local():
            self._handle.write(block)
        self._digest.update(block)
        self.size += len(block)

    @contextmanager
    def _local(self) -> Iterator[None]:
        # A local disk error (full, read-only) is not the server's fault: kept apart from
        # the OSErrors of the connection, which the client retries.
        try:
            yield
        except OSError as exc:
            raise MocError(f"{self.path}: cannot write the downloaded file: {exc}") from exc

    def check(self, sha256: str, size_bytes: int) -> None:
        """UntrustedResponseError unless the bytes written are size_bytes long with that sha256."""
        if self.size != size_bytes:
            raise UntrustedResponseError(
                f"{self.path}: the server sent {self.size} bytes, its record says {size_bytes}"
            )
        actual = self._digest.hexdigest()
        if actual != sha256:
            raise UntrustedResponseError(f"{self.path}: downloaded sha256 {actual} is not {sha256}")

    def close(self) -> None:
        """Close the file."""
        self._handle.close()

    def __enter__(self) -> StagedFile:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class Accept:
    """Which answers a request takes and how much of their body it reads."""

    ok: tuple[int, ...]
    cap: int
    what: str
    sink: StagedFile | None = None


@dataclass(frozen=True)
class Response:
    """An answer of the server: its status, headers (lower-case names) and body."""

    status: int
    headers: Mapping[str, str]
    body: bytes
    what: str = ""  # "METHOD path", for messages

    def json(self) -> Any:
        """The body as JSON (None when empty); anything else is an UntrustedResponseError."""
        if not self.body:
            return None
        try:
            return json.loads(self.body.decode("utf-8"))
        except (ValueError, RecursionError) as exc:  # UnicodeDecodeError is a ValueError
            raise UntrustedResponseError(
                f"{self.what}: the server's answer is not JSON ({str(exc)[:100]})"
            ) from None


def read_body(
    raw: http.client.HTTPResponse, *, cap: int, what: str, sink: StagedFile | None = None
) -> bytes:
    """At most cap bytes of raw's body (into sink, then b"", when given); more is refused.

    A body announced (Content-Length) or found longer than cap is an UntrustedResponseError
    raised before the excess is read: a hostile server cannot make the client hold or write
    more than it asked for. The caller must drop the connection after a refusal.
    """
    if raw.length is not None and raw.length > cap:
        raise UntrustedResponseError(
            f"{what}: the server announces a {raw.length}-byte answer, over the {cap}-byte limit"
        )
    if sink is not None:
        sink.reset()
    blocks: list[bytes] = []
    got = 0
    while True:
        # One byte more than allowed is asked for, so an overlong body is seen, not truncated.
        block = raw.read(min(READ_BLOCK, cap + 1 - got))
        if not block:
            break
        got += len(block)
        if got > cap:
            raise UntrustedResponseError(
                f"{what}: the server's answer is longer than the {cap}-byte limit"
            )
        if sink is not None:
            sink.write(block)
        else:
            blocks.append(block)
    if raw.length:
        # http.client ends a read at a dropped connection without a word; bytes announced
        # but never sent make the answer incomplete, which a retry may cure.
        raise ConnectionError(f"{what}: the connection dropped {raw.length} bytes before the end")
    return b"".join(blocks)


def read_reason(raw: http.client.HTTPResponse) -> tuple[bytes, bool]:
    """The start of a refusal's body (for its reason) and whether it was read to the end."""
    data = raw.read(ERROR_BODY_BYTES)
    return data, raw.isclosed() or not raw.read(1)


def reason_of(response: Response) -> str:
    """A refusal's reason for a message: FastAPI's detail, else the start of the body."""
    try:
        body = json.loads(response.body.decode("utf-8"))
    except (ValueError, RecursionError):
        return response.body[:200].decode("utf-8", "replace")
    if isinstance(body, dict) and "detail" in body:
        detail = body["detail"]
        if isinstance(detail, list):  # FastAPI's validation errors
            return "; ".join(_validation_error(d) for d in detail)[:1000]
        return str(detail)[:1000]
    return str(body)[:200]


def _validation_error(item: object) -> str:
    if not isinstance(item, dict):
        return str(item)[:200]
    loc = item.get("loc", [])
    where = ".".join(str(p) for p in loc) if isinstance(loc, list) else str(loc)
    return f"{where}: {item.get('msg', '')}"[:200]


def expect_fields(answer: object, what: str, **kinds: type | tuple[type, ...]) -> dict[str, Any]:
    """answer if it is a JSON object with the named fields of the given types, else refused."""
    if not isinstance(answer, dict):
        raise UntrustedResponseError(
            f"{what}: the server answered {type(answer).__name__}, not a JSON object"
        )
    for name, kind in kinds.items():
        if name not in answer:
            raise UntrustedResponseError(f"{what}: the server's answer has no {name!r}")
        value = answer[name]
        if not isinstance(value, kind) or (isinstance(value, bool) and bool not in _types(kind)):
            raise UntrustedResponseError(
                f"{what}: {name!r} must be {_kind_name(kind)}, got {value!r:.80}"
            )
    return answer


def _types(kind: type | tuple[type, ...]) -> tuple[type, ...]:
    return kind if isinstance(kind, tuple) else (kind,)


def _kind_name(kind: type | tuple[type, ...]) -> str:
    return " or ".join(t.__name__ for t in _types(kind))


def byte_count(value: object, what: str, *, most: int) -> int:
    """value if it is an int in [0, most] (not a bool), else refused naming what."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= most:
        raise UntrustedResponseError(
            f"{what} must be an integer from 0 to {most}, got {value!r:.40}"
        )
    return value


# ---------------------------------------------------------------------- push answers
def checked_record(answer: object, what: str) -> dict[str, Any]:
    """A model record the server answered, with the model_id a caller goes on with."""
    return expect_fields(answer, what, model_id=str)


def asked_for(missing: list[Any], manifest: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The files of manifest the server says it is missing, with what it has of each.

    Only the server's choice of files and its received byte counts are taken: path, sha256
    and size come from the local manifest, so a server cannot make the client read (and
    send) a file that is not part of the model.
    """
    mine = {e["path"]: e for e in manifest}
    out: dict[str, dict[str, Any]] = {}
    for k, item in enumerate(missing):
        what = f"POST /api/v1/uploads: missing[{k}]"
        asked = expect_fields(item, what, path=str, sha256=str)
        entry = mine.get(asked["path"])
        if entry is None or entry["sha256"] != asked["sha256"]:
            raise UntrustedResponseError(
                f"{what}: the server asks for {asked['path']!r:.80} "
                f"({asked['sha256']!r:.70}), which is not a file of this model"
            )
        received = byte_count(
            asked.get("received_bytes") or 0, f"{what}: received_bytes", most=entry["size_bytes"]
        )
        out[entry["path"]] = {**entry, "received_bytes": received}
    return list(out.values())


# ---------------------------------------------------------------------- records
@dataclass(frozen=True)
class RecordFile:
    """One file of a checked model record."""

    path: str
    sha256: str
    size_bytes: int


@dataclass(frozen=True)
class PullRecord:
    """A server's record of a model version, checked: safe to download and write."""

    model_id: str
    files: tuple[RecordFile, ...]
    total_bytes: int


def check_record(
    record: object,
    *,
    want: tuple[str, str],
    max_files: int,
    max_model_bytes: int,
) -> PullRecord:
    """The record of a model to pull, checked whole; UntrustedResponseError names a bad entry.

    want is (field, id) the record must carry: ("model_id", id) for a version asked for by
    its id, ("object_id", id) for an object's latest version.
    """
    what = "the server's model record"
    if not isinstance(record, dict):
        raise UntrustedResponseError(f"{what} is a {type(record).__name__}, not a JSON object")
    try:
        model_id = check_model_id(record.get("model_id", ""), f"{what}: model_id")
    except ModelFormatError as exc:
        raise UntrustedResponseError(str(exc)) from None
    field, ident = want
    if record.get(field) != ident:
        raise UntrustedResponseError(
            f"{what}: {field} is {record.get(field)!r:.80}, but {ident} was asked for"
        )
    entries = record.get("files")
    if not isinstance(entries, list) or not entries:
        raise UntrustedResponseError(f"{what}: files must be a non-empty list")
    if len(entries) > max_files:
        raise UntrustedResponseError(
            f"{what}: {len(entries)} files, over the {max_files}-file model limit"
        )
    files = tuple(
        _record_file(entry, f"files[{k}]", max_model_bytes) for k, entry in enumerate(entries)
    )
    _check_layout(files)
    total = sum(f.size_bytes for f in files)
    if total > max_model_bytes:
        raise UntrustedResponseError(
            f"{what}: its files add up to {total} bytes, over the {max_model_bytes}-byte limit"
        )
    return PullRecord(model_id=model_id, files=files, total_bytes=total)


def _record_file(entry: object, where: str, max_bytes: int) -> RecordFile:
    if not isinstance(entry, dict):
        raise UntrustedResponseError(f"{where} must be an object with path, sha256, size_bytes")
    try:
        path = check_model_path(entry.get("path"), where)
    except ModelFormatError as exc:
        raise UntrustedResponseError(str(exc)) from None
    digest = entry.get("sha256")
    if not isinstance(digest, str) or not _SHA256.match(digest):
        raise UntrustedResponseError(
            f"{where} ({path}): sha256 must be 64 lowercase hex digits, got {digest!r:.80}"
        )
    size = byte_count(entry.get("size_bytes"), f"{where} ({path}): size_bytes", most=max_bytes)
    return RecordFile(path=path, sha256=digest, size_bytes=size)


def _check_layout(files: tuple[RecordFile, ...]) -> None:
    """No path twice, none both a file and a folder of another, and model.yaml present."""
    paths: dict[str, int] = {}
    for k, f in enumerate(files):
        if f.path in paths:
            raise UntrustedResponseError(
                f"files[{k}]: {f.path!r} is listed twice (also files[{paths[f.path]}])"
            )
        paths[f.path] = k
    for k, f in enumerate(files):
        parts = f.path.split("/")
        for depth in range(1, len(parts)):
            folder = "/".join(parts[:depth])
            if folder in paths:
                raise UntrustedResponseError(
                    f"files[{k}]: {f.path!r} needs a folder {folder!r}, which files[{paths[folder]}] "
                    "lists as a file"
                )
    if MODEL_YAML not in paths:
        raise UntrustedResponseError(f"the server's model record lists no {MODEL_YAML}")


# ---------------------------------------------------------------------- staging
def open_staged(staging: Path, rel: str) -> StagedFile:
    """A new file at staging/rel (rel already checked), its folders made; never outside staging.

    Defence in depth behind the record check: the destination must resolve inside staging,
    each folder on the way must be a real folder (not a symlink), and the file is created
    exclusively without following a symlink, so nothing already there is overwritten.
    """
    root = staging.resolve()
    dest = root.joinpath(*rel.split("/"))
    if dest == root or not dest.resolve().is_relative_to(root):
        raise UntrustedResponseError(f"{rel!r}: resolves outside the staging folder")
    folder = root
    for part in rel.split("/")[:-1]:
        folder = folder / part
        with suppress(FileExistsError):
            folder.mkdir()
        if not stat.S_ISDIR(os.lstat(folder).st_mode):
            raise UntrustedResponseError(f"{rel!r}: {folder.name!r} is not a plain folder")
    if not dest.parent.resolve().is_relative_to(root):
        raise UntrustedResponseError(f"{rel!r}: resolves outside the staging folder")
    try:
        fd = os.open(dest, _NEW_FILE, 0o666)
    except FileExistsError:
        # Only a name clash the record check cannot see (names differing in case on a
        # case-insensitive file system) gets here.
        raise UntrustedResponseError(f"{rel!r}: a file of that name is already staged") from None
    return StagedFile(os.fdopen(fd, "wb"), rel)


def make_parents(folder: Path) -> list[Path]:
    """Create folder and its missing parents; the ones created, outermost first."""
    missing: list[Path] = []
    here = folder
    while not os.path.lexists(here) and here != here.parent:
        missing.append(here)
        here = here.parent
    folder.mkdir(parents=True, exist_ok=True)
    return missing[::-1]


def remove_made(made: list[Path]) -> None:
    """Remove folders make_parents created, innermost first, while they are empty."""
    for path in reversed(made):
        try:
            path.rmdir()
        except OSError:
            return


def move_into_place(staging: Path, target: Path) -> None:
    """Rename the checked staging folder to target, replacing an existing target safely.

    An existing target is renamed aside first and deleted only once the new folder is in
    place; if moving the new one in fails, the old one is put back.
    """
    parent = target.parent
    if not os.path.lexists(target):
        os.rename(staging, target)
        fsync_dir(parent)
        return
    aside = parent / f".{target.name}.old-{secrets.token_hex(6)}"
    os.rename(target, aside)
    try:
        os.rename(staging, target)
    except BaseException:
        os.rename(aside, target)
        raise
    fsync_dir(parent)
    if aside.is_dir() and not aside.is_symlink():
        shutil.rmtree(aside, ignore_errors=True)
    else:
        aside.unlink(missing_ok=True)
