"""A crane grasp's contact slope, chord and lever arm from a raster-scanned height map."""

from __future__ import annotations

import math

import pytest

from moc.model import GraspProposal
from moc.perception.grasp_quality import GraspQuality, grasp_quality
from tests.perception.test_finger_fit import CENTRE_XY_M, NARROW, WIDE, box, disc, raster_depth


def at(dx_m: float, dy_m: float, theta_rad: float) -> GraspProposal:
    """A grasp this far from the map's centre, closing along theta_rad."""
    return GraspProposal(
        x_m=CENTRE_XY_M[0] + dx_m, y_m=CENTRE_XY_M[1] + dy_m, theta_rad=theta_rad, score=0.5
    )


def quality(depth_fn: object, grasp: GraspProposal, *, noise_m: float = 0.003) -> GraspQuality:
    depth = raster_depth(depth_fn, noise_m=noise_m)  # type: ignore[arg-type]
    return grasp_quality(depth, grasp, WIDE, fingertip_z_m=0.04, centroid_xy_m=CENTRE_XY_M)


def test_a_can_holds_through_its_axis_and_not_near_its_rim() -> None:
    can = disc(0.033, 0.10)
    centre = quality(can, at(0.0, 0.0, 0.0))
    assert centre.contact_slope < 0.3
    assert centre.chord_m == pytest.approx(0.066, abs=0.006)
    assert centre.lever_arm_m < 1e-9
    assert centre.holds(WIDE, friction=0.5, min_grip_m=0.004)
    # 2.6 cm off the axis the fingers touch faces turned ~50 degrees away: squeezed out.
    rim = quality(can, at(0.0, 0.026, 0.0))
    assert rim.contact_slope > 1.0
    assert rim.lever_arm_m == pytest.approx(0.026, abs=1e-6)
    assert not rim.holds(WIDE, friction=0.5, min_grip_m=0.004)


def test_a_box_holds_square_to_its_sides_and_not_across_its_corner() -> None:
    slab = box(0.05, 0.08, 0.08)
    square = quality(slab, at(0.0, 0.0, 0.0))
    assert square.contact_slope < 0.2
    assert square.chord_m == pytest.approx(0.05, abs=0.006)
    turned = quality(slab, at(0.0, 0.0, math.pi / 4))  # contacts on the box's edges
    assert turned.contact_slope > 0.5


def test_the_chord_must_stop_the_fingers_short_of_closed() -> None:
    thin = quality(box(0.03, 0.08, 0.08), at(0.0, 0.0, 0.0))  # 3 cm between 4.3 cm fingers
    assert thin.contact_slope < 0.2
    assert not thin.holds(WIDE, friction=0.5, min_grip_m=0.004)
    narrow = grasp_quality(
        raster_depth(box(0.03, 0.08, 0.08), noise_m=0.003),
        at(0.0, 0.0, 0.0),
        NARROW,
        fingertip_z_m=0.04,
        centroid_xy_m=CENTRE_XY_M,
    )
    assert narrow.holds(NARROW, friction=0.5, min_grip_m=0.004)


def test_nothing_at_the_fingertips_height_does_not_hold() -> None:
    low = quality(box(0.05, 0.05, 0.03), at(0.0, 0.0, 0.0))  # its top is below the tips
    assert low.chord_m == 0.0 and math.isinf(low.contact_slope)
    assert not low.holds(WIDE, friction=0.5, min_grip_m=0.0)


def test_a_bar_narrower_than_the_fingers_is_judged_on_its_centre_line() -> None:
    bar = box(0.06, 0.006, 0.08)  # a 6 mm bar across the closing axis, under a 10 mm finger
    across = quality(bar, at(0.0, 0.0, math.pi / 2), noise_m=0.0)
    # The lines a finger's half-width beside it miss the bar: not a contact off the section.
    assert 0.0 < across.chord_m < 0.02 and across.contact_slope < 0.5
