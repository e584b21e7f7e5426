"""Search by photo: the moc instance detector over every object's latest model, kept in memory.

The index holds a few evenly spaced views per object (the scan's 144 crops circle the
object, so 12 keep every 30 degrees) from the model's cached detector vectors; a model
whose cache was made with other detector settings (or has none) has those crops described
again. It catches up with the catalog before each query, so a model is searchable as soon
as its upload commits.
"""

from __future__ import annotations

import io
import struct
import threading
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError
from moc.perception.detector import Detector
from moc.server.blobs import BlobStore, StorageError
from moc.server.catalog import Catalog
from moc.server.ingest import RequestError

MAX_PHOTO_BYTES = 20 * 1024 * 1024
MAX_PHOTO_SIDE_PX = 4096
_SIGNATURES = {b"\x89PNG\r\n\x1a\n": "png", b"\xff\xd8\xff": "jpeg"}
# Commits on PostgreSQL may become visible slightly out of seq order: look back this far.
_SEQ_SLACK = 512
_BATCH = 1000


def _declared_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG header; None for JPEG (sized by a reduced decode)."""
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        if len(data) < 24 or data[12:16] != b"IHDR":
            raise RequestError("photo is not a valid PNG: its IHDR header is missing")
        width, height = struct.unpack(">II", data[16:24])
        return int(width), int(height)
    return None


def decode_photo(data: bytes) -> NDArray[np.uint8]:
    """An uploaded PNG or JPEG as RGB (H, W, 3) uint8; RequestError naming what is wrong."""
    if len(data) > MAX_PHOTO_BYTES:
        raise RequestError(f"photo is over the {MAX_PHOTO_BYTES}-byte limit", status=413)
    if not any(data.startswith(sig) for sig in _SIGNATURES):
        raise RequestError(
            "photo must be a PNG or JPEG image (its first bytes are neither)", status=415
        )
    raw = np.frombuffer(data, np.uint8)
    size = _declared_size(data)
    if size is None:  # JPEG: a 1/8 decode is cheap and tells the size before the full one
        small = cv2.imdecode(raw, cv2.IMREAD_REDUCED_GRAYSCALE_8)
        if small is None:
            raise RequestError("photo could not be decoded: the JPEG data is damaged")
        size = (small.shape[1] * 8, small.shape[0] * 8)
    if max(size) > MAX_PHOTO_SIDE_PX:
        raise RequestError(
            f"photo is {size[0]}x{size[1]} px, larger than {MAX_PHOTO_SIDE_PX} px on a side",
            status=413,
        )
    bgr = cv2.imdecode(raw, cv2.IMREAD_COLOR)
    if bgr is None or bgr.ndim != 3:
        raise RequestError("photo could not be decoded: the PNG or JPEG data is damaged")
    if min(bgr.shape[:2]) < 16:
        raise RequestError(
            f"photo of {bgr.shape[1]}x{bgr.shape[0]} px is too small (16 px minimum)"
        )
    return np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))


class PhotoIndex:
    """Latest model of each object in a Detector; query with a photo of the object."""

    def __init__(
        self,
        catalog: Catalog,
        blobs: BlobStore,
        *,
        views_per_object: int = 12,
        detector: Detector | None = None,
    ) -> None:
        """An empty index over catalog's objects (filled by refresh)."""
        if views_per_object < 1:
            raise ConfigError(f"views_per_object must be >= 1, got {views_per_object}")
        self.catalog = catalog
        self.blobs = blobs
        self.views_per_object = views_per_object
        self.detector = detector or Detector()
        self._params = self.detector.cache_params()
        self._lock = threading.Lock()
        self._seq = 0
        self._indexed: dict[str, int] = {}  # object id -> seq of the version indexed
        self._seen: set[int] = set()  # versions looked at (indexed or not describable)

    def __len__(self) -> int:
        """Objects in the index."""
        return len(self._indexed)

    def refresh(self) -> int:
        """Add versions committed since the last refresh; how many were added.

        One small query when nothing is new (seq and object id of the last few hundred
        versions); only new versions' summaries are read.
        """
        added = 0
        with self._lock:
            while True:
                keys = self.catalog.latest_since(max(0, self._seq - _SEQ_SLACK), limit=_BATCH)
                fresh = [seq for seq, _object in keys if seq not in self._seen]
                for row in self.catalog.index_rows(fresh):
                    self._seen.add(int(row["seq"]))
                    object_id = row["object_id"]
                    if self._indexed.get(object_id, -1) >= row["seq"]:
                        continue
                    vectors = self._vectors(row)
                    if object_id in self._indexed:
                        self.detector.remove_object(object_id)
                        del self._indexed[object_id]
                    if vectors is not None:
                        self.detector.add_vectors(object_id, vectors)
                        self._indexed[object_id] = int(row["seq"])
                        added += 1
                if keys:
                    self._seq = max(self._seq, keys[-1][0])
                if len(keys) < _BATCH or not fresh:
                    return added

    def add_vectors(self, object_id: str, seq: int, vectors: NDArray[np.float32]) -> None:
        """Index precomputed detector vectors for an object (benchmarks fill large indexes so)."""
        with self._lock:
            if object_id in self._indexed:
                self.detector.remove_object(object_id)
            self.detector.add_vectors(object_id, vectors)
            self._indexed[object_id] = seq
            self._seen.add(seq)
            self._seq = max(self._seq, seq)

    def _vectors(self, row: dict[str, Any]) -> NDArray[np.float32] | None:
        """Up to views_per_object detector vectors of one version (None: nothing to describe)."""
        summary = row["summary"] or {}
        cached = summary.get("detector")
        try:
            if cached and cached.get("params") == self._params:
                entry = self.catalog.file_of(row["model_id"], cached["vectors"])
                array = np.load(io.BytesIO(self.blobs.read(entry["sha256"])), allow_pickle=False)
                if array.ndim == 2 and array.shape[1] == self.detector.dim and len(array):
                    spread: NDArray[np.float32] = array[self._picks(len(array))].astype(np.float32)
                    return spread
            version = self.catalog.get_version(row["model_id"])
            crops = [
                f
                for f in version["files"]
                if f["path"].startswith("crops/") and f["path"].endswith(".png")
            ]
            described = []
            for entry in (crops[i] for i in self._picks(len(crops))):
                bgr = cv2.imdecode(
                    np.frombuffer(self.blobs.read(entry["sha256"]), np.uint8), cv2.IMREAD_COLOR
                )
                if bgr is not None:
                    rgb = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), dtype=np.uint8)
                    described.append(self.detector.describe(rgb))
            return np.stack(described) if described else None
        except (RequestError, StorageError, ConfigError, ValueError, OSError):
            return None  # a model without usable views is not photo-searchable

    def _picks(self, count: int) -> NDArray[np.int64]:
        """Indices of up to views_per_object evenly spaced items of count (all when fewer)."""
        if count <= self.views_per_object:
            return np.arange(count)
        return np.linspace(0, count, self.views_per_object, endpoint=False).astype(np.int64)

    def query(self, rgb: NDArray[np.uint8], *, top: int = 10) -> list[dict[str, Any]]:
        """Objects ranked for a photo: [{object_id, score, similarity}] best first."""
        self.refresh()
        with self._lock:
            if len(self._indexed) == 0:
                return []
            matches = self.detector.predict(rgb, top=top)
        return [
            {"object_id": m.label, "score": m.score, "similarity": m.similarity, "votes": m.votes}
            for m in matches
        ]
