"""The arm's joint zero errors, fitted with the camera's mount from the board views.

An arm's encoders are zeroed to within a fraction of a degree per joint (Baxter's joint
calibration leaves a few tenths of a degree; its SDK calls a joint arrived within 0.5°). On
a one-metre arm that moves the hand millimetres, and by a different amount in each arm pose:
the mount fitted in the believed frame (moc.scan.hand_eye) absorbs the error where the board
was seen, not where the camera looks from or where the gripper goes down to grasp.

With the joint readings of every board view and the arm's published kinematics
(moc.robot.kinematics), the corners' reprojection is fitted for the joint offsets, the
mount and the board's pose at once. Views from many heights, yaws and tilts make most
joints' zeros observable; what they cannot tell apart (the first joint turning everything
about the base, the last one turning with the mount) moves camera and gripper alike and does
no harm, and a prior of Baxter's zeroing precision keeps it near zero.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from moc.errors import ConfigError
from moc.geometry import Pose
from moc.robot.kinematics import SerialChain
from moc.scan.hand_eye import LensFit, pose_of, rvec_tvec

# The prior on each joint's zero: the SDK's 0.5° arrival tolerance taken as two sigma.
PRIOR_SIGMA_RAD = math.radians(0.25)
# A detected corner's error, px (the residuals' scale against the prior's) at least; a fit
# that leaves more (the arm's per-move play, which the readings do not show, is in every
# view) is weighed by what it leaves, or that play would pass for zero errors.
CORNER_SIGMA_PX = 0.3


@dataclass(frozen=True, kw_only=True)
class JointFit:
    """The joint offsets (true angle minus reading, rad), the mount and the board's pose in
    the corrected frame, and the corners' reprojection before and after."""

    offsets_rad: tuple[float, ...]
    hand_T_camera: Pose
    table_T_board: Pose
    rms_px: float
    believed_rms_px: float  # the believed-frame fit's (no joint offsets)


def _views_joints(lens: LensFit, joints: int) -> list[NDArray[np.float64]]:
    """Every kept view's joint readings; ConfigError if one has none."""
    out = []
    for view in lens.views:
        if view.joint_rad is None or len(view.joint_rad) != joints:
            raise ConfigError(f"every board view needs its {joints} joint readings to fit zeros")
        out.append(np.asarray(view.joint_rad, dtype=np.float64))
    return out


def _residuals(
    params: NDArray[np.float64],
    lens: LensFit,
    corners_m: NDArray[np.float64],
    chain: SerialChain,
    joints: Sequence[NDArray[np.float64]],
    sigma_px: float,
) -> NDArray[np.float64]:
    """Corner errors in corner sigmas for every view, then the offsets in prior sigmas."""
    n = chain.joints
    offsets = params[:n]
    hand_T_camera = pose_of(params[n : n + 3], params[n + 3 : n + 6])
    table_T_board = pose_of(params[n + 6 : n + 9], params[n + 9 : n + 12])
    k, d = lens.intrinsics.matrix(), np.asarray(lens.distortion)
    out = []
    for view, q in zip(lens.views, joints, strict=True):
        camera_T_board = (chain.forward(q + offsets) @ hand_T_camera).inverse() @ table_T_board
        rvec, tvec = rvec_tvec(camera_T_board)
        projected, _ = cv2.projectPoints(corners_m, rvec, tvec, k, d)
        out.append((np.asarray(projected).reshape(-1, 2) - view.corners_px).ravel())
    return np.concatenate([np.concatenate(out) / sigma_px, offsets / PRIOR_SIGMA_RAD])


def fit_joint_offsets(
    lens: LensFit,
    corners_m: NDArray[np.float64],
    chain: SerialChain,
    *,
    hand_T_camera: Pose,
    table_T_board: Pose,
    believed_rms_px: float,
) -> JointFit:
    """The joint offsets, mount and board pose from the lens' views (their joint readings),
    started from the believed-frame fit (hand_T_camera, table_T_board)."""
    joints = _views_joints(lens, chain.joints)
    x0 = np.concatenate(
        [np.zeros(chain.joints), *rvec_tvec(hand_T_camera), *rvec_tvec(table_T_board)]
    )
    n = chain.joints
    sigma_px = CORNER_SIGMA_PX
    for _ in range(3):
        fit = least_squares(
            _residuals,
            x0,
            args=(lens, corners_m, chain, joints, sigma_px),
            method="trf",
            x_scale="jac",
        )
        corners = fit.fun[:-n] * sigma_px
        left_px = float(np.sqrt(np.mean(corners**2)))
        if left_px <= 1.1 * sigma_px:
            break
        sigma_px = left_px
    return JointFit(
        offsets_rad=tuple(float(v) for v in fit.x[:n]),
        hand_T_camera=pose_of(fit.x[n : n + 3], fit.x[n + 3 : n + 6]),
        table_T_board=pose_of(fit.x[n + 6 : n + 9], fit.x[n + 9 : n + 12]),
        rms_px=float(np.sqrt(np.mean(corners.reshape(-1, 2) ** 2) * 2.0)),
        believed_rms_px=believed_rms_px,
    )
