"""Rigid transforms (SE(3)) and crane-pose helpers; frames are named `a_T_b` (b in a)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def _as_vec(values: object, n: int, name: str) -> FloatArray:
    # A copy: a pose made from a live buffer (MuJoCo's site_xpos) must not move with it.
    arr = np.array(values, dtype=np.float64).reshape(-1)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be {n} finite numbers, got {values!r}")
    return arr


def quat_to_matrix(quat_wxyz: FloatArray) -> FloatArray:
    """Rotation matrix (3, 3) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = quat_wxyz
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(rot: FloatArray) -> FloatArray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (3, 3)."""
    m = np.asarray(rot, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = np.array(
            [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        )
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array(
            [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
        )
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array(
            [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
        )
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array(
            [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
        )
    q = q / np.linalg.norm(q)
    result: FloatArray = q if q[0] >= 0 else -q
    return result


def rot_z(angle_rad: float) -> FloatArray:
    """Rotation matrix (3, 3) about z."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wrap_angle(angle_rad: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle_rad + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True, kw_only=True)
class Pose:
    """A rigid transform: position_m (3,) and unit quaternion quat_wxyz (4,)."""

    position_m: FloatArray = field(default_factory=lambda: np.zeros(3))
    quat_wxyz: FloatArray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))

    def __post_init__(self) -> None:
        pos = _as_vec(self.position_m, 3, "position_m")
        quat = _as_vec(self.quat_wxyz, 4, "quat_wxyz")
        norm = float(np.linalg.norm(quat))
        if norm < 1e-9:
            raise ValueError("quat_wxyz must not be zero")
        quat = quat / norm
        object.__setattr__(self, "position_m", pos)
        object.__setattr__(self, "quat_wxyz", quat if quat[0] >= 0 else -quat)

    @staticmethod
    def from_matrix(a_T_b: FloatArray) -> Pose:
        """Pose from a homogeneous matrix (4, 4)."""
        mat = np.asarray(a_T_b, dtype=np.float64)
        return Pose(position_m=mat[:3, 3], quat_wxyz=matrix_to_quat(mat[:3, :3]))

    @staticmethod
    def from_rotation(rot: FloatArray, position_m: FloatArray) -> Pose:
        """Pose from a rotation matrix (3, 3) and a position (3,)."""
        return Pose(
            position_m=np.asarray(position_m, dtype=np.float64), quat_wxyz=matrix_to_quat(rot)
        )

    @property
    def rotation(self) -> FloatArray:
        """Rotation matrix (3, 3)."""
        return quat_to_matrix(self.quat_wxyz)

    def matrix(self) -> FloatArray:
        """Homogeneous matrix (4, 4)."""
        mat = np.eye(4)
        mat[:3, :3] = self.rotation
        mat[:3, 3] = self.position_m
        return mat

    def compose(self, b_T_c: Pose) -> Pose:
        """self (a_T_b) composed with b_T_c gives a_T_c."""
        return Pose.from_matrix(self.matrix() @ b_T_c.matrix())

    def __matmul__(self, other: Pose) -> Pose:
        return self.compose(other)

    def inverse(self) -> Pose:
        """b_T_a for self = a_T_b."""
        rot_t = self.rotation.T
        return Pose.from_rotation(rot_t, -rot_t @ self.position_m)

    def transform_point(self, point_b: FloatArray) -> FloatArray:
        """A point (3,) in frame b expressed in frame a."""
        return np.asarray(self.rotation @ np.asarray(point_b, dtype=np.float64) + self.position_m)

    def distance_to(self, other: Pose) -> tuple[float, float]:
        """(position error in m, rotation error in rad) between two poses."""
        pos_err = float(np.linalg.norm(self.position_m - other.position_m))
        dot = abs(float(np.dot(self.quat_wxyz, other.quat_wxyz)))
        return pos_err, 2.0 * math.acos(min(1.0, dot))

    def to_dict(self) -> dict[str, list[float]]:
        """Plain-list form for YAML/JSON."""
        return {
            "position_m": [float(v) for v in self.position_m],
            "quat_wxyz": [float(v) for v in self.quat_wxyz],
        }

    @staticmethod
    def from_dict(data: dict[str, object]) -> Pose:
        """Inverse of to_dict."""
        return Pose(
            position_m=np.asarray(data["position_m"]), quat_wxyz=np.asarray(data["quat_wxyz"])
        )


# A crane pose points the hand's approach axis (+z of the hand frame) straight down
# at the table: hand x = (cos yaw, sin yaw, 0), hand z = (0, 0, -1).
_CRANE_BASE = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


def crane_pose(x_m: float, y_m: float, z_m: float, yaw_rad: float = 0.0) -> Pose:
    """Table_T_hand for a hand looking straight down at (x, y), height z, rotated by yaw."""
    return Pose.from_rotation(rot_z(yaw_rad) @ _CRANE_BASE, np.array([x_m, y_m, z_m]))


def crane_yaw(table_T_hand: Pose) -> float:
    """Yaw (rad) of a crane pose: the angle of the hand's x axis in the table plane."""
    x_axis = table_T_hand.rotation[:, 0]
    return math.atan2(float(x_axis[1]), float(x_axis[0]))


def tilt_from_down(table_T_hand: Pose) -> float:
    """Angle (rad) between the hand's approach axis and straight down."""
    z_axis = table_T_hand.rotation[:, 2]
    return math.acos(max(-1.0, min(1.0, -float(z_axis[2]))))
