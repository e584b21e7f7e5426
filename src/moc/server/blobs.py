"""Content-addressed blob storage: files named by their sha256, written atomically.

Layout under the root folder:
    sha256/ab/cd/<64 hex>   a stored blob (immutable; the name is its content's sha256)
    partial/<upload id>     an upload in progress (appended to at a stated offset)
A blob becomes visible only by a rename after its bytes are on disk and their digest
checked, so a crash leaves at most a partial upload, never a wrong or half-written blob.
The same content stored twice is one file, which makes uploads idempotent; an upload that
was cut off continues from the partial file's size (resumable).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import re
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import BinaryIO

from moc.errors import MocError
from moc.fileio import fsync_dir

_DIGEST = re.compile(r"^[0-9a-f]{64}$")
_UPLOAD_ID = re.compile(r"^[0-9A-Za-z_-]{8,64}$")
_CHUNK = 1 << 20


def _load_syncfs() -> Callable[[int], int] | None:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        syncfs: Callable[[int], int] = libc.syncfs
    except (OSError, AttributeError):
        return None  # not Linux: callers fsync file by file
    return syncfs


_SYNCFS = _load_syncfs()


def _syncfs(root: Path) -> bool:
    """Flush the whole file system root is on (Linux syncfs); False where that is missing."""
    if _SYNCFS is None:
        return False
    fd = os.open(root, os.O_RDONLY)
    try:
        if _SYNCFS(fd) != 0:
            err = ctypes.get_errno()
            raise OSError(err, f"syncfs of {root} failed: {os.strerror(err)}")
    finally:
        os.close(fd)
    return True


class StorageError(MocError):
    """A blob or upload request the store cannot honour (bad name, offset, or missing)."""


class ChecksumMismatchError(StorageError):
    """The bytes received do not have the sha256 they were announced with."""


class UploadTooLargeError(StorageError):
    """An upload grew beyond the store's size limit."""


def check_digest(digest: str) -> str:
    """digest if it is a lowercase sha256 hex string, else StorageError (no path tricks)."""
    if not isinstance(digest, str) or not _DIGEST.match(digest):
        raise StorageError(f"not a sha256 digest (64 lowercase hex digits): {digest!r:.80}")
    return digest


class BlobStore:
    """Blobs under root, addressed by sha256; uploads above max_blob_bytes are refused."""

    def __init__(self, root: Path | str, *, max_blob_bytes: int = 512 * 1024 * 1024) -> None:
        """A store in root (created if missing)."""
        if max_blob_bytes < 1:
            raise StorageError(f"max_blob_bytes must be >= 1, got {max_blob_bytes}")
        self.root = Path(root)
        self.max_blob_bytes = max_blob_bytes
        (self.root / "sha256").mkdir(parents=True, exist_ok=True)
        (self.root / "partial").mkdir(parents=True, exist_ok=True)

    # ------------------------------------------------------------------ reading
    def path(self, digest: str) -> Path:
        """Where the blob with this digest lives (whether or not it exists)."""
        d = check_digest(digest)
        return self.root / "sha256" / d[:2] / d[2:4] / d

    def exists(self, digest: str) -> bool:
        """Whether a blob with this digest is stored."""
        return self.path(digest).is_file()

    def size(self, digest: str) -> int:
        """The stored blob's size in bytes; StorageError when it is not stored."""
        try:
            return self.path(digest).stat().st_size
        except FileNotFoundError:
            raise StorageError(f"no blob {digest}") from None

    def open(self, digest: str) -> BinaryIO:
        """The stored blob opened for reading; StorageError when it is not stored."""
        try:
            return self.path(digest).open("rb")
        except FileNotFoundError:
            raise StorageError(f"no blob {digest}") from None

    def read(self, digest: str) -> bytes:
        """The stored blob's bytes."""
        with self.open(digest) as handle:
            return handle.read()

    # ------------------------------------------------------------------ writing
    def put(self, chunks: Iterable[bytes] | bytes, *, sha256: str | None = None) -> str:
        """Store the bytes (one bytes object or an iterable of chunks); their sha256.

        With sha256 given, bytes that hash differently are refused (ChecksumMismatchError)
        and nothing is stored. Storing content that is already there changes nothing.
        """
        expected = None if sha256 is None else check_digest(sha256)
        parts = [chunks] if isinstance(chunks, bytes | bytearray) else chunks
        fd, tmp_name = tempfile.mkstemp(prefix=".put.", suffix=".tmp", dir=self.root / "partial")
        tmp = Path(tmp_name)
        try:
            digest = hashlib.sha256()
            size = 0
            with os.fdopen(fd, "wb") as handle:
                for part in parts:
                    size += len(part)
                    if size > self.max_blob_bytes:
                        raise UploadTooLargeError(
                            f"blob exceeds the {self.max_blob_bytes}-byte limit"
                        )
                    digest.update(part)
                    handle.write(part)
                handle.flush()
                os.fsync(handle.fileno())
            return self._commit(tmp, digest.hexdigest(), expected)
        finally:
            tmp.unlink(missing_ok=True)

    def put_many(self, items: Sequence[tuple[bytes, str | None]]) -> list[str]:
        """Store several (bytes, announced sha256 or None) at once; their digests, in order.

        Like put for each, but the bytes and then the new names reach the disk in one flush
        each (a file-system sync on Linux) instead of two fsyncs per file: a bundle of small
        files costs two disk flushes, not forty. A mismatch stores nothing new.
        """
        digests = []
        for data, expected in items:
            actual = hashlib.sha256(data).hexdigest()
            if expected is not None and actual != check_digest(expected):
                raise ChecksumMismatchError(f"sha256 is {actual}, not the announced {expected}")
            if len(data) > self.max_blob_bytes:
                raise UploadTooLargeError(f"blob exceeds the {self.max_blob_bytes}-byte limit")
            digests.append(actual)
        pending: dict[str, Path] = {}
        try:
            for (data, _expected), digest in zip(items, digests, strict=True):
                if digest in pending or self.path(digest).is_file():
                    continue
                fd, tmp_name = tempfile.mkstemp(
                    prefix=".put.", suffix=".tmp", dir=self.root / "partial"
                )
                pending[digest] = Path(tmp_name)
                with os.fdopen(fd, "wb") as handle:
                    handle.write(data)
            if not pending:
                return digests
            self._flush(pending.values())  # the bytes are on disk before any name points at them
            folders: set[Path] = set()
            for digest, tmp in pending.items():
                target = self.path(digest)
                for folder in (target.parent.parent, target.parent):
                    if not folder.is_dir():
                        folder.mkdir(exist_ok=True)
                        folders.add(folder.parent)
                os.replace(tmp, target)
                folders.add(target.parent)
            self._flush(folders)  # ... and the names are on disk before the answer
        finally:
            for tmp in pending.values():
                tmp.unlink(missing_ok=True)
        return digests

    def _flush(self, paths: Iterable[Path]) -> None:
        """Make paths' contents durable: one syncfs of the store's file system where there is
        one (Linux), else an fsync of each."""
        if _syncfs(self.root):
            return
        for path in paths:
            fsync_dir(path)

    def _commit(self, tmp: Path, actual: str, expected: str | None) -> str:
        """Rename a fully written, fsynced temporary file into place as blob actual."""
        if expected is not None and actual != expected:
            raise ChecksumMismatchError(f"sha256 is {actual}, not the announced {expected}")
        target = self.path(actual)
        if target.is_file():
            return actual  # the same content is already stored
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp, target)
        fsync_dir(target.parent)
        return actual

    # ------------------------------------------------------------------ resumable uploads
    def _partial(self, upload_id: str) -> Path:
        if not isinstance(upload_id, str) or not _UPLOAD_ID.match(upload_id):
            raise StorageError(
                f"upload id must be 8-64 letters, digits, '-' or '_', got {upload_id!r:.80}"
            )
        return self.root / "partial" / f"{upload_id}.part"

    def upload_offset(self, upload_id: str) -> int:
        """How many bytes of an upload are stored so far (0 for a new one)."""
        path = self._partial(upload_id)
        return path.stat().st_size if path.is_file() else 0

    def append(self, upload_id: str, offset: int, data: bytes) -> int:
        """Append data to an upload at offset (which must be its current size); new size.

        A client that lost its connection asks upload_offset and resends from there; a
        chunk sent again at an old offset is refused rather than written twice.
        """
        path = self._partial(upload_id)
        current = path.stat().st_size if path.is_file() else 0
        if offset != current:
            raise StorageError(
                f"upload {upload_id} is at byte {current}, a chunk for byte {offset} does not fit"
            )
        if current + len(data) > self.max_blob_bytes:
            raise UploadTooLargeError(
                f"upload {upload_id} would exceed the {self.max_blob_bytes}-byte limit"
            )
        with path.open("ab") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        return current + len(data)

    def finish(self, upload_id: str, *, sha256: str) -> str:
        """Check a complete upload against its sha256 and store it as a blob; the digest.

        On a mismatch the partial upload is discarded (ChecksumMismatchError): the client
        must send it again from byte 0.
        """
        expected = check_digest(sha256)
        path = self._partial(upload_id)
        if not path.is_file():
            raise StorageError(f"no upload {upload_id} in progress")
        digest = hashlib.sha256()
        with path.open("rb") as handle:
            while block := handle.read(_CHUNK):
                digest.update(block)
        try:
            return self._commit(path, digest.hexdigest(), expected)
        finally:
            path.unlink(missing_ok=True)

    def sweep_partials(self, *, older_than_s: float) -> int:
        """Delete uploads untouched for older_than_s seconds; how many were removed."""
        cutoff = time.time() - older_than_s
        removed = 0
        for path in (self.root / "partial").iterdir():
            try:
                if path.stat().st_mtime < cutoff:
                    path.unlink()
                    removed += 1
            except FileNotFoundError:
                continue  # finished or swept concurrently
        return removed
