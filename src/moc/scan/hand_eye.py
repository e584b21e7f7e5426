"""The camera's lens (intrinsics, distortion) and its mount on the hand, from board views.

The lens comes from the board alone (cv2.calibrateCamera: every view's board pose is free).
The mount then comes from the robot's *believed* hand poses, the ones its kinematics report:
cv2.calibrateRobotWorldHandEye solves camera_T_board · board_T_table = camera_T_hand ·
hand_T_table for hand_T_camera and table_T_board in closed form, and a least-squares fit of
the corners' reprojection refines both.

Why the believed frame: the arm's encoders and kinematics are off from the truth by a few
millimetres (joint zero errors), nearly the same error over the small region where the
robot looks and grasps. The robot never sees the truth; it commands the hand and locates
what the camera sees in one frame, the believed one. If the same error moves the real hand
in every view, this fit absorbs it: the board lands where the believed frame puts it and the
mount is the one that, composed with the believed hand pose, reproduces what the camera saw.
Then a point the camera sees is located in the believed frame exactly where sending the
believed hand there puts the real gripper — camera and gripper agree, which is what a grasp
needs; agreeing with the simulator's true frame would not help the robot at all. What is not
absorbed is the part of the arm's error that changes between the poses of the calibration
and those of use (and per-move repeatability, averaged over the views). A robot that
reports its joints gets that part fitted too, starting from this fit
(moc.scan.joint_offsets): its joint zeros, and the mount in the corrected frame.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from moc.errors import ConfigError
from moc.geometry import Pose
from moc.types import CameraIntrinsics


@dataclass(frozen=True, kw_only=True)
class BoardView:
    """One view of the board: the corners found (N, 2) px, the believed hand pose and, from a
    robot that reports them, its joint readings (rad)."""

    corners_px: NDArray[np.float64]
    table_T_hand: Pose
    joint_rad: tuple[float, ...] | None = None


@dataclass(frozen=True, kw_only=True)
class LensFit:
    """The lens fitted to the board views, and each view's board pose in the camera."""

    intrinsics: CameraIntrinsics
    distortion: tuple[float, float, float, float, float]
    rms_px: float
    camera_T_board: tuple[Pose, ...]
    views: tuple[BoardView, ...]  # the views kept (per-view outliers dropped)


def pose_of(rvec: NDArray[np.float64], tvec: NDArray[np.float64]) -> Pose:
    """The pose of an OpenCV rotation vector and translation."""
    rotation, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))
    return Pose.from_rotation(
        np.asarray(rotation, dtype=np.float64), np.asarray(tvec, dtype=np.float64).ravel()
    )


def rvec_tvec(pose: Pose) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A pose as OpenCV's rotation vector and translation."""
    rvec, _ = cv2.Rodrigues(pose.rotation)
    return np.asarray(rvec, dtype=np.float64).ravel(), np.asarray(pose.position_m)


def _calibrate(
    views: Sequence[BoardView], corners_m: NDArray[np.float64], size: tuple[int, int]
) -> tuple[float, NDArray[np.float64], NDArray[np.float64], list[Pose], NDArray[np.float64]]:
    """cv2.calibrateCamera: (rms, K, D, camera_T_board per view, per-view rms)."""
    objects = [corners_m.astype(np.float32)] * len(views)
    images = [v.corners_px.astype(np.float32).reshape(-1, 1, 2) for v in views]
    rms, k, d, rvecs, tvecs, _, _, per_view = cv2.calibrateCameraExtended(
        objects, images, size, np.eye(3), np.zeros(5)
    )
    poses = [
        pose_of(np.asarray(r, np.float64), np.asarray(t, np.float64))
        for r, t in zip(rvecs, tvecs, strict=True)
    ]
    return (
        float(rms),
        np.asarray(k, np.float64),
        np.asarray(d, np.float64).ravel(),
        poses,
        np.asarray(per_view, np.float64).ravel(),
    )


def fit_lens(
    views: Sequence[BoardView],
    corners_m: NDArray[np.float64],
    *,
    width_px: int,
    height_px: int,
    min_views: int,
) -> LensFit:
    """The pinhole and 5-coefficient plumb-bob lens over the views; a view whose corners fit
    three times worse than the median view (a mis-detection) is dropped once."""
    if len(views) < min_views:
        raise ConfigError(
            f"the camera calibration found the board in {len(views)} views, needs {min_views}: "
            "is the board flat on the table near the calibration patch, and lit?"
        )
    kept = list(views)
    rms, k, d, poses, per_view = _calibrate(kept, corners_m, (width_px, height_px))
    bad = per_view > 3.0 * max(float(np.median(per_view)), 0.05)
    if bad.any() and len(kept) - int(bad.sum()) >= min_views:
        kept = [v for v, b in zip(kept, bad, strict=True) if not b]
        rms, k, d, poses, per_view = _calibrate(kept, corners_m, (width_px, height_px))
    intrinsics = CameraIntrinsics(
        width_px=width_px,
        height_px=height_px,
        fx_px=float(k[0, 0]),
        fy_px=float(k[1, 1]),
        cx_px=float(k[0, 2]),
        cy_px=float(k[1, 2]),
    )
    return LensFit(
        intrinsics=intrinsics,
        distortion=(float(d[0]), float(d[1]), float(d[2]), float(d[3]), float(d[4])),
        rms_px=rms,
        camera_T_board=tuple(poses),
        views=tuple(kept),
    )


def _closed_form(lens: LensFit) -> tuple[Pose, Pose]:
    """(hand_T_camera, table_T_board) by cv2.calibrateRobotWorldHandEye."""
    r_w2c, t_w2c, r_b2g, t_b2g = [], [], [], []
    for view, camera_T_board in zip(lens.views, lens.camera_T_board, strict=True):
        r_w2c.append(camera_T_board.rotation)
        t_w2c.append(camera_T_board.position_m.reshape(3, 1))
        hand_T_table = view.table_T_hand.inverse()
        r_b2g.append(hand_T_table.rotation)
        t_b2g.append(hand_T_table.position_m.reshape(3, 1))
    r_b2w, t_b2w, r_g2c, t_g2c = cv2.calibrateRobotWorldHandEye(r_w2c, t_w2c, r_b2g, t_b2g)
    board_T_table = Pose.from_rotation(
        np.asarray(r_b2w, np.float64), np.asarray(t_b2w, np.float64).ravel()
    )
    camera_T_hand = Pose.from_rotation(
        np.asarray(r_g2c, np.float64), np.asarray(t_g2c, np.float64).ravel()
    )
    return camera_T_hand.inverse(), board_T_table.inverse()


def _residuals(
    params: NDArray[np.float64], lens: LensFit, corners_m: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Corner reprojection errors (px) of every view for (hand_T_camera, table_T_board)."""
    hand_T_camera = pose_of(params[0:3], params[3:6])
    table_T_board = pose_of(params[6:9], params[9:12])
    k, d = lens.intrinsics.matrix(), np.asarray(lens.distortion)
    out = []
    for view in lens.views:
        camera_T_board = (view.table_T_hand @ hand_T_camera).inverse() @ table_T_board
        rvec, tvec = rvec_tvec(camera_T_board)
        projected, _ = cv2.projectPoints(corners_m, rvec, tvec, k, d)
        out.append((np.asarray(projected).reshape(-1, 2) - view.corners_px).ravel())
    return np.concatenate(out)


def fit_hand_eye(
    lens: LensFit, corners_m: NDArray[np.float64], prior_hand_T_camera: Pose
) -> tuple[Pose, Pose, float]:
    """(hand_T_camera, table_T_board, rms px) in the believed frame; the closed form and the
    published mount both start the refinement, and the better fit is kept."""
    prior_board = lens.views[0].table_T_hand @ prior_hand_T_camera @ lens.camera_T_board[0]
    starts = [(prior_hand_T_camera, prior_board)]
    # Degenerate motions fail the closed form: the published mount still starts the fit.
    with contextlib.suppress(cv2.error):
        starts.insert(0, _closed_form(lens))
    best = None
    for hand_T_camera, table_T_board in starts:
        x0 = np.concatenate([*rvec_tvec(hand_T_camera), *rvec_tvec(table_T_board)])
        fit = least_squares(_residuals, x0, args=(lens, corners_m), method="lm")
        if best is None or fit.cost < best.cost:
            best = fit
    assert best is not None
    rms = float(np.sqrt(np.mean(best.fun.reshape(-1, 2) ** 2) * 2.0))
    return pose_of(best.x[0:3], best.x[3:6]), pose_of(best.x[6:9], best.x[9:12]), rms
