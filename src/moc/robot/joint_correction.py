"""An arm's measured joint zero errors applied: corrected hand poses, and the commands that
reach a corrected pose (for moc.robot.calibrated)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from moc.errors import UnreachableError
from moc.geometry import FloatArray, Pose
from moc.robot.kinematics import JointSensing


class JointCorrection:
    """The arm's own frame (its kinematics on its encoders) turned into the corrected one
    (the same kinematics on the encoders plus the measured offsets), and back."""

    def __init__(self, robot: JointSensing, offsets_rad: Sequence[float]) -> None:
        """robot's kinematics with its joints off by offsets_rad (true minus reading)."""
        self.robot = robot
        self.chain = robot.kinematics
        self.offsets = np.asarray(offsets_rad, dtype=np.float64)

    def left(self, joint_rad: FloatArray) -> Pose:
        """table_T_table that takes the believed hand pose at joint_rad to the corrected one."""
        return (
            self.chain.forward(joint_rad + self.offsets) @ self.chain.forward(joint_rad).inverse()
        )

    def joints_of(self, believed_hand: Pose, seed_rad: FloatArray) -> FloatArray:
        """The readings near seed_rad at which the arm believes its hand is at believed_hand."""
        return self.chain.solve(believed_hand, seed_rad=seed_rad)

    def corrected(self, believed_hand: Pose, seed_rad: FloatArray | None = None) -> Pose:
        """Where the hand is, in the corrected frame, when the arm believes believed_hand
        (readings found near seed_rad, default the arm's readings now)."""
        seed = self.robot.joint_positions() if seed_rad is None else seed_rad
        return self.left(self.joints_of(believed_hand, seed)) @ believed_hand

    def command(
        self, table_T_hand: Pose, seed_rad: FloatArray | None = None
    ) -> tuple[Pose, FloatArray]:
        """(the pose to send the arm, its readings there) for the hand to reach table_T_hand
        in the corrected frame; readings found near seed_rad (default the arm's now).

        When no readings near the seed reach it (a pose far from where the arm is, past a
        joint's turn), the pose is sent as it is: the arm's own solver decides whether it
        is reachable, and the hand lands within the correction's millimetres."""
        seed = self.robot.joint_positions() if seed_rad is None else seed_rad
        try:
            joints = self.chain.solve(table_T_hand, seed_rad=seed, offsets_rad=self.offsets)
        except UnreachableError:
            return table_T_hand, np.asarray(seed, dtype=np.float64)
        return self.chain.forward(joints), joints


def blend(a: Pose, b: Pose, fraction: float) -> Pose:
    """The pose fraction of the way from a to b (translation linear, rotation along the arc)."""
    f = float(np.clip(fraction, 0.0, 1.0))
    turn = Rotation.from_matrix(b.rotation @ a.rotation.T).as_rotvec()
    rotation = Rotation.from_rotvec(f * turn).as_matrix() @ a.rotation
    return Pose.from_rotation(rotation, (1.0 - f) * a.position_m + f * b.position_m)


def fraction_along(point_m: FloatArray, start_m: FloatArray, end_m: FloatArray) -> float:
    """How far along start -> end the point's projection lies (0 at start, 1 at end)."""
    span = end_m - start_m
    length2 = float(np.dot(span, span))
    if length2 < 1e-12:
        return 0.0
    return float(np.clip(np.dot(point_m - start_m, span) / length2, 0.0, 1.0))
