"""What appeared on the table: a view against the bare table seen before, from the same height.

On a busy table (wood grain, patterned cloth) an object's edges are no stronger than the
table's own, and edge-based proposals (moc.perception.proposals) miss it or break it into
pieces. When the robot has looked at the same patch of table empty, what changed since is
the object, whatever the table looks like. The two views need not be taken from the same
place: with the camera straight down at one height and yaw, the table plane only slides
across the image (by the camera's move over metres per pixel); the rest of the slide, the
arm's error, is measured on the table itself by phase correlation.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.errors import DataError, NoObjectError, ObjectTouchesBorderError
from moc.model import BoundingBox

# A change smaller than this (0-255, the largest channel's) is noise, drift or a shadow's
# fringe, whatever Otsu's threshold says.
MIN_CHANGE = 30.0
# Blur before comparing: the arm's error leaves the table's texture a pixel or two apart.
_BLUR_SIGMA_PX = 2.0
# The residual slide measured on the table is trusted up to this many pixels.
_MAX_RESIDUAL_PX = 6.0
# Fewer changed pixels than this are not an object (a crumb of noise), nor is a region
# narrower than MIN_SIDE_PX (a shadow's fringe, a sliver the detector cannot describe).
MIN_AREA_PX = 150
MIN_SIDE_PX = 16
# A region this close to the edge of what was compared reaches it (the opening's reach).
_TOUCH_PX = 3


def _grey(rgb: NDArray[np.uint8]) -> NDArray[np.float64]:
    return np.asarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), dtype=np.float64)


def _slid(image: NDArray[np.uint8], shift_px: tuple[float, float]) -> NDArray[np.uint8]:
    """image moved by shift_px (u, v): pixel (u, v) of the result is (u - du, v - dv) of it."""
    matrix = np.array([[1.0, 0.0, shift_px[0]], [0.0, 1.0, shift_px[1]]])
    h, w = image.shape[:2]
    return np.asarray(cv2.warpAffine(image, matrix, (w, h), flags=cv2.INTER_LINEAR, borderValue=0))


@dataclass(frozen=True, kw_only=True)
class Change:
    """What changed between two views: the mask and the rectangle where they were compared."""

    mask: NDArray[np.bool_]  # (H, W) True where the view differs from the bare table
    compared: BoundingBox  # the part of the view the slid bare view covers (less its fringe)


def _covered(
    shape: tuple[int, int], shift_px: tuple[float, float], valid_mask: NDArray[np.bool_] | None
) -> NDArray[np.bool_]:
    """(H, W) True where the bare view slid by shift_px covers the view and it is valid."""
    covered = np.asarray(_slid(np.full(shape, 255, np.uint8), shift_px) == 255)
    return covered & valid_mask if valid_mask is not None else covered


def changed_mask(
    bare_rgb: NDArray[np.uint8],
    seen_rgb: NDArray[np.uint8],
    *,
    shift_px: tuple[float, float] = (0.0, 0.0),
    valid_mask: NDArray[np.bool_] | None = None,
) -> Change:
    """Where seen_rgb differs from bare_rgb, the bare view slid by shift_px (where the table
    plane moved in the image between them; refined on the table).

    Pixels the slid bare view does not cover, and those valid_mask marks invalid (the
    robot's fingers), never count as changed.
    """
    h, w = seen_rgb.shape[:2]
    covered = _covered((h, w), shift_px, valid_mask)
    slid = _slid(bare_rgb, shift_px)
    a, b = _grey(slid), _grey(seen_rgb)
    fill = float(b[covered].mean()) if covered.any() else 0.0
    a[~covered], b[~covered] = fill, fill
    window = cv2.createHanningWindow((w, h), cv2.CV_64F)
    (du, dv), _ = cv2.phaseCorrelate(a, b, window)
    if np.hypot(du, dv) <= _MAX_RESIDUAL_PX:
        total = (shift_px[0] + du, shift_px[1] + dv)
        slid = _slid(bare_rgb, total)
        covered = _covered((h, w), total, valid_mask)
    blur = (0, 0)
    before = cv2.GaussianBlur(slid.astype(np.float32), blur, _BLUR_SIGMA_PX)
    after = cv2.GaussianBlur(seen_rgb.astype(np.float32), blur, _BLUR_SIGMA_PX)
    diff = np.abs(after - before).max(axis=2)
    # The bare view's black border bleeds into its edge pixels through the blur.
    edge = int(np.ceil(3 * _BLUR_SIGMA_PX))
    covered = cv2.erode(covered.astype(np.uint8), np.ones((2 * edge + 1,) * 2, np.uint8)) > 0
    diff[~covered] = 0.0
    diff_u8 = np.clip(diff, 0, 255).astype(np.uint8)
    rows, cols = np.nonzero(covered.any(axis=1))[0], np.nonzero(covered.any(axis=0))[0]
    if not len(rows):
        raise DataError("the bare view and this one do not overlap: nothing to compare")
    compared = BoundingBox(
        x_px=int(cols[0]),
        y_px=int(rows[0]),
        width_px=int(cols[-1] - cols[0] + 1),
        height_px=int(rows[-1] - rows[0] + 1),
    )
    if int(diff_u8.max()) < MIN_CHANGE:
        return Change(mask=np.zeros((h, w), dtype=bool), compared=compared)
    otsu, _ = cv2.threshold(diff_u8[covered], 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    mask = (diff_u8 >= max(float(otsu), MIN_CHANGE)).astype(np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((5, 5), np.uint8))
    return Change(mask=np.asarray(mask > 0), compared=compared)


def appeared_regions(change: Change) -> list[tuple[BoundingBox, tuple[str, ...]]]:
    """Every changed region of MIN_AREA_PX or more and MIN_SIDE_PX across, largest first: its
    box and the edges of what was compared it reaches ("left", "top", "right", "bottom": it
    may be cut off)."""
    mask = change.mask.astype(np.uint8)
    count, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    c = change.compared
    regions = []
    for label in sorted(range(1, count), key=lambda i: -int(stats[i, cv2.CC_STAT_AREA])):
        if int(stats[label, cv2.CC_STAT_AREA]) < MIN_AREA_PX:
            break
        x, y, w, h = (int(v) for v in stats[label, :4])
        if min(w, h) < MIN_SIDE_PX:
            continue
        sides = tuple(
            side
            for side, touches in (
                ("left", x <= c.x_px + _TOUCH_PX),
                ("top", y <= c.y_px + _TOUCH_PX),
                ("right", x + w >= c.x_px + c.width_px - _TOUCH_PX),
                ("bottom", y + h >= c.y_px + c.height_px - _TOUCH_PX),
            )
            if touches
        )
        regions.append((BoundingBox(x_px=x, y_px=y, width_px=w, height_px=h), sides))
    return regions


def appeared_box(change: Change) -> BoundingBox:
    """The box of the largest changed region.

    NoObjectError when nothing of MIN_AREA_PX changed; ObjectTouchesBorderError (with the box
    and the sides) when the region reaches the edge of what was compared (the image border,
    or where the slid bare view ends), so it may be cut off.
    """
    regions = appeared_regions(change)
    if not regions:
        raise NoObjectError("nothing appeared on the table since it was seen bare")
    box, sides = regions[0]
    if sides:
        raise ObjectTouchesBorderError(
            f"what appeared touches the image border ({', '.join(sides)})", sides=sides, box=box
        )
    return box
