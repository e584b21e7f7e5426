"""A visual vocabulary: k-means centres of SIFT descriptors and fast word assignment.

One generic vocabulary is trained once on a seeded corpus the project renders itself
(scripts/build_vocabulary.py) and shipped in moc/assets/vocabulary; it is never retrained
when objects are added, so a detector's stored vectors stay valid as a corpus grows.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from moc.errors import AssetError, ConfigError
from moc.perception.features import SIFT_DIM

DEFAULT_VOCABULARY_PATH = (
    Path(__file__).resolve().parents[1] / "assets" / "vocabulary" / "sift_words_1000.npy"
)
# Descriptors are assigned in blocks so the (block, words) distance matrix stays small.
_BLOCK = 4096


class Vocabulary:
    """k visual words (k, 128) with nearest-centre assignment by BLAS matrix products."""

    def __init__(self, centres: NDArray[np.floating]) -> None:
        """A vocabulary from centres (k, 128); k >= 2, finite values."""
        arr = np.asarray(centres)
        if arr.ndim != 2 or arr.shape[1] != SIFT_DIM or arr.shape[0] < 2:
            raise ConfigError(f"vocabulary centres must be (k >= 2, {SIFT_DIM}), got {arr.shape}")
        c = np.ascontiguousarray(arr, dtype=np.float32)
        if not np.all(np.isfinite(c)):
            raise ConfigError("vocabulary centres contain NaN or infinite values")
        self._centres = c
        self._half_sq_norm = 0.5 * np.einsum("ij,ij->i", c, c)

    @property
    def centres(self) -> NDArray[np.float32]:
        """The word centres (k, 128) float32 (a read-only view)."""
        view = self._centres.view()
        view.flags.writeable = False
        return view

    @property
    def size(self) -> int:
        """Number of words k."""
        return int(self._centres.shape[0])

    def fingerprint(self) -> str:
        """A short sha256 of the centres, to tell whether stored BoW vectors match this vocabulary."""
        return hashlib.sha256(self._centres.tobytes()).hexdigest()[:16]

    def assign(self, descriptors: NDArray[np.floating]) -> NDArray[np.int64]:
        """Index (N,) of the nearest word of each descriptor (N, 128)."""
        d = np.asarray(descriptors, dtype=np.float32)
        if d.ndim != 2 or d.shape[1] != SIFT_DIM:
            raise ConfigError(f"descriptors must be (N, {SIFT_DIM}), got {d.shape}")
        out = np.empty(d.shape[0], dtype=np.int64)
        for start in range(0, d.shape[0], _BLOCK):
            block = d[start : start + _BLOCK]
            # argmin |d - c|^2 = argmax (d . c - |c|^2 / 2): one GEMM per block.
            score = block @ self._centres.T
            score -= self._half_sq_norm
            out[start : start + _BLOCK] = np.argmax(score, axis=1)
        return out

    def histogram(self, descriptors: NDArray[np.floating]) -> NDArray[np.float32]:
        """Word counts (k,) float32 of descriptors (N, 128)."""
        words = self.assign(descriptors)
        return np.bincount(words, minlength=self.size).astype(np.float32)

    def save(self, path: Path) -> None:
        """Write the centres as float16 .npy (k × 128 × 2 bytes)."""
        np.save(Path(path), self._centres.astype(np.float16))

    @staticmethod
    def load(path: Path) -> Vocabulary:
        """Read centres written by save (or any (k, 128) .npy)."""
        p = Path(path)
        if not p.is_file():
            raise AssetError(
                f"vocabulary file {p} is missing; rebuild it with scripts/build_vocabulary.py"
            )
        try:
            centres = np.load(p, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise AssetError(f"vocabulary file {p} is unreadable: {exc}") from exc
        return Vocabulary(centres)


_DEFAULT: Vocabulary | None = None


def load_default_vocabulary() -> Vocabulary:
    """The shipped generic 1000-word vocabulary (loaded once per process)."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = Vocabulary.load(DEFAULT_VOCABULARY_PATH)
    return _DEFAULT
