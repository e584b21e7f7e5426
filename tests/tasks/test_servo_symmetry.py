"""Servo and template capture on a symmetric object, with a flat-world robot (no simulator).

The robot's camera sees the table plane z = 0 through a homography of a texture: a smooth
random table with an n-fold symmetric or an asymmetric disc pattern on it, which the test
moves. Ground truth is known exactly, so yaw modulo the symmetry can be checked.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from moc.geometry import Pose
from moc.model import CONTINUOUS_SYMMETRY, RegistrationCrop
from moc.perception.registration import registered_frame
from moc.robot.clock import Clock
from moc.tasks.servo import ServoResult, capture_registration_crops, servo_to_object
from moc.types import CameraIntrinsics, Image

TEXTURE_M_PER_PX = 0.0005
TEXTURE_ORIGIN_M = (-0.3, -0.3)  # table (x, y) of texture pixel (0, 0)
TEXTURE_PX = 1200
HAND_T_CAMERA = Pose(position_m=np.array([0.012, -0.038, -0.105]))
OBJECT_RADIUS_M = 0.07  # fills the compared disc of the 0.255 m template


def _pattern(order: int, side_px: int) -> NDArray[np.float64]:
    """A disc pattern (side_px square) repeating every 360/order degrees (1: asymmetric)."""
    c = (side_px - 1) / 2
    yy, xx = np.mgrid[0:side_px, 0:side_px].astype(np.float64)
    r, th = np.hypot(xx - c, yy - c), np.arctan2(yy - c, xx - c)
    spokes = np.cos(order * th + 0.06 * r)
    return np.asarray(128 + 90 * spokes * np.exp(-r / (0.6 * side_px)), dtype=np.float64)


class FlatWorld:
    """A Robot whose camera looks at a textured table plane (hand moves are instant)."""

    def __init__(self, order: int) -> None:
        rng = np.random.default_rng(11)
        table = rng.random((60, 60)) * 70 + 95
        self.table = cv2.resize(table, (TEXTURE_PX, TEXTURE_PX), interpolation=cv2.INTER_CUBIC)
        side = round(2 * OBJECT_RADIUS_M / TEXTURE_M_PER_PX) | 1
        self.pattern = _pattern(order, side)
        self.clock = Clock()
        self._intr = CameraIntrinsics.from_fovy(640, 400, 55.0)
        self._hand = Pose(position_m=np.array([0.0, 0.0, 0.4]))
        self.texture = self.table
        self.object_pose = Pose()

    def place(self, x_m: float, y_m: float, yaw_rad: float) -> None:
        """Put the pattern's centre at (x, y), turned by yaw (table frame)."""
        side = self.pattern.shape[0]
        c = (side - 1) / 2
        u = (x_m - TEXTURE_ORIGIN_M[0]) / TEXTURE_M_PER_PX
        v = (y_m - TEXTURE_ORIGIN_M[1]) / TEXTURE_M_PER_PX
        # Texture rows grow with table y, so a table yaw turns +u towards +v.
        mat = cv2.getRotationMatrix2D((c, c), -math.degrees(yaw_rad), 1.0)
        mat[:, 2] += (u - c, v - c)
        size = (TEXTURE_PX, TEXTURE_PX)
        warped = cv2.warpAffine(self.pattern, mat, size, flags=cv2.INTER_LINEAR)
        disc = np.zeros((side, side), np.float64)
        cv2.circle(disc, (round(c), round(c)), round(c) - 1, 1.0, -1)
        alpha = cv2.warpAffine(disc, mat, size, flags=cv2.INTER_LINEAR)
        self.texture = alpha * warped + (1 - alpha) * self.table
        rot = np.array(
            [
                [math.cos(yaw_rad), -math.sin(yaw_rad), 0.0],
                [math.sin(yaw_rad), math.cos(yaw_rad), 0.0],
                [0.0, 0.0, 1.0],
            ]
        )
        self.object_pose = Pose.from_rotation(rot, np.array([x_m, y_m, 0.0]))

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The camera's intrinsics."""
        return self._intr

    @property
    def hand_T_camera(self) -> Pose:
        """The camera's mount on the hand."""
        return HAND_T_CAMERA

    def hand_pose(self) -> Pose:
        """Where the hand is."""
        return self._hand

    def move_hand(self, table_T_hand: Pose, *, speed: float = 1.0) -> None:
        """Teleport the hand (0.5 s on the clock)."""
        self._hand = table_T_hand
        self.clock.advance(0.5)

    def camera(self) -> Image:
        """The table plane seen from the camera: a homography of the texture."""
        cam = self._hand @ HAND_T_CAMERA
        r_t = cam.rotation.T
        s = TEXTURE_M_PER_PX
        plane = np.array([[s, 0, TEXTURE_ORIGIN_M[0]], [0, s, TEXTURE_ORIGIN_M[1]], [0, 0, 0]])
        plane[:, 2] -= cam.position_m
        k = self._intr
        kmat = np.array([[k.fx_px, 0, k.cx_px], [0, k.fy_px, k.cy_px], [0, 0, 1.0]])
        homography = kmat @ r_t @ plane
        gray = cv2.warpPerspective(self.texture, homography, (640, 400), flags=cv2.INTER_LINEAR)
        g = np.clip(gray, 0, 255).astype(np.uint8)
        return Image(
            rgb=np.dstack([g, g, g]),
            intrinsics=self._intr,
            table_T_camera=cam,
            robot_time_s=self.clock.now_s,
        )

    def range_m(self) -> float | None:
        """No range sensor in this world."""
        return None


def _yaw(pose: Pose) -> float:
    return math.atan2(float(pose.rotation[1, 0]), float(pose.rotation[0, 0]))


def _scan(world: FlatWorld, offset_m: tuple[float, float]) -> list:  # type: ignore[type-arg]
    """Templates over the object's mark, which is offset_m off its true centre."""
    world.place(0.03, -0.03, 0.0)
    return capture_registration_crops(
        world,  # type: ignore[arg-type]
        HAND_T_CAMERA,
        x_m=0.03 + offset_m[0],
        y_m=-0.03 + offset_m[1],
        camera_heights_m=(0.255, 0.35),
        camera_x_yaw_rad=math.pi,
    )


@pytest.mark.parametrize(("order", "yaw_deg"), [(4, 130.0), (3, -100.0)])
def test_servo_on_symmetric_object_reports_yaw_modulo_its_order(order: int, yaw_deg: float) -> None:
    world = FlatWorld(order)
    crops = _scan(world, (0.003, -0.002))  # the mark is 3.6 mm off the rotation centre
    assert [c.rotational_symmetry for c in crops] == [order, order]
    # The templates were re-centred on the rotation centre: the registered origin is there.
    origin = registered_frame(crops[0]).position_m
    assert math.hypot(origin[0] - 0.03, origin[1] + 0.03) < 0.001
    result, truth = _move_and_servo(
        world, crops, (0.08, 0.05, math.radians(yaw_deg)), start_xy_m=(0.095, 0.04)
    )
    assert result.converged and result.symmetry_order == order and result.yaw_defined
    est = result.table_T_object.position_m
    assert math.hypot(est[0] - truth.position_m[0], est[1] - truth.position_m[1]) < 0.001
    err = math.remainder(_yaw(result.table_T_object) - _yaw(truth), 2 * math.pi / order)
    assert abs(math.degrees(err)) < 1.0
    # The servo turned the camera to the nearest equivalent yaw: no more than half a period.
    assert abs(result.residuals_rad[-1]) <= math.pi / order


def _move_and_servo(
    world: FlatWorld,
    crops: list[RegistrationCrop],
    place: tuple[float, float, float],
    *,
    start_xy_m: tuple[float, float],
) -> tuple[ServoResult, Pose]:
    """Move the scanned object to place (x, y, yaw), servo from start; (result, true frame)."""
    scan_pose = world.object_pose
    world.place(*place)
    result = servo_to_object(
        world,  # type: ignore[arg-type]
        crops,
        start_xy_m=start_xy_m,
        yaw_rad=0.0,
        height_m=0.255,
    )
    return result, world.object_pose @ scan_pose.inverse() @ registered_frame(crops[0])


def test_asymmetric_object_keeps_its_full_yaw() -> None:
    world = FlatWorld(1)
    crops = _scan(world, (0.0, 0.0))
    assert [c.rotational_symmetry for c in crops] == [1, 1]
    result, truth = _move_and_servo(
        world, crops, (-0.05, 0.06, math.radians(150.0)), start_xy_m=(-0.04, 0.05)
    )
    assert result.symmetry_order == 1 and result.yaw_defined
    err = math.remainder(_yaw(result.table_T_object) - _yaw(truth), 2 * math.pi)
    assert abs(math.degrees(err)) < 1.0


def test_continuous_symmetry_servo_leaves_yaw_undefined() -> None:
    world = FlatWorld(1)
    # Concentric rings only: the same at every turn.
    side = world.pattern.shape[0]
    c = (side - 1) / 2
    yy, xx = np.mgrid[0:side, 0:side].astype(np.float64)
    world.pattern = 128 + 90 * np.cos(0.25 * np.hypot(xx - c, yy - c))
    crops = _scan(world, (0.0, 0.0))
    assert crops[0].rotational_symmetry == CONTINUOUS_SYMMETRY
    result, truth = _move_and_servo(
        world, crops, (0.02, 0.1, math.radians(-70.0)), start_xy_m=(0.03, 0.09)
    )
    assert not result.yaw_defined and result.registration.theta_rad is None
    assert all(r == 0.0 for r in result.residuals_rad)
    est = result.table_T_object.position_m
    assert math.hypot(est[0] - truth.position_m[0], est[1] - truth.position_m[1]) < 0.001
