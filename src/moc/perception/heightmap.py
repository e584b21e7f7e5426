"""Height maps from IR range readings: a fine map of readings averaged down to a coarse grid.

Grid convention (the same as moc.model.DepthData and docs/model-format.md): row index i runs
along table +y, column index j along table +x, and cell (i, j) has its centre at table
(x, y) = origin_xy_m + (j, i) · cell_m. Heights are metres above the table (z = 0), NaN where
no reading fell. The reference system accumulated readings into a 1 mm map and averaged it to
21 × 21 cells of 1 cm; that is the default here.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError, NoObjectError
from moc.model import DepthData

__all__ = [
    "COARSE_STATISTICS",
    "HeightMap",
    "accumulate_heightmap",
    "footprint_centre_xy_m",
    "heightmap_to_points",
]


@dataclass(frozen=True, kw_only=True)
class HeightMap:
    """A coarse height map with the fine map it was averaged from, both on table-frame grids.

    Cell (i, j) of either map is centred at origin + (j, i) · cell size (row along +y).
    """

    heightmap_m: NDArray[np.float32]  # (cells, cells) metres above the table; NaN = no reading
    cell_m: float
    origin_xy_m: tuple[float, float]  # table (x, y) of the centre of coarse cell (0, 0)
    fine_heightmap_m: NDArray[np.float32]  # (cells·k, cells·k), k = cell_m / fine_cell_m
    fine_cell_m: float
    fine_origin_xy_m: tuple[float, float]  # table (x, y) of the centre of fine cell (0, 0)
    readings: NDArray[np.int32]  # (cells, cells) number of readings per coarse cell

    def cell_centres_xy_m(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Table x and y (each (cells, cells)) of every coarse cell's centre."""
        rows, cols = self.heightmap_m.shape
        y_m = self.origin_xy_m[1] + np.arange(rows) * self.cell_m
        x_m = self.origin_xy_m[0] + np.arange(cols) * self.cell_m
        xx, yy = np.meshgrid(x_m, y_m)
        return xx, yy

    def to_depth_data(self, pointcloud_m: NDArray[np.float32] | None = None) -> DepthData:
        """The model-format DepthData of the coarse map, with an optional point cloud (N, 3)."""
        if pointcloud_m is None:
            return DepthData(
                heightmap_m=self.heightmap_m.copy(),
                cell_m=self.cell_m,
                origin_xy_m=self.origin_xy_m,
            )
        return DepthData(
            heightmap_m=self.heightmap_m.copy(),
            cell_m=self.cell_m,
            origin_xy_m=self.origin_xy_m,
            pointcloud_m=np.asarray(pointcloud_m, dtype=np.float32).reshape(-1, 3),
        )


def _block_mean(blocks: NDArray[np.float64]) -> NDArray[np.float64]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN blocks stay NaN
        return np.asarray(np.nanmean(blocks, axis=-1))


def _block_median(blocks: NDArray[np.float64]) -> NDArray[np.float64]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.asarray(np.nanmedian(blocks, axis=-1))


# Registry: how the fine cells inside one coarse cell are combined.
COARSE_STATISTICS: dict[str, Callable[[NDArray[np.float64]], NDArray[np.float64]]] = {
    "mean": _block_mean,
    "median": _block_median,
}


def accumulate_heightmap(
    points_table_m: NDArray[np.floating],
    *,
    centre_xy_m: tuple[float, float],
    cells: int = 21,
    cell_m: float = 0.01,
    fine_cell_m: float = 0.001,
    statistic: str = "median",
) -> HeightMap:
    """Bin IR points (N, 3) in the table frame into a fine map, then reduce it to cells × cells.

    Each fine cell holds the mean of the readings that fell in it (the sensor's 5 mm noise
    averages down); each coarse cell is the `statistic` ("median" by default: robust to the
    mixed readings where the beam grazes an object's rim, or "mean") of its fine cells that
    have readings. The coarse grid is centred on centre_xy_m; points outside it and
    non-finite points are ignored.
    """
    if statistic not in COARSE_STATISTICS:
        raise ConfigError(
            f"unknown statistic {statistic!r}; valid choices: {', '.join(COARSE_STATISTICS)}"
        )
    if cells < 1:
        raise ConfigError(f"cells must be >= 1, got {cells}")
    if not (cell_m > 0 and fine_cell_m > 0):
        raise ConfigError(f"cell_m and fine_cell_m must be > 0, got {cell_m}, {fine_cell_m}")
    ratio = cell_m / fine_cell_m
    k = round(ratio)
    if k < 1 or abs(ratio - k) > 1e-6 * ratio:
        raise ConfigError(
            f"cell_m ({cell_m}) must be a whole multiple of fine_cell_m ({fine_cell_m})"
        )
    points = np.asarray(points_table_m, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ConfigError(f"points_table_m must be (N, 3), got shape {points.shape}")
    points = points[np.all(np.isfinite(points), axis=1)]
    n_fine = cells * k
    # Lower-left corner of the whole grid, table frame.
    corner_x = float(centre_xy_m[0]) - cells * cell_m / 2.0
    corner_y = float(centre_xy_m[1]) - cells * cell_m / 2.0
    col = np.floor((points[:, 0] - corner_x) / fine_cell_m).astype(np.int64)
    row = np.floor((points[:, 1] - corner_y) / fine_cell_m).astype(np.int64)
    inside = (col >= 0) & (col < n_fine) & (row >= 0) & (row < n_fine)
    flat = row[inside] * n_fine + col[inside]
    z_m = points[inside, 2]
    count = np.bincount(flat, minlength=n_fine * n_fine)
    total = np.bincount(flat, weights=z_m, minlength=n_fine * n_fine)
    fine = np.full(n_fine * n_fine, np.nan)
    hit = count > 0
    fine[hit] = total[hit] / count[hit]
    fine_map = fine.reshape(n_fine, n_fine)
    # (cells, k, cells, k) -> (cells, cells, k·k): the fine cells of each coarse cell.
    blocks = fine_map.reshape(cells, k, cells, k).transpose(0, 2, 1, 3).reshape(cells, cells, -1)
    coarse = COARSE_STATISTICS[statistic](blocks)
    readings = count.reshape(cells, k, cells, k).sum(axis=(1, 3)).astype(np.int32)
    return HeightMap(
        heightmap_m=coarse.astype(np.float32),
        cell_m=float(cell_m),
        origin_xy_m=(corner_x + cell_m / 2.0, corner_y + cell_m / 2.0),
        fine_heightmap_m=fine_map.astype(np.float32),
        fine_cell_m=float(fine_cell_m),
        fine_origin_xy_m=(corner_x + fine_cell_m / 2.0, corner_y + fine_cell_m / 2.0),
        readings=readings,
    )


def _grid(
    heightmap: HeightMap | DepthData, fine: bool
) -> tuple[NDArray[np.float32], float, tuple[float, float]]:
    """(grid (H, W) m, cell side m, origin xy m) of the coarse or, with fine, the 1 mm map."""
    if not fine:
        return heightmap.heightmap_m, heightmap.cell_m, heightmap.origin_xy_m
    if not isinstance(heightmap, HeightMap):
        raise ConfigError("fine=True needs a HeightMap (DepthData has no fine map)")
    return heightmap.fine_heightmap_m, heightmap.fine_cell_m, heightmap.fine_origin_xy_m


def heightmap_to_points(
    heightmap: HeightMap | DepthData, *, fine: bool = False
) -> NDArray[np.float32]:
    """Points (M, 3) float32 in the table frame at the centres of the cells with a reading.

    fine=True uses a HeightMap's fine map instead of the coarse one.
    """
    grid, cell, origin = _grid(heightmap, fine)
    rows, cols = np.nonzero(np.isfinite(grid))
    return np.stack(
        [origin[0] + cols * cell, origin[1] + rows * cell, grid[rows, cols]], axis=1
    ).astype(np.float32)


def footprint_centre_xy_m(
    heightmap: HeightMap, *, min_height_m: float = 0.01, fine: bool = True
) -> tuple[float, float]:
    """Table (x, y) of the centroid of the cells at least min_height_m above the table.

    fine=True (default) uses the fine map: a 1 mm grid places the footprint to a fraction
    of a millimetre. Raises NoObjectError when no cell is that high.
    """
    grid, cell, origin = _grid(heightmap, fine)
    with np.errstate(invalid="ignore"):
        rows, cols = np.nonzero(grid >= min_height_m)
    if len(rows) == 0:
        raise NoObjectError(f"no cell of the height map stands {min_height_m} m above the table")
    return (
        float(origin[0] + cols.mean() * cell),
        float(origin[1] + rows.mean() * cell),
    )
