"""Self-calibration against the simulator's truth, the YAML cache, and range sweeps."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from moc.errors import ConfigError, UnreachableError
from moc.geometry import crane_pose
from moc.scan.calibration import (
    CALIBRATION_VERSION,
    calibration_path,
    load_calibration,
    save_calibration,
)
from moc.scan.self_calibration import calibrate, load_or_calibrate
from moc.sim import baxter
from moc.sim.robot import SimRobot, profile_fraction


def test_calibration_matches_the_simulator(robot: SimRobot) -> None:
    t0 = robot.clock.now_s
    cal = calibrate(robot, robot_id="sim-test")
    # Table top is z = 0 in the simulator; the IR averages ~100 readings of 5 mm noise.
    assert abs(cal.table_z_m) < 0.002
    assert abs(cal.table_z_camera_m) < 0.002
    # The simulated IR has no bias along the beam.
    assert abs(cal.range_offset_m) < 0.003
    assert 0.003 < cal.range_noise_m < 0.007
    fx_true = robot.intrinsics.fx_px
    assert abs(cal.fx_px - fx_true) / fx_true < 0.005
    assert len(cal.magnifications) == 4
    for mag in cal.magnifications:
        true_m_per_px = mag.camera_z_m / fx_true
        assert abs(mag.m_per_px - true_m_per_px) / true_m_per_px < 0.005
        assert abs(cal.m_per_px_at(mag.camera_z_m) - true_m_per_px) / true_m_per_px < 0.005
    heights = sorted(m.camera_z_m for m in cal.magnifications)
    assert heights[0] == pytest.approx(0.255, abs=0.003)
    assert heights[-1] == pytest.approx(0.655, abs=0.003)
    # Robot time is charged, and it is the robot's, not zero.
    assert cal.robot_time_s == pytest.approx(robot.clock.now_s - t0)
    assert 5.0 < cal.robot_time_s < 60.0


def test_calibration_yaml_round_trip_and_cache(robot: SimRobot, tmp_path: Path) -> None:
    cal, measured = load_or_calibrate(robot, robot_id="sim/test", cache_dir=tmp_path)
    assert measured
    path = calibration_path(tmp_path, "sim/test")
    assert path.is_file() and "/" not in path.name
    t_before = robot.clock.now_s
    again, measured_again = load_or_calibrate(robot, robot_id="sim/test", cache_dir=tmp_path)
    assert not measured_again
    assert robot.clock.now_s == t_before  # a cached calibration costs no robot time
    assert again == cal
    save_calibration(cal, tmp_path / "copy.yaml")
    assert load_calibration(tmp_path / "copy.yaml") == cal
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind


def test_bad_calibration_file_is_reported(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"version: {CALIBRATION_VERSION}\nrobot: x\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="missing or has a bad field"):
        load_calibration(bad)
    bad.write_text("version: 99\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="version 99"):
        load_calibration(bad)


def test_sweep_range_streams_readings_along_the_line(robot: SimRobot) -> None:
    robot.operator.place_object("box:60x60x50", x_m=0.03, y_m=-0.03, yaw_rad=0.0)
    hand_z = 0.15
    # In a crane pose at yaw 0 the sensor sits 32 mm to +y of the hand: aim it at the box.
    y = -0.03 - 0.032
    robot.move_hand(crane_pose(-0.07, y, hand_z, 0.0))
    t0 = robot.clock.now_s
    samples = robot.sweep_range(crane_pose(0.13, y, hand_z, 0.0), speed=0.1, rate_hz=30.0)
    duration = robot.clock.now_s - t0
    # One reading per 1/30 s of the move (the settle at the end has none).
    assert len(samples) == pytest.approx(30.0 * (duration - robot.time_model.settle_time_s), abs=2)
    times = np.array([s.robot_time_s for s in samples])
    assert np.allclose(np.diff(times), 1.0 / 30.0)
    assert times[0] == pytest.approx(t0)
    xs = np.array([s.table_T_range.position_m[0] for s in samples])
    assert np.all(np.diff(xs) >= -1e-4)  # the sensor moves monotonically along the line
    assert robot.hand_pose().distance_to(crane_pose(0.13, y, hand_z, 0.0))[0] < 0.002
    # Readings see the box top (50 mm) in the middle and the table at the ends.
    sensor_z = hand_z - baxter.hand_T_range.position_m[2]
    heights = [sensor_z - s.range_m for s in samples if s.range_m is not None]
    on_box = [
        sensor_z - s.range_m
        for s in samples
        if s.range_m is not None and abs(s.table_T_range.position_m[0] - 0.03) < 0.02
    ]
    assert np.median(on_box) == pytest.approx(0.05, abs=0.004)
    assert min(heights) == pytest.approx(0.0, abs=0.02)


def test_sweep_range_errors(robot: SimRobot) -> None:
    with pytest.raises(UnreachableError):
        robot.sweep_range(crane_pose(2.0, 0.0, 0.2, 0.0))
    with pytest.raises(ConfigError, match="rate_hz"):
        robot.sweep_range(crane_pose(0.0, 0.0, 0.2, 0.0), rate_hz=0.0)


def test_profile_fraction_is_a_monotone_trapezoid() -> None:
    t = np.linspace(0.0, 2.0, 201)
    s = np.array([profile_fraction(float(v), 2.0, 0.25) for v in t])
    assert s[0] == 0.0 and s[-1] == pytest.approx(1.0)
    assert np.all(np.diff(s) >= 0)
    # Cruise: constant speed in the middle.
    mid = np.diff(s[50:150])
    assert np.allclose(mid, mid[0])
    tri = [profile_fraction(float(v), 0.3, 0.25) for v in np.linspace(0, 0.3, 31)]
    assert tri[15] == pytest.approx(0.5, abs=1e-9) and math.isclose(tri[-1], 1.0)
