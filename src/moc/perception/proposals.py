"""Object proposals on a textured table: the original system's "modified Canny" detector.

Pipeline (all vectorised with cv2/numpy):

1. Gaussian blur, σ = 2 px, of the RGB image.
2. Luma Y and chroma Cr, Cb (BT.601, 0..255 scale; chroma without the 128 offset).
3. Squared 5×5 Sobel gradient magnitude per channel, normalised so that a ramp of one grey
   level per pixel gives 1: energy = |∇Cr|² + |∇Cb|² + luma_weight · |∇Y|².
4. The energy summed over cells of 10×10 px on a 5 px stride (cell (i, j) covers rows
   5i .. 5i + 9 and columns 5j .. 5j + 9).
5. Hysteresis without non-maximum suppression: cells above high_fraction · reference are
   seeds, cells above low_fraction · reference may join; components grow 4-connected from
   seeds through low cells. With join_cells = j > 0, low cells up to 2j cells apart
   (8-connected after a j-cell dilation) grow into one component: an object's outline often
   breaks at a diagonal step, a specular highlight or a two-tone edge (a can's rim, a fork's
   tines and handle), and each piece would otherwise be a box of its own. The box is still
   that of the low cells themselves, not of the dilation.
6. A component's bounding box (in cells) is rejected when it is narrower than min_side_cells
   in either direction or covers fewer than min_area_cells cells (box width × height);
   boxes inside another box are dropped.

The reference level. The thresholds are fractions of an absolute energy level, not of the
strongest cell of the image: relative to the image's own maximum, a bare table would always
produce proposals (its strongest texture cell would be the "object"). The right reference is
what the table itself looks like. `calibrate_reference_level` takes views of the bare table
and sets the reference so that the strongest table cell sits `calibration_margin` times
below the *low* threshold: the table texture then never even joins a component, so bare
table → no proposals and boxes do not leak into the table around an object. Without a
calibration, `ProposalConfig.default_reference_level` is used: the same rule applied to
moc's simulated table textures (several seeds, camera heights 0.25-0.65 m, measured in
tests/perception/test_proposals.py). The table is meant to carry its texture in luma with
little chroma, so chroma edges (coloured objects) dominate the energy, while the weighted
luma term still finds grey, white and metal objects whose outline is a strong luma step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.errors import (
    ConfigError,
    DataError,
    MultipleObjectsError,
    NoObjectError,
    ObjectTouchesBorderError,
)
from moc.model import BoundingBox

__all__ = [
    "DEFAULT_REFERENCE_LEVEL",
    "REFERENCE_CHOICES",
    "CellEnergy",
    "ProposalConfig",
    "border_sides",
    "calibrate_reference_level",
    "cell_energy",
    "merged_if_one_cluster",
    "propose_objects",
    "single_object",
]

# Calibrated on moc's simulated tables (see the module docstring); units: energy per cell,
# i.e. (grey levels per pixel)² summed over the 100 pixels of a cell.
DEFAULT_REFERENCE_LEVEL = 6.0e3

# BT.601 luma and (offset-free) chroma from RGB in 0..255.
_RGB_TO_YCRCB = np.array(
    [
        [0.299, 0.587, 0.114],
        [0.5, -0.418688, -0.081312],
        [-0.168736, -0.331264, 0.5],
    ],
    dtype=np.float32,
)
# cv2's Sobel response to a ramp of slope 1 per kernel size (5×5: smoothing 16 × derivative 8).
_SOBEL_GAIN = {1: 2.0, 3: 8.0, 5: 128.0, 7: 2048.0}


@dataclass(frozen=True, kw_only=True)
class ProposalConfig:
    """Parameters of the modified Canny proposals (defaults: REFERENCE.md "Object proposals")."""

    blur_sigma_px: float = 2.0
    sobel_ksize: int = 5
    luma_weight: float = 0.25  # weight of |∇Y|² against |∇Cr|² + |∇Cb|²
    cell_px: int = 10
    stride_px: int = 5
    high_fraction: float = 0.35
    low_fraction: float = 0.20
    min_side_cells: int = 2  # boxes narrower than this (either side) are rejected
    min_area_cells: int = 16  # boxes covering fewer cells (width × height) are rejected
    # Low cells this close (in cells, after a dilation by join_cells) are one component; 0 is
    # the original 4-connected rule. 1 joins pieces of one outline up to ~10 px apart, and
    # keeps objects 2.5 cm apart (~30 px from 0.4 m) separate; 2 would merge them.
    join_cells: int = 1
    drop_nested: bool = True
    # Which reference level the thresholds are fractions of: a key of REFERENCE_CHOICES.
    reference: str = "fixed"
    default_reference_level: float = DEFAULT_REFERENCE_LEVEL
    # calibrate_reference_level puts the bare table's strongest cell this many times below
    # the low threshold.
    calibration_margin: float = 1.25

    def __post_init__(self) -> None:
        if self.blur_sigma_px < 0:
            raise ConfigError(f"blur_sigma_px must be >= 0, got {self.blur_sigma_px}")
        if self.sobel_ksize not in (1, 3, 5, 7):
            raise ConfigError(f"sobel_ksize must be one of 1, 3, 5, 7, got {self.sobel_ksize}")
        if self.luma_weight < 0:
            raise ConfigError(f"luma_weight must be >= 0, got {self.luma_weight}")
        if self.cell_px < 1 or self.stride_px < 1:
            raise ConfigError(
                f"cell_px and stride_px must be >= 1, got {self.cell_px}, {self.stride_px}"
            )
        if not 0.0 < self.low_fraction <= self.high_fraction:
            raise ConfigError(
                f"need 0 < low_fraction <= high_fraction, got {self.low_fraction}, "
                f"{self.high_fraction}"
            )
        if self.min_side_cells < 1 or self.min_area_cells < 1:
            raise ConfigError("min_side_cells and min_area_cells must be >= 1")
        if self.join_cells < 0:
            raise ConfigError(f"join_cells must be >= 0, got {self.join_cells}")
        if self.reference not in REFERENCE_CHOICES:
            raise ConfigError(
                f"unknown reference {self.reference!r}; valid choices: "
                f"{', '.join(sorted(REFERENCE_CHOICES))}"
            )
        if self.default_reference_level <= 0:
            raise ConfigError(
                f"default_reference_level must be > 0, got {self.default_reference_level}"
            )
        if self.calibration_margin < 1.0:
            raise ConfigError(f"calibration_margin must be >= 1, got {self.calibration_margin}")


@dataclass(frozen=True, kw_only=True)
class CellEnergy:
    """Gradient energy per cell (rows, cols) float32 and the cell geometry in pixels."""

    energy: NDArray[np.float32]  # (rows, cols); cell (i, j) starts at pixel (stride·j, stride·i)
    cell_px: int
    stride_px: int
    image_shape: tuple[int, int]  # (H, W) of the source image


def _check_rgb(rgb: NDArray[np.uint8], config: ProposalConfig) -> None:
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ConfigError(f"rgb must be an (H, W, 3) array, got {getattr(rgb, 'shape', rgb)!r}")
    if rgb.dtype != np.uint8:
        raise ConfigError(f"rgb must be uint8, got {rgb.dtype}")
    if min(rgb.shape[:2]) < config.cell_px:
        raise DataError(f"image {rgb.shape[:2]} is smaller than one {config.cell_px} px cell")


def _mask_cells(
    sums: NDArray[np.float64],
    valid_mask: NDArray[np.bool_],
    cfg: ProposalConfig,
    index: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]],
) -> NDArray[np.float64]:
    """sums with every cell that the blur and gradient let an invalid pixel reach zeroed."""
    reach = math.ceil(3.0 * cfg.blur_sigma_px) + cfg.sobel_ksize // 2
    invalid = (~np.asarray(valid_mask, dtype=bool)).astype(np.uint8)
    if reach > 0:
        side = 2 * reach + 1
        invalid = np.asarray(cv2.dilate(invalid, np.ones((side, side), np.uint8)), np.uint8)
    integral = cv2.integral(invalid)
    r0, r1, c0, c1 = index
    hits = (
        integral[np.ix_(r1, c1)]
        - integral[np.ix_(r0, c1)]
        - integral[np.ix_(r1, c0)]
        + integral[np.ix_(r0, c0)]
    )
    return np.where(hits > 0, 0.0, sums)


def cell_energy(
    rgb: NDArray[np.uint8],
    *,
    config: ProposalConfig | None = None,
    valid_mask: NDArray[np.bool_] | None = None,
) -> CellEnergy:
    """The chroma-weighted squared-gradient energy of rgb (H, W, 3) uint8 summed per cell.

    valid_mask (H, W), True where the pixel shows the scene (moc.types.Image.valid_mask):
    cells whose energy an invalid pixel (the robot's own fingers) reaches count as 0.
    """
    cfg = config or ProposalConfig()
    _check_rgb(rgb, cfg)
    if valid_mask is not None and valid_mask.shape != rgb.shape[:2]:
        raise ConfigError(f"valid_mask {valid_mask.shape} does not match the image {rgb.shape[:2]}")
    image = rgb.astype(np.float32)
    if cfg.blur_sigma_px > 0:
        image = np.asarray(cv2.GaussianBlur(image, (0, 0), cfg.blur_sigma_px), np.float32)
    ycc = image @ _RGB_TO_YCRCB.T  # (H, W, 3): Y, Cr, Cb
    gain = _SOBEL_GAIN[cfg.sobel_ksize]
    gx = cv2.Sobel(ycc, cv2.CV_32F, 1, 0, ksize=cfg.sobel_ksize) / gain
    gy = cv2.Sobel(ycc, cv2.CV_32F, 0, 1, ksize=cfg.sobel_ksize) / gain
    squared = gx * gx + gy * gy  # (H, W, 3)
    weights = np.array([cfg.luma_weight, 1.0, 1.0], dtype=np.float32)
    pixel_energy = np.ascontiguousarray(squared @ weights, dtype=np.float64)  # (H, W)
    height, width = pixel_energy.shape
    rows = (height - cfg.cell_px) // cfg.stride_px + 1
    cols = (width - cfg.cell_px) // cfg.stride_px + 1
    integral = cv2.integral(pixel_energy)  # (H + 1, W + 1)
    r0 = np.arange(rows) * cfg.stride_px
    c0 = np.arange(cols) * cfg.stride_px
    r1, c1 = r0 + cfg.cell_px, c0 + cfg.cell_px
    sums = (
        integral[np.ix_(r1, c1)]
        - integral[np.ix_(r0, c1)]
        - integral[np.ix_(r1, c0)]
        + integral[np.ix_(r0, c0)]
    )
    if valid_mask is not None:
        sums = _mask_cells(sums, valid_mask, cfg, (r0, r1, c0, c1))
    return CellEnergy(
        energy=np.maximum(sums, 0.0).astype(np.float32),
        cell_px=cfg.cell_px,
        stride_px=cfg.stride_px,
        image_shape=(height, width),
    )


def _fixed_reference(energy: NDArray[np.float32], level: float) -> float:
    """The calibrated (or default) level as it is."""
    return level


def _image_max_reference(energy: NDArray[np.float32], level: float) -> float:
    """The image's strongest cell, floored at the calibrated level (the original's style).

    The floor keeps a bare table proposal-free; above it, thresholds follow the strongest
    edge, so faint marks beside a very contrasted object do not join it.
    """
    return max(level, float(energy.max(initial=0.0)))


# Registry: how the reference level of the hysteresis thresholds is chosen.
REFERENCE_CHOICES: dict[str, Callable[[NDArray[np.float32], float], float]] = {
    "fixed": _fixed_reference,
    "image_max": _image_max_reference,
}


def calibrate_reference_level(
    bare_table_rgb: NDArray[np.uint8] | Sequence[NDArray[np.uint8]],
    *,
    config: ProposalConfig | None = None,
    valid_mask: NDArray[np.bool_] | None = None,
) -> float:
    """A reference level from one or more views of the bare table (no objects in view).

    The strongest table cell over all views ends up calibration_margin times below the low
    threshold, so the table texture alone never forms or joins a proposal; cells on the
    robot's own pixels (valid_mask False) do not count.
    """
    cfg = config or ProposalConfig()
    images = [bare_table_rgb] if isinstance(bare_table_rgb, np.ndarray) else list(bare_table_rgb)
    if not images:
        raise ConfigError("calibrate_reference_level needs at least one bare-table image")
    strongest = max(
        float(cell_energy(image, config=cfg, valid_mask=valid_mask).energy.max())
        for image in images
    )
    # A perfectly flat image would give 0; keep a level that still rejects sensor noise.
    return max(strongest, 1e-3) * cfg.calibration_margin / cfg.low_fraction


def _boxes_in_cells(
    energy: NDArray[np.float32], high: float, low: float, join_cells: int = 0
) -> NDArray[np.int64]:
    """Boxes (K, 4) as (col0, row0, col1, row1) inclusive cells of the hysteresis components."""
    low_mask = (energy > low).astype(np.uint8)
    if join_cells > 0:
        side = 2 * join_cells + 1
        grown = cv2.dilate(low_mask, np.ones((side, side), np.uint8))
        count, labels = cv2.connectedComponents(grown, connectivity=8)
    else:
        count, labels = cv2.connectedComponents(low_mask, connectivity=4)
    if count <= 1:
        return np.zeros((0, 4), dtype=np.int64)
    seeded = np.zeros(count, dtype=bool)
    seeded[np.unique(labels[energy > high])] = True
    seeded[0] = False  # label 0 is everything below the low threshold
    # Extents of each component's own low cells (the dilation only decides who joins).
    rows, cols = np.nonzero(low_mask)
    ids = np.asarray(labels, dtype=np.int64)[rows, cols]
    big = np.iinfo(np.int64).max
    col0, row0 = np.full(count, big), np.full(count, big)
    col1, row1 = np.full(count, -1), np.full(count, -1)
    np.minimum.at(col0, ids, cols)
    np.minimum.at(row0, ids, rows)
    np.maximum.at(col1, ids, cols)
    np.maximum.at(row1, ids, rows)
    keep = seeded & (col1 >= 0)
    return np.stack([col0[keep], row0[keep], col1[keep], row1[keep]], axis=1).astype(np.int64)


def _drop_nested(boxes: NDArray[np.int64]) -> NDArray[np.int64]:
    """Boxes not contained in another box (of two identical boxes, the first is kept)."""
    if len(boxes) < 2:
        return boxes
    c0, r0, c1, r1 = (boxes[:, k] for k in range(4))
    inside = (
        (c0[:, None] >= c0[None, :])
        & (r0[:, None] >= r0[None, :])
        & (c1[:, None] <= c1[None, :])
        & (r1[:, None] <= r1[None, :])
    )  # inside[a, b]: box a lies within box b
    np.fill_diagonal(inside, False)
    same = inside & inside.T
    # Of identical boxes keep the lowest index: a is dropped by an identical b only if b < a.
    order = np.arange(len(boxes))
    dropped = (inside & ~same).any(axis=1) | (same & (order[None, :] < order[:, None])).any(axis=1)
    return boxes[~dropped]


def _reference_level(
    energy: NDArray[np.float32], cfg: ProposalConfig, level: float | None
) -> float:
    base = cfg.default_reference_level if level is None else float(level)
    if not base > 0:
        raise ConfigError(f"reference_level must be > 0, got {level!r}")
    return REFERENCE_CHOICES[cfg.reference](energy, base)


def propose_objects(
    rgb: NDArray[np.uint8],
    *,
    config: ProposalConfig | None = None,
    reference_level: float | None = None,
    valid_mask: NDArray[np.bool_] | None = None,
) -> list[BoundingBox]:
    """Bounding boxes (pixels) of the objects in rgb (H, W, 3) uint8, largest area first.

    reference_level comes from calibrate_reference_level on the same table and camera height;
    None uses config.default_reference_level. valid_mask: see cell_energy (no proposal grows
    from the robot's own fingers).
    """
    cfg = config or ProposalConfig()
    cells = cell_energy(rgb, config=cfg, valid_mask=valid_mask)
    reference = _reference_level(cells.energy, cfg, reference_level)
    boxes = _boxes_in_cells(
        cells.energy, cfg.high_fraction * reference, cfg.low_fraction * reference, cfg.join_cells
    )
    if len(boxes):
        width_cells = boxes[:, 2] - boxes[:, 0] + 1
        height_cells = boxes[:, 3] - boxes[:, 1] + 1
        keep = (
            (width_cells >= cfg.min_side_cells)
            & (height_cells >= cfg.min_side_cells)
            & (width_cells * height_cells >= cfg.min_area_cells)
        )
        boxes = boxes[keep]
    if cfg.drop_nested:
        boxes = _drop_nested(boxes)
    out = [
        BoundingBox(
            x_px=int(c0) * cfg.stride_px,
            y_px=int(r0) * cfg.stride_px,
            width_px=int(c1 - c0) * cfg.stride_px + cfg.cell_px,
            height_px=int(r1 - r0) * cfg.stride_px + cfg.cell_px,
        )
        for c0, r0, c1, r1 in boxes
    ]
    out.sort(key=lambda box: (-box.width_px * box.height_px, box.y_px, box.x_px))
    return out


def _box_gap_px(a: BoundingBox, b: BoundingBox) -> float:
    """The distance between two boxes (0 when they overlap or touch), px."""
    dx = max(b.x_px - (a.x_px + a.width_px), a.x_px - (b.x_px + b.width_px), 0)
    dy = max(b.y_px - (a.y_px + a.height_px), a.y_px - (b.y_px + b.height_px), 0)
    return math.hypot(dx, dy)


def merged_if_one_cluster(boxes: Sequence[BoundingBox], gap_px: float) -> BoundingBox | None:
    """The union of boxes when each is within gap_px of another (one chain of neighbours),
    else None.

    On a busy table a large, plain object's outline can break where its colour is close to
    the table's, and its printed parts come out as boxes of their own, side by side.
    """
    if not boxes:
        return None
    joined, rest = [boxes[0]], list(boxes[1:])
    while rest:
        near = [b for b in rest if any(_box_gap_px(a, b) <= gap_px for a in joined)]
        if not near:
            return None
        joined += near
        rest = [b for b in rest if b not in near]
    x0 = min(b.x_px for b in joined)
    y0 = min(b.y_px for b in joined)
    x1 = max(b.x_px + b.width_px for b in joined)
    y1 = max(b.y_px + b.height_px for b in joined)
    return BoundingBox(x_px=x0, y_px=y0, width_px=x1 - x0, height_px=y1 - y0)


def border_sides(
    box: BoundingBox, image_shape: tuple[int, int], *, config: ProposalConfig | None = None
) -> tuple[str, ...]:
    """Which image borders ("left", "top", "right", "bottom") box touches, for (H, W)."""
    cfg = config or ProposalConfig()
    height, width = image_shape
    # The last cell of a row/column ends here; a box reaching it touches that border.
    last_x = ((width - cfg.cell_px) // cfg.stride_px) * cfg.stride_px + cfg.cell_px
    last_y = ((height - cfg.cell_px) // cfg.stride_px) * cfg.stride_px + cfg.cell_px
    sides = []
    if box.x_px <= 0:
        sides.append("left")
    if box.y_px <= 0:
        sides.append("top")
    if box.x_px + box.width_px >= last_x:
        sides.append("right")
    if box.y_px + box.height_px >= last_y:
        sides.append("bottom")
    return tuple(sides)


def _describe(box: BoundingBox) -> str:
    return f"x={box.x_px} y={box.y_px} w={box.width_px} h={box.height_px}"


def single_object(
    rgb: NDArray[np.uint8],
    *,
    config: ProposalConfig | None = None,
    reference_level: float | None = None,
    valid_mask: NDArray[np.bool_] | None = None,
) -> BoundingBox:
    """The one object's box in rgb; raises instead of guessing when that is not clear.

    NoObjectError: no proposal. MultipleObjectsError: more than one (lists them all).
    ObjectTouchesBorderError: the one box touches the image border (names the sides).
    """
    cfg = config or ProposalConfig()
    boxes = propose_objects(rgb, config=cfg, reference_level=reference_level, valid_mask=valid_mask)
    height, width = rgb.shape[:2]
    if not boxes:
        raise NoObjectError(
            f"no object found in the {width}x{height} image: nothing on the table stands out "
            f"from its texture (reference level {_reference_text(cfg, reference_level)})"
        )
    if len(boxes) > 1:
        listed = "; ".join(
            _describe(box)
            + (
                f" (touches {'/'.join(border_sides(box, (height, width), config=cfg))})"
                if border_sides(box, (height, width), config=cfg)
                else ""
            )
            for box in boxes
        )
        raise MultipleObjectsError(
            f"{len(boxes)} objects found where one was expected: {listed}", boxes=tuple(boxes)
        )
    box = boxes[0]
    sides = border_sides(box, (height, width), config=cfg)
    if sides:
        raise ObjectTouchesBorderError(
            f"the object's box ({_describe(box)}) touches the {' and '.join(sides)} "
            f"border{'s' if len(sides) > 1 else ''} of the {width}x{height} image, so it may "
            f"be cut off; move the camera towards the object or higher",
            sides=sides,
            box=box,
        )
    return box


def _reference_text(cfg: ProposalConfig, level: float | None) -> str:
    if level is None:
        return f"{cfg.default_reference_level:.4g}, the uncalibrated default"
    return f"{level:.4g}, calibrated"
