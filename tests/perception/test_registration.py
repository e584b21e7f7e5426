"""Registration crops and the NCC localizer on the real simulator: known motions recovered."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from moc.errors import ConfigError, DataError, LocalizationError
from moc.geometry import Pose
from moc.model import RegistrationCrop
from moc.perception.registration import (
    Localizer,
    RegistrationConfig,
    make_registration_crop,
    registered_frame,
)
from moc.sim.baxter import hand_T_camera
from moc.sim.config import SimConfig
from moc.sim.robot import SimRobot
from moc.tasks.servo import capture_registration_crops, hand_pose_for_camera

SCAN_XY_M = (0.03, -0.03)


@pytest.fixture(scope="module")
def scanned(
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[tuple[SimRobot, list[RegistrationCrop], Pose]]:
    """A robot with a mug scanned at two heights: (robot, crops, scan-time object pose)."""
    robot = SimRobot(
        SimConfig(realism="ideal", cache_dir=str(tmp_path_factory.mktemp("moc_cache")))
    )
    robot.operator.place_object("ycb:025_mug", x_m=SCAN_XY_M[0], y_m=SCAN_XY_M[1], yaw_rad=0.0)
    crops = capture_registration_crops(
        robot,
        hand_T_camera,
        x_m=SCAN_XY_M[0],
        y_m=SCAN_XY_M[1],
        camera_heights_m=(0.255, 0.388),
        camera_x_yaw_rad=math.pi,
    )
    scan_pose = robot.workcell.object_pose(robot.operator.instance("ycb:025_mug"))
    yield robot, crops, scan_pose
    robot.workcell.close()


def _planar(pose: Pose) -> tuple[float, float, float]:
    x_axis = pose.rotation[:, 0]
    return float(pose.position_m[0]), float(pose.position_m[1]), math.atan2(x_axis[1], x_axis[0])


def test_crop_geometry_and_registered_frame(
    scanned: tuple[SimRobot, list[RegistrationCrop], Pose],
) -> None:
    _, crops, _ = scanned
    low = crops[0]
    assert low.rgb.shape == (100, 100, 3)
    assert low.height_m == pytest.approx(0.255, abs=2e-3)
    fx = 0.5 * 400 / math.tan(math.radians(SimConfig(realism="ideal").camera_fovy_deg) / 2)
    assert low.m_per_px == pytest.approx(2 * low.height_m / fx, rel=1e-6)
    x, y, theta = _planar(registered_frame(low))
    assert (x, y) == pytest.approx(SCAN_XY_M, abs=1e-4)
    # Camera yaw pi: the image x axis points along table -x.
    assert abs(math.remainder(theta - math.pi, 2 * math.pi)) < 1e-3


def test_calibrated_m_per_px_override_and_bad_sizes(
    scanned: tuple[SimRobot, list[RegistrationCrop], Pose],
) -> None:
    robot, _, _ = scanned
    image = robot.camera()
    crop = make_registration_crop(image, table_z_m=0.0, m_per_px=0.00123)
    assert crop.m_per_px == 0.00123
    with pytest.raises(ConfigError, match="crop_px"):
        make_registration_crop(image, table_z_m=0.0, crop_px=50, out_px=100)


@pytest.mark.parametrize(
    ("dx_m", "dy_m", "dtheta_deg"),
    [(0.04, -0.03, 25.0), (-0.05, 0.06, 90.0), (0.02, 0.05, 170.0), (0.06, 0.02, -120.0)],
)
def test_locate_recovers_known_motion(
    scanned: tuple[SimRobot, list[RegistrationCrop], Pose],
    dx_m: float,
    dy_m: float,
    dtheta_deg: float,
) -> None:
    robot, crops, scan_pose = scanned
    name = "ycb:025_mug"
    robot.operator.place_object(
        name, x_m=SCAN_XY_M[0] + dx_m, y_m=SCAN_XY_M[1] + dy_m, yaw_rad=math.radians(dtheta_deg)
    )
    now_pose = robot.workcell.object_pose(robot.operator.instance(name))
    truth = now_pose @ scan_pose.inverse() @ registered_frame(crops[0])
    tx, ty, tth = _planar(truth)
    # Look from the scan height straight over where the object now is (as a servo step would),
    # with the camera at a different yaw than at scan time.
    robot.move_hand(
        hand_pose_for_camera(
            hand_T_camera,
            x_m=tx + 0.004,
            y_m=ty - 0.003,
            camera_z_m=0.255,
            camera_x_yaw_rad=math.pi + 0.3,
        )
    )
    reg = Localizer().locate(robot.camera(), crops, table_z_m=0.0)
    assert reg.template_index == 0
    assert reg.score > 0.8
    assert math.hypot(reg.x_m - tx, reg.y_m - ty) < 0.003
    assert abs(math.degrees(math.remainder(reg.theta_rad - tth, 2 * math.pi))) < 3.0


def test_absent_object_raises(scanned: tuple[SimRobot, list[RegistrationCrop], Pose]) -> None:
    robot, crops, _ = scanned
    # Look at an empty part of the table, far from the mug.
    robot.operator.place_object("ycb:025_mug", x_m=0.14, y_m=0.28, yaw_rad=0.0)
    robot.move_hand(
        hand_pose_for_camera(
            hand_T_camera, x_m=-0.08, y_m=-0.30, camera_z_m=0.255, camera_x_yaw_rad=0.0
        )
    )
    with pytest.raises(LocalizationError, match="object not found"):
        Localizer().locate(robot.camera(), crops)


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ConfigError, match="valid: gray, rgb"):
        RegistrationConfig(channels="hsv")
    with pytest.raises(ConfigError, match="odd"):
        RegistrationConfig(scales=2)
    with pytest.raises(DataError, match="no registration templates"):
        Localizer().choose_template([], 0.3)


def test_synthetic_rotation_is_recovered_without_simulator() -> None:
    """Pure-image check of the rotation sign: a textured patch rotated by a known angle."""
    rng = np.random.default_rng(3)
    import cv2

    from moc.types import CameraIntrinsics, Image

    noise = (rng.random((60, 60)) * 255).astype(np.uint8)
    big = cv2.resize(noise, (640, 640), interpolation=cv2.INTER_CUBIC)
    rgb = np.dstack([big] * 3)[120:520, :]  # (400, 640, 3)
    intr = CameraIntrinsics.from_fovy(640, 400, 55.0)
    cam = Pose.from_rotation(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 0.3]))
    crop = make_registration_crop(
        Image(rgb=rgb, intrinsics=intr, table_T_camera=cam, robot_time_s=0.0), table_z_m=0.0
    )
    angle_deg = 40.0  # in the image, from +u towards +v
    rot = cv2.getRotationMatrix2D((intr.cx_px + 30, intr.cy_px - 20), -angle_deg, 1.0)
    moved = cv2.warpAffine(rgb, rot, (640, 400), flags=cv2.INTER_LINEAR)
    image = Image(rgb=moved, intrinsics=intr, table_T_camera=cam, robot_time_s=0.0)
    reg = Localizer(RegistrationConfig(suppress_static=False)).locate(image, [crop])
    assert math.degrees(reg.rotation_rad) == pytest.approx(angle_deg, abs=1.0)
    # Pixel-offset maps to the table: image +u is table +x, image +v is table -y here.
    th0 = _planar(registered_frame(crop))[2]
    assert reg.theta_rad == pytest.approx(th0 - math.radians(angle_deg), abs=0.02)
