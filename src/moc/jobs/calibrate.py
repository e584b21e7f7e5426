"""The calibrate job: the robot measures its camera, IR sensor and table (with the operator's
help) and caches the result under its identity, so its next scan, pick or localization uses it.

A robot that only uses other robots' models never scans; this is how it calibrates first.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from moc.jobs.common import ProgressCallback, Report, calibration_cache_dir
from moc.robot import DEFAULT_BACKEND, open_station
from moc.scan.calibration import Calibration, calibration_path, save_calibration
from moc.scan.self_calibration import calibrate, load_or_calibrate


@dataclass(frozen=True, kw_only=True)
class CalibrateReport(Report):
    """What the robot measured about itself, where it is cached, what it cost."""

    robot_identity: str
    measured_now: bool  # False: the cached calibration was still good
    cache_file: str
    robot_time_s: float  # of this calibration (as recorded in it when it was cached)
    human_time_s: float
    table_z_m: float
    range_offset_mm: float
    range_xy_offset_mm: list[float] | None
    fx_px: float
    camera: dict[str, Any] | None  # the lens and mount summary; None: the published camera


def _camera_summary(calibration: Calibration) -> dict[str, Any] | None:
    """The measured camera as JSON values (None when it kept the published one)."""
    camera = calibration.camera
    if camera is None:
        return None
    k = camera.intrinsics
    return {
        "fx_px": round(k.fx_px, 2),
        "fy_px": round(k.fy_px, 2),
        "cx_px": round(k.cx_px, 2),
        "cy_px": round(k.cy_px, 2),
        "distortion": [round(v, 5) for v in camera.distortion],
        "hand_T_camera_xyz_mm": [round(v * 1000.0, 2) for v in camera.hand_T_camera.position_m],
        "reprojection_rms_px": round(camera.reprojection_rms_px, 3),
        "views_used": camera.views_used,
        "own_pixels_fraction": None
        if camera.own_pixels is None
        else round(float(camera.own_pixels.mean()), 4),
    }


def calibrate_job(
    *,
    seed: int = 0,
    force: bool = False,
    cache_dir: Path | str | None = None,
    progress: ProgressCallback | None = None,
    robot: str = DEFAULT_BACKEND,
    robot_options: Mapping[str, str] | None = None,
) -> CalibrateReport:
    """Calibrate the robot (force: even when its cached calibration is still good); cache it."""
    folder = Path(cache_dir) if cache_dir is not None else calibration_cache_dir()
    with open_station(robot, seed=seed, **dict(robot_options or {})) as station:
        identity = station.robot.identity
        if force:
            calibration = calibrate(
                station.robot, robot_id=identity, progress=progress, operator=station.operator
            )
            save_calibration(calibration, calibration_path(folder, identity))
            measured = True
        else:
            calibration, measured = load_or_calibrate(
                station.robot,
                robot_id=identity,
                cache_dir=folder,
                progress=progress,
                operator=station.operator,
            )
    xy = calibration.range_xy_offset_m
    return CalibrateReport(
        robot_identity=identity,
        measured_now=measured,
        cache_file=str(calibration_path(folder, identity)),
        robot_time_s=round(calibration.robot_time_s, 3),
        human_time_s=round(calibration.human_time_s, 3),
        table_z_m=round(calibration.table_z_m, 5),
        range_offset_mm=round(calibration.range_offset_m * 1000.0, 2),
        range_xy_offset_mm=None if xy is None else [round(v * 1000.0, 2) for v in xy],
        fx_px=round(calibration.fx_px, 2),
        camera=_camera_summary(calibration),
    )
