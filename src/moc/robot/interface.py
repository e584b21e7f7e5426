"""The Robot protocol the whole pipeline runs on, the human Operator beside it, and the
truth a simulator can report (never decide) with."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from types import TracebackType
from typing import Protocol, Self, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from moc.geometry import Pose
from moc.robot.clock import Clock
from moc.types import CameraIntrinsics, Fingers, GripResult, Image, RangeSample, Workspace


@runtime_checkable
class Robot(Protocol):
    """What moc needs from an arm with a wrist camera, wrist range sensor and gripper.

    Poses are table_T_hand in the table frame (origin on the table surface, z up). A robot
    holds resources (a simulator, a driver connection): close() releases them, and a robot
    is a context manager that closes on exit.
    """

    clock: Clock

    @property
    def identity(self) -> str:
        """This robot's name: one physical arm (its calibration is cached under it)."""
        ...

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The wrist camera's intrinsics."""
        ...

    @property
    def hand_T_camera(self) -> Pose:
        """Where the wrist camera sits on the hand (OpenCV camera frame), as the robot's
        specification or hand-eye calibration gives it."""
        ...

    @property
    def workspace(self) -> Workspace:
        """The table region over which the hand reaches crane poses at every yaw."""
        ...

    @property
    def max_hand_z_m(self) -> float:
        """The highest hand height above the table at which crane poses reach the workspace."""
        ...

    @property
    def fingers(self) -> Fingers:
        """The gripper's fingers as they are mounted now."""
        ...

    @property
    def finger_slots(self) -> Mapping[str, Fingers]:
        """The fingers each slot of the gripper would give, innermost first (the Operator
        moves them: Operator.change_fingers)."""
        ...

    def hand_pose(self) -> Pose:
        """The hand's current pose in the table frame."""
        ...

    def move_hand(self, table_T_hand: Pose, *, speed: float = 1.0) -> None:
        """Move the hand to a pose; raises UnreachableError naming the pose if it cannot.

        speed is a joint speed ratio in (0, 1], as Baxter's set_joint_position_speed takes it.
        """
        ...

    def camera(self) -> Image:
        """Capture a wrist-camera image."""
        ...

    def crane_yaw_range_rad(self, table_T_hand: Pose) -> tuple[float, float]:
        """The hand yaws (lowest, highest; rad, unwrapped, less than a turn apart) that a
        crane pose at table_T_hand's position reaches by turning the wrist's last joint
        alone from the arm's solution for table_T_hand: where a spin in place fits."""
        ...

    def sweep_camera(self, waypoints: Sequence[Pose], *, speed: float = 1.0) -> list[Image]:
        """Move the hand through waypoints (table_T_hand) without stopping, capturing a
        wrist image as it passes each; each image is posed where the robot believed the
        camera was then.

        Robot time is one move's time (no stop per frame); frames taken while moving may be
        smeared and lag their pose a little, as a real camera's do. Raises UnreachableError
        naming a pose the hand cannot reach in a straight line.
        """
        ...

    def range_m(self) -> float | None:
        """The wrist range sensor's reading in metres, None when out of range."""
        ...

    def sweep_range(
        self, table_T_hand_goal: Pose, *, speed: float = 1.0, rate_hz: float = 30.0
    ) -> list[RangeSample]:
        """Move the hand in a straight line to a pose, streaming range readings at rate_hz.

        Robot time is the move's time (no stop per reading), as with a range topic read while
        the arm moves; raises UnreachableError if no straight line reaches the goal.
        """
        ...

    def open_gripper(self) -> None:
        """Open the gripper fully."""
        ...

    def close_gripper(self) -> GripResult:
        """Close the gripper and report the finger opening and whether something is held."""
        ...

    def close(self) -> None:
        """Release the robot's resources; the robot is not used afterwards."""
        ...

    def __enter__(self) -> Self:
        """The robot itself."""
        ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        """close()."""
        ...


@runtime_checkable
class Operator(Protocol):
    """What a human does beside the robot; each action advances the human-time clock."""

    clock: Clock

    def place_object(self, name: str, *, x_m: float, y_m: float, yaw_rad: float) -> None:
        """Put the named object on the table at (x, y) with the given yaw."""
        ...

    def place_anywhere(self, name: str, *, x_m: float, y_m: float) -> None:
        """Put the named object down near (x, y) any way up and at any yaw (the robot does
        not mind how: a person may lay it on a side)."""
        ...

    def reset_object(self, name: str) -> None:
        """Put the named object back where it was last placed."""
        ...

    def remove_object(self, name: str) -> None:
        """Take the named object off the table (it can be placed again later)."""
        ...

    def change_fingers(self, slot: str) -> None:
        """Move the gripper's fingers to a slot of Robot.finger_slots (nothing if there)."""
        ...


@runtime_checkable
class TruthReader(Protocol):
    """What a simulator knows and a real workcell does not: for reports and scores only.

    Jobs read it after the robot has decided, to say how well it did; tasks never see it.
    """

    def object_pose(self, name: str) -> Pose:
        """Where the named object (as the operator placed it) truly is: table_T_object."""
        ...

    def in_hand(self, name: str) -> bool:
        """Whether the gripper truly holds the named object."""
        ...

    def hand_pose_reached(self, table_T_hand: Pose) -> Pose:
        """Where the hand truly goes when the arm is sent to table_T_hand (the pose it
        believes it reaches; for a calibrated robot, moc.robot.calibrated.sent_pose): how
        far the robot's own frame is off, at that pose."""
        ...

    def object_extents_m(self, name: str) -> tuple[float, float, float]:
        """The named object's true bounding box (x, y, z) in its body frame."""
        ...

    def picture(
        self, table_T_camera: Pose, *, width_px: int, height_px: int, fovy_deg: float
    ) -> NDArray[np.uint8]:
        """An RGB picture (H, W, 3) of the table from a camera at table_T_camera (OpenCV
        frame), with the robot hidden: for reports."""
        ...
