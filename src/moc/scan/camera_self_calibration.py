"""The camera's self-calibration: the operator lays a checkerboard down, the robot looks.

The operator puts the board on the calibration patch (roughly: anywhere within a few cm and
tens of degrees). The robot finds it from above with its published camera, then views it
from planned poses relative to where it found it: several heights over the camera's
working range, yaws spread, some wrists tilted so the mount's rotation and height are
observable, and the board brought near every image corner where the lens distorts most.
Views in which the board is not whole (cut by the fingers or the border) are skipped for
the lens but still serve the own-pixel mask. The lens and mount are then fitted
(moc.scan.hand_eye) and the operator takes the board away.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError, UnreachableError
from moc.geometry import Pose, rot_z
from moc.robot.camera_model import CameraCalibration
from moc.robot.interface import Operator, Robot
from moc.robot.kinematics import JointSensing
from moc.robot.targets import Checkerboard, checkerboard_of
from moc.scan.board_corners import find_corners
from moc.scan.hand_eye import BoardView, fit_hand_eye, fit_lens
from moc.scan.joint_offsets import fit_joint_offsets
from moc.scan.own_pixels import OwnPixelsConfig, own_pixels
from moc.types import CameraIntrinsics, Image

# The camera looking straight down with its x axis along the table's x (a crane camera).
_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


@dataclass(frozen=True, kw_only=True)
class PlannedView:
    """A view relative to the board: camera height above it, the camera's yaw against the
    board's, where the board's centre should appear (fractions of the image from its
    centre, +right and +down) and the camera's tilt about its own x and y axes."""

    height_m: float
    yaw_deg: float = 0.0
    at: tuple[float, float] = (0.0, 0.0)
    tilt_deg: tuple[float, float] = (0.0, 0.0)


# Low views, all at one height and yaw (the gripper's shading stays the same), that sweep
# the printed squares over every part of the image, each twice a square apart (so every
# pixel of the scene sees ink and paper): the own-pixel mask. Some show the whole board
# below the fingers and serve the lens too.
MASK_VIEWS = tuple(
    PlannedView(height_m=0.25, at=(u + du, v + du))
    for v in (-0.47, 0.47)
    for u in (-0.52, 0.0, 0.52)
    for du in (0.0, 0.05)
)
# Views for the lens and mount: the board near each image corner at several heights (the
# lens' edges), yaws all round, and wrists tilted by 17-25° about both camera axes: the
# foreshortening fixes the focal length, the turns about three axes the mount.
LENS_VIEWS = (
    PlannedView(height_m=0.26, at=(-0.45, 0.4)),
    PlannedView(height_m=0.26, at=(0.45, 0.4)),
    PlannedView(height_m=0.32, yaw_deg=20.0, at=(0.0, 0.25), tilt_deg=(25.0, 0.0)),
    PlannedView(height_m=0.32, yaw_deg=-20.0, at=(0.0, 0.25), tilt_deg=(-25.0, 0.0)),
    PlannedView(height_m=0.36, yaw_deg=90.0, at=(0.0, 0.25), tilt_deg=(0.0, 25.0)),
    PlannedView(height_m=0.36, yaw_deg=-90.0, at=(0.0, 0.25), tilt_deg=(0.0, -25.0)),
    PlannedView(height_m=0.40, yaw_deg=135.0, at=(0.0, 0.2), tilt_deg=(-25.0, 0.0)),
    PlannedView(height_m=0.40, yaw_deg=-135.0, at=(0.0, 0.2), tilt_deg=(0.0, -25.0)),
    PlannedView(height_m=0.42, yaw_deg=-30.0, at=(-0.62, 0.55)),
    PlannedView(height_m=0.42, yaw_deg=30.0, at=(0.62, 0.55)),
    PlannedView(height_m=0.46, yaw_deg=60.0, at=(0.0, 0.1), tilt_deg=(17.0, -17.0)),
    PlannedView(height_m=0.50, at=(-0.72, 0.72)),
    PlannedView(height_m=0.50, at=(0.72, 0.72)),
    PlannedView(height_m=0.50, yaw_deg=45.0, at=(0.0, 0.2), tilt_deg=(25.0, 0.0)),
    PlannedView(height_m=0.50, yaw_deg=-45.0, at=(0.3, 0.3), tilt_deg=(0.0, 25.0)),
    PlannedView(height_m=0.55, yaw_deg=-60.0, at=(0.0, 0.3), tilt_deg=(-17.0, 17.0)),
    PlannedView(height_m=0.60, at=(-0.75, -0.45)),
    PlannedView(height_m=0.60, at=(0.75, -0.45)),
    PlannedView(height_m=0.33, at=(-0.55, 0.5)),
    PlannedView(height_m=0.33, at=(0.55, 0.5)),
    PlannedView(height_m=0.58, yaw_deg=10.0, at=(-0.8, 0.78)),
    PlannedView(height_m=0.58, yaw_deg=-10.0, at=(0.8, 0.78)),
    # The image's top corners, beside the fingers (the right one hides the top right
    # corner more often than not).
    PlannedView(height_m=0.50, at=(-0.7, -0.45)),
    PlannedView(height_m=0.50, yaw_deg=90.0, at=(-0.7, -0.45)),
    PlannedView(height_m=0.50, yaw_deg=45.0, at=(-0.6, -0.55)),
    PlannedView(height_m=0.60, yaw_deg=90.0, at=(-0.55, -0.65)),
    PlannedView(height_m=0.60, at=(0.7, -0.45)),
    PlannedView(height_m=0.60, yaw_deg=90.0, at=(0.7, -0.45)),
)


@dataclass(frozen=True, kw_only=True)
class CameraCalibrationConfig:
    """Where the operator lays the board and how the robot views it."""

    board: str = "board:checker9x6_20mm"
    board_xy_m: tuple[float, float] = (0.03, -0.03)
    overview_height_m: float = 0.55  # camera above the table to find the board first
    mask_views: tuple[PlannedView, ...] = MASK_VIEWS
    views: tuple[PlannedView, ...] = LENS_VIEWS
    min_views: int = 10
    own_pixels: OwnPixelsConfig = field(default_factory=OwnPixelsConfig)
    # Fit the arm's joint zeros with the mount when the robot reports its joints (False:
    # the mount alone, in the believed frame; an ablation).
    fit_joint_zeros: bool = True

    def __post_init__(self) -> None:
        checkerboard_of(self.board)
        if len(self.mask_views) + len(self.views) < self.min_views:
            raise ConfigError(
                f"{len(self.views)} planned views cannot give the {self.min_views} needed"
            )
        for view in self.mask_views + self.views:
            if not 0.1 <= view.height_m <= 1.0:
                raise ConfigError(f"a board view's height must be 0.1-1 m, got {view.height_m}")
            if max(abs(t) for t in view.tilt_deg) > 30.0:
                raise ConfigError(f"a board view's tilt must be at most 30°, got {view.tilt_deg}")


def camera_pose_for(view: PlannedView, table_T_board: Pose, intrinsics: CameraIntrinsics) -> Pose:
    """table_T_camera that shows the board's centre where view asks, from its height."""
    yaw = math.atan2(float(table_T_board.rotation[1, 0]), float(table_T_board.rotation[0, 0]))
    tx, ty = (math.radians(t) for t in view.tilt_deg)
    tilt_x = cv2.Rodrigues(np.array([tx, 0.0, 0.0]))[0]
    tilt_y = cv2.Rodrigues(np.array([0.0, ty, 0.0]))[0]
    rotation = rot_z(yaw + math.radians(view.yaw_deg)) @ _DOWN @ tilt_x @ tilt_y
    k = intrinsics
    u = k.cx_px + view.at[0] * k.width_px / 2.0
    v = k.cy_px + view.at[1] * k.height_px / 2.0
    ray = rotation @ np.array([(u - k.cx_px) / k.fx_px, (v - k.cy_px) / k.fy_px, 1.0])
    centre = table_T_board.position_m
    return Pose.from_rotation(rotation, centre - ray * (view.height_m / -float(ray[2])))


def _board_pose(image: Image, corners_px: NDArray[np.float64], board: Checkerboard) -> Pose:
    """Where the board is (table frame) from one view with the camera as the robot states it."""
    ok, rvec, tvec = cv2.solvePnP(
        board.corners_m(), corners_px, image.intrinsics.matrix(), np.zeros(5)
    )
    if not ok:
        raise ConfigError("the calibration board's pose could not be solved from its corners")
    rotation, _ = cv2.Rodrigues(rvec)
    return image.table_T_camera @ Pose.from_rotation(
        np.asarray(rotation, np.float64), np.asarray(tvec, np.float64).ravel()
    )


def _find_board(robot: Robot, config: CameraCalibrationConfig, board: Checkerboard) -> Pose:
    """The board's rough pose from above the patch (the published camera)."""
    x, y = config.board_xy_m
    centre = Pose(position_m=np.array([x, y, 0.0]))
    overview = PlannedView(height_m=config.overview_height_m, at=(0.0, 0.25))
    for shift in ((0.0, 0.0), (0.0, 0.06), (0.0, -0.06), (0.06, 0.0), (-0.06, 0.0)):
        near = Pose(position_m=centre.position_m + np.array([*shift, 0.0]))
        camera = camera_pose_for(overview, near, robot.intrinsics)
        robot.move_hand(camera @ robot.hand_T_camera.inverse())
        image = robot.camera()
        corners = find_corners(image.rgb, board)
        if corners is not None:
            return _board_pose(image, corners, board)
    raise ConfigError(
        f"the calibration board {board.name} is not in view over {config.board_xy_m}: "
        "was it laid flat on the calibration patch, print up?"
    )


def _capture(
    robot: Robot, planned_views: Sequence[PlannedView], board: Checkerboard, table_T_board: Pose
) -> tuple[list[BoardView], list[NDArray[np.uint8]]]:
    """Every reachable planned view: (the board views found, every image taken)."""
    views: list[BoardView] = []
    images: list[NDArray[np.uint8]] = []
    for planned in planned_views:
        camera = camera_pose_for(planned, table_T_board, robot.intrinsics)
        try:
            robot.move_hand(camera @ robot.hand_T_camera.inverse())
        except UnreachableError:
            continue
        image = robot.camera()
        images.append(image.rgb)
        corners = find_corners(image.rgb, board)
        if corners is not None:
            joints = None
            if isinstance(robot, JointSensing):
                joints = tuple(float(v) for v in robot.joint_positions())
            views.append(
                BoardView(corners_px=corners, table_T_hand=robot.hand_pose(), joint_rad=joints)
            )
    return views, images


def calibrate_camera(
    robot: Robot, operator: Operator, config: CameraCalibrationConfig | None = None
) -> CameraCalibration:
    """The camera's lens, mount and own pixels, with the operator's board (placed, removed)."""
    cfg = config or CameraCalibrationConfig()
    board = checkerboard_of(cfg.board)
    t0, human_t0 = robot.clock.now_s, operator.clock.now_s
    prior = robot.hand_T_camera
    k = robot.intrinsics
    operator.place_object(board.name, x_m=cfg.board_xy_m[0], y_m=cfg.board_xy_m[1], yaw_rad=0.0)
    try:
        table_T_board = _find_board(robot, cfg, board)
        views, images = _capture(robot, cfg.mask_views, board, table_T_board)
        lens_views, _ = _capture(robot, cfg.views, board, table_T_board)
        views += lens_views
    finally:
        operator.remove_object(board.name)
    corners_m = board.corners_m()
    lens = fit_lens(
        views, corners_m, width_px=k.width_px, height_px=k.height_px, min_views=cfg.min_views
    )
    hand_T_camera, table_T_board, believed_rms = fit_hand_eye(lens, corners_m, prior)
    offsets = None
    if cfg.fit_joint_zeros and isinstance(robot, JointSensing):
        # The joints' zero errors with the mount: camera and gripper then agree in every
        # arm pose, not only around the board's views (moc.scan.joint_offsets).
        joint_fit = fit_joint_offsets(
            lens,
            corners_m,
            robot.kinematics,
            hand_T_camera=hand_T_camera,
            table_T_board=table_T_board,
            believed_rms_px=believed_rms,
        )
        hand_T_camera, table_T_board = joint_fit.hand_T_camera, joint_fit.table_T_board
        offsets = joint_fit.offsets_rad
    # The mask is in the undistorted image the CalibratedRobot delivers.
    partial = CameraCalibration(
        intrinsics=lens.intrinsics,
        distortion=lens.distortion,
        hand_T_camera=hand_T_camera,
        reprojection_rms_px=lens.rms_px,
        views_used=len(lens.views),
        robot_time_s=0.0,
        human_time_s=0.0,
    )
    maps = partial.undistortion_maps()
    undistorted = [
        np.asarray(
            cv2.remap(rgb, *maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), np.uint8
        )
        for rgb in images
    ]
    return CameraCalibration(
        intrinsics=lens.intrinsics,
        distortion=lens.distortion,
        hand_T_camera=hand_T_camera,
        reprojection_rms_px=lens.rms_px,
        views_used=len(lens.views),
        robot_time_s=robot.clock.now_s - t0,
        human_time_s=operator.clock.now_s - human_t0,
        own_pixels=own_pixels(undistorted, cfg.own_pixels),
        table_z_m=float(table_T_board.position_m[2]) - board.thickness_m,
        joint_offsets_rad=offsets,
    )
