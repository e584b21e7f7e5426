"""The coarse IR cross's middle of an object, which centres its registration templates."""

from __future__ import annotations

import numpy as np
import pytest

from moc.errors import ConfigError
from moc.geometry import Pose
from moc.scan.calibration import Calibration
from moc.scan.coarse_cross import cross_centre_xy
from moc.types import RangeSample

# The IR beam looking straight down from 0.3 m (its +z along the table's -z).
_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
HAND_Z_M = 0.3


def _calibration(xy_offset_m: tuple[float, float] | None = None) -> Calibration:
    return Calibration(
        robot="test",
        table_z_m=0.0,
        table_z_camera_m=0.0,
        range_offset_m=0.0,
        range_noise_m=0.001,
        range_xy_offset_m=xy_offset_m,
        fx_px=380.0,
        magnifications=(),
        robot_time_s=0.0,
    )


def _line(
    axis: int, through_m: float, box: tuple[float, float, float, float, float]
) -> list[RangeSample]:
    """Readings every 2 mm along table axis over a box (x0, y0, x1, y1, height) on the table."""
    x0, y0, x1, y1, height = box
    samples = []
    for s in np.arange(-0.12, 0.12, 0.002):
        x, y = (s, through_m) if axis == 0 else (through_m, s)
        inside = x0 <= x <= x1 and y0 <= y <= y1
        pose = Pose.from_rotation(_DOWN, np.array([x, y, HAND_Z_M]))
        reading = HAND_Z_M - (height if inside else 0.0)
        samples.append(RangeSample(table_T_range=pose, range_m=reading, robot_time_s=0.0))
    return samples


def test_the_cross_finds_the_middle_of_what_it_crossed() -> None:
    # A 6 x 4 cm box 3 cm tall centred at (7, -4) mm; the camera's centre was (0, 0).
    box = (-0.023, -0.024, 0.037, 0.016, 0.03)
    lines = [_line(0, 0.0, box), _line(1, 0.0, box)]
    x, y = cross_centre_xy(lines, _calibration(), (0.0, 0.0))
    assert x == pytest.approx(0.007, abs=0.0015) and y == pytest.approx(-0.004, abs=0.0015)


def test_the_camera_centre_stands_when_the_cross_disagrees_or_misses() -> None:
    box = (-0.023, -0.024, 0.037, 0.016, 0.03)
    lines = [_line(0, 0.0, box), _line(1, 0.0, box)]
    # 2 cm from what the camera saw: something else on a line (a handle), not the middle.
    assert cross_centre_xy(lines, _calibration(), (0.02, 0.01)) == (0.02, 0.01)
    # A line that meets nothing raised.
    flat = [_line(0, 0.0, (0.5, 0.5, 0.6, 0.6, 0.03)), _line(1, 0.0, box)]
    assert cross_centre_xy(flat, _calibration(), (0.0, 0.0)) == (0.0, 0.0)
    with pytest.raises(ConfigError, match="2 lines"):
        cross_centre_xy(lines[:1], _calibration(), (0.0, 0.0))


def test_the_cross_uses_the_calibrated_ir_mount() -> None:
    # The beam really leaves 3 mm along the range frame's x from where the mount says: the
    # readings are where the beam truly hit, so the published positions lie 3 mm short.
    box = (-0.023, -0.024, 0.037, 0.016, 0.03)
    shifted = (box[0] - 0.003, box[1], box[2] - 0.003, box[3], box[4])
    lines = [_line(0, 0.0, shifted), _line(1, 0.0, shifted)]
    x, _ = cross_centre_xy(lines, _calibration((0.003, 0.0)), (0.0, 0.0))
    assert x == pytest.approx(0.007, abs=0.0015)
