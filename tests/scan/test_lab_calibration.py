"""A lab robot calibrates on any table: the board replaces the magnification line, and the
IR's target is found by its top's outline, not by everything that changed around it."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from moc.geometry import Pose
from moc.robot.targets import box_size_of
from moc.scan.calibration import CalibrationConfig
from moc.scan.camera_self_calibration import CameraCalibrationConfig
from moc.scan.range_calibration import fit_top_outline_px
from moc.scan.self_calibration import calibrate
from moc.sim.config import SimConfig
from moc.sim.robot import SimRobot
from moc.sim.scoring import range_vs_camera_mm
from moc.types import CameraIntrinsics, Image

# Development robot seed 206 draws a laminate table, which shows phase correlation no shift
# (the magnification line used to fail on it) and an IR mount error of (-1.5, -2.3) mm.
LAMINATE_ROBOT = 206


def test_a_lab_robot_calibrates_on_a_plain_laminate_table() -> None:
    config = SimConfig(realism="lab", robot_seed=LAMINATE_ROBOT, seed=LAMINATE_ROBOT)
    with SimRobot(config) as robot:
        assert robot.workcell.imperfections.table_surface == "laminate"
        cal = calibrate(robot, robot_id=robot.identity, operator=robot.operator)
        assert cal.camera is not None and cal.camera.table_z_m is not None
        # The board measured the lens and the table: no magnification line was needed.
        assert cal.magnifications == ()
        assert cal.fx_px == np.sqrt(cal.camera.intrinsics.fx_px * cal.camera.intrinsics.fy_px)
        assert cal.table_z_camera_m == cal.camera.table_z_m
        assert abs(cal.table_z_camera_m) < 0.002  # the table top is z = 0

        def ir_mm(xy: tuple[float, float] | None) -> float:
            return float(
                np.median(
                    range_vs_camera_mm(
                        robot,
                        cal.camera,  # type: ignore[arg-type]
                        xy_offset_m=xy,
                        range_offset_m=cal.range_offset_m,
                        table_z_m=cal.table_z_camera_m,
                    )
                )
            )

        # The measured IR offset brings what the IR and the camera see together.
        assert cal.range_xy_offset_m is not None
        assert ir_mm(cal.range_xy_offset_m) < 2.5 < ir_mm(None)


def _scene(shift_px: tuple[float, float], angle_rad: float, side_px: float) -> Image:
    """A wood-like table with a red box top, its dark shadow and a lit side face beside it."""
    rng = np.random.default_rng(7)
    h, w = 240, 320
    grain = rng.normal(0.0, 18.0, (h, 1)) + rng.normal(0.0, 8.0, (h, w))
    rgb = np.clip(np.stack([150 + grain, 95 + 0.7 * grain, 55 + 0.4 * grain], axis=2), 0, 255)
    centre = np.array([w / 2.0 + shift_px[0], h / 2.0 + shift_px[1]])
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    ex, ey = np.array([c, s]), np.array([-s, c])
    half = side_px / 2.0

    def quad(offset: np.ndarray, grow: float = 0.0) -> np.ndarray:
        corners = [
            offset + (sx * ex + sy * ey) * (half + grow)
            for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))
        ]
        return np.round((centre + np.array(corners)) * 16).astype(np.int32)

    # The shadow: the top's outline slid down-left by 25 px (a tilted lamp).
    cv2.fillPoly(rgb, [quad(np.array([-18.0, 18.0]))], (60, 40, 25), cv2.LINE_AA, 4)
    # The side face seen off-centre: a strip along the top's right edge.
    cv2.fillPoly(rgb, [quad(np.array([6.0, 0.0]))], (235, 110, 100), cv2.LINE_AA, 4)
    cv2.fillPoly(rgb, [quad(np.zeros(2))], (200, 40, 35), cv2.LINE_AA, 4)
    k = CameraIntrinsics(
        width_px=w, height_px=h, fx_px=300.0, fy_px=300.0, cx_px=w / 2, cy_px=h / 2
    )
    return Image(rgb=rgb.astype(np.uint8), intrinsics=k, table_T_camera=Pose(), robot_time_s=0.0)


def test_the_box_top_is_found_by_its_outline_despite_its_shadow_and_side() -> None:
    angle = np.radians(12.0)
    seen = _scene((3.3, -2.6), angle, side_px=80.0)
    # Where a centroid of everything that differs from the table would start: far off.
    rough = (160.0 + 3.3 - 8.0, 120.0 - 2.6 + 7.0)
    u, v, found = fit_top_outline_px(seen, rough, angle + np.radians(2.0), (80.0, 80.0))
    assert np.hypot(u - 163.3, v - 117.4) < 0.5
    assert abs(np.degrees(found - angle)) < 0.5


def test_box_targets_have_a_size_and_others_do_not() -> None:
    assert box_size_of("box:60x60x50") == (0.06, 0.06, 0.05)
    assert box_size_of("box:40x45.5x60") == (0.04, 0.0455, 0.06)
    assert box_size_of("board:checker9x6_20mm") is None
    assert box_size_of("ycb:025_mug") is None


def test_the_ir_finds_the_box_itself_when_the_cameras_guess_misses_it() -> None:
    # Development robot 250's joint errors part its camera and IR by ~1.4 cm at the box's
    # pose: the short lines around the camera's guess crossed the box's edge and missed it
    # ("saw only the table"). One long line along each side finds it; the offset is good.
    config = SimConfig(realism="lab", robot_seed=250, seed=250)
    with SimRobot(config) as robot:
        cal = calibrate(robot, robot_id=robot.identity, operator=robot.operator)
        assert cal.camera is not None and cal.range_xy_offset_m is not None
        errors = range_vs_camera_mm(
            robot,
            cal.camera,
            xy_offset_m=cal.range_xy_offset_m,
            range_offset_m=cal.range_offset_m,
            table_z_m=cal.table_z_camera_m,
        )
        uncorrected = range_vs_camera_mm(
            robot,
            cal.camera,
            xy_offset_m=None,
            range_offset_m=cal.range_offset_m,
            table_z_m=cal.table_z_camera_m,
        )
        # The measured offset removes most of the IR's disagreement with the camera: 4.2 ->
        # 0.6 mm with the joint zeros fitted (5.7 -> 3.3 mm before, when this robot's joint
        # errors were left in the believed frame).
        assert float(np.median(errors)) < min(1.2, 0.3 * float(np.median(uncorrected)))


def test_the_ir_offset_averages_the_arms_rest_error_over_views_and_lines() -> None:
    """Each arm move rests ~1 mm off (repeatability): one camera view and two IR lines per
    axis put it all into the offset (dev robots 201, 203, 204 with their joint zero errors
    removed, so that the believed frame is the true one: 0.9, 0.8, 1.2 mm off the drawn
    mount, mean 0.96); four views and four lines per axis average it (0.1, 0.4, 0.8 mm).

    The joint zeros are not fitted here: on an arm without zero errors the fit reads the
    views' unseen per-move play as zeros of up to ~0.1° and moves this offset by a few
    tenths of a millimetre (0.7, 0.5, 0.9 mm), which would hide what is measured."""
    config = CalibrationConfig(camera=CameraCalibrationConfig(fit_joint_zeros=False))
    errors_mm = []
    for robot_seed in (201, 203, 204):
        drawn = SimConfig(realism="lab", robot_seed=robot_seed, seed=robot_seed)
        flaws = drawn.resolved_imperfections()
        still = dataclasses.replace(flaws.arm, joint_offset_rad=(0.0,) * 7)
        flaws = dataclasses.replace(flaws, arm=still)
        with SimRobot(dataclasses.replace(drawn, imperfections=flaws)) as robot:
            cal = calibrate(robot, robot_id=robot.identity, operator=robot.operator, config=config)
        assert cal.range_xy_offset_m is not None
        off_m = np.asarray(cal.range_xy_offset_m) - np.asarray(flaws.range.mount_xyz_m[:2])
        errors_mm.append(1000.0 * float(np.hypot(*off_m)))
    assert max(errors_mm) < 1.0 and float(np.mean(errors_mm)) < 0.65, errors_mm
