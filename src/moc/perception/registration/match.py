"""NCC matching primitives: candidate poses, rotation-safe rotated templates, sub-pixel peaks."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Candidate:
    """A pose of the template in the working image and its NCC score."""

    score: float
    x_px: float  # template centre in the working image, working pixels
    y_px: float
    angle_rad: float
    scale: float


def support_side(side_px: int, scale: float, support: str) -> int:
    """Odd side of a template of side_px turned and scaled, cut to its support (SUPPORT_MODES)."""
    # circle: the whole (scaled) template, scored inside its inscribed circle; square: the
    # square inside that circle. Both are rotation-safe.
    side = side_px * scale if support == "circle" else side_px * scale / math.sqrt(2.0)
    n = math.floor(side)
    return n - 1 if n % 2 == 0 else n  # odd, so the centre is a pixel centre


def rotated(
    template: NDArray[np.float32], angle_rad: float, scale: float, support: str
) -> NDArray[np.float32]:
    """The template rotated by angle (from +u towards +v) and scaled about its centre.

    It is cut to its rotation-safe support (odd side, centred on the template centre).
    """
    n = template.shape[0]
    side = support_side(n, scale, support)
    c_src = (n - 1) / 2.0
    c_dst = (side - 1) / 2.0
    cos_a, sin_a = math.cos(angle_rad) * scale, math.sin(angle_rad) * scale
    # Forward map src -> dst: p' = c_dst + S R (p - c_src), with R rotating +u towards +v.
    mat = np.array(
        [
            [cos_a, -sin_a, c_dst - (cos_a * c_src - sin_a * c_src)],
            [sin_a, cos_a, c_dst - (sin_a * c_src + cos_a * c_src)],
        ]
    )
    out = cv2.warpAffine(template, mat, (side, side), flags=cv2.INTER_LINEAR)
    return np.asarray(out, dtype=np.float32)


def parabola_offset(left: float, centre: float, right: float) -> float:
    """Offset in [-0.5, 0.5] samples of the vertex of the parabola through three samples."""
    denom = left - 2.0 * centre + right
    if denom >= 0:  # not a maximum: keep the sample
        return 0.0
    return float(np.clip(0.5 * (left - right) / denom, -0.5, 0.5))


def peak_offset(res: NDArray[np.float32], ix: int, iy: int) -> tuple[float, float]:
    """Parabolic sub-pixel offset (dx, dy) of the peak at (ix, iy) of a response (H, W).

    0 along an axis where the peak is on the border.
    """
    dx = dy = 0.0
    if 0 < ix < res.shape[1] - 1:
        dx = parabola_offset(float(res[iy, ix - 1]), float(res[iy, ix]), float(res[iy, ix + 1]))
    if 0 < iy < res.shape[0] - 1:
        dy = parabola_offset(float(res[iy - 1, ix]), float(res[iy, ix]), float(res[iy + 1, ix]))
    return dx, dy
