"""CalibratedRobot: any Robot seen through its measured camera (lens, mount, own pixels)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from moc.geometry import Pose
from moc.robot.camera_model import CameraCalibration
from moc.robot.clock import Clock
from moc.robot.interface import Robot
from moc.robot.lifecycle import Closes
from moc.types import CameraIntrinsics, Fingers, GripResult, Image, RangeSample, Workspace


class CalibratedRobot(Closes):
    """A Robot whose camera() gives undistorted images with the calibrated intrinsics, posed
    by the calibrated mount, and marks the robot's own pixels; all else is the inner robot's."""

    def __init__(self, robot: Robot, camera: CameraCalibration) -> None:
        """robot seen through camera (measured on this robot: moc.scan.camera_self_calibration)."""
        self.inner = robot
        self.camera_calibration = camera
        self.clock: Clock = robot.clock
        self._maps = camera.undistortion_maps()
        # The lens maps some output pixels outside the sensor: they show nothing real.
        k = camera.intrinsics
        inside = (
            (self._maps[0] >= 0)
            & (self._maps[0] <= k.width_px - 1)
            & (self._maps[1] >= 0)
            & (self._maps[1] <= k.height_px - 1)
        )
        own = camera.own_pixels if camera.own_pixels is not None else np.zeros_like(inside)
        self.valid_mask = np.asarray(inside & ~own, dtype=bool)

    @property
    def identity(self) -> str:
        """The inner robot's identity."""
        return self.inner.identity

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The calibrated intrinsics of the undistorted images camera() returns."""
        return self.camera_calibration.intrinsics

    @property
    def hand_T_camera(self) -> Pose:
        """The calibrated camera mount (in the robot's believed hand frame)."""
        return self.camera_calibration.hand_T_camera

    @property
    def workspace(self) -> Workspace:
        """The inner robot's workspace."""
        return self.inner.workspace

    @property
    def max_hand_z_m(self) -> float:
        """The inner robot's highest crane height."""
        return self.inner.max_hand_z_m

    @property
    def fingers(self) -> Fingers:
        """The inner robot's fingers."""
        return self.inner.fingers

    @property
    def finger_slots(self) -> Mapping[str, Fingers]:
        """The inner robot's finger slots."""
        return self.inner.finger_slots

    def hand_pose(self) -> Pose:
        """The inner robot's hand pose."""
        return self.inner.hand_pose()

    def move_hand(self, table_T_hand: Pose, *, speed: float = 1.0) -> None:
        """Move the inner robot's hand."""
        self.inner.move_hand(table_T_hand, speed=speed)

    def camera(self) -> Image:
        """An undistorted image, calibrated intrinsics, table_T_camera = hand pose @ mount."""
        return self._through_lens(self.inner.camera())

    def crane_yaw_range_rad(self, table_T_hand: Pose) -> tuple[float, float]:
        """The inner robot's wrist yaw range."""
        return self.inner.crane_yaw_range_rad(table_T_hand)

    def sweep_camera(self, waypoints: Sequence[Pose], *, speed: float = 1.0) -> list[Image]:
        """The inner robot's camera sweep, each frame seen as camera() sees it."""
        return [self._through_lens(raw) for raw in self.inner.sweep_camera(waypoints, speed=speed)]

    def _through_lens(self, raw: Image) -> Image:
        """raw (the inner robot's image) undistorted and posed by the calibrated mount."""
        rgb = cv2.remap(
            raw.rgb,
            self._maps[0],
            self._maps[1],
            interpolation=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        # The inner image is posed at its hand pose @ its own (published) mount.
        table_T_hand = raw.table_T_camera @ self.inner.hand_T_camera.inverse()
        return Image(
            rgb=np.asarray(rgb, dtype=np.uint8),
            intrinsics=self.intrinsics,
            table_T_camera=table_T_hand @ self.hand_T_camera,
            robot_time_s=raw.robot_time_s,
            valid_mask=self.valid_mask,
        )

    def range_m(self) -> float | None:
        """The inner robot's range reading."""
        return self.inner.range_m()

    def sweep_range(
        self, table_T_hand_goal: Pose, *, speed: float = 1.0, rate_hz: float = 30.0
    ) -> list[RangeSample]:
        """The inner robot's range sweep."""
        return self.inner.sweep_range(table_T_hand_goal, speed=speed, rate_hz=rate_hz)

    def open_gripper(self) -> None:
        """Open the inner robot's gripper."""
        self.inner.open_gripper()

    def close_gripper(self) -> GripResult:
        """Close the inner robot's gripper."""
        return self.inner.close_gripper()

    def close(self) -> None:
        """Close the inner robot."""
        self.inner.close()


def calibrated(robot: Robot, camera: CameraCalibration | None) -> Robot:
    """robot seen through camera; robot itself when there is no camera calibration (and a
    CalibratedRobot is re-wrapped around its inner robot, never stacked)."""
    if camera is None:
        return robot
    inner = robot.inner if isinstance(robot, CalibratedRobot) else robot
    return CalibratedRobot(inner, camera)
