"""The Robot protocol the whole pipeline runs on, and the human Operator beside it."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from moc.geometry import Pose
from moc.robot.clock import Clock
from moc.types import CameraIntrinsics, GripResult, Image, RangeSample


@runtime_checkable
class Robot(Protocol):
    """What moc needs from an arm with a wrist camera, wrist range sensor and gripper.

    Poses are table_T_hand in the table frame (origin on the table surface, z up).
    """

    clock: Clock

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The wrist camera's intrinsics."""
        ...

    def hand_pose(self) -> Pose:
        """The hand's current pose in the table frame."""
        ...

    def move_hand(self, table_T_hand: Pose, *, speed: float = 1.0) -> None:
        """Move the hand to a pose; raises UnreachableError naming the pose if it cannot."""
        ...

    def camera(self) -> Image:
        """Capture a wrist-camera image."""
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


@runtime_checkable
class Operator(Protocol):
    """What a human does beside the robot; each action advances the human-time clock."""

    clock: Clock

    def place_object(self, name: str, *, x_m: float, y_m: float, yaw_rad: float) -> None:
        """Put the named object on the table at (x, y) with the given yaw."""
        ...

    def reset_object(self, name: str) -> None:
        """Put the named object back where it was last placed."""
        ...
