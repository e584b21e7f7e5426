"""The content-addressed blob store: atomic, verified, idempotent and resumable writes."""

from __future__ import annotations

import hashlib
import os
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from moc.server import BlobStore, ChecksumMismatchError, StorageError, UploadTooLargeError
from moc.server.staging import Staging


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def leftovers(store: BlobStore) -> list[Path]:
    """Files in the partial folder (temporary writes and uploads in progress)."""
    return sorted((store.root / "partial").iterdir())


def test_put_stores_by_sha256_once(tmp_path: Path) -> None:
    store = BlobStore(tmp_path / "blobs")
    data = np.random.default_rng(0).bytes(100_000)
    digest = store.put([data[:30_000], data[30_000:]], sha256=sha(data))
    assert digest == sha(data) and store.exists(digest)
    assert store.read(digest) == data and store.size(digest) == len(data)
    assert store.path(digest).relative_to(store.root).parts[:3] == (
        "sha256",
        digest[:2],
        digest[2:4],
    )
    assert store.put(data) == digest  # the same content again: idempotent
    assert len(list((store.root / "sha256").rglob("*"))) == 3  # ab/, ab/cd/, the blob
    assert leftovers(store) == []


def test_wrong_checksum_and_oversize_store_nothing(tmp_path: Path) -> None:
    store = BlobStore(tmp_path, max_blob_bytes=1000)
    with pytest.raises(ChecksumMismatchError, match="not the announced"):
        store.put(b"hello", sha256=sha(b"other"))
    assert not store.exists(sha(b"hello"))
    with pytest.raises(UploadTooLargeError, match="1000-byte limit"):
        store.put([b"x" * 600, b"y" * 600])
    assert leftovers(store) == []
    assert list((store.root / "sha256").iterdir()) == []


@pytest.mark.parametrize("bad", ["../../etc/passwd", "A" * 64, "abc", "0" * 63 + "/", "", "0" * 65])
def test_names_that_are_not_digests_are_refused(tmp_path: Path, bad: str) -> None:
    store = BlobStore(tmp_path)
    with pytest.raises(StorageError, match="not a sha256 digest"):
        store.path(bad)
    with pytest.raises(StorageError, match="not a sha256 digest"):
        store.put(b"data", sha256=bad)


def test_missing_blob_is_named(tmp_path: Path) -> None:
    store = BlobStore(tmp_path)
    with pytest.raises(StorageError, match=f"no blob {'0' * 64}"):
        store.read("0" * 64)


def test_an_interrupted_upload_resumes_from_its_offset(tmp_path: Path) -> None:
    data = np.random.default_rng(1).bytes(50_000)
    digest = sha(data)
    first = Staging(BlobStore(tmp_path))
    assert first.received("robot7-upload1", digest) == 0
    assert first.append("robot7-upload1", digest, 0, data[:20_000]) == 20_000
    # The connection drops; a new store (a restarted server) sees how far it got.
    again = Staging(BlobStore(tmp_path))
    offset = again.received("robot7-upload1", digest)
    assert offset == 20_000
    with pytest.raises(StorageError, match="at byte 20000 of this file, a chunk for byte 0"):
        again.append("robot7-upload1", digest, 0, data[:20_000])  # a resent old chunk
    again.append("robot7-upload1", digest, offset, data[offset:])
    assert again.finish("robot7-upload1", digest) == digest
    # Finished, it waits in the upload's staging folder: not a stored blob before the commit.
    assert not again.store.exists(digest)
    assert again.source("robot7-upload1", digest) == again.pending_path("robot7-upload1", digest)
    again.commit("robot7-upload1", [digest])
    assert again.store.read(digest) == data and leftovers(again.store) == []
    assert again.source(None, digest) == again.store.path(digest)


def test_a_corrupted_upload_is_discarded(tmp_path: Path) -> None:
    staging = Staging(BlobStore(tmp_path, max_blob_bytes=100))
    real = sha(b"the real bytes")
    staging.append("upload-abc", real, 0, b"corrupt bytes")
    with pytest.raises(ChecksumMismatchError, match="send the file again from byte 0"):
        staging.finish("upload-abc", real)
    assert leftovers(staging.store) == [] and staging.received("upload-abc", real) == 0
    with pytest.raises(UploadTooLargeError):
        staging.append("upload-big", real, 0, b"z" * 101)
    with pytest.raises(StorageError, match="of upload upload-none in progress"):
        staging.finish("upload-none", sha(b""))
    for bad in ("../x", "short", "a" * 65, "has space!"):
        with pytest.raises(StorageError, match="upload id must be"):
            staging.received(bad, real)


def test_a_refused_upload_leaves_nothing(tmp_path: Path) -> None:
    staging = Staging(BlobStore(tmp_path))
    files = [(b"one", sha(b"one")), (b"two", sha(b"two"))]
    staging.put("upload-refused", files)
    staging.append("upload-refused", sha(b"three"), 0, b"thr")
    assert staging.missing("upload-refused", [sha(b"one"), sha(b"three")]) == [sha(b"three")]
    assert staging.discard("upload-refused") == 3 + 3 + 3
    assert staging.bytes_held() == 0 and not staging.folder("upload-refused").exists()
    assert list((staging.store.root / "sha256").iterdir()) == []


def test_temporaries_of_cut_off_writes_are_swept(tmp_path: Path) -> None:
    store = BlobStore(tmp_path)
    old = store.root / "partial" / ".put.crashed.tmp"
    new = store.root / "partial" / ".put.writing.tmp"
    old.write_bytes(b"abandoned")
    new.write_bytes(b"in progress")
    os.utime(old, (time.time() - 7200, time.time() - 7200))
    assert store.sweep_temporaries(before=time.time() - 3600) == 1
    assert not old.exists() and new.exists()


def test_concurrent_writers_lose_nothing(tmp_path: Path) -> None:
    """64 writers, half of them storing the same content: every blob present and intact."""
    store = BlobStore(tmp_path)
    rng = np.random.default_rng(2)
    payloads = [rng.bytes(20_000) for _ in range(32)] + [b"shared content"] * 32
    with ThreadPoolExecutor(max_workers=16) as pool:
        digests = list(pool.map(lambda d: store.put(d, sha256=sha(d)), payloads))
    assert digests == [sha(p) for p in payloads]
    for payload in payloads:
        assert store.read(sha(payload)) == payload
    assert leftovers(store) == []
