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


def _rotvec(rotation: FloatArray) -> FloatArray:
    """Axis-angle (3,) of a rotation (3, 3) near identity (the solver's small errors)."""
    vee = np.array(
        [
            rotation[2, 1] - rotation[1, 2],
            rotation[0, 2] - rotation[2, 0],
            rotation[1, 0] - rotation[0, 1],
        ]
    )
    sin_a = 0.5 * float(np.linalg.norm(vee))
    cos_a = 0.5 * (float(np.trace(rotation)) - 1.0)
    angle = float(np.arctan2(sin_a, cos_a))
    if sin_a < 1e-12:
        return np.asarray(0.5 * vee)
    return np.asarray(vee * (angle / (2.0 * sin_a)))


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

    def forward(self, joint_rad: Sequence[float] | FloatArray) -> Pose:
        """table_T_hand at the joint angles (rad)."""
        q = self._check(joint_rad)
        out = self.table_T_base.matrix()
        for origin, angle in zip(self.joint_origins, q, strict=True):
            out = out @ origin.matrix() @ _rot_z(float(angle))
        return Pose.from_matrix(out @ self.flange_T_hand.matrix())

    def jacobian(self, joint_rad: Sequence[float] | FloatArray) -> FloatArray:
        """(6, n): the hand's linear (m/rad) and angular velocity per joint, table frame."""
        q = self._check(joint_rad)
        frames = []
        out = self.table_T_base.matrix()
        for origin, angle in zip(self.joint_origins, q, strict=True):
            out = out @ origin.matrix()
            frames.append(out.copy())
            out = out @ _rot_z(float(angle))
        hand = (out @ self.flange_T_hand.matrix())[:3, 3]
        jac = np.zeros((6, self.joints))
        for i, frame in enumerate(frames):
            axis, point = frame[:3, 2], frame[:3, 3]
            jac[:3, i] = np.cross(axis, hand - point)
            jac[3:, i] = axis
        return jac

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
            here = self.forward(q + offsets).matrix()
            error = np.concatenate(
                [goal[:3, 3] - here[:3, 3], _rotvec(goal[:3, :3] @ here[:3, :3].T)]
            )
            if np.linalg.norm(error[:3]) < _TOL_POS_M and np.linalg.norm(error[3:]) < _TOL_ROT_RAD:
                return q
            jac = self.jacobian(q + offsets)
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
