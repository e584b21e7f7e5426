"""Instance detector: dense SIFT bag of words + colour histogram + metric size, kNN over objects.

Each crop becomes one vector: the word histogram of its dense SIFT descriptors under a fixed,
generic vocabulary, its colour histogram and, when the camera's scale is known, a code of the
object mask's size in metres, each normalised, weighted and concatenated, so the dot product
of two vectors is (1 - s) · ((1 - w) · BoW cosine + w · colour cosine) + s · size kernel.
Known objects are rows of one float32 matrix; a query is one BLAS matrix-vector product and a
partial sort. Adding or removing an object only appends or deletes that object's rows:
nothing is refit.

The size term: the robot knows table_T_camera for every scan crop and detection view, so a
pixel's size on the table plane is known (table_metres_per_px) and the mask's principal
lengths in metres cost nothing. They separate objects of one colour but different size (a
white cup from a white plate, a teaspoon from a ladle). Where the scale is unknown (a photo
from an unknown distance) the size block is zero and the term is simply off: the ranking is
that of BoW + colour. (An index mixing objects with and without a scale favours, by up to
size_weight, the ones with it when a query has one.)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError
from moc.geometry import Pose
from moc.model import BoundingBox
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
from moc.perception.registration import pixel_ray_table
from moc.perception.vocabulary import Vocabulary, load_default_vocabulary
from moc.types import CameraIntrinsics

NORMS: tuple[str, ...] = ("sqrt_l2", "l2", "l1")
# Size code: Gaussian bumps over log(length / m), spaced SIZE_STEP_SIGMAS · sigma apart,
# covering principal lengths from 4 mm to 0.8 m (a fork's width to a tray).
SIZE_LOG_RANGE: tuple[float, float] = (math.log(0.004), math.log(0.8))
SIZE_STEP_SIGMAS = 1.0
# Bumped whenever what describe_parts measures as size changes (old caches re-described).
SIZE_FEATURES = "mask_axes_m_v1"


@dataclass(frozen=True, kw_only=True)
class DetectorConfig:
    """Detector settings; defaults are the ones measured best in benchmarks/detection.py."""

    # Neighbours that vote (the original system's kNN used 4). With 24 views an object at
    # N = 1000 the nearest view alone ranked best on the dev split of
    # benchmarks/detection.py (k = 4: 0.877 vs 0.880; equal at N = 100).
    k: int = 1
    # Share of the colour-histogram cosine in the BoW + colour similarity. At N = 100, 0.7
    # won the dev split (masked, rg: 0.98 vs 0.94 colour only, 0.62 BoW only); among 1000
    # objects many procedural ones share a texture style, BoW words tell them apart less
    # than colour does, and 0.9 won the mean of the N = 100 and N = 1000 dev top-1
    # (N = 1000 dev: 0.880 vs 0.850 at 0.7, both with the size term).
    colour_weight: float = 0.9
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
    # Share of the size kernel (mask principal lengths in metres) in the similarity; 0 = off.
    # Small on purpose: an object moved to a new pose may rest on another face, and
    # perspective and shadows change its outline, so size only breaks near-ties. 0.05 won
    # the dev split (N = 1000 dev top-1 0.880 vs 0.862 without; 0.878 at 0.1, 0.85 at 0.2).
    size_weight: float = 0.05
    # Width of the size kernel in log(length): 0.15 ≈ ±16 %, about the spread of one
    # object's lengths between views at 0.35-0.45 m (perspective of its top, mask dilation).
    size_sigma: float = 0.15

    def __post_init__(self) -> None:
        if self.k < 1:
            raise ConfigError(f"DetectorConfig.k must be >= 1, got {self.k}")
        if self.max_keypoints is not None and self.max_keypoints < 8:
            raise ConfigError(
                f"DetectorConfig.max_keypoints must be >= 8 or None, got {self.max_keypoints}"
            )
        if not 0.0 <= self.colour_weight <= 1.0:
            raise ConfigError(f"colour_weight must be in [0, 1], got {self.colour_weight}")
        if not 0.0 <= self.size_weight < 1.0:
            raise ConfigError(f"size_weight must be in [0, 1), got {self.size_weight}")
        if not 0.02 <= self.size_sigma <= 2.0:
            raise ConfigError(f"size_sigma must be in [0.02, 2] (log units), got {self.size_sigma}")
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


def table_metres_per_px(
    table_T_camera: Pose,
    intrinsics: CameraIntrinsics,
    box: BoundingBox,
    *,
    table_z_m: float = 0.0,
) -> float:
    """Metres per pixel on the table plane z = table_z_m at a box's centre.

    The depth (along the optical axis) of the table point seen at the box's centre over the
    focal length: the scale of the object's footprint in that crop.
    """
    u = box.x_px + (box.width_px - 1) / 2.0
    v = box.y_px + (box.height_px - 1) / 2.0
    point = pixel_ray_table(table_T_camera, intrinsics, u, v, table_z_m)
    depth_m = float((point - table_T_camera.position_m) @ table_T_camera.rotation[:, 2])
    return depth_m / math.sqrt(intrinsics.fx_px * intrinsics.fy_px)


def mask_lengths_m(mask: NDArray[np.bool_], metres_per_px: float) -> NDArray[np.float32]:
    """(major, minor) principal lengths (2,) in metres of a mask (H, W) bool.

    sqrt(12 · variance) along each principal axis: a filled l × w rectangle gives (l, w).
    """
    if not metres_per_px > 0.0 or not math.isfinite(metres_per_px):
        raise ConfigError(f"metres_per_px must be a finite number > 0, got {metres_per_px}")
    rows, cols = np.nonzero(mask)
    if len(rows) < 2:
        return np.full(2, metres_per_px, dtype=np.float32)
    points = np.stack([cols, rows]).astype(np.float64)
    variances = np.linalg.eigvalsh(np.cov(points))[::-1]  # (2,) major first
    # A pixel is a unit square (variance 1/12), so even a 1 px line has a width.
    lengths = np.sqrt(12.0 * np.maximum(variances, 0.0) + 1.0) * metres_per_px
    return np.asarray(lengths, dtype=np.float32)


def _size_centres(sigma: float) -> NDArray[np.float64]:
    """Log-length centres of the size code's bumps for kernel width sigma."""
    lo, hi = SIZE_LOG_RANGE
    step = SIZE_STEP_SIGMAS * sigma
    return np.asarray(lo + step * np.arange(math.floor((hi - lo) / step) + 1))


def size_code_dim(sigma: float) -> int:
    """Length of the size code for kernel width sigma (log units)."""
    return 2 * len(_size_centres(sigma))


def size_code(lengths_m: NDArray[np.floating], sigma: float) -> NDArray[np.float32]:
    """Unit-norm size codes (n, 2G) of principal lengths (n, 2) m; NaN rows (unknown) are zero.

    Each length's log becomes G Gaussian bumps of width sigma (unit norm), the two are
    concatenated and scaled by 1/sqrt(2), so the dot product of two codes is about the mean
    over the two lengths of exp(-(Δ log length)² / (4 sigma²)): 1 for the same size, ~0.8 at
    one sigma apart, ~0 at twice the size. (The product kernel over both lengths measured
    no better on the dev split of benchmarks/detection.py at G² instead of 2G dimensions.)
    """
    lengths = np.atleast_2d(np.asarray(lengths_m, dtype=np.float64))
    lo, hi = SIZE_LOG_RANGE
    centres = _size_centres(sigma)
    known = np.all(np.isfinite(lengths), axis=1) & np.all(lengths > 0, axis=1)
    out = np.zeros((len(lengths), 2 * len(centres)), dtype=np.float32)
    if known.any():
        logs = np.clip(np.log(lengths[known]), lo, hi)  # (m, 2)
        bumps = np.exp(-0.5 * ((logs[:, :, None] - centres[None, None, :]) / sigma) ** 2)
        bumps /= np.linalg.norm(bumps, axis=2, keepdims=True) * math.sqrt(2.0)
        out[known] = bumps.reshape(len(logs), -1)
    return out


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
        self._size_dim = size_code_dim(self.config.size_sigma)
        self.dim = self.vocabulary.size + self.config.colour_bins**2 + self._size_dim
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
        self, rgb: NDArray[np.uint8], *, metres_per_px: float | None = None
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
        """(word counts (K,), colour histogram (B*B,), mask lengths (2,) m) of an RGB crop.

        rgb is (H, W, 3) uint8; metres_per_px is the crop's scale on the table
        (table_metres_per_px), None when unknown: the lengths are then NaN.
        """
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
        lengths = np.full(2, np.nan, dtype=np.float32)
        if metres_per_px is not None:
            # The unmasked detector has no outline: the crop box stands in for it.
            outline = mask if mask is not None else np.ones(image.shape[:2], dtype=bool)
            lengths = mask_lengths_m(outline, metres_per_px)
        return self.vocabulary.histogram(descriptors), colours, lengths

    def combine(
        self,
        word_counts: NDArray[np.floating],
        colours: NDArray[np.floating],
        lengths_m: NDArray[np.floating] | None = None,
    ) -> NDArray[np.float32]:
        """Detector vectors (n, D) (or (D,)) from word counts (n, K), colours (n, B*B), lengths.

        lengths_m (n, 2) are describe_parts' mask lengths; None or NaN rows (scale unknown)
        leave the size block zero.
        """
        counts = np.asarray(word_counts, dtype=np.float32)
        hist = np.asarray(colours, dtype=np.float32)
        single = counts.ndim == 1
        counts, hist = np.atleast_2d(counts), np.atleast_2d(hist)
        if lengths_m is None:
            lengths = np.full((len(counts), 2), np.nan)
        else:
            lengths = np.atleast_2d(np.asarray(lengths_m, dtype=np.float64))
        k_words, bins2 = self.vocabulary.size, self.config.colour_bins**2
        if (
            counts.shape[1] != k_words
            or hist.shape[1] != bins2
            or lengths.shape[1] != 2
            or not len(counts) == len(hist) == len(lengths)
        ):
            raise ConfigError(
                f"combine needs word counts (n, {k_words}), colours (n, {bins2}) and lengths "
                f"(n, 2), got {counts.shape}, {hist.shape} and {lengths.shape}"
            )
        cfg = self.config
        w, ws = cfg.colour_weight, cfg.size_weight
        out = np.empty((len(counts), self.dim), dtype=np.float32)
        out[:, :k_words] = np.sqrt((1.0 - ws) * (1.0 - w)) * _normalise(counts, cfg.bow_norm)
        end = k_words + bins2
        out[:, k_words:end] = np.sqrt((1.0 - ws) * w) * _normalise(hist, cfg.colour_norm)
        out[:, end:] = np.sqrt(ws) * size_code(lengths, cfg.size_sigma)
        return out[0] if single else out

    def describe(
        self, rgb: NDArray[np.uint8], *, metres_per_px: float | None = None
    ) -> NDArray[np.float32]:
        """The detector vector (D,) float32 of an RGB crop (H, W, 3) uint8.

        Unit L2 norm when metres_per_px is given, sqrt(1 - size_weight) without it.
        """
        vector: NDArray[np.float32] = self.combine(
            *self.describe_parts(rgb, metres_per_px=metres_per_px)
        )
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

    def add_object(
        self,
        label: str,
        crops: Sequence[NDArray[np.uint8]],
        *,
        metres_per_px: Sequence[float | None] | None = None,
    ) -> None:
        """Describe crops (RGB arrays) of one object and add them under label.

        metres_per_px: each crop's scale on the table (None: unknown for all or that crop).
        """
        if len(crops) == 0:
            raise ConfigError(f"add_object({label!r}) needs at least one crop")
        scales = list(metres_per_px) if metres_per_px is not None else [None] * len(crops)
        if len(scales) != len(crops):
            raise ConfigError(
                f"add_object({label!r}): {len(crops)} crops but {len(scales)} metres_per_px"
            )
        vectors = np.stack(
            [self.describe(c, metres_per_px=m) for c, m in zip(crops, scales, strict=True)]
        )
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
        """What cached word counts, colour histograms and mask lengths (describe_parts) depend on.

        Parts cached under equal parts_params can be recombined (combine) under any
        weighting or size kernel; otherwise the crops must be described again.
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
            "size_features": SIZE_FEATURES,
        }

    def cache_params(self) -> dict[str, str | float | int]:
        """What a cached vector depends on: store with the vectors, compare before reuse."""
        cfg = self.config
        return {
            **self.parts_params(),
            "colour_weight": cfg.colour_weight,
            "bow_norm": cfg.bow_norm,
            "colour_norm": cfg.colour_norm,
            "size_weight": cfg.size_weight,
            "size_sigma": cfg.size_sigma,
        }

    # ------------------------------------------------------------------ queries
    def predict(
        self, rgb: NDArray[np.uint8], *, top: int = 5, metres_per_px: float | None = None
    ) -> list[Match]:
        """The top objects for an RGB crop, best first (see Match for the score).

        metres_per_px: the crop's scale on the table (table_metres_per_px); None leaves the
        size term out of this query.
        """
        self._require_objects()
        vector = self.describe(rgb, metres_per_px=metres_per_px)
        return self.predict_vectors(vector[None, :], top=top)[0]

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
