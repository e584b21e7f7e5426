"""Instance detector: dense SIFT bag of words + colour histogram, kNN over known objects.

Each crop becomes one vector: the word histogram of its dense SIFT descriptors under a fixed,
generic vocabulary and its colour histogram, each normalised, weighted and concatenated, so
the dot product of two vectors is (1 - w) · BoW cosine + w · colour cosine. Known objects are
rows of one float32 matrix; a query is one BLAS matrix-vector product and a partial sort.
Adding or removing an object only appends or deletes that object's rows: nothing is refit.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError
from moc.perception.features import (
    COLOUR_BINS,
    COLOUR_SPACES,
    SIFT_BLUR_SIGMA_PX,
    SIFT_KEYPOINT_SIZE_PX,
    SIFT_STRIDE_PX,
    check_rgb,
    colour_histogram,
    dense_sift,
    object_mask,
)
from moc.perception.vocabulary import Vocabulary, load_default_vocabulary

NORMS: tuple[str, ...] = ("sqrt_l2", "l2", "l1")


@dataclass(frozen=True, kw_only=True)
class DetectorConfig:
    """Detector settings; defaults are the ones measured best in benchmarks/detection.py."""

    k: int = 4  # neighbours that vote (the original system's kNN; 1-8 within 1% on dev)
    # Share of the colour-histogram cosine in the similarity; 0.7 won the dev split of
    # benchmarks/detection.py at N = 100 (masked, rg: dev top-1 0.98, vs 0.94 colour only
    # and 0.62 BoW only).
    colour_weight: float = 0.7
    bow_norm: str = "sqrt_l2"  # of the word counts: sqrt_l2 (Hellinger), l2 or l1
    colour_norm: str = "sqrt_l2"
    colour_bins: int = COLOUR_BINS
    # rg chromaticity (brightness-invariant) or the original's Cr × Cb; see features.py.
    colour_space: str = "rg"
    sift_size_px: float = SIFT_KEYPOINT_SIZE_PX
    sift_stride_px: int = SIFT_STRIDE_PX
    sift_blur_sigma_px: float = SIFT_BLUR_SIGMA_PX
    # Count only the object's descriptors and pixels (moc.perception.features.object_mask),
    # not the table around it.
    mask_background: bool = True
    # Large crops are described on a wider grid with at most this many keypoints (None: no
    # cap): dense SIFT costs ~40 µs a keypoint, and a bowl's 200 px crop has 1444 at 5 px.
    max_keypoints: int | None = 600

    def __post_init__(self) -> None:
        if self.k < 1:
            raise ConfigError(f"DetectorConfig.k must be >= 1, got {self.k}")
        if self.max_keypoints is not None and self.max_keypoints < 8:
            raise ConfigError(
                f"DetectorConfig.max_keypoints must be >= 8 or None, got {self.max_keypoints}"
            )
        if not 0.0 <= self.colour_weight <= 1.0:
            raise ConfigError(f"colour_weight must be in [0, 1], got {self.colour_weight}")
        if self.colour_space not in COLOUR_SPACES:
            raise ConfigError(
                f"DetectorConfig.colour_space must be one of {', '.join(COLOUR_SPACES)}, "
                f"got {self.colour_space!r}"
            )
        for name in ("bow_norm", "colour_norm"):
            if getattr(self, name) not in NORMS:
                raise ConfigError(
                    f"DetectorConfig.{name} must be one of {', '.join(NORMS)}, "
                    f"got {getattr(self, name)!r}"
                )


@dataclass(frozen=True, kw_only=True)
class Match:
    """One candidate object: score = similarity-weighted share of the k votes, in [0, 1]."""

    label: str
    score: float
    votes: int  # how many of the k nearest crops belong to this object
    similarity: float  # cosine similarity of this object's nearest crop, in [0, 1]


def _normalise(rows: NDArray[np.float32], how: str) -> NDArray[np.float32]:
    """Normalise each row (n, d) of non-negative counts; all-zero rows stay zero."""
    x = np.asarray(rows, dtype=np.float32)
    if how == "sqrt_l2":
        total = x.sum(axis=1, keepdims=True)
        # sqrt of an L1-normalised histogram has unit L2 norm (Hellinger kernel).
        return np.asarray(np.sqrt(x / np.maximum(total, 1e-12)), dtype=np.float32)
    if how == "l1":
        total = x.sum(axis=1, keepdims=True)
        x = x / np.maximum(total, 1e-12)
    norm = np.linalg.norm(x, axis=1, keepdims=True)
    return np.asarray(x / np.maximum(norm, 1e-12), dtype=np.float32)


class Detector:
    """kNN instance detector over labelled crop vectors; incremental add and remove."""

    def __init__(
        self, vocabulary: Vocabulary | None = None, *, config: DetectorConfig | None = None
    ) -> None:
        """A detector with no objects; vocabulary defaults to the shipped generic one."""
        self.vocabulary = vocabulary if vocabulary is not None else load_default_vocabulary()
        self.config = config or DetectorConfig()
        self.dim = self.vocabulary.size + self.config.colour_bins**2
        self._rows = np.zeros((0, self.dim), dtype=np.float32)  # capacity grows by doubling
        self._row_label = np.zeros(0, dtype=np.int32)
        self._n = 0
        self._names: list[str] = []  # label id -> name ("" once removed)
        self._ids: dict[str, int] = {}

    # ------------------------------------------------------------------ description
    @property
    def labels(self) -> list[str]:
        """Known object labels, in the order they were added."""
        return list(self._ids)

    def __len__(self) -> int:
        """Number of stored crop vectors."""
        return self._n

    def describe_parts(
        self, rgb: NDArray[np.uint8]
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """(word counts (K,), colour histogram (B*B,)) of an RGB crop (H, W, 3) uint8."""
        image = check_rgb(rgb, "crop")
        cfg = self.config
        mask = object_mask(image) if cfg.mask_background else None
        descriptors = dense_sift(
            image,
            size_px=cfg.sift_size_px,
            stride_px=cfg.sift_stride_px,
            blur_sigma_px=cfg.sift_blur_sigma_px,
            mask=mask,
            max_keypoints=cfg.max_keypoints,
        )
        if len(descriptors) == 0:
            raise ConfigError(
                f"crop of {image.shape[1]}x{image.shape[0]} px is too small for a "
                f"{cfg.sift_size_px:g} px SIFT patch"
            )
        colours = colour_histogram(image, bins=cfg.colour_bins, mask=mask, space=cfg.colour_space)
        return self.vocabulary.histogram(descriptors), colours

    def combine(
        self, word_counts: NDArray[np.floating], colours: NDArray[np.floating]
    ) -> NDArray[np.float32]:
        """Detector vectors (n, D) (or (D,)) from word counts (n, K) and colour histograms (n, B*B)."""
        counts = np.asarray(word_counts, dtype=np.float32)
        hist = np.asarray(colours, dtype=np.float32)
        single = counts.ndim == 1
        counts, hist = np.atleast_2d(counts), np.atleast_2d(hist)
        k_words, bins2 = self.vocabulary.size, self.config.colour_bins**2
        if counts.shape[1] != k_words or hist.shape[1] != bins2 or len(counts) != len(hist):
            raise ConfigError(
                f"combine needs word counts (n, {k_words}) and colours (n, {bins2}), got "
                f"{counts.shape} and {hist.shape}"
            )
        w = self.config.colour_weight
        out = np.empty((len(counts), self.dim), dtype=np.float32)
        out[:, :k_words] = np.sqrt(1.0 - w) * _normalise(counts, self.config.bow_norm)
        out[:, k_words:] = np.sqrt(w) * _normalise(hist, self.config.colour_norm)
        return out[0] if single else out

    def describe(self, rgb: NDArray[np.uint8]) -> NDArray[np.float32]:
        """The detector vector (D,) float32 of an RGB crop (H, W, 3) uint8 (unit L2 norm)."""
        counts, hist = self.describe_parts(rgb)
        vector: NDArray[np.float32] = self.combine(counts, hist)
        return vector

    # ------------------------------------------------------------------ the index
    def fit(self, crops_by_object: Mapping[str, Sequence[NDArray[np.uint8]]]) -> None:
        """Forget every object, then add each label's crops."""
        if not crops_by_object:
            raise ConfigError("fit needs at least one object: a mapping label -> crops")
        self.clear()
        for label, crops in crops_by_object.items():
            self.add_object(label, crops)

    def clear(self) -> None:
        """Remove every object."""
        self._rows = np.zeros((0, self.dim), dtype=np.float32)
        self._row_label = np.zeros(0, dtype=np.int32)
        self._n = 0
        self._names, self._ids = [], {}

    def add_object(self, label: str, crops: Sequence[NDArray[np.uint8]]) -> None:
        """Describe crops (RGB arrays) of one object and add them under label."""
        if len(crops) == 0:
            raise ConfigError(f"add_object({label!r}) needs at least one crop")
        vectors = np.stack([self.describe(c) for c in crops])
        self.add_vectors(label, vectors)

    def add_vectors(self, label: str, vectors: NDArray[np.floating]) -> None:
        """Add precomputed detector vectors (n, D) under label (appended if label is known)."""
        if not isinstance(label, str) or not label:
            raise ConfigError(f"label must be a non-empty string, got {label!r}")
        v = np.atleast_2d(np.asarray(vectors, dtype=np.float32))
        if v.ndim != 2 or v.shape[1] != self.dim or len(v) == 0:
            raise ConfigError(f"vectors for {label!r} must be (n >= 1, {self.dim}), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ConfigError(f"vectors for {label!r} contain NaN or infinite values")
        if label not in self._ids:
            self._ids[label] = len(self._names)
            self._names.append(label)
        need = self._n + len(v)
        if need > len(self._rows):
            capacity = max(need, 2 * len(self._rows), 256)
            rows = np.zeros((capacity, self.dim), dtype=np.float32)
            rows[: self._n] = self._rows[: self._n]
            row_label = np.zeros(capacity, dtype=np.int32)
            row_label[: self._n] = self._row_label[: self._n]
            self._rows, self._row_label = rows, row_label
        self._rows[self._n : need] = v
        self._row_label[self._n : need] = self._ids[label]
        self._n = need

    def _label_id(self, label: str) -> int:
        if label not in self._ids:
            known = ", ".join(self._ids) if len(self._ids) <= 20 else f"{len(self._ids)} labels"
            raise ConfigError(f"unknown object label {label!r}; known: {known or '(none)'}")
        return self._ids[label]

    def remove_object(self, label: str) -> None:
        """Delete every vector of label; other objects' rows are untouched (only compacted)."""
        ident = self._label_id(label)
        keep = self._row_label[: self._n] != ident
        n = int(keep.sum())
        self._rows[:n] = self._rows[: self._n][keep]
        self._row_label[:n] = self._row_label[: self._n][keep]
        self._n = n
        del self._ids[label]
        self._names[ident] = ""

    def vectors(self, label: str) -> NDArray[np.float32]:
        """A copy of the stored vectors (n, D) of label, e.g. to cache in an object model."""
        ident = self._label_id(label)
        rows: NDArray[np.float32] = self._rows[: self._n][self._row_label[: self._n] == ident]
        return rows.copy()

    def parts_params(self) -> dict[str, str | float | int]:
        """What cached word counts and colour histograms (describe_parts) depend on.

        Parts cached under equal parts_params can be recombined (combine) under any
        weighting; otherwise the crops must be described again.
        """
        cfg = self.config
        return {
            "vocabulary": self.vocabulary.fingerprint(),
            "words": self.vocabulary.size,
            "colour_bins": cfg.colour_bins,
            "colour_space": cfg.colour_space,
            "sift_size_px": cfg.sift_size_px,
            "sift_stride_px": cfg.sift_stride_px,
            "sift_blur_sigma_px": cfg.sift_blur_sigma_px,
            "mask_background": int(cfg.mask_background),
            "max_keypoints": 0 if cfg.max_keypoints is None else cfg.max_keypoints,
        }

    def cache_params(self) -> dict[str, str | float | int]:
        """What a cached vector depends on: store with the vectors, compare before reuse."""
        cfg = self.config
        return {
            **self.parts_params(),
            "colour_weight": cfg.colour_weight,
            "bow_norm": cfg.bow_norm,
            "colour_norm": cfg.colour_norm,
        }

    # ------------------------------------------------------------------ queries
    def predict(self, rgb: NDArray[np.uint8], *, top: int = 5) -> list[Match]:
        """The top objects for an RGB crop, best first (see Match for the score)."""
        self._require_objects()
        return self.predict_vectors(self.describe(rgb)[None, :], top=top)[0]

    def predict_vectors(self, vectors: NDArray[np.floating], *, top: int = 5) -> list[list[Match]]:
        """Predictions for query vectors (q, D), one list of Match per query."""
        self._require_objects()
        if top < 1:
            raise ConfigError(f"top must be >= 1, got {top}")
        q = np.atleast_2d(np.asarray(vectors, dtype=np.float32))
        if q.shape[1] != self.dim:
            raise ConfigError(f"query vectors must be (q, {self.dim}), got {q.shape}")
        rows, row_label = self._rows[: self._n], self._row_label[: self._n]
        k = min(self.config.k, self._n)
        # A pool of candidates larger than k, so up to `top` objects can be ranked.
        pool = min(self._n, max(k, 32 * top))
        sims = rows @ q.T if len(q) > 1 else (rows @ q[0])[:, None]  # (n, q)
        results: list[list[Match]] = []
        for j in range(len(q)):
            s = sims[:, j]
            cand = np.argpartition(-s, pool - 1)[:pool] if pool < self._n else np.arange(self._n)
            cand = cand[np.argsort(-s[cand], kind="stable")]
            results.append(self._matches(s[cand], row_label[cand], k, top))
        return results

    def _matches(
        self, sims: NDArray[np.float32], ids: NDArray[np.int32], k: int, top: int
    ) -> list[Match]:
        """Matches from candidates sorted by decreasing similarity."""
        weights = np.maximum(sims[:k].astype(np.float64), 1e-9)
        total = float(weights.sum())
        share: dict[int, float] = {}
        votes: dict[int, int] = {}
        for ident, wgt in zip(ids[:k].tolist(), weights.tolist(), strict=True):
            share[ident] = share.get(ident, 0.0) + wgt / total
            votes[ident] = votes.get(ident, 0) + 1
        best: dict[int, float] = {}
        for ident, sim in zip(ids.tolist(), sims.tolist(), strict=True):
            best.setdefault(ident, sim)
        order = sorted(best, key=lambda i: (-share.get(i, 0.0), -best[i]))
        return [
            Match(
                label=self._names[i],
                score=float(min(1.0, share.get(i, 0.0))),
                votes=votes.get(i, 0),
                similarity=float(np.clip(best[i], 0.0, 1.0)),
            )
            for i in order[:top]
        ]

    def _require_objects(self) -> None:
        if self._n == 0:
            raise ConfigError("the detector knows no objects yet: call fit or add_object first")
