"""Tests of poses and crane-pose helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from moc.geometry import Pose, crane_pose, crane_yaw, matrix_to_quat, quat_to_matrix, tilt_from_down


def _random_pose(rng: np.random.Generator) -> Pose:
    quat = rng.normal(size=4)
    return Pose(position_m=rng.normal(size=3), quat_wxyz=quat)


def test_compose_with_inverse_is_identity() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        pose = _random_pose(rng)
        ident = pose @ pose.inverse()
        pos_err, rot_err = ident.distance_to(Pose())
        assert pos_err < 1e-12
        assert rot_err < 1e-6


def test_quaternion_matrix_round_trip() -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        quat = quat if quat[0] >= 0 else -quat
        rot = quat_to_matrix(quat)
        assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-12)
        assert np.allclose(matrix_to_quat(rot), quat, atol=1e-9)


def test_crane_pose_points_down_with_yaw() -> None:
    for yaw in (-3.0, -1.0, 0.0, 0.5, 2.9):
        pose = crane_pose(0.1, -0.2, 0.3, yaw)
        assert tilt_from_down(pose) == pytest.approx(0.0, abs=1e-9)
        assert crane_yaw(pose) == pytest.approx(yaw, abs=1e-9)
        assert np.allclose(pose.rotation[:, 2], [0.0, 0.0, -1.0])
        assert np.allclose(pose.position_m, [0.1, -0.2, 0.3])


def test_transform_point_matches_matrix() -> None:
    pose = crane_pose(1.0, 2.0, 3.0, math.pi / 2)
    point = np.array([0.1, 0.0, 0.2])
    expected = (pose.matrix() @ np.append(point, 1.0))[:3]
    assert np.allclose(pose.transform_point(point), expected)


def test_pose_dict_round_trip_and_validation() -> None:
    pose = crane_pose(0.5, 0.25, 0.125, 0.3)
    again = Pose.from_dict(pose.to_dict())
    assert again.distance_to(pose)[0] == 0.0
    with pytest.raises(ValueError, match="position_m"):
        Pose(position_m=np.array([0.0, float("nan"), 0.0]))
    with pytest.raises(ValueError, match="quat_wxyz"):
        Pose(quat_wxyz=np.zeros(4))


def test_a_pose_owns_its_arrays() -> None:
    """A pose made from a buffer that later changes (a simulator's state) keeps its value."""
    position = np.array([0.1, 0.2, 0.3])
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    pose = Pose(position_m=position, quat_wxyz=quat)
    position[:] = 9.0
    quat[:] = [0.0, 1.0, 0.0, 0.0]
    assert np.allclose(pose.position_m, [0.1, 0.2, 0.3])
    assert np.allclose(pose.quat_wxyz, [1.0, 0.0, 0.0, 0.0])
