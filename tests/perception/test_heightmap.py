"""IR height maps: fine accumulation, coarse reduction, grid conventions, noise robustness."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from moc.errors import ConfigError, NoObjectError
from moc.model import DepthData
from moc.perception.heightmap import (
    HeightMap,
    accumulate_heightmap,
    footprint_centre_xy_m,
    heightmap_to_points,
)

CENTRE_XY_M = (0.0317, -0.0452)


def raster(
    height_fn: object, *, noise_m: float = 0.0, seed: int = 0, step_m: float = 0.0007
) -> NDArray[np.float64]:
    """IR raster points (N, 3): lines along x every 1 cm, a reading every step_m along them."""
    rng = np.random.default_rng(seed)
    cx, cy = CENTRE_XY_M
    xs = np.arange(cx - 0.105, cx + 0.105, step_m)
    ys = np.arange(cy - 0.1, cy + 0.101, 0.01)
    xx, yy = np.meshgrid(xs, ys)
    zz = height_fn(xx, yy) + rng.normal(0.0, noise_m, xx.shape)  # type: ignore[operator]
    return np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=1)


def block(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """A 3.2 cm (x) × 1.2 cm (y) block, 30 mm high, 3 cm to +x of the map centre."""
    inside = (np.abs(x - CENTRE_XY_M[0] - 0.03) < 0.016) & (np.abs(y - CENTRE_XY_M[1]) < 0.006)
    return np.where(inside, 0.03, 0.0)


def test_grid_geometry_matches_depth_data_convention() -> None:
    hmap = accumulate_heightmap(raster(block), centre_xy_m=CENTRE_XY_M)
    assert hmap.heightmap_m.shape == (21, 21) and hmap.heightmap_m.dtype == np.float32
    assert hmap.fine_heightmap_m.shape == (210, 210)
    # Cell (10, 10) is centred on the requested centre; cell (0, 0) 10 cells lower in x and y.
    assert hmap.origin_xy_m == pytest.approx((CENTRE_XY_M[0] - 0.1, CENTRE_XY_M[1] - 0.1))
    assert hmap.fine_origin_xy_m == pytest.approx(
        (CENTRE_XY_M[0] - 0.105 + 0.0005, CENTRE_XY_M[1] - 0.105 + 0.0005)
    )
    # Rows run along +y, columns along +x: the block is on row 10, columns 12..14 (x + 2..4 cm).
    high = np.argwhere(hmap.heightmap_m > 0.015)
    assert high.tolist() == [[10, 12], [10, 13], [10, 14]]
    xx, yy = hmap.cell_centres_xy_m()
    assert xx[0, 13] == pytest.approx(CENTRE_XY_M[0] + 0.03)
    assert yy[12, 0] == pytest.approx(CENTRE_XY_M[1] + 0.02)
    depth = hmap.to_depth_data()
    assert isinstance(depth, DepthData) and depth.origin_xy_m == pytest.approx(hmap.origin_xy_m)
    assert np.array_equal(depth.heightmap_m, hmap.heightmap_m, equal_nan=True)
    assert hmap.readings.sum() == len(raster(block))


@pytest.mark.parametrize("statistic", ["median", "mean"])
def test_sensor_noise_averages_out(statistic: str) -> None:
    truth = accumulate_heightmap(raster(block), centre_xy_m=CENTRE_XY_M).heightmap_m
    noisy = accumulate_heightmap(
        raster(block, noise_m=0.005, seed=3), centre_xy_m=CENTRE_XY_M, statistic=statistic
    ).heightmap_m
    # One raster line per cell row, ~14 readings per cell: σ 5 mm → ~1.5 mm per cell.
    error_m = np.abs(noisy - truth)
    assert float(np.median(error_m)) < 0.0015
    assert float(np.percentile(error_m, 95)) < 0.004
    interior = noisy[10, 12:15]  # cells fully on the block
    assert np.all(np.abs(interior - 0.03) < 0.004)


def test_missing_readings_are_nan_and_outside_points_ignored() -> None:
    points = raster(block)
    points = points[points[:, 1] < CENTRE_XY_M[1] + 0.045]  # the raster stopped early
    extra = np.array([[5.0, 5.0, 1.0], [np.nan, 0.0, 0.0]])  # far away, and a broken reading
    hmap = accumulate_heightmap(np.vstack([points, extra]), centre_xy_m=CENTRE_XY_M)
    assert np.all(np.isnan(hmap.heightmap_m[15:]))  # rows with y > centre + 4.5 cm
    assert np.all(np.isfinite(hmap.heightmap_m[:15]))
    assert np.isnan(hmap.fine_heightmap_m[0, 1])  # between raster lines: no reading
    cloud = heightmap_to_points(hmap)
    assert cloud.shape == (15 * 21, 3) and cloud.dtype == np.float32
    assert np.all(cloud[:, 1] < CENTRE_XY_M[1] + 0.046)


def test_points_round_trip_through_cells() -> None:
    hmap = accumulate_heightmap(raster(block), centre_xy_m=CENTRE_XY_M)
    cloud = heightmap_to_points(hmap)
    again = accumulate_heightmap(cloud, centre_xy_m=CENTRE_XY_M)
    assert np.allclose(again.heightmap_m, hmap.heightmap_m, atol=1e-6, equal_nan=True)
    fine = heightmap_to_points(hmap, fine=True)
    assert len(fine) == int(np.isfinite(hmap.fine_heightmap_m).sum())
    assert float(fine[:, 2].max()) == pytest.approx(0.03)
    with pytest.raises(ConfigError, match="needs a HeightMap"):
        heightmap_to_points(hmap.to_depth_data(), fine=True)
    assert isinstance(hmap, HeightMap)


def test_bad_arguments_are_named() -> None:
    with pytest.raises(ConfigError, match="whole multiple"):
        accumulate_heightmap(raster(block), centre_xy_m=CENTRE_XY_M, fine_cell_m=0.003)
    with pytest.raises(ConfigError, match=r"\(N, 3\)"):
        accumulate_heightmap(np.zeros((4, 2)), centre_xy_m=CENTRE_XY_M)
    with pytest.raises(ConfigError, match="valid choices: mean, median"):
        accumulate_heightmap(raster(block), centre_xy_m=CENTRE_XY_M, statistic="mode")


def test_footprint_centre_finds_the_block() -> None:
    # A block in the middle of a raster row: y is on the row, x within a reading or so.
    hmap = accumulate_heightmap(raster(block, noise_m=0.002, seed=1), centre_xy_m=CENTRE_XY_M)
    fine_xy = footprint_centre_xy_m(hmap, min_height_m=0.015)
    assert fine_xy[0] == pytest.approx(CENTRE_XY_M[0] + 0.03, abs=0.0007)
    assert fine_xy[1] == pytest.approx(CENTRE_XY_M[1], abs=0.0007)
    coarse_xy = footprint_centre_xy_m(hmap, min_height_m=0.015, fine=False)
    assert coarse_xy == pytest.approx((CENTRE_XY_M[0] + 0.03, CENTRE_XY_M[1]), abs=0.001)
    # Shifting every reading shifts the footprint by as much.
    shifted = raster(block) + np.array([0.004, -0.003, 0.0])
    moved = footprint_centre_xy_m(accumulate_heightmap(shifted, centre_xy_m=CENTRE_XY_M))
    assert moved[0] - fine_xy[0] == pytest.approx(0.004, abs=0.0007)
    assert moved[1] == pytest.approx(CENTRE_XY_M[1] - 0.003, abs=0.0007)
    with pytest.raises(NoObjectError, match=r"0\.05 m above"):
        footprint_centre_xy_m(hmap, min_height_m=0.05)
