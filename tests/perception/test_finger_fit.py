"""Which grasps fit around an object for a given finger gap, from a raster-scanned height map."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from numpy.typing import NDArray

from moc.errors import ConfigError, NoGraspError
from moc.model import DepthData, GraspProposal
from moc.perception.grasp_quality import grasp_quality
from moc.perception.grasps import (
    edge_filled,
    finger_clearance_m,
    finger_offset_cells,
    fitting_proposals,
    object_cells,
    object_frame,
    top_height_m,
)
from moc.perception.heightmap import accumulate_heightmap
from moc.tasks.fingers import fit_fingers
from moc.tasks.pick import PickConfig
from moc.types import Fingers

CENTRE_XY_M = (0.4, -0.1)
NARROW = Fingers()  # Baxter's innermost slot: 5-49 mm
WIDE = Fingers(closed_gap_m=0.043, open_gap_m=0.087)  # two slots further out
HeightFn = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]


def raster_depth(height_fn: HeightFn, *, noise_m: float = 0.0, seed: int = 0) -> DepthData:
    """A DepthData as the basic scan makes it: IR lines 1 cm apart along x, a reading per mm."""
    cx, cy = CENTRE_XY_M
    along = np.arange(-0.105, 0.105, 0.001)
    lines = np.arange(-0.10, 0.1001, 0.01)
    xx, yy = np.meshgrid(cx + along, cy + lines)
    zz = height_fn(xx - cx, yy - cy)
    zz = zz + np.random.default_rng(seed).normal(0.0, noise_m, zz.shape)
    points = np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=1)
    hmap = accumulate_heightmap(points, centre_xy_m=CENTRE_XY_M)
    return hmap.to_depth_data(points.astype(np.float32))


def disc(radius_m: float, height_m: float) -> HeightFn:
    """An upright cylinder (a can) centred on the map."""
    return lambda x, y: np.where(np.hypot(x, y) <= radius_m, height_m, 0.0)


def box(width_x_m: float, length_y_m: float, height_m: float) -> HeightFn:
    """An axis-aligned box centred on the map."""
    return lambda x, y: np.where(
        (np.abs(x) <= width_x_m / 2) & (np.abs(y) <= length_y_m / 2), height_m, 0.0
    )


def ring(outer_m: float, wall_m: float, height_m: float) -> HeightFn:
    """A cup: a thin wall around a floor 5 mm high."""

    def height(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        r = np.hypot(x, y)
        return np.where(r <= outer_m - wall_m, 0.005, np.where(r <= outer_m, height_m, 0.0))

    return height


def test_filter_offset_follows_the_open_gap() -> None:
    assert finger_offset_cells(0.049, 0.01) == 1  # the reference's 3x3 filters
    assert finger_offset_cells(0.068, 0.01) == 2
    assert finger_offset_cells(0.087, 0.01) == 3
    with pytest.raises(ConfigError):
        finger_offset_cells(0.0, 0.01)
    with pytest.raises(ConfigError, match="closed_gap_m < open_gap_m"):
        Fingers(closed_gap_m=0.05, open_gap_m=0.04)


def test_a_narrow_box_fits_the_narrow_fingers_across_its_short_side() -> None:
    depth = raster_depth(box(0.03, 0.06, 0.05), noise_m=0.005)
    grasps = fitting_proposals(depth, NARROW, grasp_depth_m=0.025)
    assert grasps, "a 3 cm wide box must fit a 4.9 cm opening"
    for grasp in grasps:
        assert grasp.finger_gap_m == NARROW.gap_m
        # Across the 3 cm side (closing along x), near the box's middle: never the long side.
        assert min(grasp.theta_rad % math.pi, math.pi - grasp.theta_rad % math.pi) < 0.8
        assert abs(grasp.x_m - CENTRE_XY_M[0]) <= 0.011
    across = [g for g in grasps if g.theta_rad == 0.0]
    assert across, "straight across the short side fits"
    clearance = finger_clearance_m(depth, across[0], NARROW, grasp_depth_m=0.025)
    assert clearance is not None and clearance > 0.0


def test_a_can_wider_than_the_opening_only_fits_wider_fingers() -> None:
    depth = raster_depth(disc(0.033, 0.10), noise_m=0.005)
    assert fitting_proposals(depth, NARROW, grasp_depth_m=0.025) == []
    wide = fitting_proposals(depth, WIDE, grasp_depth_m=0.025)
    assert wide, "a 6.6 cm can must fit an 8.7 cm opening"
    centre = np.array(CENTRE_XY_M)
    assert any(np.hypot(*(np.array([g.x_m, g.y_m]) - centre)) <= 0.011 for g in wide)
    assert all(g.finger_gap_m == WIDE.gap_m for g in wide)


def test_the_edge_of_a_tall_object_between_raster_lines_blocks_a_finger() -> None:
    """The cells average a partly covered cell down; the points a line away still show it."""
    depth = raster_depth(disc(0.033, 0.10))
    grasps = fitting_proposals(depth, NARROW, grasp_depth_m=0.025, min_top_fraction=0.0)
    assert grasps == []


def test_a_cup_is_taken_by_its_wall_with_narrow_fingers() -> None:
    depth = raster_depth(ring(0.04, 0.004, 0.09), noise_m=0.005)
    grasps = fitting_proposals(depth, NARROW, grasp_depth_m=0.025)
    assert grasps
    r = math.hypot(grasps[0].x_m - CENTRE_XY_M[0], grasps[0].y_m - CENTRE_XY_M[1])
    assert 0.025 <= r <= 0.05  # on the wall, one finger inside the cup, one outside


def test_range_noise_on_an_empty_table_is_not_something_to_grasp() -> None:
    depth = raster_depth(lambda x, y: 0.0 * x + 0.002 * (np.hypot(x, y) < 0.006), noise_m=0.005)
    assert fitting_proposals(depth, NARROW, grasp_depth_m=0.025) == []


def test_fit_fingers_puts_first_the_setting_whose_grasp_holds() -> None:
    # A 3 cm cube stops fingers closing to 4.3 cm short of nothing: only the narrow ones hold.
    cube = raster_depth(box(0.03, 0.03, 0.05), noise_m=0.005)
    assert next(name for name, _ in fit_fingers(cube, {"wide": WIDE, "narrow": NARROW})) == (
        "narrow"
    )
    # The same fingers take a 3 x 6 cm box along its 6 cm side, through its middle.
    ((_, along),) = fit_fingers(raster_depth(box(0.03, 0.06, 0.05), noise_m=0.005), {"w": WIDE})
    assert along[0].theta_rad == pytest.approx(math.pi / 2)
    assert math.hypot(along[0].x_m - CENTRE_XY_M[0], along[0].y_m - CENTRE_XY_M[1]) <= 0.011
    can_depth = raster_depth(disc(0.033, 0.10), noise_m=0.005)
    assert [name for name, _ in fit_fingers(can_depth, {"wide": WIDE, "narrow": NARROW})] == [
        "wide"
    ]
    # Within a setting, the grasps with room beside the fingers come first, and of those the
    # one through the can's axis, not the rim the filter scores highest.
    ((_, grasps),) = fit_fingers(can_depth, {"wide": WIDE})
    roomy = fitting_proposals(
        can_depth, WIDE, grasp_depth_m=0.025, margin_m=PickConfig().comfort_margin_m
    )

    def where(gs: list[GraspProposal]) -> list[tuple[float, float, float]]:
        return sorted((g.x_m, g.y_m, g.theta_rad) for g in gs)

    # (The filter's grasps; the centroid's own along the axes, _axis_grasps, come after.)
    listed = set(where(fitting_proposals(can_depth, WIDE, grasp_depth_m=0.025)))
    of_filter = [g for g in grasps if where([g])[0] in listed]
    assert roomy and where(of_filter[: len(roomy)]) == where(roomy) and len(grasps) > len(roomy)
    assert math.hypot(grasps[0].x_m - CENTRE_XY_M[0], grasps[0].y_m - CENTRE_XY_M[1]) <= 0.006
    rim = max(roomy, key=lambda g: g.score)
    assert math.hypot(rim.x_m - CENTRE_XY_M[0], rim.y_m - CENTRE_XY_M[1]) > 0.015
    slab = raster_depth(box(0.3, 0.3, 0.05), noise_m=0.005)  # wider than the scanned map
    with pytest.raises(NoGraspError, match=r"narrow \(opens 4\.9 cm\).*wide \(opens 8\.7 cm\)"):
        fit_fingers(slab, {"narrow": NARROW, "wide": WIDE})


def test_equal_settings_take_the_narrowest_closing_and_flat_objects_the_filters_order() -> None:
    # Both settings hold a 4 cm cube through its middle with room: the one closing further
    # comes first, whichever order they are offered in.
    cube = raster_depth(box(0.04, 0.04, 0.06), noise_m=0.003)
    far = Fingers(closed_gap_m=0.005, open_gap_m=0.09)
    near = Fingers(closed_gap_m=0.015, open_gap_m=0.09)
    for options in ({"near": near, "far": far}, {"far": far, "near": near}):
        assert next(name for name, _ in fit_fingers(cube, options)) == "far"
    # A 1.5 cm tall slab is grasped at the table, where the map cannot resolve its section:
    # the fitting grasps stay in the filter's order, roomy first.
    slab = raster_depth(box(0.02, 0.08, 0.015), noise_m=0.003)
    ((_, grasps),) = fit_fingers(slab, {"narrow": NARROW})
    cfg = PickConfig()
    roomy = fitting_proposals(
        slab,
        NARROW,
        grasp_depth_m=cfg.grasp_depth_m,
        min_grasp_z_m=cfg.min_grasp_z_m,
        margin_m=cfg.comfort_margin_m,
    )
    assert roomy and grasps[: len(roomy)] == roomy


def test_a_box_lying_flat_is_grasped_through_its_middle_and_a_low_rim_keeps_the_filters_order() -> (
    None
):
    cfg = PickConfig()

    def roomy(depth: DepthData, fingers: Fingers) -> list[GraspProposal]:
        return fitting_proposals(
            depth,
            fingers,
            grasp_depth_m=cfg.grasp_depth_m,
            min_grasp_z_m=cfg.min_grasp_z_m,
            margin_m=cfg.comfort_margin_m,
        )

    # A 9 x 7 cm box 2.8 cm tall (a gelatin box lying flat): under grasp depth + 7 mm, but a
    # solid block, so its grasps are ranked by how they hold. The narrow fingers reach only
    # its corners, which do not; the wide ones take it across its middle.
    flat_box = raster_depth(box(0.09, 0.07, 0.028), noise_m=0.001)
    name, grasps = fit_fingers(flat_box, {"narrow": NARROW, "wide": WIDE})[0]
    assert name == "wide"
    assert math.hypot(grasps[0].x_m - CENTRE_XY_M[0], grasps[0].y_m - CENTRE_XY_M[1]) <= 0.015
    # As tall but a rim round a low floor (a plate's, a saucer's): not solid, so the map's
    # section is not what the fingers meet, and the filter's order stands, roomy first.
    saucer = raster_depth(ring(0.04, 0.008, 0.03), noise_m=0.003)
    ((_, rim_grasps),) = fit_fingers(saucer, {"narrow": NARROW})
    first = roomy(saucer, NARROW)
    assert first and rim_grasps[: len(first)] == first


def test_an_empty_map_has_no_grasp_and_bad_pick_settings_are_refused() -> None:
    empty = raster_depth(lambda x, y: 0.0 * x, noise_m=0.003)
    with pytest.raises(NoGraspError, match="no finger setting fits"):
        fit_fingers(empty, {"narrow": NARROW})
    bads = (
        {"grasp_friction": 0.0},
        {"lever_arm_step_m": -0.01},
        {"min_grip_m": -1e-3},
        {"min_body_m": -1e-3},
    )
    for bad in bads:
        with pytest.raises(ConfigError, match="grasp_friction and lever_arm_step_m"):
            PickConfig(**bad)  # type: ignore[arg-type]


def _can_ringed_by_dropouts(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """A 10 x 5.1 cm can 8 cm tall whose rounded, shiny long sides return no reading: the
    IR lines that graze them (1 cm either side of its edge) come back empty there."""
    height = np.where((np.abs(x) < 0.05) & (np.abs(y) < 0.0255), 0.08, 0.0)
    grazing = (np.abs(x) < 0.055) & (np.abs(y) > 0.021) & (np.abs(y) < 0.035)
    return np.where(grazing, np.nan, height)


def test_cells_without_a_reading_at_an_objects_edge_count_as_its_edge() -> None:
    """A lab scan of a potted-meat can: the slot opening 68 mm was chosen across its 51 mm
    (the empty edge cells counted as free table) and jammed or slipped on a dev robot."""
    depth = raster_depth(_can_ringed_by_dropouts)
    grid = np.asarray(depth.heightmap_m)
    assert np.isnan(grid).sum() >= 10, "the scan must have empty cells along the sides"
    finite_rows = np.nonzero((np.nan_to_num(grid) > 0.01).any(axis=1))[0]
    rows = np.nonzero(object_cells(grid, 0.01).any(axis=1))[0]
    assert len(finite_rows) == 5 and len(rows) == 7  # the empty rows at both sides join it
    filled = edge_filled(grid, 0.01)
    assert np.isfinite(filled[rows]).all() and np.nanmax(filled) == pytest.approx(0.08, abs=0.002)
    # Elsewhere on the table an empty cell stays unknown.
    assert np.isnan(edge_filled(np.array([[np.nan, 0.0, 0.0], [0.0, 0.0, 0.0]]), 0.01)[0, 0])
    # Counted as table, the empty rows let the 68 mm opening fit across the 51 mm and rank
    # first (narrowest closing); counted as the can's edge, they are under its fingers.
    slot2 = Fingers(closed_gap_m=0.024, open_gap_m=0.068)
    best, grasps = fit_fingers(depth, {"slot-2": slot2, "slot-3": WIDE})[0]
    assert best == "slot-3"
    assert math.isclose(abs(math.sin(grasps[0].theta_rad)), 1.0, abs_tol=1e-6)  # across


def _turned_box(width_m: float, length_m: float, height_m: float, yaw_rad: float) -> HeightFn:
    """A box centred on the map, its length turned yaw_rad from +x."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)

    def height(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
        along, across = c * x + s * y, -s * x + c * y
        inside = (np.abs(along) <= length_m / 2) & (np.abs(across) <= width_m / 2)
        return np.where(inside, height_m, 0.0)

    return height


def test_a_box_turned_between_the_filters_angles_is_closed_across_its_own_sides() -> None:
    """A pudding box lying flat turned 52°: the filters close at 0, 45, 90 and 135°, 7° off
    its sides, where the widest fingers fit only at its corners, which do not hold (5 of 5
    missed on a dev robot). A grasp at its centroid along its minor axis fits and holds
    (ranked after those with more room: on a lab robot that took its picks 0 -> 4 of 5)."""
    cfg = PickConfig()
    widest = Fingers(closed_gap_m=0.062, open_gap_m=0.106)
    depth = raster_depth(_turned_box(0.089, 0.11, 0.035, math.radians(52.0)), noise_m=0.001)
    ((_, grasps),) = fit_fingers(depth, {"slot-4": widest})
    centroid = object_frame(depth).centre_xy_m

    def holds(grasp: GraspProposal) -> bool:
        top = top_height_m(depth, grasp, half_span_m=widest.inner_half_span_m, half_width_m=0.01)
        assert top is not None
        tips_z_m = max(cfg.min_grasp_z_m, top - cfg.grasp_depth_m)
        quality = grasp_quality(
            depth, grasp, widest, fingertip_z_m=tips_z_m, centroid_xy_m=centroid
        )
        return quality.holds(widest, friction=cfg.grasp_friction, min_grip_m=cfg.min_grip_m)

    filters = fitting_proposals(depth, widest, grasp_depth_m=0.025)
    assert filters and not any(holds(g) for g in filters)
    best = next(g for g in grasps if holds(g))
    turn = (best.theta_rad - math.radians(142.0) + math.pi / 2) % math.pi - math.pi / 2
    assert abs(math.degrees(turn)) < 3.0, math.degrees(best.theta_rad)
    assert math.hypot(best.x_m - CENTRE_XY_M[0], best.y_m - CENTRE_XY_M[1]) < 0.005
