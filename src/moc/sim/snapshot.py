"""A wrist-camera snapshot from a crane pose over an object placed in the simulated workcell."""

from __future__ import annotations

import math
import time
from pathlib import Path

from moc.errors import ConfigError
from moc.fileio import write_png_atomic
from moc.geometry import crane_pose, crane_yaw
from moc.sim.baxter import WORKSPACE, WORKSPACE_MAX_HAND_Z_M, hand_T_camera
from moc.sim.robot import SimRobot
from moc.sim.workcell import SimConfig
from moc.types import Image


def take_snapshot(
    *,
    object_name: str,
    out_path: Path,
    hand_height_m: float = 0.40,
    yaw_deg: float = 0.0,
    seed: int = 0,
) -> dict[str, object]:
    """Have the operator place an object, move the hand over it, save the wrist image.

    The robot goes to where the operator put the object (the workspace centre), not to
    the simulator's ground truth; the returned summary reports both so a person can check.
    """
    out_path = Path(out_path)
    if out_path.suffix.lower() != ".png":
        raise ConfigError(f"--out must name a .png file, got {str(out_path)!r}")
    if not 0.02 <= hand_height_m <= WORKSPACE_MAX_HAND_Z_M:
        raise ConfigError(
            f"hand height {hand_height_m} m is outside 0.02..{WORKSPACE_MAX_HAND_Z_M} m"
        )
    wall_start = time.perf_counter()
    robot = SimRobot(SimConfig(seed=seed))
    try:
        x_m = (WORKSPACE.x_min_m + WORKSPACE.x_max_m) / 2.0
        y_m = (WORKSPACE.y_min_m + WORKSPACE.y_max_m) / 2.0
        robot.operator.place_object(object_name, x_m=x_m, y_m=y_m, yaw_rad=0.0)
        # The camera sits beside the grasp axis: shift the hand so the camera is centred.
        yaw_rad = math.radians(yaw_deg)
        target = crane_pose(x_m, y_m, hand_height_m, yaw_rad)
        offset_table = target.rotation @ hand_T_camera.position_m
        target = crane_pose(x_m - offset_table[0], y_m - offset_table[1], hand_height_m, yaw_rad)
        robot.move_hand(target)
        image: Image = robot.camera()
        range_m = robot.range_m()
        write_png_atomic(out_path, image.rgb)
        instance = robot.operator.instance(object_name)
        truth = robot.workcell.object_pose(instance)
        hand = robot.hand_pose()
        return {
            "object": object_name,
            "image": str(out_path.resolve()),
            "image_size_px": f"{image.rgb.shape[1]}x{image.rgb.shape[0]}",
            "fx_px": round(image.intrinsics.fx_px, 2),
            "hand_xyz_m": [round(float(v), 4) for v in hand.position_m],
            "hand_yaw_deg": round(math.degrees(crane_yaw(hand)), 2),
            "camera_height_m": round(float(image.table_T_camera.position_m[2]), 4),
            "range_m": None if range_m is None else round(range_m, 4),
            "object_xyz_m_truth": [round(float(v), 4) for v in truth.position_m],
            "robot_time_s": round(robot.clock.now_s, 3),
            "human_time_s": round(robot.operator.clock.now_s, 3),
            "wall_time_s": round(time.perf_counter() - wall_start, 3),
        }
    finally:
        robot.workcell.close()
