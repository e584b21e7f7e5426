"""Jobs after a scan look through the camera the scan calibrated (the cached calibration)."""

from __future__ import annotations

from pathlib import Path

from moc.jobs.common import calibrated_station
from moc.robot.calibrated import CalibratedRobot
from moc.robot.camera_model import CameraCalibration
from moc.scan.calibration import Calibration, calibration_path, save_calibration
from moc.sim import baxter
from moc.sim.config import SimConfig
from moc.sim.station import open_sim_station


def _calibration(robot_id: str, camera: CameraCalibration | None) -> Calibration:
    return Calibration(
        robot=robot_id,
        table_z_m=0.0,
        table_z_camera_m=0.0,
        range_offset_m=0.0,
        range_noise_m=0.005,
        range_xy_offset_m=None,
        fx_px=380.0,
        magnifications=(),
        robot_time_s=60.0,
        camera=camera,
    )


def test_a_job_sees_through_the_cached_camera_and_goes_on_without_one(tmp_path: Path) -> None:
    with open_sim_station(config=SimConfig(realism="ideal", cache_dir=str(tmp_path))) as station:
        identity = station.robot.identity
        # No calibration cached yet: the robot as it is.
        assert calibrated_station(station, tmp_path).robot is station.robot
        published = station.robot.intrinsics
        camera = CameraCalibration(
            intrinsics=published,
            distortion=(0.01, -0.02, 0.0, 0.0, 0.0),
            hand_T_camera=baxter.hand_T_camera,
            reprojection_rms_px=0.1,
            views_used=20,
            robot_time_s=55.0,
            human_time_s=10.0,
        )
        save_calibration(_calibration(identity, camera), calibration_path(tmp_path, identity))
        seeing = calibrated_station(station, tmp_path)
        assert isinstance(seeing.robot, CalibratedRobot)
        assert seeing.robot.camera_calibration.distortion == camera.distortion
        assert seeing.robot.clock is station.robot.clock  # robot time is still counted
        image = seeing.robot.camera()
        assert image.intrinsics == camera.intrinsics and image.valid_mask is not None
        # A calibration without a camera, or an unreadable file: the robot as it is.
        save_calibration(_calibration(identity, None), calibration_path(tmp_path, identity))
        assert calibrated_station(station, tmp_path).robot is station.robot
        calibration_path(tmp_path, identity).write_text("version: 1\n")
        assert calibrated_station(station, tmp_path).robot is station.robot
