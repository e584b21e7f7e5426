"""The camera's self-calibration against the simulator's truth (read here, in tests only).

Per lab robot: the lens (focal, principal point, distortion), the arm's joint zeros and the
mount's effect (a point the calibrated camera sees is where the gripper goes), the robot's
own pixels, and the CalibratedRobot's undistorted images; the ideal robot recovers the
published camera.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from moc.geometry import crane_pose
from moc.perception.proposals import calibrate_reference_level, propose_objects
from moc.robot.calibrated import CalibratedRobot
from moc.robot.camera_model import CameraCalibration
from moc.robot.targets import checkerboard_of
from moc.scan.board_corners import find_corners
from moc.scan.calibration import (
    CALIBRATION_VERSION,
    calibration_path,
    load_calibration,
    save_calibration,
)
from moc.scan.camera_calibration import camera_centred_hand_pose
from moc.scan.camera_self_calibration import PlannedView, calibrate_camera, camera_pose_for
from moc.scan.self_calibration import load_or_calibrate
from moc.sim.config import SimConfig
from moc.sim.realism import ArmErrors, draw_imperfections
from moc.sim.robot import SimRobot
from moc.sim.scoring import gripper_vs_camera_mm, lens_errors

LAB_SEEDS = (1, 2, 3, 4, 5)
BOARD = checkerboard_of("board:checker9x6_20mm")


@pytest.fixture(scope="module")
def calibrated_robots(
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[dict[int, tuple[SimRobot, CameraCalibration]]]:
    """One calibrated robot per seed (-1: the ideal robot), made on first use."""
    cache = str(tmp_path_factory.mktemp("camcal_cache"))
    made: dict[int, tuple[SimRobot, CameraCalibration]] = {}

    class Lazy(dict[int, tuple[SimRobot, CameraCalibration]]):
        def __missing__(self, seed: int) -> tuple[SimRobot, CameraCalibration]:
            realism = "ideal" if seed < 0 else "lab"
            robot = SimRobot(SimConfig(realism=realism, robot_seed=max(seed, 0), cache_dir=cache))
            made[seed] = (robot, calibrate_camera(robot, robot.operator))
            self[seed] = made[seed]
            return made[seed]

    yield Lazy()
    for robot, _ in made.values():
        robot.close()


def _lens_errors(robot: SimRobot, cal: CameraCalibration) -> dict[str, float]:
    """Focal (fraction), principal point (px) and distortion (px) errors against the truth."""
    return dataclasses.asdict(lens_errors(robot, cal))


# Known miss (issue 17, open): lab robot 2's own-pixel mask covers 17 % of its fingers and
# its magnification step finds no image shift. (Robot 3's distortion, 1.04 px off inside the
# outer 12 px, came within 1 px with the views of the image's top corners.)
LENS_SEEDS = [
    pytest.param(seed, marks=pytest.mark.xfail(strict=True, reason=why))
    if (why := {2: "mask misses the fingers"}.get(seed))
    else seed
    for seed in LAB_SEEDS
]


@pytest.mark.parametrize("seed", LENS_SEEDS)
def test_a_lab_robot_recovers_its_lens_and_its_own_pixels(calibrated_robots, seed: int) -> None:
    robot, cal = calibrated_robots[seed]
    errors = _lens_errors(robot, cal)
    assert errors["focal"] < 0.01, errors
    assert errors["centre_px"] < 3.0, errors
    assert errors["distortion_px"] < 1.0, errors
    assert errors["distortion_edge_px"] < 2.0, errors
    assert cal.reprojection_rms_px < 0.3 and cal.views_used >= 15
    assert 30.0 < cal.robot_time_s < 120.0 and cal.human_time_s == pytest.approx(10.0)
    # The fingers: what the robot's geoms add to the (undistorted) view is in the mask.
    wc = robot.workcell
    robot.move_hand(crane_pose(0.03, -0.03, 0.3, 0.0))
    with_robot = wc.render(wc.wrist_camera_pose(), show_robot=True).astype(float)
    without = wc.render(wc.wrist_camera_pose(), show_robot=False).astype(float)
    fingers = np.abs(with_robot - without).max(axis=2) > 60
    assert cal.own_pixels is not None
    assert fingers.mean() > 0.01
    assert 0.01 < cal.own_pixels.mean() < 0.3
    # (the renders are the published pinhole, not the lens, and the robot's geoms also cast
    # the arm's shadow: compare away from the outlines)
    core = cv2.erode(fingers.astype(np.uint8), np.ones((15, 15), np.uint8)).astype(bool)
    near = cv2.dilate(fingers.astype(np.uint8), np.ones((31, 31), np.uint8)).astype(bool)
    assert cal.own_pixels[core].mean() > 0.85
    assert near[cal.own_pixels].mean() > 0.9


@pytest.mark.parametrize("seed", LAB_SEEDS)
def test_camera_and_gripper_agree_once_the_joint_zeros_are_fitted(
    calibrated_robots, seed: int
) -> None:
    robot, cal = calibrated_robots[seed]
    full = gripper_vs_camera_mm(robot, cal)
    # The true camera in the arm's believed frame: its joint zero errors move the hand
    # differently in the views and at the table, which no camera mount absorbs.
    truth = CameraCalibration(
        intrinsics=robot.wrist_truth.intrinsics,
        distortion=robot.wrist_truth.errors.distortion,
        hand_T_camera=robot.wrist_truth.hand_T_camera,
        reprojection_rms_px=0.0,
        views_used=0,
        robot_time_s=0.0,
        human_time_s=0.0,
    )
    known = gripper_vs_camera_mm(robot, truth)
    assert np.median(full) < 1.0 and full.max() < 2.0, (np.median(full), full.max())
    assert np.median(full) < np.median(known), (np.median(full), np.median(known))
    # The zeros the board views can tell apart (s1 to w1) are the drawn ones; the first and
    # last joints turn camera and gripper alike and stay at the prior's zero.
    assert cal.joint_offsets_rad is not None
    drawn = robot.workcell.imperfections.arm.joint_offset_rad
    for joint in range(1, 6):
        assert math.degrees(abs(cal.joint_offsets_rad[joint] - drawn[joint])) < 0.1, joint


def test_an_arm_error_the_same_everywhere_is_absorbed(calibrated_robots) -> None:
    """The shoulder's zero alone turns the whole arm: camera and gripper agree to about a
    millimetre (one lab robot: each calibration costs the suite ~10 s)."""
    seed = LAB_SEEDS[-1]
    robot, _ = calibrated_robots[seed]
    flaws = draw_imperfections("lab", robot_seed=seed, episode_seed=0)
    constant = replace(flaws.arm, joint_offset_rad=(flaws.arm.joint_offset_rad[0], *(0.0,) * 6))
    config = replace(robot.config, imperfections=replace(flaws, arm=constant))
    with SimRobot(config) as other:
        errors = gripper_vs_camera_mm(other, calibrate_camera(other, other.operator))
    assert errors.mean() < 1.0 and errors.max() < 1.5, errors


def test_the_ideal_robot_recovers_the_published_camera(calibrated_robots) -> None:
    robot, cal = calibrated_robots[-1]
    errors = _lens_errors(robot, cal)
    assert robot.wrist_truth.intrinsics == robot.intrinsics
    assert errors["focal"] < 0.005 and errors["centre_px"] < 2.0, errors
    assert errors["distortion_edge_px"] < 1.0, errors
    assert cal.own_pixels is not None and cal.own_pixels.mean() < 0.001
    # A perfect arm still gets zeros of a few hundredths of a degree (the corners' own
    # systematic residuals, 0.26 px, fall by a tenth with them): 0.2 mm median, 0.7 max.
    errors_mm = gripper_vs_camera_mm(robot, cal)
    assert np.median(errors_mm) < 0.3 and errors_mm.max() < 0.8, errors_mm
    assert cal.joint_offsets_rad is not None
    assert max(abs(v) for v in cal.joint_offsets_rad) < math.radians(0.05)
    pub = robot.hand_T_camera
    assert cal.hand_T_camera.distance_to(pub)[0] < 0.002
    assert math.degrees(cal.hand_T_camera.distance_to(pub)[1]) < 0.3


def test_frames_on_the_move_are_seen_through_the_calibrated_camera(calibrated_robots) -> None:
    robot, cal = calibrated_robots[3]
    seen = CalibratedRobot(robot, cal)
    poses = [crane_pose(0.03, -0.03, 0.35, yaw) for yaw in (0.0, 0.3, 0.6)]
    seen.move_hand(poses[0])
    frames = seen.sweep_camera(poses[1:], speed=0.25)
    assert len(frames) == 2
    for frame, pose in zip(frames, poses[1:], strict=True):
        assert frame.intrinsics == cal.intrinsics and frame.valid_mask is seen.valid_mask
        # Posed by the calibrated mount at the robot's believed hand pose for the waypoint.
        expected = pose @ cal.hand_T_camera
        assert frame.table_T_camera.distance_to(expected)[0] < 3e-4


def test_the_calibrated_robot_sees_straight_board_edges(calibrated_robots) -> None:
    robot, cal = calibrated_robots[3]
    seen = CalibratedRobot(robot, cal)
    assert seen.intrinsics == cal.intrinsics and seen.identity == robot.identity
    robot.operator.place_object(BOARD.name, x_m=0.03, y_m=-0.03, yaw_rad=0.0)
    try:
        # The board in the lower left corner of the view, where the lens bends most.
        board_pose = robot.workcell.object_pose(robot.operator.instance(BOARD.name))
        view = PlannedView(height_m=0.45, at=(-0.62, 0.6))
        camera = camera_pose_for(view, board_pose, robot.intrinsics)
        robot.move_hand(camera @ robot.hand_T_camera.inverse())
        bends = []
        for image in (robot.camera(), seen.camera()):
            corners = find_corners(image.rgb, BOARD)
            assert corners is not None
            rows = corners.reshape(BOARD.inner_rows, BOARD.inner_cols, 2)
            # How far the outer rows and columns of corners bow from a straight line.
            bow = []
            for line in (rows[0], rows[-1], rows[:, 0], rows[:, -1]):
                centred = line - line.mean(axis=0)
                normal = np.linalg.svd(centred)[2][1]
                bow.append(float(np.ptp(centred @ normal)))
            bends.append(max(bow))
        # (a weak check: over one board the bow is a few tenths of a pixel, near the
        # corners' own noise: 0.47-0.72 px raw, 0.42-0.43 px undistorted here)
        assert bends[1] < bends[0] and bends[1] < 0.5, bends
        image = seen.camera()
        expected = seen.hand_pose() @ cal.hand_T_camera
        assert image.table_T_camera.distance_to(expected)[0] < 1e-9
        assert image.valid_mask is not None and not image.valid_mask[cal.own_pixels].any()
    finally:
        robot.operator.remove_object(BOARD.name)


def test_proposals_do_not_fire_on_the_fingers(calibrated_robots) -> None:
    robot, cal = calibrated_robots[3]
    seen = CalibratedRobot(robot, cal)
    robot.move_hand(camera_centred_hand_pose(seen, 0.03, -0.03, 0.40, 0.0, cal.hand_T_camera))
    bare = seen.camera()
    level = calibrate_reference_level(bare.rgb, valid_mask=bare.valid_mask)
    assert propose_objects(bare.rgb, reference_level=level)  # the fingers, unmasked
    assert not propose_objects(bare.rgb, reference_level=level, valid_mask=bare.valid_mask)
    robot.operator.place_object("proc:box:6", x_m=0.05, y_m=-0.03, yaw_rad=0.3)
    try:
        boxes = propose_objects(
            seen.camera().rgb, reference_level=level, valid_mask=bare.valid_mask
        )
        assert len(boxes) == 1
    finally:
        robot.operator.remove_object("proc:box:6")


def test_the_camera_calibration_is_cached_per_robot(calibrated_robots, tmp_path: Path) -> None:
    # (the ideal robot: lab robot 2's magnification step finds no image shift, open)
    robot, _ = calibrated_robots[-1]
    cal, measured = load_or_calibrate(
        robot, robot_id=robot.identity, cache_dir=tmp_path, operator=robot.operator
    )
    assert measured and cal.camera is not None and cal.robot == "sim-baxter-ideal-0"
    assert cal.robot_time_s > cal.camera.robot_time_s > 0.0
    again = load_calibration(calibration_path(tmp_path, robot.identity))
    assert again.camera is not None and cal.camera.own_pixels is not None
    assert np.array_equal(again.camera.own_pixels, cal.camera.own_pixels)
    assert again.camera.distortion == cal.camera.distortion
    assert cal.camera.joint_offsets_rad is not None
    assert again.camera.joint_offsets_rad == cal.camera.joint_offsets_rad
    assert again.camera.hand_T_camera.distance_to(cal.camera.hand_T_camera)[0] < 1e-12
    t0 = robot.clock.now_s
    cached, measured_again = load_or_calibrate(
        robot, robot_id=robot.identity, cache_dir=tmp_path, operator=robot.operator
    )
    assert not measured_again and robot.clock.now_s == t0 and cached.camera is not None
    # A file of the previous version (no camera) is never read as this one: recalibrated.
    path = calibration_path(tmp_path, robot.identity)
    text = path.read_text(encoding="utf-8").replace(f"version: {CALIBRATION_VERSION}", "version: 1")
    path.write_text(text, encoding="utf-8")
    with pytest.raises(Exception, match="version 1 is not supported"):
        load_calibration(path)
    redone, measured_now = load_or_calibrate(
        robot, robot_id=robot.identity, cache_dir=tmp_path, operator=robot.operator
    )
    assert measured_now and redone.camera is not None
    save_calibration(redone, tmp_path / "copy.yaml")
    assert load_calibration(tmp_path / "copy.yaml").camera is not None


def test_an_arm_without_errors_gives_a_camera_only_calibration(calibrated_robots) -> None:
    """The ablation that isolates the camera: no arm error, the mount's effect is ~0."""
    flaws = draw_imperfections("lab", robot_seed=4, episode_seed=0)
    with SimRobot(SimConfig(imperfections=replace(flaws, arm=ArmErrors()))) as robot:
        cal = calibrate_camera(robot, robot.operator)
        assert gripper_vs_camera_mm(robot, cal).max() < 0.6
