"""An arm's forward kinematics as its driver publishes them, and the robots that report joints.

A real arm ships its kinematic description (Baxter's URDF); a driver that reads the joint
encoders and publishes that chain lets the calibration fit what the encoders get wrong (each
joint's zero, moc.scan.joint_offsets) and the calibrated robot correct for it
(moc.robot.calibrated). The chain is a serial one of revolute joints, each turning about its
own z axis, as URDF joint origins describe them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from scipy.spatial.transform import Rotation

from moc.errors import ConfigError, UnreachableError
from moc.geometry import FloatArray, Pose

# The solver's stopping point: far inside a millimetre and a tenth of a degree.
_TOL_POS_M = 1e-6
_TOL_ROT_RAD = 1e-6
_DAMPING = 1e-6
_MAX_ITERS = 30
_MAX_STEP_RAD = 0.2


def _rot_z(angle_rad: float) -> FloatArray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array(
        [[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    )


@dataclass(frozen=True, kw_only=True, eq=False)
class SerialChain:
    """A serial arm: table_T_base, each joint's frame in its parent's at zero angle (the
    joint turns about its z), and the last joint's frame to the hand."""

    table_T_base: Pose
    joint_origins: tuple[Pose, ...]
    flange_T_hand: Pose

    def __post_init__(self) -> None:
        if not self.joint_origins:
            raise ConfigError("a serial chain needs at least one joint")

    @property
    def joints(self) -> int:
        """How many joints the chain has."""
        return len(self.joint_origins)

    def _check(self, joint_rad: Sequence[float] | FloatArray) -> FloatArray:
        q = np.asarray(joint_rad, dtype=np.float64).ravel()
        if q.shape != (self.joints,) or not np.all(np.isfinite(q)):
            raise ConfigError(f"the chain needs {self.joints} finite joint angles, got {q}")
        return q

    def _pass(self, q: FloatArray) -> tuple[FloatArray, list[FloatArray]]:
        """One walk down the chain: table_T_hand (4, 4) and each joint's frame (4, 4)."""
        frames = []
        out = self.table_T_base.matrix()
        for origin, angle in zip(self.joint_origins, q, strict=True):
            out = out @ origin.matrix()
            frames.append(out)
            out = out @ _rot_z(float(angle))
        return out @ self.flange_T_hand.matrix(), frames

    @staticmethod
    def _jacobian(hand: FloatArray, frames: list[FloatArray]) -> FloatArray:
        jac = np.zeros((6, len(frames)))
        for i, frame in enumerate(frames):
            axis, point = frame[:3, 2], frame[:3, 3]
            jac[:3, i] = np.cross(axis, hand[:3, 3] - point)
            jac[3:, i] = axis
        return jac

    def forward(self, joint_rad: Sequence[float] | FloatArray) -> Pose:
        """table_T_hand at the joint angles (rad)."""
        return Pose.from_matrix(self._pass(self._check(joint_rad))[0])

    def jacobian(self, joint_rad: Sequence[float] | FloatArray) -> FloatArray:
        """(6, n): the hand's linear (m/rad) and angular velocity per joint, table frame."""
        return self._jacobian(*self._pass(self._check(joint_rad)))

    def solve(
        self,
        table_T_hand: Pose,
        *,
        seed_rad: Sequence[float] | FloatArray,
        offsets_rad: Sequence[float] | FloatArray | None = None,
    ) -> FloatArray:
        """Joint readings q near seed_rad with forward(q + offsets_rad) = table_T_hand.

        Damped least squares from the seed: for the small corrections this serves (a pose
        the arm already nearly reaches), not a global solver. UnreachableError if it does
        not converge.
        """
        q = self._check(seed_rad).copy()
        offsets = np.zeros(self.joints) if offsets_rad is None else self._check(offsets_rad)
        goal = table_T_hand.matrix()
        for _ in range(_MAX_ITERS):
            here, frames = self._pass(q + offsets)
            turn = Rotation.from_matrix(goal[:3, :3] @ here[:3, :3].T).as_rotvec()
            error = np.concatenate([goal[:3, 3] - here[:3, 3], turn])
            if np.linalg.norm(error[:3]) < _TOL_POS_M and np.linalg.norm(error[3:]) < _TOL_ROT_RAD:
                return q
            jac = self._jacobian(here, frames)
            step = jac.T @ np.linalg.solve(jac @ jac.T + _DAMPING * np.eye(6), error)
            biggest = float(np.max(np.abs(step)))
            if biggest > _MAX_STEP_RAD:
                step *= _MAX_STEP_RAD / biggest
            q = q + step
        raise UnreachableError(
            f"the arm's kinematics found no joints near the seed for {table_T_hand}"
        )


@runtime_checkable
class JointSensing(Protocol):
    """A robot that reports its joint encoders and publishes its arm's kinematics; its
    hand_pose() is kinematics.forward(joint_positions())."""

    @property
    def kinematics(self) -> SerialChain:
        """The arm's published kinematic chain (table frame to hand)."""
        ...

    def joint_positions(self) -> FloatArray:
        """What the joint encoders read now (rad)."""
        ...
