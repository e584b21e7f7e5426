"""Features for instance detection: dense SIFT, colour and chroma histograms, outline shape.

Parameters follow the original system (REFERENCE.md "Detection"): SIFT descriptors on a dense
grid, keypoint size 10 px, stride 5 px, over a grey image blurred with σ = 1 px; a 16×16
colour histogram. The original's histogram is over the chroma channels (Cr, Cb)
(colour_space="crcb"); the default here is over rg chromaticity, r = R / (R + G + B) and
g = G / (R + G + B) ("rg"), which does not move when the light gets brighter or dimmer:
Cr and Cb are offsets that scale with brightness, so a view under a 0.6x-1.4x light lands in
other bins (benchmarks/detection.py dev split: colour-only top-1 0.82 -> 0.94 at N = 100).

Both can be restricted to an object mask (`object_mask`): a proposal box around a thin or
round object is mostly table, and the table's words and its grey centre bins are common to
every object, so counting them only dilutes the similarity between two views of one object.

The mask's outline gives two turn-invariant shape descriptors (`width_profile` along the
major axis, `radial_histogram` of distances from the centroid in metres), and a CIELAB chroma
histogram separates the near-grey colours that chromaticity lumps together: among 1000
objects many are plain white ceramic or brushed metal.
"""

from __future__ import annotations

import threading

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError
from moc.perception.proposals import DEFAULT_REFERENCE_LEVEL, ProposalConfig, cell_energy

SIFT_KEYPOINT_SIZE_PX = 10.0
SIFT_STRIDE_PX = 5
SIFT_BLUR_SIGMA_PX = 1.0
SIFT_DIM = 128
# Descriptors are sampled from the half-resolution octave of SIFT's pyramid (octave 1, first
# layer): the descriptor window in image pixels is the same as at full resolution, a 10 px
# keypoint is where SIFT's own detector would put it (octave 1), and it is 3.5x faster here.
_SIFT_OCTAVE = 1
COLOUR_BINS = 16  # per chroma axis: the histogram has COLOUR_BINS**2 cells (the original's)
# CIELAB chroma histogram: CHROMA_BINS cells over 0..CHROMA_MAX (OpenCV's 8-bit a, b units).
CHROMA_BINS = 16
CHROMA_MAX = 80.0
# Outline descriptors: slices of the width profile, distance bins of the radial histogram.
PROFILE_BINS = 16
RADIAL_BINS = 24
RADIAL_MAX_M = 0.16
COLOUR_SPACES: tuple[str, ...] = ("rg", "crcb")
# rg chromaticity bins span [0, RG_RANGE) per axis; larger r or g (saturated red or green)
# falls in the last bin. Grey sits at (1/3, 1/3).
RG_RANGE = 0.75
# A mask smaller than this share of the crop is not trusted: the whole crop is used instead.
MIN_MASK_FRACTION = 0.05
# Fewer masked keypoints than this and the mask is ignored (the crop's every keypoint counts).
MIN_MASK_KEYPOINTS = 8

_SIFT = threading.local()  # per-thread extractors (see _sift)


def check_rgb(rgb: object, what: str = "image") -> NDArray[np.uint8]:
    """rgb as a contiguous (H, W, 3) uint8 array; ConfigError naming what is wrong otherwise."""
    if not isinstance(rgb, np.ndarray):
        raise ConfigError(f"{what} must be an RGB numpy array (H, W, 3) uint8, got {type(rgb)}")
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ConfigError(f"{what} must have shape (H, W, 3), got {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise ConfigError(f"{what} must be uint8 (0..255), got dtype {rgb.dtype}")
    if rgb.shape[0] < 1 or rgb.shape[1] < 1:
        raise ConfigError(f"{what} is empty: shape {rgb.shape}")
    return np.ascontiguousarray(rgb)


def _sift() -> cv2.SIFT:
    # One per thread: a server describes photos in several threads at once, and OpenCV
    # does not promise that one extractor may compute in two threads together.
    sift: cv2.SIFT | None = getattr(_SIFT, "extractor", None)
    if sift is None:
        sift = cv2.SIFT_create()  # type: ignore[attr-defined]  # missing from the stubs
        _SIFT.extractor = sift
    return sift


def _grid(height_px: int, width_px: int, size_px: float, stride_px: float) -> NDArray[np.float64]:
    """Centres (N, 2) as (x, y) px of a grid whose size_px patches lie inside the image."""
    half = size_px / 2.0
    xs = np.arange(half, width_px - half + 1e-6, stride_px)
    ys = np.arange(half, height_px - half + 1e-6, stride_px)
    gx, gy = np.meshgrid(xs, ys)  # row-major: y outer, x inner
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def _keypoints(centres: NDArray[np.float64], size_px: float) -> list[cv2.KeyPoint]:
    # Angle 0: descriptors are not rotated to a dominant gradient; scans see every yaw, so
    # rotation is learned from the views instead of normalised away (as in the original).
    octave = _SIFT_OCTAVE & 255  # OpenCV packs octave | layer << 8 | ...; layer 0
    return [cv2.KeyPoint(float(x), float(y), size_px, 0.0, 0.0, octave) for x, y in centres]


def dense_keypoints(
    height_px: int,
    width_px: int,
    *,
    size_px: float = SIFT_KEYPOINT_SIZE_PX,
    stride_px: float = SIFT_STRIDE_PX,
) -> list[cv2.KeyPoint]:
    """Upright keypoints on a regular grid whose patches lie inside a (height, width) image."""
    return _keypoints(_grid(height_px, width_px, size_px, stride_px), size_px)


def _in_mask(centres: NDArray[np.float64], mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Which grid centres (N, 2) (x, y) fall on a True pixel of mask (H, W)."""
    cols = np.clip(centres[:, 0].astype(np.int64), 0, mask.shape[1] - 1)
    rows = np.clip(centres[:, 1].astype(np.int64), 0, mask.shape[0] - 1)
    return np.asarray(mask[rows, cols], dtype=bool)


def masked_centres(
    height_px: int,
    width_px: int,
    *,
    size_px: float = SIFT_KEYPOINT_SIZE_PX,
    stride_px: float = SIFT_STRIDE_PX,
    mask: NDArray[np.bool_] | None = None,
    max_keypoints: int | None = None,
) -> NDArray[np.float64]:
    """The dense grid's centres (N, 2) (x, y) px that dense_sift describes.

    mask (H, W) keeps the centres on the object (all of them if fewer than
    MIN_MASK_KEYPOINTS remain); max_keypoints widens the stride of a large crop until at
    most that many remain, so describing it costs no more than a mid-sized one.
    """
    if mask is not None and mask.shape != (height_px, width_px):
        raise ConfigError(f"mask must be ({height_px}, {width_px}), got {mask.shape}")
    if max_keypoints is not None and max_keypoints < MIN_MASK_KEYPOINTS:
        raise ConfigError(f"max_keypoints must be >= {MIN_MASK_KEYPOINTS}, got {max_keypoints}")

    def select(stride: float) -> NDArray[np.float64]:
        centres = _grid(height_px, width_px, size_px, stride)
        if mask is None:
            return centres
        inside = centres[_in_mask(centres, mask)]
        return inside if len(inside) >= MIN_MASK_KEYPOINTS else centres

    centres = select(float(stride_px))
    if max_keypoints is not None and len(centres) > max_keypoints:
        # Keypoints scale as 1 / stride²: one step to about the cap, then nudge until under.
        stride = float(stride_px) * float(np.sqrt(len(centres) / max_keypoints))
        centres = select(stride)
        while len(centres) > max_keypoints:
            stride *= 1.05
            centres = select(stride)
    return centres


def dense_sift(
    rgb: NDArray[np.uint8],
    *,
    size_px: float = SIFT_KEYPOINT_SIZE_PX,
    stride_px: int = SIFT_STRIDE_PX,
    blur_sigma_px: float = SIFT_BLUR_SIGMA_PX,
    mask: NDArray[np.bool_] | None = None,
    max_keypoints: int | None = None,
) -> NDArray[np.float32]:
    """SIFT descriptors (N, 128) float32 on a dense grid; N = 0 for images smaller than a patch.

    mask and max_keypoints select the grid points as masked_centres describes.
    """
    image = check_rgb(rgb)
    if size_px <= 0 or stride_px < 1:
        raise ConfigError(f"size_px must be > 0 and stride_px >= 1, got {size_px}, {stride_px}")
    centres = masked_centres(
        image.shape[0],
        image.shape[1],
        size_px=size_px,
        stride_px=stride_px,
        mask=mask,
        max_keypoints=max_keypoints,
    )
    keypoints = _keypoints(centres, size_px)
    if not keypoints:
        return np.zeros((0, SIFT_DIM), dtype=np.float32)
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    if blur_sigma_px > 0:
        grey = cv2.GaussianBlur(grey, (0, 0), blur_sigma_px)
    _, descriptors = _sift().compute(grey, keypoints)
    if descriptors is None:
        return np.zeros((0, SIFT_DIM), dtype=np.float32)
    return np.ascontiguousarray(descriptors, dtype=np.float32)


def colour_histogram(
    rgb: NDArray[np.uint8],
    *,
    bins: int = COLOUR_BINS,
    mask: NDArray[np.bool_] | None = None,
    space: str = "rg",
    soft: bool = False,
) -> NDArray[np.float32]:
    """Normalised (sum 1) colour histogram (bins*bins,) float32 of the mask's pixels.

    space "rg": r × g chromaticity, r major; "crcb": Cr × Cb, Cr major (the original's).
    mask (H, W) bool selects the pixels (None or an all-False mask: every pixel).
    soft: each pixel is shared bilinearly between the four cells around its colour, so a
    colour near a cell edge does not jump cells when the light or the view shifts it.
    """
    image = check_rgb(rgb)
    if not 1 <= bins <= 256:
        raise ConfigError(f"bins must be in [1, 256], got {bins}")
    if space not in COLOUR_SPACES:
        raise ConfigError(
            f"unknown colour space {space!r}; valid choices: {', '.join(COLOUR_SPACES)}"
        )
    pixels = _masked_pixels(image, mask)
    if space == "rg":
        # +1 per channel keeps black pixels defined (they land on grey, like the table's
        # shadows) instead of dividing by zero.
        values = pixels.astype(np.float32) + 1.0
        total = values.sum(axis=1)
        scale = bins / RG_RANGE
        x, y = values[:, 0] / total * scale, values[:, 1] / total * scale  # (N,) in cells
    else:
        ycrcb = cv2.cvtColor(pixels[None, :, :], cv2.COLOR_RGB2YCrCb)[0].astype(np.float32)
        x, y = ycrcb[:, 1] * (bins / 256.0), ycrcb[:, 2] * (bins / 256.0)
    if soft:
        counts = _bilinear_counts(x - 0.5, y - 0.5, bins)
    else:
        xi = np.minimum(x.astype(np.int64), bins - 1)
        yi = np.minimum(y.astype(np.int64), bins - 1)
        counts = np.bincount(xi * bins + yi, minlength=bins * bins).astype(np.float64)
    return np.asarray(counts / counts.sum(), dtype=np.float32)


def _masked_pixels(image: NDArray[np.uint8], mask: NDArray[np.bool_] | None) -> NDArray[np.uint8]:
    """The mask's pixels (N, 3) of image (H, W, 3); every pixel for None or an empty mask."""
    if mask is not None and mask.shape != image.shape[:2]:
        raise ConfigError(f"mask must be {image.shape[:2]}, got {mask.shape}")
    return image[mask] if mask is not None and mask.any() else image.reshape(-1, 3)


def _bilinear_counts(
    x: NDArray[np.floating], y: NDArray[np.floating], bins: int
) -> NDArray[np.float64]:
    """2-D histogram (bins*bins,) of points (x, y) in cell units, each split over 4 cells."""
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    counts = np.zeros(bins * bins, dtype=np.float64)
    for dx, wx in ((0, 1.0 - fx), (1, fx)):
        for dy, wy in ((0, 1.0 - fy), (1, fy)):
            xi = np.clip(x0.astype(np.int64) + dx, 0, bins - 1)
            yi = np.clip(y0.astype(np.int64) + dy, 0, bins - 1)
            counts += np.bincount(xi * bins + yi, weights=wx * wy, minlength=bins * bins)
    return counts


def chroma_histogram(
    rgb: NDArray[np.uint8],
    *,
    bins: int = CHROMA_BINS,
    mask: NDArray[np.bool_] | None = None,
) -> NDArray[np.float32]:
    """Normalised (sum 1) histogram (bins,) float32 of the mask's CIELAB chroma, 0 to CHROMA_MAX.

    Chroma is the distance from grey, sqrt(a² + b²): chromaticity histograms put white,
    silver and pale tints in the one or two cells around grey, and this is what still
    separates a white mug from a cream one.
    """
    image = check_rgb(rgb)
    if bins < 1:
        raise ConfigError(f"bins must be >= 1, got {bins}")
    pixels = _masked_pixels(image, mask)
    lab = cv2.cvtColor(pixels[None, :, :], cv2.COLOR_RGB2LAB)[0].astype(np.float32)
    chroma = np.hypot(lab[:, 1] - 128.0, lab[:, 2] - 128.0)
    cells = np.minimum((chroma * (bins / CHROMA_MAX)).astype(np.int64), bins - 1)
    counts = np.bincount(cells, minlength=bins).astype(np.float64)
    return np.asarray(counts / counts.sum(), dtype=np.float32)


def _principal_coordinates(
    mask: NDArray[np.bool_],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Coordinates (N,), (N,) px of the mask's pixels along its major and minor axes."""
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        return np.zeros(0), np.zeros(0)
    points = np.stack([cols, rows]).astype(np.float64)
    offsets = points - points.mean(axis=1, keepdims=True)
    if len(rows) < 2:
        return offsets[0], offsets[1]
    variances, axes = np.linalg.eigh(np.cov(points))
    major = axes[:, int(np.argmax(variances))]
    minor = np.array([-major[1], major[0]])
    return major @ offsets, minor @ offsets


def width_profile(mask: NDArray[np.bool_], *, bins: int = PROFILE_BINS) -> NDArray[np.float32]:
    """The mask's width (bins,) px in equal slices along its major axis, heavier half first.

    A turn-invariant outline: a fork's tines and handle, a mug's handle against its body.
    The axis has no sign, so the profile is read from the end whose half holds more pixels.
    """
    if bins < 2:
        raise ConfigError(f"bins must be >= 2, got {bins}")
    along, _ = _principal_coordinates(mask)
    if len(along) == 0:
        return np.zeros(bins, dtype=np.float32)
    lo, hi = float(along.min()) - 0.5, float(along.max()) + 0.5
    counts = np.histogram(along, bins=bins, range=(lo, hi))[0].astype(np.float64)
    widths = counts / ((hi - lo) / bins)
    if counts[: bins // 2].sum() < counts[bins - bins // 2 :].sum():
        widths = widths[::-1]
    return np.asarray(widths, dtype=np.float32)


def radial_histogram(
    mask: NDArray[np.bool_],
    metres_per_px: float,
    *,
    bins: int = RADIAL_BINS,
    max_m: float = RADIAL_MAX_M,
) -> NDArray[np.float32]:
    """Share (bins,) of the mask's pixels at each distance 0..max_m from its centroid, in metres.

    Turn-invariant and metric: a disc of radius r fills the bins below r in proportion to
    their area, a handle or a spout adds a bump farther out. Farther pixels land in the last bin.
    """
    if not metres_per_px > 0.0 or not np.isfinite(metres_per_px):
        raise ConfigError(f"metres_per_px must be a finite number > 0, got {metres_per_px}")
    along, across = _principal_coordinates(mask)
    if len(along) == 0:
        return np.zeros(bins, dtype=np.float32)
    radius_m = np.hypot(along, across) * metres_per_px
    cells = np.minimum((radius_m * (bins / max_m)).astype(np.int64), bins - 1)
    counts = np.bincount(cells, minlength=bins).astype(np.float64)
    return np.asarray(counts / counts.sum(), dtype=np.float32)


def object_mask(
    rgb: NDArray[np.uint8],
    *,
    reference_level: float = DEFAULT_REFERENCE_LEVEL,
    dilate_px: int = 3,
    config: ProposalConfig | None = None,
) -> NDArray[np.bool_]:
    """The object's pixels (H, W) bool in a crop of rgb (H, W, 3) uint8; all True if unsure.

    The proposals' own rule, on the crop: cells whose gradient energy passes the low
    hysteresis threshold are object (edges and texture), regions they enclose are object
    too (a plain-coloured face has no gradient inside its outline), dilated by dilate_px.
    The table's texture stays below that threshold by calibration, so what is left out is
    table. A mask under MIN_MASK_FRACTION of the crop is not trusted.
    """
    image = check_rgb(rgb, "crop")
    cfg = config or ProposalConfig()
    height, width = image.shape[:2]
    everything = np.ones((height, width), dtype=bool)
    if min(height, width) < cfg.cell_px:
        return everything
    energy = cell_energy(image, config=cfg).energy  # (rows, cols)
    rows, cols = np.nonzero(energy > cfg.low_fraction * reference_level)
    if len(rows) == 0:
        return everything
    # Paint each passing cell's pixels: a summed-area trick instead of a loop over cells.
    marks = np.zeros((height + 1, width + 1), dtype=np.int32)
    r0, c0 = rows * cfg.stride_px, cols * cfg.stride_px
    np.add.at(marks, (r0, c0), 1)
    np.add.at(marks, (r0 + cfg.cell_px, c0), -1)
    np.add.at(marks, (r0, c0 + cfg.cell_px), -1)
    np.add.at(marks, (r0 + cfg.cell_px, c0 + cfg.cell_px), 1)
    painted = (marks.cumsum(axis=0).cumsum(axis=1)[:height, :width] > 0).astype(np.uint8)
    # Holes: background regions not connected to the crop's border.
    _, labels = cv2.connectedComponents(1 - painted, connectivity=4)
    outside = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    mask = (painted > 0) | ~np.isin(labels, outside)
    if dilate_px > 0:
        kernel = np.ones((2 * dilate_px + 1, 2 * dilate_px + 1), np.uint8)
        mask = cv2.dilate(mask.astype(np.uint8), kernel) > 0
    if mask.mean() < MIN_MASK_FRACTION:
        return everything
    return np.asarray(mask, dtype=bool)
