"""Frames taken while the arm moves (Robot.sweep_camera) and the wrist's reach in yaw."""

from __future__ import annotations

import numpy as np
import pytest

from moc.errors import ConfigError, UnreachableError
from moc.geometry import Pose, crane_pose, crane_yaw
from moc.robot.clock import TimeModel, joint_move_time_s
from moc.sim import baxter, camera_sweep
from moc.sim.config import SimConfig
from moc.sim.realism import CameraErrors, Imperfections
from moc.sim.robot import SimRobot, path_travel_rad
from moc.types import CameraIntrinsics

HAND_Z_M = 0.35


def _spin(robot: SimRobot, x_m: float = 0.0, y_m: float = 0.0) -> list[Pose]:
    """Eight crane poses turning in place through the wrist's reach."""
    lo, hi = robot.crane_yaw_range_rad(crane_pose(x_m, y_m, HAND_Z_M, 0.0))
    yaws = np.linspace(lo + 0.2, hi - 0.2, 8)
    return [crane_pose(x_m, y_m, HAND_Z_M, float(y)) for y in yaws]


def test_a_spin_in_the_wrists_reach_turns_the_last_joint_alone(make_robot) -> None:
    robot = make_robot(realism="ideal")
    lo, hi = robot.crane_yaw_range_rad(crane_pose(0.0, 0.0, HAND_Z_M, 0.0))
    # Baxter's w2 turns ±175°: the reach is that span, wherever its middle lies.
    assert hi - lo == pytest.approx(2 * 3.059, abs=1e-3)
    poses = _spin(robot)
    robot.move_hand(poses[0])
    robot.sweep_camera(poses[1:], speed=0.25)
    travel = path_travel_rad(robot.last_path_q)
    assert travel[6] == pytest.approx((hi - lo) - 0.4, abs=0.1)  # one way, no unwinding
    assert float(travel[:6].max()) < 0.1  # the rest of the arm stays put


def test_a_sweep_takes_a_frame_at_each_waypoint_for_one_moves_time(make_robot) -> None:
    robot = make_robot(realism="ideal")
    poses = _spin(robot)
    robot.move_hand(poses[0])
    t0 = robot.clock.now_s
    frames = robot.sweep_camera(poses[1:], speed=0.25)
    elapsed = robot.clock.now_s - t0
    assert len(frames) == 7
    # One move: one ramp and one settle for the whole spin, the wrist at 0.25 of 4 rad/s.
    expected = joint_move_time_s(
        path_travel_rad(robot.last_path_q), baxter.JOINT_MAX_SPEED_RAD_S, TimeModel(), speed=0.25
    )
    assert elapsed == pytest.approx(expected)
    stops = sum(
        joint_move_time_s(
            np.array([0.0] * 6 + [abs(b - a)]), baxter.JOINT_MAX_SPEED_RAD_S, TimeModel()
        )
        for a, b in zip(
            [crane_yaw(p) for p in poses[:-1]], [crane_yaw(p) for p in poses[1:]], strict=True
        )
    )
    assert elapsed < stops  # stopping at every gear, even at full speed, takes longer
    times = [f.robot_time_s for f in frames]
    assert times == sorted(times) and t0 < times[0] and times[-1] < robot.clock.now_s
    # Each frame is posed where the robot believed the camera was at its waypoint.
    for frame, pose in zip(frames, poses[1:], strict=True):
        believed = pose @ baxter.hand_T_camera
        assert np.allclose(frame.table_T_camera.position_m, believed.position_m, atol=2e-4)
    # The ideal camera's frame at a waypoint is the still capture from there.
    robot.move_hand(poses[-1])
    still = robot.camera().rgb.astype(float)
    assert np.abs(frames[-1].rgb.astype(float) - still).mean() < 2.0


def test_a_lab_camera_smears_frames_taken_on_the_move(make_robot) -> None:
    shutter = CameraErrors(exposure_s=0.03)
    robot = make_robot(imperfections=Imperfections(camera=shutter))
    poses = _spin(robot)
    robot.move_hand(poses[0])
    moving = robot.sweep_camera(poses[1:4], speed=0.5)[1].rgb.astype(float)
    robot.move_hand(poses[2])
    still = robot.camera().rgb.astype(float)

    def sharpness(rgb: np.ndarray) -> float:
        return float(np.abs(np.diff(rgb.mean(axis=2), axis=1)).mean())

    assert sharpness(moving) < 0.9 * sharpness(still)
    # Without an exposure time the frame on the move is as sharp as the still one.
    sharp = make_robot(realism="ideal")
    sharp.move_hand(poses[0])
    frame = sharp.sweep_camera(poses[1:4], speed=0.5)[1].rgb.astype(float)
    sharp.move_hand(poses[2])
    assert sharpness(frame) == pytest.approx(sharpness(sharp.camera().rgb.astype(float)), rel=0.02)


def test_lab_robots_draw_an_exposure_and_a_latency() -> None:
    lab = SimConfig(realism="lab", robot_seed=3).resolved_imperfections().camera
    assert 0.008 <= lab.exposure_s <= 0.025 and 0.0 <= lab.frame_latency_s <= 0.015
    ideal = SimConfig(realism="ideal").resolved_imperfections().camera
    assert ideal.exposure_s == 0.0 and ideal.frame_latency_s == 0.0
    with pytest.raises(ConfigError, match="exposure_s"):
        CameraErrors(exposure_s=-0.01)
    with pytest.raises(ConfigError, match="frame_latency_s"):
        CameraErrors(frame_latency_s=0.5)


def test_a_sweep_refuses_no_waypoints_and_names_an_unreachable_one(make_robot) -> None:
    robot = make_robot(realism="ideal")
    with pytest.raises(ConfigError, match="at least one waypoint"):
        robot.sweep_camera([])
    with pytest.raises(UnreachableError):
        robot.sweep_camera([crane_pose(3.0, 0.0, HAND_Z_M, 0.0)])


def test_the_table_homography_moves_pixels_as_the_camera_moves() -> None:
    k = CameraIntrinsics.from_fovy(640, 400, 50.0)
    above = crane_pose(0.0, 0.0, 0.4, 0.0) @ baxter.hand_T_camera
    shifted = Pose(position_m=np.array([0.01, 0.0, 0.0])) @ above
    h = camera_sweep.table_homography(k, above, shifted)
    # A 1 cm sideways move from 0.4 m above the table shifts the image by f * 0.01 / depth.
    depth = float(above.position_m[2])
    centre = h @ np.array([k.cx_px, k.cy_px, 1.0])
    moved = np.hypot(*(centre[:2] / centre[2] - [k.cx_px, k.cy_px]))
    assert moved == pytest.approx(k.fx_px * 0.01 / depth, rel=1e-3)
    assert np.allclose(camera_sweep.table_homography(k, above, above), np.eye(3))
    assert camera_sweep.exposure_offsets_s(0.0) == [0.0]
    offsets = camera_sweep.exposure_offsets_s(0.02)
    assert len(offsets) == camera_sweep.BLUR_TAPS and offsets[0] == pytest.approx(-0.01)
