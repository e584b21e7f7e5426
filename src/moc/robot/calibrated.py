"""CalibratedRobot: any Robot seen through its measured camera (lens, mount, own pixels) and,
when it reports its joints, with its measured joint zero errors corrected."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.geometry import Pose
from moc.robot.camera_model import CameraCalibration
from moc.robot.clock import Clock
from moc.robot.interface import Robot
from moc.robot.joint_correction import JointCorrection, blend, fraction_along
from moc.robot.kinematics import JointSensing
from moc.robot.lifecycle import Closes
from moc.types import CameraIntrinsics, Fingers, GripResult, Image, RangeSample, Workspace


class CalibratedRobot(Closes):
    """A Robot whose camera() gives undistorted images with the calibrated intrinsics, posed
    by the calibrated mount, and marks the robot's own pixels.

    With the arm's joint offsets measured (CameraCalibration.joint_offsets_rad) and an inner
    robot that reports its joints, poses are in the corrected frame: hand_pose() and every
    image and range reading are the inner robot's corrected, and a hand sent to a pose is
    sent where the corrected kinematics put it there (moc.robot.joint_correction). All else
    is the inner robot's.
    """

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
        offsets = camera.joint_offsets_rad
        self.correction = (
            JointCorrection(robot, offsets)
            if offsets is not None and isinstance(robot, JointSensing)
            else None
        )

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

    def _joints(self) -> NDArray[np.float64]:
        assert self.correction is not None
        return self.correction.robot.joint_positions()

    def hand_pose(self) -> Pose:
        """The inner robot's hand pose (corrected when the joint offsets are known)."""
        believed = self.inner.hand_pose()
        if self.correction is None:
            return believed
        return self.correction.left(self._joints()) @ believed

    def command_pose(self, table_T_hand: Pose) -> Pose:
        """The pose the inner robot is sent so that its hand reaches table_T_hand in this
        robot's frame (the pose itself without joint offsets)."""
        if self.correction is None:
            return table_T_hand
        return self.correction.command(table_T_hand)[0]

    def move_hand(self, table_T_hand: Pose, *, speed: float = 1.0) -> None:
        """Move the inner robot's hand to table_T_hand in this robot's frame."""
        self.inner.move_hand(self.command_pose(table_T_hand), speed=speed)

    def camera(self) -> Image:
        """An undistorted image, calibrated intrinsics, table_T_camera = hand pose @ mount."""
        raw = self.inner.camera()
        return self._through_lens(raw, None if self.correction is None else self._joints())

    def crane_yaw_range_rad(self, table_T_hand: Pose) -> tuple[float, float]:
        """The inner robot's wrist yaw range at the pose it is sent for table_T_hand."""
        return self.inner.crane_yaw_range_rad(self.command_pose(table_T_hand))

    def sweep_camera(self, waypoints: Sequence[Pose], *, speed: float = 1.0) -> list[Image]:
        """The inner robot's camera sweep through waypoints (this robot's frame), each frame
        seen as camera() sees it."""
        if self.correction is None:
            raws = self.inner.sweep_camera(waypoints, speed=speed)
            return [self._through_lens(raw) for raw in raws]
        seed = self._joints()
        commands, joints = [], []
        for waypoint in waypoints:
            command, seed = self.correction.command(waypoint, seed)
            commands.append(command)
            joints.append(seed)
        raws = self.inner.sweep_camera(commands, speed=speed)
        mount = self.inner.hand_T_camera.inverse()
        return [
            self._through_lens(raw, self.correction.joints_of(raw.table_T_camera @ mount, q))
            for raw, q in zip(raws, joints, strict=True)
        ]

    def _through_lens(self, raw: Image, joint_rad: NDArray[np.float64] | None = None) -> Image:
        """raw (the inner robot's image) undistorted and posed by the calibrated mount (and
        the joint correction at the readings joint_rad it was taken at)."""
        rgb = cv2.remap(
            raw.rgb,
            self._maps[0],
            self._maps[1],
            interpolation=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        # The inner image is posed at its hand pose @ its own (published) mount.
        table_T_hand = raw.table_T_camera @ self.inner.hand_T_camera.inverse()
        if self.correction is not None and joint_rad is not None:
            table_T_hand = self.correction.left(joint_rad) @ table_T_hand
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
        """The inner robot's range sweep to table_T_hand_goal (this robot's frame); with the
        joint offsets known, each reading is re-posed by the correction blended between the
        sweep's two ends (it changes by a hair over a sweep)."""
        if self.correction is None:
            return self.inner.sweep_range(table_T_hand_goal, speed=speed, rate_hz=rate_hz)
        start_rad = self._joints()
        command, end_rad = self.correction.command(table_T_hand_goal, start_rad)
        samples = self.inner.sweep_range(command, speed=speed, rate_hz=rate_hz)
        if not samples:
            return samples
        left0, left1 = self.correction.left(start_rad), self.correction.left(end_rad)
        first = samples[0].table_T_range.position_m
        last = samples[-1].table_T_range.position_m
        return [
            dataclasses.replace(
                s,
                table_T_range=blend(
                    left0, left1, fraction_along(s.table_T_range.position_m, first, last)
                )
                @ s.table_T_range,
            )
            for s in samples
        ]

    def open_gripper(self) -> None:
        """Open the inner robot's gripper."""
        self.inner.open_gripper()

    def close_gripper(self) -> GripResult:
        """Close the inner robot's gripper."""
        return self.inner.close_gripper()

    def close(self) -> None:
        """Close the inner robot."""
        self.inner.close()


def sent_pose(robot: Robot, table_T_hand: Pose) -> Pose:
    """The pose the arm itself is sent for robot's hand to reach table_T_hand in robot's
    frame (a CalibratedRobot's joint correction; any other robot's pose as it is): what a
    TruthReader's hand_pose_reached takes."""
    return robot.command_pose(table_T_hand) if isinstance(robot, CalibratedRobot) else table_T_hand


def calibrated(robot: Robot, camera: CameraCalibration | None) -> Robot:
    """robot seen through camera; robot itself when there is no camera calibration (and a
    CalibratedRobot is re-wrapped around its inner robot, never stacked)."""
    if camera is None:
        return robot
    inner = robot.inner if isinstance(robot, CalibratedRobot) else robot
    return CalibratedRobot(inner, camera)
