"""A robot's self-calibration scored against the simulator's truth (tests and benchmarks only).

Nothing the robot decides reads this module: it compares what a calibration measured with the
errors the simulated robot drew (moc.sim.realism) and says how far off it is, in the units a
user cares about (pixels of lens error, millimetres the gripper misses by).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.geometry import Pose, crane_pose
from moc.robot.camera_model import CameraCalibration
from moc.sim import baxter
from moc.sim.robot import SimRobot
from moc.types import CameraIntrinsics

# The lens is fitted where the board's corners reach; the outermost pixels are extrapolated.
EDGE_PX = 12
# Table points around the calibration patch and the scan spot, seen from scan-like views.
_POINT_OFFSETS_M = (-0.08, 0.0, 0.08)
_VIEWS = ((0.25, 0.0), (0.40, 1.0), (0.55, -1.0))  # (camera height m, yaw rad)


@dataclass(frozen=True, kw_only=True)
class LensErrors:
    """A calibrated lens against the true one."""

    focal: float  # worst relative focal-length error of fx, fy
    centre_px: float  # principal point distance
    distortion_px: float  # worst pixel displacement error inside EDGE_PX of the border
    distortion_edge_px: float  # worst over the whole image


def _displacement_px(k: CameraIntrinsics, distortion: tuple[float, ...]) -> NDArray[np.float64]:
    """Where each pixel (every 4th) moves when its distortion is removed, (N, 2) px."""
    u, v = np.meshgrid(np.arange(0, k.width_px, 4.0), np.arange(0, k.height_px, 4.0))
    pixels = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
    undistorted = cv2.undistortPoints(pixels, k.matrix(), np.asarray(distortion), P=k.matrix())
    return np.asarray(undistorted.reshape(-1, 2) - pixels.reshape(-1, 2))


def lens_errors(robot: SimRobot, cal: CameraCalibration) -> LensErrors:
    """Focal (fraction), principal point (px) and distortion (px) errors against the truth."""
    true_k = robot.wrist_truth.intrinsics
    k = cal.intrinsics
    diff = np.linalg.norm(
        _displacement_px(true_k, robot.wrist_truth.errors.distortion)
        - _displacement_px(k, cal.distortion),
        axis=1,
    )
    u, v = np.meshgrid(np.arange(0, k.width_px, 4.0), np.arange(0, k.height_px, 4.0))
    inner = (
        (u.ravel() >= EDGE_PX)
        & (u.ravel() < k.width_px - EDGE_PX)
        & (v.ravel() >= EDGE_PX)
        & (v.ravel() < k.height_px - EDGE_PX)
    )
    return LensErrors(
        focal=max(abs(k.fx_px / true_k.fx_px - 1.0), abs(k.fy_px / true_k.fy_px - 1.0)),
        centre_px=math.hypot(k.cx_px - true_k.cx_px, k.cy_px - true_k.cy_px),
        distortion_px=float(diff[inner].max()),
        distortion_edge_px=float(diff.max()),
    )


def _camera_centred(x_m: float, y_m: float, camera_z_m: float, yaw_rad: float, h_T_c: Pose) -> Pose:
    """The crane hand pose that puts a camera mounted at h_T_c at (x, y, z) looking down."""
    offset = crane_pose(x_m, y_m, 0.0, yaw_rad).rotation @ h_T_c.position_m
    return crane_pose(x_m - offset[0], y_m - offset[1], camera_z_m - offset[2], yaw_rad)


def gripper_vs_camera_mm(robot: SimRobot, cal: CameraCalibration) -> NDArray[np.float64]:
    """For table points seen from scan-like views: how far the real gripper, sent where the
    calibrated camera locates the point (believed frame), passes from the real point, mm.

    The arm is taken without its per-move rest error (repeatability is not calibration).
    """
    errors = []
    for dx in _POINT_OFFSETS_M:
        for dy in _POINT_OFFSETS_M:
            point = np.array([0.03 + dx, -0.03 + dy, 0.02])
            for height, yaw in _VIEWS:
                asked = _camera_centred(
                    point[0] + 0.02, point[1] - 0.01, height, yaw, cal.hand_T_camera
                )
                origin, direction = _calibrated_ray(robot, cal, _believed(robot, cal, asked), point)
                # The believed point whose gripper pose lands on the real point, on the ray.
                target = point.copy()
                for _ in range(3):
                    on_ray = origin + float(np.dot(target - origin, direction)) * direction
                    x_m, y_m, z_m = (float(v) for v in on_ray)
                    reached = _true_hand(robot, cal, crane_pose(x_m, y_m, z_m, 0.0)).position_m
                    target = point - (reached - on_ray)
                errors.append(1000.0 * np.linalg.norm(np.cross(target - origin, direction)))
    return np.asarray(errors)


def _measured_offsets(cal: CameraCalibration) -> NDArray[np.float64]:
    """The joint offsets the calibration measured (zeros: none measured)."""
    return np.asarray(cal.joint_offsets_rad if cal.joint_offsets_rad is not None else np.zeros(7))


def _joints_for(robot: SimRobot, cal: CameraCalibration, pose: Pose) -> NDArray[np.float64]:
    """The readings at which the calibrated robot's frame has the hand at pose (the frame
    of its corrected kinematics when the calibration measured joint offsets)."""
    q = robot.ik.solve(pose, seed=np.asarray(robot.joint_positions()))
    if cal.joint_offsets_rad is None:
        return q
    return robot.kinematics.solve(pose, seed_rad=q, offsets_rad=_measured_offsets(cal))


def _believed(robot: SimRobot, cal: CameraCalibration, asked: Pose) -> Pose:
    """The hand pose the calibrated robot reports after moving to asked (reachable)."""
    return robot.kinematics.forward(_joints_for(robot, cal, asked) + _measured_offsets(cal))


def _true_hand(robot: SimRobot, cal: CameraCalibration, believed: Pose) -> Pose:
    """Where the hand really is when the calibrated robot believes it is at believed (no
    rest error)."""
    offsets = np.asarray(robot.workcell.imperfections.arm.joint_offset_rad)
    return robot.ik.forward(_joints_for(robot, cal, believed) + offsets)


def _camera_sees_m(
    robot: SimRobot, cal: CameraCalibration, point_m: NDArray[np.float64], table_z_m: float
) -> NDArray[np.float64]:
    """Where the calibrated camera, 0.3 m over point_m, says the table point is (believed)."""
    asked = _camera_centred(point_m[0] + 0.02, point_m[1] - 0.01, 0.30, 0.0, cal.hand_T_camera)
    origin, direction = _calibrated_ray(robot, cal, _believed(robot, cal, asked), point_m)
    return np.asarray(origin + (table_z_m - origin[2]) / direction[2] * direction)


def _calibrated_ray(
    robot: SimRobot, cal: CameraCalibration, believed: Pose, point_m: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(origin, unit direction) in the believed frame of the ray on which the calibrated
    camera, with the hand believed at believed, sees the true point_m (the true camera's
    pixel, undistorted with the calibrated lens)."""
    wrist = robot.wrist_truth
    camera = _true_hand(robot, cal, believed) @ wrist.hand_T_camera
    seen = camera.inverse().transform_point(point_m).reshape(1, 3)
    true_k, true_d = wrist.intrinsics.matrix(), np.asarray(wrist.errors.distortion)
    pixel, _ = cv2.projectPoints(seen, np.zeros(3), np.zeros(3), true_k, true_d)
    ray = cv2.undistortPoints(
        pixel.reshape(1, 1, 2), cal.intrinsics.matrix(), np.asarray(cal.distortion)
    ).ravel()
    believed_camera = believed @ cal.hand_T_camera
    direction = believed_camera.rotation @ np.array([ray[0], ray[1], 1.0])
    return believed_camera.position_m, direction / np.linalg.norm(direction)


def range_vs_camera_mm(
    robot: SimRobot,
    cal: CameraCalibration,
    *,
    xy_offset_m: tuple[float, float] | None,
    range_offset_m: float,
    table_z_m: float,
) -> NDArray[np.float64]:
    """For IR readings of the bare table from raster-like hand poses: how far (xy, mm) the
    point the calibrated IR says the beam hit is from where the calibrated camera sees that
    point. A model's height map and its crops must agree (its grasps are placed by the one,
    the object by the other); the camera's own agreement with the gripper is
    gripper_vs_camera_mm. The reading is noiseless here (noise is not calibration).
    """
    across = np.array([*(xy_offset_m or (0.0, 0.0)), 0.0])
    true_h_T_r = robot.workcell.true_hand_T_range
    errors = []
    for dx in _POINT_OFFSETS_M:
        for dy in _POINT_OFFSETS_M:
            for hand_z, yaw in ((0.12, 0.0), (0.15, 1.0), (0.20, -1.0)):
                believed = _believed(robot, cal, crane_pose(0.03 + dx, -0.03 + dy, hand_z, yaw))
                beam = _true_hand(robot, cal, believed) @ true_h_T_r
                direction = beam.rotation[:, 2]
                reading_m = -beam.position_m[2] / direction[2]  # to the table top, z = 0
                hit = beam.position_m + reading_m * direction
                said_range = believed @ baxter.hand_T_range
                said = said_range.position_m + said_range.rotation @ (
                    across + np.array([0.0, 0.0, reading_m - range_offset_m])
                )
                seen = _camera_sees_m(robot, cal, hit, table_z_m)
                errors.append(1000.0 * float(np.linalg.norm(said[:2] - seen[:2])))
    return np.asarray(errors)
