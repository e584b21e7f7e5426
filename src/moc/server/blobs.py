"""Content-addressed blob storage: files named by their sha256, written atomically.

Layout under the root folder:
    sha256/ab/cd/<64 hex>   a stored blob (immutable; the name is its content's sha256)
    partial/                temporary files being written (and uploads' chunked files)
    pending/<upload id>/    complete files of open uploads (moc.server.staging)
    gc.lock                 held shared by code that relies on a blob staying, exclusively
                            by the garbage collector while it deletes
A blob becomes visible only by a rename after its bytes are on disk and their digest
checked, so a crash leaves at most a temporary file, never a wrong or half-written blob.
The same content stored twice is one file, which makes uploads idempotent.

Blobs are collected when nothing references them (moc.server.gc). A blob's modification
time is its lease: whoever relies on a stored blob without a database row naming it yet
(an upload told "the server has this file already", a commit about to record it) touches
it under the shared lock, and the collector deletes only blobs untouched for its grace
period, re-checking that under the exclusive lock just before each delete.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import hashlib
import os
import re
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import BinaryIO

from moc.errors import MocError
from moc.fileio import fsync_dir

_DIGEST = re.compile(r"^[0-9a-f]{64}$")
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
        self._lock_path = self.root / "gc.lock"
        self._lock_path.touch(exist_ok=True)
        self._folders: set[Path] = set()  # fan-out folders known to exist (at most 65,792)

    # ------------------------------------------------------------------ the collector's lock
    @contextlib.contextmanager
    def lease_lock(self, *, exclusive: bool = False) -> Iterator[None]:
        """Hold the store's lock: shared to rely on blobs staying, exclusive to delete them.

        An flock on a file of the store, so it holds between threads (each call opens the
        file anew) and between server processes alike.
        """
        with self._lock_path.open("rb") as handle:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
            try:
                yield
            finally:
                fcntl.flock(handle.fileno(), fcntl.LOCK_UN)

    def claim(self, digests: Iterable[str]) -> set[str]:
        """The digests that are stored, each touched so the collector keeps it (its lease)."""
        found: set[str] = set()
        with self.lease_lock():
            for digest in digests:
                path = self.path(digest)
                try:
                    os.utime(path)
                except FileNotFoundError:
                    continue
                found.add(digest)
        return found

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
            already = self.claim(set(digests))
            for (data, _expected), digest in zip(items, digests, strict=True):
                if digest in pending or digest in already:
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
        if self.claim([actual]):
            return actual  # the same content is already stored (and now freshly leased)
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp, target)
        fsync_dir(target.parent)
        return actual

    def adopt(self, files: Sequence[tuple[Path, str]]) -> None:
        """Move verified files (path, its sha256) into the store, durably; each is consumed.

        The files' bytes reach the disk before any name in the store points at them, and the
        names before this returns: two flushes for the lot. Content already stored is
        leased again instead, and the duplicate file removed.
        """
        if not files:
            return
        self._flush(path for path, _ in files)
        folders: set[Path] = set()
        with self.lease_lock():
            for source, digest in files:
                target = self.path(digest)
                try:
                    os.utime(target)
                    source.unlink(missing_ok=True)
                    continue
                except FileNotFoundError:
                    pass
                for folder in (target.parent.parent, target.parent):
                    if folder not in self._folders and not folder.is_dir():
                        folder.mkdir(exist_ok=True)
                        folders.add(folder.parent)
                    self._folders.add(folder)  # folders are never removed
                try:
                    os.replace(source, target)
                except FileNotFoundError:
                    if not target.is_file():  # a concurrent commit moved it in: fine if there
                        raise StorageError(
                            f"file for blob {digest} vanished before commit"
                        ) from None
                folders.add(target.parent)
        self._flush(folders)

    # ------------------------------------------------------------------ collecting
    def stored(self) -> Iterator[tuple[str, float, int]]:
        """Every stored blob as (digest, modification time, size in bytes), in no order."""
        for first in sorted(os.scandir(self.root / "sha256"), key=lambda e: e.name):
            if not first.is_dir(follow_symlinks=False):
                continue
            for second in os.scandir(first.path):
                if not second.is_dir(follow_symlinks=False):
                    continue
                for entry in os.scandir(second.path):
                    if _DIGEST.match(entry.name) and entry.is_file(follow_symlinks=False):
                        try:
                            info = entry.stat(follow_symlinks=False)
                        except FileNotFoundError:
                            continue
                        yield entry.name, info.st_mtime, info.st_size

    def delete_unleased(self, digests: Iterable[str], *, leased_after: float) -> tuple[int, int]:
        """Delete these blobs unless touched at or after leased_after; (count, bytes) deleted.

        Under the exclusive lock, so no one can lease a blob between its check and its delete.
        The caller has made sure nothing references them.
        """
        count = size = 0
        with self.lease_lock(exclusive=True):
            for digest in digests:
                path = self.path(digest)
                try:
                    info = path.stat()
                    if info.st_mtime >= leased_after:
                        continue
                    path.unlink()
                except FileNotFoundError:
                    continue
                count += 1
                size += info.st_size
        return count, size

    def sweep_temporaries(self, *, before: float) -> int:
        """Delete temporary files (of writes cut off by a crash) untouched since before; how many."""
        cutoff = before
        removed = 0
        for path in (self.root / "partial").glob(".put.*.tmp"):
            try:
                if path.stat().st_mtime < cutoff:
                    path.unlink()
                    removed += 1
            except FileNotFoundError:
                continue
        return removed
