"""An upload's files before its commit: kept apart from the store, so refusing costs nothing.

Layout under the blob store's root:
    pending/<upload id>/<sha256>       a complete, checked file of an open upload
    partial/<upload id>-<sha256>.part  a large file arriving in chunks at stated offsets
Nothing here is a stored blob: a commit checks the upload as a model and only then moves
its files into the store (BlobStore.adopt); a refused upload's files are deleted with its
folder, and an abandoned one's by the collector once it is stale. Files that other models
already stored are never sent twice: the store says which it has (and leases them).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import re
import shutil
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO

from moc.server.blobs import (
    BlobStore,
    ChecksumMismatchError,
    StorageError,
    UploadTooLargeError,
    check_digest,
)

_UPLOAD_ID = re.compile(r"^[0-9A-Za-z_-]{8,64}$")
_CHUNK = 1 << 20


def check_upload_id(upload_id: str) -> str:
    """upload_id if it is a safe upload id (8-64 letters, digits, '-' or '_')."""
    if not isinstance(upload_id, str) or not _UPLOAD_ID.match(upload_id):
        raise StorageError(
            f"upload id must be 8-64 letters, digits, '-' or '_', got {upload_id!r:.80}"
        )
    return upload_id


class Staging:
    """Pending and partial files of uploads, beside a BlobStore (same file system)."""

    def __init__(self, store: BlobStore) -> None:
        """The staging area of store (created if missing)."""
        self.store = store
        self.pending_root = store.root / "pending"
        self.partial_root = store.root / "partial"
        self.pending_root.mkdir(parents=True, exist_ok=True)
        self.partial_root.mkdir(parents=True, exist_ok=True)

    # ------------------------------------------------------------------ where files are
    def folder(self, upload_id: str) -> Path:
        """The folder of an upload's complete files (whether or not it exists)."""
        return self.pending_root / check_upload_id(upload_id)

    def pending_path(self, upload_id: str, digest: str) -> Path:
        """Where a complete file of an upload is kept until its commit."""
        return self.folder(upload_id) / check_digest(digest)

    def _partial(self, upload_id: str, digest: str) -> Path:
        return self.partial_root / f"{check_upload_id(upload_id)}-{check_digest(digest)}.part"

    def source(self, upload_id: str | None, digest: str) -> Path | None:
        """The file holding digest for this upload: its own pending file, else the store's."""
        if upload_id is not None:
            pending = self.pending_path(upload_id, digest)
            if pending.is_file():
                return pending
        stored = self.store.path(digest)
        return stored if stored.is_file() else None

    def missing(self, upload_id: str, digests: Sequence[str]) -> list[str]:
        """Which digests neither the upload nor the store has (the store's are leased)."""
        unsent = [d for d in digests if not self.pending_path(upload_id, d).is_file()]
        have = self.store.claim(unsent)
        return [d for d in unsent if d not in have]

    # ------------------------------------------------------------------ whole files
    def put(self, upload_id: str, items: Sequence[tuple[bytes, str]]) -> list[str]:
        """Keep whole files (bytes, announced sha256) for an upload; their digests.

        Every file is checked first (digest, size limit), so a bad one keeps none of them.
        Files are not flushed to disk here: the commit flushes them once, all together.
        """
        limit = self.store.max_blob_bytes
        for data, expected in items:
            if len(data) > limit:
                raise UploadTooLargeError(f"blob exceeds the {limit}-byte limit")
            actual = hashlib.sha256(data).hexdigest()
            if actual != check_digest(expected):
                raise ChecksumMismatchError(f"sha256 is {actual}, not the announced {expected}")
        folder = self.folder(upload_id)
        folder.mkdir(exist_ok=True)
        for data, digest in items:
            # Written in place, not renamed in: a file a crash tore is found by the commit,
            # which hashes every staged file again, and is then sent again (409).
            try:
                fd = os.open(folder / digest, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                continue  # sent before (a retried request)
            with os.fdopen(fd, "wb") as handle:
                handle.write(data)
        return [digest for _, digest in items]

    def put_stream(self, upload_id: str, handle: IO[bytes], size_bytes: int) -> str:
        """Keep a file read from handle (exactly size_bytes, in chunks); its sha256.

        For archive members, which can be large: never more than a chunk in memory.
        """
        if size_bytes > self.store.max_blob_bytes:
            raise UploadTooLargeError(f"blob exceeds the {self.store.max_blob_bytes}-byte limit")
        folder = self.folder(upload_id)
        folder.mkdir(exist_ok=True)
        hasher = hashlib.sha256()
        fd, tmp = tempfile.mkstemp(prefix=".put.", suffix=".tmp", dir=self.partial_root)
        try:
            left = size_bytes
            with os.fdopen(fd, "wb") as out:
                while left > 0:
                    block = handle.read(min(_CHUNK, left))
                    if not block:
                        raise StorageError(f"file ended {left} bytes before its announced size")
                    hasher.update(block)
                    out.write(block)
                    left -= len(block)
            digest = hasher.hexdigest()
            os.replace(tmp, folder / digest)
        finally:
            Path(tmp).unlink(missing_ok=True)
        return digest

    # ------------------------------------------------------------------ chunked files
    def received(self, upload_id: str, digest: str) -> int:
        """How many bytes of a chunked file have arrived (0 when none)."""
        path = self._partial(upload_id, digest)
        return path.stat().st_size if path.is_file() else 0

    @contextlib.contextmanager
    def _locked_partial(self, upload_id: str, digest: str) -> Iterator[int]:
        """The chunked file opened for appending, locked against other writers of it."""
        path = self._partial(upload_id, digest)
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield fd
        finally:
            os.close(fd)  # closing releases the lock

    def append(self, upload_id: str, digest: str, offset: int, data: bytes) -> int:
        """Append a chunk at offset, which must be the file's current size; its new size.

        Writers of one file queue on a lock, so two chunks sent for the same offset (a
        client's retry racing its first try) cannot both land: the second is refused, and
        the client asks where the file is and goes on from there.
        """
        with self._locked_partial(upload_id, digest) as fd:
            current = os.fstat(fd).st_size
            if offset != current:
                raise StorageError(
                    f"upload {upload_id} is at byte {current} of this file, a chunk for byte "
                    f"{offset} does not fit"
                )
            if current + len(data) > self.store.max_blob_bytes:
                raise UploadTooLargeError(
                    f"upload {upload_id} would exceed the {self.store.max_blob_bytes}-byte limit"
                )
            view = memoryview(data)
            while view:
                written = os.write(fd, view)
                view = view[written:]
            os.fsync(fd)  # an acknowledged chunk survives a crash: the client will not resend it
            return current + len(data)

    def finish(self, upload_id: str, digest: str) -> str:
        """Check a complete chunked file against its sha256 and keep it as pending; the digest.

        On a mismatch the chunks are discarded (ChecksumMismatchError): the client sends the
        file again from byte 0.
        """
        expected = check_digest(digest)
        path = self._partial(upload_id, digest)
        if not path.is_file():
            raise StorageError(f"no chunked file {digest[:16]}… of upload {upload_id} in progress")
        with self._locked_partial(upload_id, digest):
            hasher = hashlib.sha256()
            with path.open("rb") as handle:
                while block := handle.read(_CHUNK):
                    hasher.update(block)
            if hasher.hexdigest() != expected:
                path.unlink(missing_ok=True)
                raise ChecksumMismatchError(
                    f"sha256 is {hasher.hexdigest()}, not the announced {expected}; the "
                    "chunks were discarded: send the file again from byte 0"
                )
            folder = self.folder(upload_id)
            folder.mkdir(exist_ok=True)
            os.replace(path, folder / expected)
        return expected

    # ------------------------------------------------------------------ after the commit
    def commit(self, upload_id: str, digests: Sequence[str]) -> None:
        """Move the upload's pending files among digests into the store (durably)."""
        files = []
        for digest in dict.fromkeys(digests):
            pending = self.pending_path(upload_id, digest)
            if pending.is_file():
                files.append((pending, digest))
        self.store.adopt(files)

    def discard(self, upload_id: str) -> int:
        """Delete everything an upload left here (pending and chunked files); bytes freed."""
        freed = sum(_remove(p) for p in self.partial_root.glob(f"{upload_id}-*.part"))
        folder = self.folder(upload_id)
        try:
            folder.rmdir()  # the usual case: a commit moved every file into the store
            return freed
        except FileNotFoundError:
            return freed
        except OSError:
            pass  # files are left: a refused or abandoned upload
        freed += sum(_remove(p) for p in folder.iterdir())
        shutil.rmtree(folder, ignore_errors=True)
        return freed

    # ------------------------------------------------------------------ for the collector
    def uploads(self) -> dict[str, float]:
        """Upload id -> when anything of it last changed, for every upload with files here."""
        seen: dict[str, float] = {}
        for entry in os.scandir(self.pending_root):
            if entry.is_dir(follow_symlinks=False) and _UPLOAD_ID.match(entry.name):
                # A commit (or discard) may remove the folder while it is read: it then has
                # nothing left to collect.
                with contextlib.suppress(FileNotFoundError):
                    newest = entry.stat(follow_symlinks=False).st_mtime
                    for inner in os.scandir(entry.path):
                        with contextlib.suppress(FileNotFoundError):
                            newest = max(newest, inner.stat(follow_symlinks=False).st_mtime)
                    seen[entry.name] = newest
        for path in self.partial_root.glob("*.part"):
            upload_id = path.name.rsplit("-", 1)[0]
            with contextlib.suppress(FileNotFoundError):
                seen[upload_id] = max(seen.get(upload_id, 0.0), path.stat().st_mtime)
        return seen

    def bytes_held(self) -> int:
        """Bytes of every pending and chunked file (what open uploads hold on disk)."""
        total = 0
        for root in (self.pending_root, self.partial_root):
            for path in root.rglob("*"):
                with contextlib.suppress(FileNotFoundError):
                    if path.is_file():
                        total += path.stat().st_size
        return total


def _remove(path: Path) -> int:
    """Delete a file; its size (0 when it was gone already)."""
    try:
        size = path.stat().st_size
        path.unlink()
    except FileNotFoundError:
        return 0
    return size


def staged_archive_id() -> str:
    """A fresh upload id for the files of one archive upload (never a catalog upload)."""
    return f"archive-{os.urandom(12).hex()}-{int(time.time())}"
