"""Grasp proposals from a height map: the object's frame and ranked crane grasps (x, y, θ).

The reference system scored crane grasps with four hand-made 3×3 filters on its IR map, one
per gripper angle θ ∈ {0, π/4, π/2, 3π/4}. Each filter is "2 × centre − the two cells where
the fingers go", L2-normalised, the diagonal ones further scaled by 0.6 (their finger cells
are √2 cells away). The reference searched the central 15 × 15 cells of its 21 × 21 grid:
15 · 15 · 4 = 900 arms scored here (the reference's count of 1764 = 21 · 21 · 4 covers every
cell of the grid, including the 3-cell border where the fingers would fall off the map).

Sign. The reference filtered a *range* map r (distance from the sensor), took the response
R and scored μ = (max R − R)/(max R − min R): the most negative response, "object under the
centre, free space at the fingers", scored highest. Our map is a *height* map h = c − r, so
the same filter gives −R; the equivalent score is μ = (R_h − min R_h)/(max R_h − min R_h).

Which filter goes with which θ follows the hand frame: the fingers close along hand x =
(cos θ, sin θ) in the table plane and sit on either side of the grasp point along it; rows of
the map run along +y and columns along +x (moc.perception.heightmap), so
θ = 0 → the fingers at (row, col ± 1): [0 0 0; −1 2 −1; 0 0 0];
θ = π/4 → at (row + 1, col + 1) and (row − 1, col − 1): [−1 0 0; 0 2 0; 0 0 −1];
θ = π/2 → at (row ± 1, col): [0 −1 0; 0 2 0; 0 −1 0];
θ = 3π/4 → at (row + 1, col − 1) and (row − 1, col + 1): [0 0 −1; 0 2 0; −1 0 0].
Prior pseudo-counts for the grasp learner: S = μ, F = 1 − μ.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError, NoObjectError
from moc.model import DepthData, GraspProposal
from moc.perception.heightmap import HeightMap
from moc.types import Fingers

__all__ = [
    "GRASP_ANGLES_RAD",
    "GraspConfig",
    "ObjectFrame",
    "edge_filled",
    "filled_grid",
    "finger_clearance_m",
    "finger_offset_cells",
    "fitting_proposals",
    "grasp_filters",
    "grasp_scores",
    "object_cells",
    "object_frame",
    "propose_grasps",
    "top_height_m",
]

GRASP_ANGLES_RAD: tuple[float, ...] = (0.0, math.pi / 4.0, math.pi / 2.0, 3.0 * math.pi / 4.0)


@dataclass(frozen=True, kw_only=True)
class GraspConfig:
    """Parameters of the crane-grasp proposals (defaults: REFERENCE.md "Grasp proposals")."""

    search_cells: int = 15  # central search_cells × search_cells cells are searched
    diagonal_scale: float = 0.6
    # Finger cells this many cells from the centre; 1 is the reference's 3×3 filters. 2 (a
    # 4 cm gap on 1 cm cells) centres grasps on objects up to ~3 cm wide instead of on edges.
    finger_offset_cells: int = 1
    min_object_height_m: float = 0.005  # cells above this count as object (object_frame)

    def __post_init__(self) -> None:
        if self.search_cells < 1:
            raise ConfigError(f"search_cells must be >= 1, got {self.search_cells}")
        if self.diagonal_scale <= 0:
            raise ConfigError(f"diagonal_scale must be > 0, got {self.diagonal_scale}")
        if self.finger_offset_cells < 1:
            raise ConfigError(f"finger_offset_cells must be >= 1, got {self.finger_offset_cells}")
        if self.min_object_height_m < 0:
            raise ConfigError("min_object_height_m must be >= 0")


def finger_offset_cells(open_gap_m: float, cell_m: float) -> int:
    """Cells from a grasp's centre to its filter's finger cells for fingers opening to open_gap_m.

    The last whole cell inside half the gap, at least 1: the reference's 3×3 filters for
    Baxter's 4.9 cm opening on 1 cm cells, wider filters for wider finger slots.
    """
    if open_gap_m <= 0 or cell_m <= 0:
        raise ConfigError(f"open_gap_m and cell_m must be > 0, got {open_gap_m} and {cell_m}")
    return max(1, round(open_gap_m / 2.0 / cell_m) - 1)


@dataclass(frozen=True, kw_only=True)
class ObjectFrame:
    """The object's centre and principal axes on the table, from its height map."""

    centre_xy_m: tuple[float, float]  # centroid of the object cells, table frame
    major_axis_rad: float  # direction of the major axis from +x, in (-π/2, π/2]
    extents_m: tuple[float, float]  # size along the major and the minor axis


def grasp_filters(config: GraspConfig | None = None) -> NDArray[np.float32]:
    """The four filters (4, n, n), one per GRASP_ANGLES_RAD entry, normalised and scaled."""
    cfg = config or GraspConfig()
    d = cfg.finger_offset_cells
    n = 2 * d + 1
    filters = np.zeros((4, n, n), dtype=np.float32)
    # (row, col) steps from the centre to a finger for θ = 0, π/4, π/2, 3π/4.
    steps = ((0, 1), (1, 1), (1, 0), (1, -1))
    for k, (dr, dc) in enumerate(steps):
        filters[k, d, d] = 2.0
        filters[k, d + d * dr, d + d * dc] = -1.0
        filters[k, d - d * dr, d - d * dc] = -1.0
        filters[k] /= np.linalg.norm(filters[k])
        if dr != 0 and dc != 0:
            filters[k] *= cfg.diagonal_scale
    return filters


def filled_grid(heightmap_m: NDArray[np.floating]) -> NDArray[np.float32]:
    """NaN cells (no reading) replaced by the mean of their valid 3×3 neighbours, else 0.

    A cell without a reading is far more often a missed reading next to its neighbours than
    a hole, and filling it with the table level would fake free space for the fingers.
    """
    grid = np.asarray(heightmap_m, dtype=np.float32)
    valid = np.isfinite(grid)
    if valid.all():
        return grid.copy()
    values = np.where(valid, grid, 0.0).astype(np.float32)
    kernel = np.ones((3, 3), dtype=np.float32)
    sums = cv2.filter2D(values, -1, kernel, borderType=cv2.BORDER_CONSTANT)
    counts = cv2.filter2D(valid.astype(np.float32), -1, kernel, borderType=cv2.BORDER_CONSTANT)
    neighbour_mean = np.where(counts > 0, sums / np.maximum(counts, 1.0), 0.0)
    return np.where(valid, grid, neighbour_mean).astype(np.float32)


def _grid(
    heightmap: HeightMap | DepthData,
) -> tuple[NDArray[np.float32], float, tuple[float, float]]:
    grid = np.asarray(heightmap.heightmap_m, dtype=np.float32)
    if grid.ndim != 2:
        raise ConfigError(f"heightmap_m must be (H, W), got shape {grid.shape}")
    return (
        grid,
        float(heightmap.cell_m),
        (float(heightmap.origin_xy_m[0]), float(heightmap.origin_xy_m[1])),
    )


def largest_patch(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The largest 8-connected patch of a mask of raised height-map cells.

    Range noise leaves single raised cells scattered over the table, which would drag a
    centroid and axes (a 3 x 6 cm box measured 20 x 12 cm with them).
    """
    count, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    if count <= 2:
        return mask
    sizes = np.bincount(labels[mask], minlength=count)
    return np.asarray(labels == int(np.argmax(sizes)))


def edge_filled(grid_m: NDArray[np.floating], min_height_m: float) -> NDArray[np.float32]:
    """The height map (H, W) with each cell that has no reading but touches a raised cell
    (8-connected, above min_height_m) set to the highest raised cell it touches; other
    cells as they are.

    The beam returns least from an object's steep, rounded or shiny sides: a lab scan of a
    can rings it with cells without a reading, each partly over it. Left out they would
    shrink the object by a cell on each side, and count as free table under a finger.
    """
    grid = np.asarray(grid_m, dtype=np.float32)
    missing = ~np.isfinite(grid)
    if not missing.any():
        return grid
    with np.errstate(invalid="ignore"):
        raised = np.where(np.isfinite(grid) & (grid > min_height_m), grid, 0.0)
    highest = cv2.dilate(raised.astype(np.float32), np.ones((3, 3), np.uint8))
    return np.where(missing & (highest > min_height_m), highest, grid).astype(np.float32)


def object_cells(grid_m: NDArray[np.floating], min_height_m: float) -> NDArray[np.bool_]:
    """The object's cells of a height map (H, W): the largest patch above min_height_m,
    with the cells without a reading at its edge (edge_filled)."""
    grid = edge_filled(grid_m, min_height_m)
    with np.errstate(invalid="ignore"):
        above = np.isfinite(grid) & (grid > min_height_m)
    return largest_patch(above)


def object_frame(
    heightmap: HeightMap | DepthData, *, config: GraspConfig | None = None, fine: bool = False
) -> ObjectFrame:
    """Centroid and principal axes of the largest patch of cells above min_object_height_m.

    fine=True uses a HeightMap's fine (1 mm) map: sub-degree axes where the 1 cm grid's
    rasterisation costs up to ~2° on a 14 × 5 cm rectangle.
    """
    cfg = config or GraspConfig()
    if fine:
        if not isinstance(heightmap, HeightMap):
            raise ConfigError("fine=True needs a HeightMap (DepthData has no fine map)")
        grid = np.asarray(heightmap.fine_heightmap_m, dtype=np.float32)
        cell_m, origin = heightmap.fine_cell_m, heightmap.fine_origin_xy_m
    else:
        grid, cell_m, origin = _grid(heightmap)
    rows, cols = np.nonzero(object_cells(grid, cfg.min_object_height_m))
    if rows.size == 0:
        raise NoObjectError(
            f"the {grid.shape[0]}x{grid.shape[1]} height map has no cell higher than "
            f"{cfg.min_object_height_m * 1000:.1f} mm above the table: no object to grasp"
        )
    xy = np.stack([origin[0] + cols * cell_m, origin[1] + rows * cell_m], axis=1)
    centre = xy.mean(axis=0)
    offsets = xy - centre
    cov = offsets.T @ offsets / len(xy)
    eigenvalues, eigenvectors = np.linalg.eigh(cov)
    major = eigenvectors[:, int(np.argmax(eigenvalues))]
    angle = math.atan2(float(major[1]), float(major[0]))
    # An axis has no direction: fold into (-π/2, π/2].
    if angle <= -math.pi / 2:
        angle += math.pi
    elif angle > math.pi / 2:
        angle -= math.pi
    axis_major = np.array([math.cos(angle), math.sin(angle)])
    axis_minor = np.array([-axis_major[1], axis_major[0]])
    along, across = offsets @ axis_major, offsets @ axis_minor
    return ObjectFrame(
        centre_xy_m=(float(centre[0]), float(centre[1])),
        major_axis_rad=angle,
        extents_m=(
            float(along.max() - along.min()) + cell_m,
            float(across.max() - across.min()) + cell_m,
        ),
    )


def grasp_scores(
    heightmap: HeightMap | DepthData, *, config: GraspConfig | None = None
) -> NDArray[np.float32]:
    """Filter responses (4, H, W) on the height map, one plane per GRASP_ANGLES_RAD entry.

    Higher = more object under the grasp point and less where the fingers go.
    """
    grid, _, _ = _grid(heightmap)
    filled = filled_grid(grid)
    filters = grasp_filters(config)
    return np.stack(
        [cv2.filter2D(filled, cv2.CV_32F, f, borderType=cv2.BORDER_REPLICATE) for f in filters]
    )


def propose_grasps(
    heightmap: HeightMap | DepthData,
    *,
    config: GraspConfig | None = None,
    max_proposals: int | None = None,
) -> list[GraspProposal]:
    """Crane grasps over the central search window, best first, with priors S = μ, F = 1 − μ.

    μ = (R − min R)/(max R − min R) over every searched arm (see the module docstring).
    Equal scores are ordered by distance to the object's centre, so a uniform bar is
    grasped in its middle. Raises NoObjectError when no cell stands above the table.
    """
    cfg = config or GraspConfig()
    grid, cell_m, origin = _grid(heightmap)
    frame = object_frame(heightmap, config=cfg)
    rows, cols = grid.shape
    if cfg.search_cells > min(rows, cols):
        raise ConfigError(f"search_cells {cfg.search_cells} exceeds the {rows}x{cols} height map")
    r0 = (rows - cfg.search_cells) // 2
    c0 = (cols - cfg.search_cells) // 2
    window = grasp_scores(heightmap, config=cfg)[
        :, r0 : r0 + cfg.search_cells, c0 : c0 + cfg.search_cells
    ]  # (4, S, S)
    low, high = float(window.min()), float(window.max())
    span = high - low
    mu = (window - low) / span if span > 0 else np.full_like(window, 0.5)
    k_idx, r_idx, c_idx = np.meshgrid(
        np.arange(4), np.arange(cfg.search_cells), np.arange(cfg.search_cells), indexing="ij"
    )
    x_m = origin[0] + (c_idx + c0) * cell_m
    y_m = origin[1] + (r_idx + r0) * cell_m
    distance = np.hypot(x_m - frame.centre_xy_m[0], y_m - frame.centre_xy_m[1])
    # Round so float noise in equal responses does not beat the centre tie-break.
    order = np.lexsort((distance.ravel(), -np.round(mu.ravel(), 6)))
    if max_proposals is not None:
        order = order[: max(0, max_proposals)]
    mu_flat, x_flat, y_flat, k_flat = mu.ravel(), x_m.ravel(), y_m.ravel(), k_idx.ravel()
    return [
        GraspProposal(
            x_m=float(x_flat[i]),
            y_m=float(y_flat[i]),
            theta_rad=GRASP_ANGLES_RAD[int(k_flat[i])],
            score=float(mu_flat[i]),
            prior_successes=float(mu_flat[i]),
            prior_failures=float(1.0 - mu_flat[i]),
        )
        for i in order
    ]


@dataclass(frozen=True, kw_only=True)
class _Rect:
    """A rectangle on the table turned by theta_rad: along_m (low, high) along
    (cos θ, sin θ) from centre_xy_m, ±half_across_m across."""

    centre_xy_m: tuple[float, float]
    theta_rad: float
    along_m: tuple[float, float]
    half_across_m: float

    def grown(self, by_m: float) -> _Rect:
        """The rectangle with every side moved out by by_m."""
        low, high = self.along_m
        return dataclasses.replace(
            self, along_m=(low - by_m, high + by_m), half_across_m=self.half_across_m + by_m
        )

    def contains(self, x_m: NDArray[np.float64], y_m: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Which of the points (x, y) (any broadcastable shapes) lie inside."""
        c, s_ = math.cos(self.theta_rad), math.sin(self.theta_rad)
        dx, dy = x_m - self.centre_xy_m[0], y_m - self.centre_xy_m[1]
        along, across = dx * c + dy * s_, -dx * s_ + dy * c
        low, high = self.along_m
        return np.asarray((along >= low) & (along <= high) & (np.abs(across) <= self.half_across_m))


def _between_rect(grasp: GraspProposal, half_span_m: float, half_width_m: float) -> _Rect:
    """What a grasp's fingers close on: half_span_m along its closing axis, half_width_m across."""
    return _Rect(
        centre_xy_m=(grasp.x_m, grasp.y_m),
        theta_rad=grasp.theta_rad,
        along_m=(-half_span_m, half_span_m),
        half_across_m=half_width_m,
    )


def _cells_in(depth: DepthData, rect: _Rect) -> NDArray[np.bool_]:
    """Height-map cells (H, W) whose centre is in rect (at least the nearest cells)."""
    rows, cols = depth.heightmap_m.shape
    ys = depth.origin_xy_m[1] + depth.cell_m * np.arange(rows, dtype=np.float64)
    xs = depth.origin_xy_m[0] + depth.cell_m * np.arange(cols, dtype=np.float64)
    half = depth.cell_m / 2.0
    low, high = rect.along_m
    if high - low < depth.cell_m:
        mid = (low + high) / 2.0
        low, high = min(low, mid - half), max(high, mid + half)
    wide = dataclasses.replace(
        rect, along_m=(low, high), half_across_m=max(rect.half_across_m, half)
    )
    return wide.contains(xs[None, :], ys[:, None])


def _edge_heights(depth: DepthData) -> NDArray[np.float32]:
    """The map's heights (H, W) with the object's edge cells without a reading counted as
    its edge (edge_filled): what stands where, for the fingers."""
    return edge_filled(depth.heightmap_m, GraspConfig().min_object_height_m)


def _cells_max(heights: NDArray[np.float32], depth: DepthData, rect: _Rect) -> float | None:
    """The highest of heights (_edge_heights of depth) in rect (_cells_in); None if none is
    known."""
    values = heights[_cells_in(depth, rect)]
    values = values[np.isfinite(values)]
    return float(values.max()) if len(values) else None


def _raised_patches(depth: DepthData, config: GraspConfig, min_cells: int = 3) -> NDArray[np.bool_]:
    """Cells of the raised 8-connected patches of at least min_cells cells (H, W): the
    object's parts, without the single cells range noise raises on the table."""
    grid = np.asarray(depth.heightmap_m, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        above = np.isfinite(grid) & (grid > config.min_object_height_m)
    count, labels = cv2.connectedComponents(above.astype(np.uint8), connectivity=8)
    sizes = np.bincount(labels[above], minlength=count)
    keep = np.nonzero(sizes >= min_cells)[0]
    return np.isin(labels, keep[keep > 0]) & above


def _points_top(depth: DepthData, rect: _Rect) -> float | None:
    """The second-highest raster point in rect (so one outlier reading does not decide);
    None without points there."""
    cloud = np.asarray(depth.pointcloud_m, dtype=np.float64)
    if not len(cloud):
        return None
    z = np.sort(cloud[rect.contains(cloud[:, 0], cloud[:, 1]), 2])
    z = z[np.isfinite(z)]
    if not len(z):
        return None
    return float(z[-2] if len(z) >= 2 else z[-1])


def top_height_m(
    depth: DepthData | None, grasp: GraspProposal, *, half_span_m: float, half_width_m: float
) -> float | None:
    """The highest height-map value between a grasp's open fingertips; None if unknown.

    The region is the rectangle half_span_m along the closing axis (hand x at θ) and
    half_width_m across it around the model-frame grasp centre: what the fingers will close
    on, not what lies beside them.
    """
    if depth is None:
        return None
    return _cells_max(_edge_heights(depth), depth, _between_rect(grasp, half_span_m, half_width_m))


def _top_between(
    depth: DepthData, heights: NDArray[np.float32], grasp: GraspProposal, fingers: Fingers
) -> float | None:
    """top_height_m between these fingers (Fingers.inner_half_span_m), of heights."""
    rect = _between_rect(grasp, fingers.inner_half_span_m, fingers.width_m / 2)
    return _cells_max(heights, depth, rect)


def finger_clearance_m(
    depth: DepthData,
    grasp: GraspProposal,
    fingers: Fingers,
    *,
    grasp_depth_m: float,
    min_grasp_z_m: float = 0.0,
    margin_m: float = 0.003,
    point_noise_m: float = 0.015,
) -> float | None:
    """How far above the map under either open finger the fingertips stop; None if unknown.

    The fingertips go grasp_depth_m below the top between the fingers (not below
    min_grasp_z_m); each finger's footprint is widened by margin_m for the error of the
    localization. What stands under a finger is the higher of the cells there (centres
    inside) and the raster's points there (within half a cell more, the lines' spacing)
    less point_noise_m (3σ of the IR's noise): a cell only partly over an object averages
    the object down, so at a tall object's edge only the points show it. Negative: a finger
    lands on the object (a jam).
    """
    return _clearance(
        depth,
        _edge_heights(depth),
        grasp,
        fingers,
        grasp_depth_m=grasp_depth_m,
        min_grasp_z_m=min_grasp_z_m,
        margin_m=margin_m,
        point_noise_m=point_noise_m,
    )


def _clearance(
    depth: DepthData,
    heights: NDArray[np.float32],
    grasp: GraspProposal,
    fingers: Fingers,
    *,
    grasp_depth_m: float,
    min_grasp_z_m: float,
    margin_m: float,
    point_noise_m: float = 0.015,
) -> float | None:
    """finger_clearance_m with the map's heights (_edge_heights) worked out once."""
    top = _top_between(depth, heights, grasp, fingers)
    if top is None:
        return None
    z_m = max(min_grasp_z_m, top - grasp_depth_m)
    inner, outer = fingers.open_gap_m / 2.0, fingers.open_gap_m / 2.0 + fingers.thickness_m
    under_m: list[float] = []
    for turn in (0.0, math.pi):
        finger = _Rect(
            centre_xy_m=(grasp.x_m, grasp.y_m),
            theta_rad=grasp.theta_rad + turn,
            along_m=(inner, outer),
            half_across_m=fingers.width_m / 2.0,
        ).grown(margin_m)
        cells = _cells_max(heights, depth, finger)
        # The raster's lines are a cell apart: an edge between two lines is up to half a
        # cell nearer than the nearest line shows it, in any direction the finger turns.
        points = _points_top(depth, finger.grown(depth.cell_m / 2.0))
        if cells is not None:
            under_m.append(cells)
        if points is not None:
            under_m.append(points - point_noise_m)
    # A finger off the map is over the table beyond the scanned area.
    return z_m - (max(under_m) if under_m else 0.0)


def fitting_proposals(
    depth: DepthData,
    fingers: Fingers,
    *,
    grasp_depth_m: float,
    min_grasp_z_m: float = 0.0,
    min_clearance_m: float = -0.003,
    margin_m: float = 0.003,
    min_top_m: float = 0.01,
    min_top_fraction: float = 0.4,
    config: GraspConfig | None = None,
) -> list[GraspProposal]:
    """propose_grasps for these fingers, keeping only grasps whose fingers can reach down.

    The filters' finger cells follow the open gap (finger_offset_cells); a grasp is kept when
    something stands between the fingers (above min_object_height_m) and neither open finger
    comes down on the object (finger_clearance_m >= min_clearance_m, each finger's footprint
    widened by margin_m). "Something" is a cell
    of a raised patch of 3 cells or more: range noise raises single cells on the table. Best
    first; empty when the object is too wide for these fingers everywhere. Each grasp records the fingers' gap.
    """
    base = config or GraspConfig()
    cfg = GraspConfig(
        search_cells=base.search_cells,
        diagonal_scale=base.diagonal_scale,
        finger_offset_cells=finger_offset_cells(fingers.open_gap_m, depth.cell_m),
        min_object_height_m=base.min_object_height_m,
    )
    patches = _raised_patches(depth, cfg)
    if not patches.any():
        return []
    low_top_m = max(min_top_m, min_top_fraction * float(np.nanmax(depth.heightmap_m[patches])))
    heights = _edge_heights(depth)
    kept: list[GraspProposal] = []
    for grasp in propose_grasps(depth, config=cfg):
        between = _cells_in(
            depth, _between_rect(grasp, fingers.inner_half_span_m, fingers.width_m / 2.0)
        )
        if not np.any(patches & between):  # nothing but table (or a noise cell) there
            continue
        top = _top_between(depth, heights, grasp, fingers)
        if top is None or top < low_top_m:
            continue
        clearance = _clearance(
            depth,
            heights,
            grasp,
            fingers,
            grasp_depth_m=grasp_depth_m,
            min_grasp_z_m=min_grasp_z_m,
            margin_m=margin_m,
        )
        if clearance is not None and clearance >= min_clearance_m:
            kept.append(dataclasses.replace(grasp, finger_gap_m=fingers.gap_m))
    return kept
