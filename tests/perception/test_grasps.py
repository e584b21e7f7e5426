"""Crane-grasp proposals and object frames on synthetic height maps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import NDArray

from moc.errors import NoObjectError
from moc.model import DepthData, GraspProposal
from moc.perception.grasps import (
    GRASP_ANGLES_RAD,
    GraspConfig,
    grasp_filters,
    grasp_scores,
    object_frame,
    propose_grasps,
)
from moc.perception.heightmap import accumulate_heightmap

CENTRE_XY_M = (0.05, -0.1)


def depth(grid_m: NDArray[np.floating]) -> DepthData:
    """A 1 cm DepthData whose centre cell (10, 10) sits at CENTRE_XY_M."""
    rows, cols = grid_m.shape
    origin = (CENTRE_XY_M[0] - (cols // 2) * 0.01, CENTRE_XY_M[1] - (rows // 2) * 0.01)
    return DepthData(heightmap_m=np.asarray(grid_m, np.float32), cell_m=0.01, origin_xy_m=origin)


def dense_points(height_fn: object, step_m: float = 0.001) -> NDArray[np.float64]:
    cx, cy = CENTRE_XY_M
    axis = np.arange(-0.105, 0.105, step_m) + step_m / 2
    xx, yy = np.meshgrid(cx + axis, cy + axis)
    zz = height_fn(xx, yy)  # type: ignore[operator]
    return np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=1)


def test_filters_are_the_reference_ones() -> None:
    filters = grasp_filters()
    assert filters.shape == (4, 3, 3)
    s6 = math.sqrt(6.0)
    expected = [
        np.array([[0, 0, 0], [-1, 2, -1], [0, 0, 0]]) / s6,  # θ = 0: fingers along ±x
        0.6 * np.array([[-1, 0, 0], [0, 2, 0], [0, 0, -1]]) / s6,  # θ = π/4
        np.array([[0, -1, 0], [0, 2, 0], [0, -1, 0]]) / s6,  # θ = π/2: fingers along ±y
        0.6 * np.array([[0, 0, -1], [0, 2, 0], [-1, 0, 0]]) / s6,  # θ = 3π/4
    ]
    for got, want in zip(filters, expected, strict=True):
        assert np.allclose(got, want, atol=1e-6)
    assert np.allclose(GRASP_ANGLES_RAD, [0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4])


def test_object_under_centre_free_fingers_scores_highest() -> None:
    """The height-map sign: a 1-cell bump with table where the fingers go gets μ = 1."""
    grid = np.zeros((21, 21), np.float32)
    grid[10, 10] = 0.03
    proposals = propose_grasps(depth(grid))
    assert len(proposals) == 15 * 15 * 4
    best = proposals[0]
    assert (best.x_m, best.y_m) == pytest.approx(CENTRE_XY_M)
    assert best.score == pytest.approx(1.0)
    # The finger cells of the bump are the worst: object under a finger, table under the centre.
    worst = proposals[-1]
    assert worst.score == pytest.approx(0.0)
    assert math.hypot(worst.x_m - CENTRE_XY_M[0], worst.y_m - CENTRE_XY_M[1]) == pytest.approx(0.01)
    # A pit (a hole below the table) is the opposite and never beats the bump.
    scores = grasp_scores(depth(grid))
    assert scores[:, 10, 10].min() > 0
    assert scores[0, 10, 11] < 0 and scores[2, 11, 10] < 0 and scores[1, 11, 11] < 0
    for p in proposals:
        assert isinstance(p, GraspProposal)
        assert p.prior_successes == pytest.approx(p.score)
        assert p.prior_failures == pytest.approx(1.0 - p.score)
    assert [p.score for p in proposals] == sorted((p.score for p in proposals), reverse=True)


def test_thin_bar_along_x_is_grasped_across_at_its_middle() -> None:
    def bar(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        along = np.abs(x - CENTRE_XY_M[0]) < 0.06  # 12 cm long in x
        across = np.abs(y - CENTRE_XY_M[1]) < 0.005  # 1 cm wide in y
        return np.where(along & across, 0.02, 0.0)

    hmap = accumulate_heightmap(dense_points(bar), centre_xy_m=CENTRE_XY_M)
    proposals = propose_grasps(hmap)
    best = proposals[0]
    # Fingers close along hand x = (cos θ, sin θ): across a bar lying along x means θ = π/2.
    assert best.theta_rad == pytest.approx(math.pi / 2)
    assert best.y_m == pytest.approx(CENTRE_XY_M[1], abs=1e-9)
    assert best.x_m == pytest.approx(CENTRE_XY_M[0], abs=1e-9)  # the tie-break: the middle
    top = [p for p in proposals if p.score > 0.99]
    assert len(top) >= 9 and all(p.theta_rad == pytest.approx(math.pi / 2) for p in top)
    assert all(abs(p.y_m - CENTRE_XY_M[1]) < 1e-9 for p in top)
    # Closing along the bar (θ = 0) is far worse.
    along = max(p.score for p in proposals if p.theta_rad == 0.0)
    assert along < 0.6


def test_noisy_bar_still_closes_across() -> None:
    rng = np.random.default_rng(5)

    def bar(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        on = (np.abs(x - CENTRE_XY_M[0]) < 0.06) & (np.abs(y - CENTRE_XY_M[1]) < 0.005)
        return np.where(on, 0.02, 0.0) + rng.normal(0.0, 0.005, x.shape)

    points = dense_points(bar)
    in_cells = (points[:, 1] - CENTRE_XY_M[1]) / 0.01
    points = points[np.abs(in_cells - np.round(in_cells)) < 0.06]  # lines through cell centres
    hmap = accumulate_heightmap(points, centre_xy_m=CENTRE_XY_M)  # 1 cm raster lines, σ 5 mm
    for p in propose_grasps(hmap, max_proposals=5):
        assert p.theta_rad == pytest.approx(math.pi / 2)
        assert abs(p.y_m - CENTRE_XY_M[1]) < 1e-9 and abs(p.x_m - CENTRE_XY_M[0]) < 0.06


def test_off_grid_box_is_grasped_near_its_centre() -> None:
    box_xy = (CENTRE_XY_M[0] + 0.0234, CENTRE_XY_M[1] - 0.0163)

    def box(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        on = (np.abs(x - box_xy[0]) < 0.009) & (np.abs(y - box_xy[1]) < 0.009)
        return np.where(on, 0.04, 0.0)

    hmap = accumulate_heightmap(dense_points(box), centre_xy_m=CENTRE_XY_M, statistic="mean")
    best = propose_grasps(hmap)[0]
    assert math.hypot(best.x_m - box_xy[0], best.y_m - box_xy[1]) < 0.0075  # the nearest cell
    frame = object_frame(hmap, fine=True)
    assert frame.centre_xy_m == pytest.approx(box_xy, abs=0.001)

    # A 3 cm box: the reference 3×3 filters prefer its edges; fingers 2 cells out centre it.
    def wide(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        on = (np.abs(x - box_xy[0]) < 0.015) & (np.abs(y - box_xy[1]) < 0.015)
        return np.where(on, 0.04, 0.0)

    hmap = accumulate_heightmap(dense_points(wide), centre_xy_m=CENTRE_XY_M, statistic="mean")
    best = propose_grasps(hmap, config=GraspConfig(finger_offset_cells=2))[0]
    assert math.hypot(best.x_m - box_xy[0], best.y_m - box_xy[1]) < 0.0075


def test_empty_map_is_a_clear_error() -> None:
    with pytest.raises(NoObjectError, match=r"no cell higher than 5\.0 mm"):
        propose_grasps(depth(np.zeros((21, 21))))
    with pytest.raises(NoObjectError, match="no object to grasp"):
        object_frame(depth(np.full((21, 21), np.nan)))


def test_nan_cells_are_filled_from_neighbours_not_treated_as_table() -> None:
    grid = np.zeros((21, 21), np.float32)
    grid[10, 4:17] = 0.02  # bar along x
    grid[10, 10] = np.nan  # a missed reading in its middle
    grid[0:3, :] = np.nan  # a raster line that never happened
    proposals = propose_grasps(depth(grid))
    assert all(np.isfinite(p.score) for p in proposals)
    best = proposals[0]
    assert best.theta_rad == pytest.approx(math.pi / 2) and best.y_m == pytest.approx(
        CENTRE_XY_M[1]
    )
    # The hole is filled with its neighbours' mean (2/3 of the bar height): still a grasp
    # across the bar, not "table under the centre".
    at_hole = grasp_scores(depth(grid))[2, 10, 10]
    assert at_hole > 0


@pytest.mark.parametrize("angle_deg", [-73.0, -30.0, 0.0, 17.0, 45.0, 62.0, 89.0])
def test_object_frame_recovers_a_rotated_rectangle(angle_deg: float) -> None:
    angle = math.radians(angle_deg)
    centre = (CENTRE_XY_M[0] + 0.0041, CENTRE_XY_M[1] - 0.0063)

    def rect(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        u = (x - centre[0]) * math.cos(angle) + (y - centre[1]) * math.sin(angle)
        v = -(x - centre[0]) * math.sin(angle) + (y - centre[1]) * math.cos(angle)
        return np.where((np.abs(u) < 0.07) & (np.abs(v) < 0.025), 0.03, 0.0)

    hmap = accumulate_heightmap(dense_points(rect), centre_xy_m=CENTRE_XY_M)
    # The 1 mm fine map gives the axis within 2° (in fact 0.5°); the 1 cm grid's
    # rasterisation costs up to ~2.5° on this 14 × 5 cm rectangle.
    for fine, max_error_deg, max_offset_m in ((True, 0.5, 0.001), (False, 2.5, 0.005)):
        frame = object_frame(hmap, fine=fine)
        error_deg = (math.degrees(frame.major_axis_rad) - angle_deg + 90.0) % 180.0 - 90.0
        assert abs(error_deg) < max_error_deg, (fine, frame)
        assert -math.pi / 2 < frame.major_axis_rad <= math.pi / 2
        assert frame.centre_xy_m == pytest.approx(centre, abs=max_offset_m)
        assert frame.extents_m[0] == pytest.approx(0.14, abs=0.015)
        assert frame.extents_m[1] == pytest.approx(0.05, abs=0.015)
