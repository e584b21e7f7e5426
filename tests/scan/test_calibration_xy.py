"""The IR sensor's xy offset: measured by the robot on a box, and used by the IR raster."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from moc.errors import ConfigError
from moc.geometry import Pose, crane_pose
from moc.perception.heightmap import accumulate_heightmap, footprint_centre_xy_m
from moc.scan.calibration import (
    Calibration,
    CalibrationConfig,
    beam_points_m,
    calibration_path,
    load_calibration,
    save_calibration,
)
from moc.scan.data import ScanConfig
from moc.scan.plan import RasterConfig
from moc.scan.range_calibration import line_centre_m
from moc.scan.scanner import _Scanner
from moc.scan.self_calibration import calibrate, load_or_calibrate
from moc.sim.config import SimConfig
from moc.sim.realism import Imperfections, OperatorErrors, RangeErrors
from moc.sim.robot import SimRobot
from moc.types import RangeSample

# The sensor sits 4 mm to +x and 3 mm to -y of where the robot's description says (range
# frame), and 2 mm lower along the beam.
MOUNT_ERROR_M = (0.004, -0.003, 0.002)
TARGET = CalibrationConfig().range_xy_target


@pytest.fixture(scope="module")
def misaligned(
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[tuple[SimRobot, Calibration, float, float]]:
    """A robot whose IR sensor is mounted off its description, calibrated with its operator."""
    cache = tmp_path_factory.mktemp("xy_cache")
    robot = SimRobot(
        SimConfig(realism="ideal", cache_dir=str(cache), range_mount_error_m=MOUNT_ERROR_M)
    )
    t0, human_t0 = robot.clock.now_s, robot.operator.clock.now_s
    cal = calibrate(robot, robot_id="sim-xy", operator=robot.operator)
    yield robot, cal, robot.clock.now_s - t0, robot.operator.clock.now_s - human_t0
    robot.workcell.close()


def test_the_robot_measures_its_ir_xy_offset(
    misaligned: tuple[SimRobot, Calibration, float, float],
) -> None:
    robot, cal, robot_s, human_s = misaligned
    assert cal.range_xy_offset_m is not None
    error_mm = (np.asarray(cal.range_xy_offset_m) - MOUNT_ERROR_M[:2]) * 1000.0
    assert np.all(np.abs(error_mm) < 1.0), error_mm
    # The along-beam part of the error is the along-beam offset (a shorter reading).
    assert cal.range_offset_m == pytest.approx(-MOUNT_ERROR_M[2], abs=0.002)
    # Robot and human time are charged and recorded: two placements by the operator.
    assert cal.robot_time_s == pytest.approx(robot_s)
    assert cal.human_time_s == pytest.approx(human_s) and human_s > 0
    # The target ends up set aside, far from the calibration patch.
    assert TARGET is not None
    aside = robot.workcell.object_pose(robot.operator.instance(TARGET)).position_m[:2]
    assert aside == pytest.approx(CalibrationConfig().range_xy_aside_xy_m, abs=0.01)


def test_the_raster_puts_the_object_where_it_is(
    misaligned: tuple[SimRobot, Calibration, float, float],
) -> None:
    robot, cal, _, _ = misaligned
    name = "box:40x30x40"
    robot.operator.place_object(name, x_m=0.03, y_m=-0.03, yaw_rad=0.3)
    truth = robot.workcell.object_pose(robot.operator.instance(name)).position_m[:2]
    errors_mm = []
    for calibration in (dataclasses.replace(cal, range_xy_offset_m=None), cal):
        # The scan's own raster path, over a small square to keep the test quick.
        scanner = _Scanner(
            robot, robot.operator, ScanConfig(raster=RasterConfig(half_width_m=0.045)), 0, None
        )
        scanner.calibration = calibration
        _, points, _ = scanner.raster((0.03, -0.03))
        points = points - np.array([0.0, 0.0, calibration.table_z_m])
        hmap = accumulate_heightmap(points, centre_xy_m=(0.03, -0.03), cells=9)
        centre = footprint_centre_xy_m(hmap, min_height_m=0.02)
        errors_mm.append(float(np.hypot(*(np.asarray(centre) - truth))) * 1000.0)
    # Without the offset the footprint is off by about the mount error (5 mm); with it, by
    # what the 1 cm line spacing and the offset's ~1 mm precision leave (1.6 mm here).
    assert errors_mm[0] > 3.0
    assert errors_mm[1] < 2.0
    robot.workcell.remove_object(robot.operator.instance(name))


def test_a_cached_calibration_without_the_offset_is_completed(
    misaligned: tuple[SimRobot, Calibration, float, float], tmp_path: Path
) -> None:
    robot, cal, _, _ = misaligned
    old = dataclasses.replace(cal, range_xy_offset_m=None)
    save_calibration(old, calibration_path(tmp_path, "sim-xy"))
    # Without an operator nothing can be measured: the cache is used as it is.
    same, measured = load_or_calibrate(robot, robot_id="sim-xy", cache_dir=tmp_path)
    assert not measured and same.range_xy_offset_m is None
    t0 = robot.clock.now_s
    done, measured = load_or_calibrate(
        robot, robot_id="sim-xy", cache_dir=tmp_path, operator=robot.operator
    )
    assert measured and done.range_xy_offset_m is not None
    # Measured again with the IR's 5 mm noise: within ~1 mm (0.1 and 1.0 mm here).
    assert np.allclose(done.range_xy_offset_m, MOUNT_ERROR_M[:2], atol=0.0015)
    assert done.robot_time_s == pytest.approx(old.robot_time_s + robot.clock.now_s - t0)
    assert done.table_z_m == old.table_z_m and done.fx_px == old.fx_px
    # ...and cached: the next scan pays nothing.
    t1 = robot.clock.now_s
    again, measured = load_or_calibrate(
        robot, robot_id="sim-xy", cache_dir=tmp_path, operator=robot.operator
    )
    assert not measured and again == done and robot.clock.now_s == t1


def test_offset_yaml_round_trip_and_validation(
    misaligned: tuple[SimRobot, Calibration, float, float], tmp_path: Path
) -> None:
    _, cal, _, _ = misaligned
    path = save_calibration(cal, tmp_path / "cal.yaml")
    assert load_calibration(path) == cal
    for bad, match in (
        ([0.001], "null or \\[x, y\\]"),
        ("0.001", "null or \\[x, y\\]"),
        ([0.2, 0.0], "not a plausible sensor offset"),
        ([float("nan"), 0.0], "not a plausible sensor offset"),
    ):
        data = cal.to_dict()
        data["range_xy_offset_m"] = bad
        with pytest.raises(ConfigError, match=match):
            Calibration.from_dict(data)


def test_beam_points_shift_across_the_beam_in_the_range_frame() -> None:
    # A crane pose at yaw 90°: range-frame x points along table +y.
    table_T_range = crane_pose(0.1, 0.2, 0.3, np.pi / 2) @ Pose()
    samples = [
        RangeSample(table_T_range=table_T_range, range_m=0.25, robot_time_s=0.0),
        RangeSample(table_T_range=table_T_range, range_m=None, robot_time_s=0.1),
    ]
    plain = beam_points_m(samples, 0.01)
    assert plain == pytest.approx(np.array([[0.1, 0.2, 0.3 - 0.24]]))
    shifted = beam_points_m(samples, 0.01, xy_offset_m=(0.004, 0.0))
    assert shifted - plain == pytest.approx(
        np.array([[*(table_T_range.rotation[:2, 0] * 0.004), 0.0]])
    )
    assert abs(shifted[0, 1] - plain[0, 1]) == pytest.approx(0.004)


def test_mount_error_config_is_checked() -> None:
    with pytest.raises(ConfigError, match="range_mount_error_m"):
        SimConfig(realism="ideal", range_mount_error_m=(0.05, 0.0, 0.0))
    with pytest.raises(ConfigError, match="range_xy_line_m"):
        CalibrationConfig(range_xy_line_m=0.5)


def test_line_centre_ignores_a_stray_reading() -> None:
    rng = np.random.default_rng(2)
    xs = np.arange(-0.05, 0.05, 0.0008)
    heights = np.where(np.abs(xs - 0.0123) < 0.03, 0.05, 0.0) + rng.normal(0.0, 0.005, len(xs))
    heights[5] = 0.05  # one reading far off the box, as high as its top
    samples = [
        RangeSample(
            table_T_range=crane_pose(float(x), 0.0, 0.2, 0.0), range_m=0.2 - h, robot_time_s=0.0
        )
        for x, h in zip(xs, heights, strict=True)
    ]
    centre, width, top = line_centre_m(samples, axis=0, table_z_m=0.0, offset_m=0.0)
    assert centre == pytest.approx(0.0123, abs=0.0008)
    assert width == pytest.approx(0.06, abs=0.0016)
    assert float(np.median(top)) == pytest.approx(0.05, abs=0.002)
    with pytest.raises(ConfigError, match="both sides"):
        line_centre_m(samples[:45], axis=0, table_z_m=0.0, offset_m=0.0)


def test_a_target_put_down_turned_and_off_the_mark_still_calibrates(tmp_path: Path) -> None:
    """A person puts the box down ~2 cm off and ~25 degrees turned: lines along its own sides
    still find the offset (lines along the table axes disagreed by 7-10 mm and failed)."""
    careless = OperatorErrors(
        place_sigma_m=1.0, place_max_m=0.02, yaw_sigma_rad=10.0, yaw_max_rad=math.radians(25.0)
    )
    flaws = Imperfections(operator=careless, range=RangeErrors(mount_xyz_m=MOUNT_ERROR_M))
    robot = SimRobot(SimConfig(cache_dir=str(tmp_path), seed=4, imperfections=flaws))
    try:
        cal = calibrate(robot, robot_id="sim-careless", operator=robot.operator)
    finally:
        robot.close()
    assert cal.range_xy_offset_m is not None
    error_mm = (np.asarray(cal.range_xy_offset_m) - MOUNT_ERROR_M[:2]) * 1000.0
    assert np.all(np.abs(error_mm) < 0.6), error_mm
