"""Local and global image features for instance detection: dense SIFT and a Cr×Cb histogram.

Parameters follow the original system (REFERENCE.md "Detection"): SIFT descriptors on a dense
grid, keypoint size 10 px, stride 5 px, over a grey image blurred with σ = 1 px; a 16×16
histogram over the chroma channels (Cr, Cb).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError

SIFT_KEYPOINT_SIZE_PX = 10.0
SIFT_STRIDE_PX = 5
SIFT_BLUR_SIGMA_PX = 1.0
SIFT_DIM = 128
# Descriptors are sampled from the half-resolution octave of SIFT's pyramid (octave 1, first
# layer): the descriptor window in image pixels is the same as at full resolution, a 10 px
# keypoint is where SIFT's own detector would put it (octave 1), and it is 3.5x faster here.
_SIFT_OCTAVE = 1
COLOUR_BINS = 16  # per chroma axis: the histogram has COLOUR_BINS**2 cells

_SIFT: cv2.SIFT | None = None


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
    global _SIFT
    if _SIFT is None:
        _SIFT = cv2.SIFT_create()  # type: ignore[attr-defined]  # missing from the stubs
    return _SIFT


def dense_keypoints(
    height_px: int,
    width_px: int,
    *,
    size_px: float = SIFT_KEYPOINT_SIZE_PX,
    stride_px: int = SIFT_STRIDE_PX,
) -> list[cv2.KeyPoint]:
    """Upright keypoints on a regular grid whose patches lie inside a (height, width) image."""
    half = size_px / 2.0
    xs = np.arange(half, width_px - half + 1e-6, stride_px)
    ys = np.arange(half, height_px - half + 1e-6, stride_px)
    # Angle 0: descriptors are not rotated to a dominant gradient; scans see every yaw, so
    # rotation is learned from the views instead of normalised away (as in the original).
    octave = _SIFT_OCTAVE & 255  # OpenCV packs octave | layer << 8 | ...; layer 0
    return [cv2.KeyPoint(float(x), float(y), size_px, 0.0, 0.0, octave) for y in ys for x in xs]


def dense_sift(
    rgb: NDArray[np.uint8],
    *,
    size_px: float = SIFT_KEYPOINT_SIZE_PX,
    stride_px: int = SIFT_STRIDE_PX,
    blur_sigma_px: float = SIFT_BLUR_SIGMA_PX,
) -> NDArray[np.float32]:
    """SIFT descriptors (N, 128) float32 on a dense grid; N = 0 for images smaller than a patch."""
    image = check_rgb(rgb)
    if size_px <= 0 or stride_px < 1:
        raise ConfigError(f"size_px must be > 0 and stride_px >= 1, got {size_px}, {stride_px}")
    keypoints = dense_keypoints(
        image.shape[0], image.shape[1], size_px=size_px, stride_px=stride_px
    )
    if not keypoints:
        return np.zeros((0, SIFT_DIM), dtype=np.float32)
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    if blur_sigma_px > 0:
        grey = cv2.GaussianBlur(grey, (0, 0), blur_sigma_px)
    _, descriptors = _sift().compute(grey, keypoints)
    if descriptors is None:
        return np.zeros((0, SIFT_DIM), dtype=np.float32)
    return np.ascontiguousarray(descriptors, dtype=np.float32)


def colour_histogram(rgb: NDArray[np.uint8], *, bins: int = COLOUR_BINS) -> NDArray[np.float32]:
    """Normalised (sum 1) Cr×Cb histogram (bins*bins,) float32, Cr major."""
    image = check_rgb(rgb)
    if bins < 1 or 256 % bins:
        raise ConfigError(f"bins must divide 256, got {bins}")
    ycrcb = cv2.cvtColor(image, cv2.COLOR_RGB2YCrCb)
    shift = int(np.log2(256 // bins))
    cr = ycrcb[..., 1].astype(np.int64) >> shift
    cb = ycrcb[..., 2].astype(np.int64) >> shift
    counts = np.bincount((cr * bins + cb).ravel(), minlength=bins * bins).astype(np.float32)
    return np.asarray(counts / counts.sum(), dtype=np.float32)
