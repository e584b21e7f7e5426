"""A wrist camera as calibrated (CameraCalibration): lens, mount and the robot's own pixels.

The record moc.scan's camera calibration measures and moc.robot.calibrated's CalibratedRobot
applies; it is stored inside the robot's calibration file (moc.scan.calibration).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError
from moc.geometry import Pose
from moc.types import CameraIntrinsics


@dataclass(frozen=True, kw_only=True, eq=False)
class CameraCalibration:
    """The wrist camera's intrinsics, plumb-bob distortion and mount on the hand, as measured.

    hand_T_camera is in the robot's believed hand frame (its kinematics): see
    moc.scan.hand_eye for why that, not the true mount, is what makes camera and gripper
    agree. own_pixels (H, W) bool marks pixels that show the robot itself (its fingers), in
    the undistorted image; None when not measured.
    """

    intrinsics: CameraIntrinsics
    distortion: tuple[float, float, float, float, float]  # k1, k2, p1, p2, k3
    hand_T_camera: Pose
    reprojection_rms_px: float  # corners against the fitted lens, over the views used
    views_used: int
    robot_time_s: float
    human_time_s: float
    own_pixels: NDArray[np.bool_] | None = None
    # The table's height under the board (its fitted pose less its thickness), in the same
    # believed frame as hand_T_camera; None when not measured.
    table_z_m: float | None = None
    # The arm's joint zero errors (true angle minus reading, rad, one per joint), fitted with
    # the mount (moc.scan.joint_offsets): then hand_T_camera and table_z_m are in the frame
    # of the corrected kinematics, which moc.robot.calibrated applies. None: not measured
    # (a robot that reports no joints), the believed frame as it is.
    joint_offsets_rad: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if len(self.distortion) != 5 or not all(math.isfinite(v) for v in self.distortion):
            raise ConfigError(f"camera distortion needs 5 finite values, got {self.distortion}")
        k = self.intrinsics
        if not (k.fx_px > 0 and k.fy_px > 0):
            raise ConfigError(f"camera focal lengths must be > 0, got {k.fx_px}, {k.fy_px}")
        if self.joint_offsets_rad is not None and not all(
            math.isfinite(v) and abs(v) < 0.1 for v in self.joint_offsets_rad
        ):
            raise ConfigError(
                f"joint offsets must be finite and under 0.1 rad, got {self.joint_offsets_rad}"
            )
        if self.own_pixels is not None and self.own_pixels.shape != (k.height_px, k.width_px):
            raise ConfigError(
                f"own_pixels is {self.own_pixels.shape[::-1]} px, the camera "
                f"{k.width_px}x{k.height_px}"
            )

    def undistortion_maps(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """cv2.remap tables from the delivered image to a pinhole one with the same K."""
        k = self.intrinsics
        map_x, map_y = cv2.initUndistortRectifyMap(
            k.matrix(),
            np.asarray(self.distortion),
            None,
            k.matrix(),
            (k.width_px, k.height_px),
            cv2.CV_32FC1,
        )
        return np.asarray(map_x, np.float32), np.asarray(map_y, np.float32)

    def to_dict(self) -> dict[str, Any]:
        """Plain form for YAML (the own-pixel mask run-length coded, row by row)."""
        return {
            "intrinsics": self.intrinsics.to_dict(),
            "distortion": [float(v) for v in self.distortion],
            "hand_T_camera": self.hand_T_camera.to_dict(),
            "reprojection_rms_px": float(self.reprojection_rms_px),
            "views_used": int(self.views_used),
            "robot_time_s": float(self.robot_time_s),
            "human_time_s": float(self.human_time_s),
            "own_pixels_runs": None if self.own_pixels is None else mask_runs(self.own_pixels),
            "table_z_m": None if self.table_z_m is None else float(self.table_z_m),
            "joint_offsets_rad": None
            if self.joint_offsets_rad is None
            else [float(v) for v in self.joint_offsets_rad],
        }

    @staticmethod
    def from_dict(data: dict[str, Any]) -> CameraCalibration:
        """Inverse of to_dict; raises ConfigError naming a missing or bad field."""
        try:
            k = data["intrinsics"]
            intrinsics = CameraIntrinsics(
                width_px=int(k["width_px"]),
                height_px=int(k["height_px"]),
                fx_px=float(k["fx_px"]),
                fy_px=float(k["fy_px"]),
                cx_px=float(k["cx_px"]),
                cy_px=float(k["cy_px"]),
            )
            d = [float(v) for v in data["distortion"]]
            runs = data["own_pixels_runs"]
            table_z = data["table_z_m"]
            offsets = data.get("joint_offsets_rad")
            return CameraCalibration(
                intrinsics=intrinsics,
                distortion=(d[0], d[1], d[2], d[3], d[4]),
                hand_T_camera=Pose.from_dict(data["hand_T_camera"]),
                reprojection_rms_px=float(data["reprojection_rms_px"]),
                views_used=int(data["views_used"]),
                robot_time_s=float(data["robot_time_s"]),
                human_time_s=float(data["human_time_s"]),
                own_pixels=None
                if runs is None
                else mask_of_runs(runs, (intrinsics.height_px, intrinsics.width_px)),
                table_z_m=None if table_z is None else float(table_z),
                joint_offsets_rad=None if offsets is None else tuple(float(v) for v in offsets),
            )
        except (KeyError, TypeError, ValueError, IndexError) as error:
            raise ConfigError(
                f"camera calibration is missing or has a bad field: {error}"
            ) from error


def mask_runs(mask: NDArray[np.bool_]) -> list[int]:
    """Run lengths of a boolean mask read row by row, starting with a run of False."""
    flat = np.asarray(mask, dtype=bool).ravel()
    edges = np.flatnonzero(np.diff(flat.astype(np.int8))) + 1
    bounds = np.concatenate([[0], edges, [flat.size]])
    runs = [int(v) for v in np.diff(bounds)]
    return [0, *runs] if flat.size and flat[0] else runs


def mask_of_runs(runs: list[int], shape: tuple[int, int]) -> NDArray[np.bool_]:
    """Inverse of mask_runs for a mask of shape (H, W)."""
    lengths = np.asarray(runs, dtype=np.int64)
    if lengths.ndim != 1 or (lengths < 0).any() or int(lengths.sum()) != shape[0] * shape[1]:
        raise ConfigError(
            f"own_pixels_runs must be run lengths adding up to {shape[0]}x{shape[1]} pixels"
        )
    values = np.arange(len(lengths)) % 2 == 1
    return np.repeat(values, lengths).reshape(shape)
