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
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError
from moc.perception.detector import Detector
from moc.server.blobs import BlobStore, StorageError
from moc.server.catalog import Catalog
from moc.server.ingest import RequestError

_SIGNATURES = {b"\x89PNG\r\n\x1a\n": "png", b"\xff\xd8\xff": "jpeg"}
# Commits on PostgreSQL may become visible slightly out of seq order: look back this far.
_SEQ_SLACK = 512
_BATCH = 1000
# JPEG markers that start a frame and carry its size (SOF0-SOF15 but DHT, JPG and DAC).
_SOF_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
_STANDALONE = frozenset(range(0xD0, 0xDA)) | {0x01}
_REDUCED = (
    (8, cv2.IMREAD_REDUCED_COLOR_8),
    (4, cv2.IMREAD_REDUCED_COLOR_4),
    (2, cv2.IMREAD_REDUCED_COLOR_2),
)


@dataclass(frozen=True, kw_only=True)
class PhotoLimits:
    """What a photo may be: bytes, pixels (from its header), and the side it is shrunk to."""

    max_bytes: int = 20 * 1024 * 1024
    max_pixels: int = 16 * 1024 * 1024
    side_px: int = 640


def png_size(data: bytes) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR header."""
    if len(data) < 24 or data[12:16] != b"IHDR":
        raise RequestError("photo is not a valid PNG: its IHDR header is missing")
    width, height = struct.unpack(">II", data[16:24])
    return int(width), int(height)


def jpeg_size(data: bytes) -> tuple[int, int]:
    """(width, height) from a JPEG's frame header, read by walking its markers."""
    at = 2
    while at + 4 <= len(data):
        if data[at] != 0xFF:
            break
        marker = data[at + 1]
        if marker == 0xFF:  # fill byte
            at += 1
            continue
        if marker in _STANDALONE:
            at += 2
            continue
        (length,) = struct.unpack(">H", data[at + 2 : at + 4])
        if marker in _SOF_MARKERS and at + 9 <= len(data):
            height, width = struct.unpack(">HH", data[at + 5 : at + 9])
            return int(width), int(height)
        if marker == 0xDA or length < 2:  # scan data before any frame header
            break
        at += 2 + length
    raise RequestError("photo is not a valid JPEG: no frame header gives its size")


def decode_photo(data: bytes, limits: PhotoLimits | None = None) -> NDArray[np.uint8]:
    """An uploaded PNG or JPEG as RGB (H, W, 3) uint8, at most limits.side_px on a side.

    Its size is read from the header and checked before anything is decoded; a large JPEG
    is decoded at a reduced scale, and what comes out is shrunk to side_px, so a photo
    costs about what a camera frame costs to describe, whatever was sent.
    """
    lim = limits or PhotoLimits()
    if len(data) > lim.max_bytes:
        raise RequestError(f"photo is over the {lim.max_bytes}-byte limit", status=413)
    kind = next((k for sig, k in _SIGNATURES.items() if data.startswith(sig)), None)
    if kind is None:
        raise RequestError(
            "photo must be a PNG or JPEG image (its first bytes are neither)", status=415
        )
    width, height = png_size(data) if kind == "png" else jpeg_size(data)
    if min(width, height) < 16:
        raise RequestError(f"photo of {width}x{height} px is too small (16 px minimum)")
    if width * height > lim.max_pixels:
        raise RequestError(
            f"photo is {width}x{height} px ({width * height} pixels), over the "
            f"{lim.max_pixels}-pixel limit",
            status=413,
        )
    flag = cv2.IMREAD_COLOR
    if kind == "jpeg":
        flag = next((f for k, f in _REDUCED if max(width, height) // k >= lim.side_px), flag)
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), flag)
    if bgr is None or bgr.ndim != 3 or min(bgr.shape[:2]) < 1:
        raise RequestError("photo could not be decoded: the PNG or JPEG data is damaged")
    side = max(bgr.shape[:2])
    if side > lim.side_px:
        scale = lim.side_px / side
        size = (max(1, round(bgr.shape[1] * scale)), max(1, round(bgr.shape[0] * scale)))
        bgr = cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)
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
        self._lock = threading.Lock()  # the detector's rows (held for adds and searches)
        self._refresh_lock = threading.Lock()  # one catch-up with the catalog at a time
        self._seq = 0
        self._indexed: dict[str, int] = {}  # object id -> seq of the version indexed
        self._seen: set[int] = set()  # versions looked at (indexed or not describable)

    def __len__(self) -> int:
        """Objects in the index."""
        return len(self._indexed)

    def refresh(self) -> int:
        """Add versions committed since the last refresh; how many were added.

        One small query when nothing is new (seq and object id of the last few hundred
        versions); only new versions' summaries are read. New views are described outside
        the index's lock, so queries go on meanwhile.
        """
        added = 0
        with self._refresh_lock:
            while True:
                keys = self.catalog.latest_since(max(0, self._seq - _SEQ_SLACK), limit=_BATCH)
                fresh = [seq for seq, _object in keys if seq not in self._seen]
                for row in self.catalog.index_rows(fresh):
                    added += self._index_row(row)
                if keys:
                    self._seq = max(self._seq, keys[-1][0])
                if len(keys) < _BATCH or not fresh:
                    return added

    def _index_row(self, row: dict[str, Any]) -> int:
        """Index one version's views unless a newer one of its object is there; 1 if added."""
        self._seen.add(int(row["seq"]))
        object_id = row["object_id"]
        if self._indexed.get(object_id, -1) >= row["seq"]:
            return 0
        vectors = self._vectors(row)
        with self._lock:
            if object_id in self._indexed:
                self.detector.remove_object(object_id)
                del self._indexed[object_id]
            if vectors is None:
                return 0
            self.detector.add_vectors(object_id, vectors)
            self._indexed[object_id] = int(row["seq"])
        return 1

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
        if len(self._indexed) == 0:
            return []
        vector = self.detector.describe(rgb)  # the slow part, outside the lock
        with self._lock:
            if len(self._indexed) == 0:
                return []
            matches = self.detector.predict_vectors(vector[None, :], top=top)[0]
        return [
            {"object_id": m.label, "score": m.score, "similarity": m.similarity, "votes": m.votes}
            for m in matches
        ]
