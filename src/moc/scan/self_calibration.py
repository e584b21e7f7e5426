"""Calibration the robot does itself: table height, IR offset, camera magnification per height.

Nothing here reads simulator ground truth. The robot only knows its own kinematics (the
poses it reports for the hand, the camera and the range sensor) and what its sensors see:

- the camera (needs the operator, who lays a checkerboard down and takes it away): its
  lens, its mount on the hand and the robot's own pixels (moc.scan.camera_self_calibration);
  everything after it runs on the robot seen through that camera (CalibratedRobot);

- table height: IR readings over the bare table, taken while sweeping, averaged;
- camera magnification (only when no board was laid: the board gives focal length and the
  camera's table height better, on any table): at each registration height the camera moves
  sideways by a known distance and the image shift of the textured table (phase
  correlation) gives metres per pixel at the table plane; a line through m/px against camera
  height gives the focal length (slope) and the table height seen by the camera (where m/px
  reaches zero);
- IR along-beam offset: the range sensor's table height minus the camera's table height;
- IR xy offset (needs the operator, who puts a box on the calibration patch and afterwards
  sets it aside): IR lines across the box find its edges where the sensor's published mount
  says the beam was; the camera (calibrated above) sees the box's top directly. The centre
  the camera sees minus the centre the IR edges give is where the beam really is relative
  to its published mount.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from moc.geometry import Pose
from moc.robot.calibrated import calibrated
from moc.robot.interface import Operator, Robot
from moc.scan.calibration import (
    CALIBRATION_VERSION,
    Calibration,
    CalibrationConfig,
    Magnification,
    calibration_path,
    calibration_version_of,
    load_calibration,
    save_calibration,
    xy_offset_of,
)
from moc.scan.camera_calibration import fit_magnification, hand_T_camera_of, measure_magnification
from moc.scan.camera_self_calibration import calibrate_camera
from moc.scan.range_calibration import measure_range_xy_offset, measure_table_z


def calibrate(
    robot: Robot,
    *,
    robot_id: str,
    config: CalibrationConfig | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    operator: Operator | None = None,
) -> Calibration:
    """Run the self-calibration; robot and human time are charged to the current phase.

    Without an operator the camera keeps its published lens and mount (camera None) and the
    IR xy offset is not measured (range_xy_offset_m None), nor with config.camera or
    config.range_xy_target None: everything else needs only bare table.
    """
    cfg = config or CalibrationConfig()
    t0 = robot.clock.now_s
    human_t0 = operator.clock.now_s if operator is not None else 0.0
    camera = None
    if operator is not None and cfg.camera is not None:
        camera = calibrate_camera(robot, operator, cfg.camera)
    robot = calibrated(robot, camera)
    hand_T_camera = hand_T_camera_of(robot)
    with_xy = operator is not None and cfg.range_xy_target is not None
    steps = len(cfg.camera_heights_m) + 1 + int(with_xy)
    table_z, noise, _ = measure_table_z(robot, cfg)
    if progress:
        progress("calibration", 1, steps)
    if camera is not None and camera.table_z_m is not None:
        # The board gave the lens (focal length) and the table under it, to a fraction of a
        # millimetre and in the frame of its calibrated mount; the magnification line would
        # measure them again, less well (~1 mm) and only on a textured table: a plain
        # laminate or a fine cloth shows phase correlation no shift to measure.
        mags: tuple[Magnification, ...] = ()
        fx_px = math.sqrt(camera.intrinsics.fx_px * camera.intrinsics.fy_px)
        table_z_camera = camera.table_z_m
    else:
        mags = _magnifications(robot, cfg, table_z, hand_T_camera, progress, steps)
        fx_px, table_z_camera = fit_magnification(mags)
    # A reading too long by b puts the IR table b too low: b = camera z - IR z.
    range_offset = table_z_camera - table_z
    xy: tuple[float, float] | None = None
    if with_xy:
        assert operator is not None
        xy = measure_range_xy_offset(
            robot,
            operator,
            config=cfg,
            table_z_camera_m=table_z_camera,
            range_offset_m=range_offset,
            fx_px=fx_px,
            hand_T_camera=hand_T_camera,
        ).offset_xy_m
        if progress:
            progress("calibration", steps, steps)
    return Calibration(
        robot=robot_id,
        table_z_m=table_z,
        table_z_camera_m=table_z_camera,
        range_offset_m=range_offset,
        range_noise_m=noise,
        range_xy_offset_m=None if xy is None else xy_offset_of(xy),
        fx_px=fx_px,
        magnifications=mags,
        robot_time_s=robot.clock.now_s - t0,
        human_time_s=(operator.clock.now_s - human_t0) if operator is not None else 0.0,
        camera=camera,
    )


def _magnifications(
    robot: Robot,
    cfg: CalibrationConfig,
    table_z_m: float,
    hand_T_camera: Pose,
    progress: Callable[[str, int, int], None] | None,
    steps: int,
) -> tuple[Magnification, ...]:
    """m/px at the table from each registration height, lowest first (the table height
    measurement left the hand low)."""
    mags: list[Magnification] = []
    cx, cy = cfg.centre_xy_m
    heights = sorted(cfg.camera_heights_m)
    for i, cam_z in enumerate(heights):
        mags.append(
            measure_magnification(
                robot,
                x_m=cx,
                y_m=cy,
                camera_z_m=table_z_m + cam_z,
                shift_m=cfg.shift_m * cam_z / heights[0],
                hand_T_camera=hand_T_camera,
            )
        )
        if progress:
            progress("calibration", i + 2, steps)
    return tuple(mags)


def add_range_xy_offset(
    robot: Robot, operator: Operator, calibration: Calibration, config: CalibrationConfig
) -> Calibration:
    """calibration with the IR xy offset measured now (its robot and human time added)."""
    t0, human_t0 = robot.clock.now_s, operator.clock.now_s
    robot = calibrated(robot, calibration.camera)
    measured = measure_range_xy_offset(
        robot,
        operator,
        config=config,
        table_z_camera_m=calibration.table_z_camera_m,
        range_offset_m=calibration.range_offset_m,
        fx_px=calibration.fx_px,
        hand_T_camera=hand_T_camera_of(robot),
    )
    return replace(
        calibration,
        range_xy_offset_m=xy_offset_of(measured.offset_xy_m),
        robot_time_s=calibration.robot_time_s + robot.clock.now_s - t0,
        human_time_s=calibration.human_time_s + operator.clock.now_s - human_t0,
    )


def load_or_calibrate(
    robot: Robot,
    *,
    robot_id: str,
    cache_dir: Path | str | None,
    config: CalibrationConfig | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    operator: Operator | None = None,
) -> tuple[Calibration, bool]:
    """The cached calibration of robot_id if there is one, else a fresh one (then cached).

    A cached file of an older version is treated as missing (recalibrated, replaced), and so
    is one without the camera when an operator could help measure it now. With an operator,
    a cached calibration without the IR xy offset gets it measured (and cached) now.
    Returns (calibration, measured_now).
    """
    cfg = config or CalibrationConfig()
    if cache_dir is not None:
        path = calibration_path(cache_dir, robot_id)
        if path.is_file() and _usable(path, cfg, operator):
            cached = load_calibration(path)
            if (
                cached.range_xy_offset_m is not None
                or operator is None
                or cfg.range_xy_target is None
            ):
                return cached, False
            completed = add_range_xy_offset(robot, operator, cached, cfg)
            save_calibration(completed, path)
            return completed, True
    calibration = calibrate(
        robot, robot_id=robot_id, config=cfg, progress=progress, operator=operator
    )
    if cache_dir is not None:
        save_calibration(calibration, calibration_path(cache_dir, robot_id))
    return calibration, True


def _usable(path: Path, config: CalibrationConfig, operator: Operator | None) -> bool:
    """Whether a cached calibration file serves now (its version, its camera)."""
    if calibration_version_of(path) != CALIBRATION_VERSION:
        return False
    wants_camera = operator is not None and config.camera is not None
    return not wants_camera or load_calibration(path).camera is not None
