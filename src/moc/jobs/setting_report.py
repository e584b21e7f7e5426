"""The table-setting report: each object's score and story from the truth, the failures,
and a picture of the final table (all read from the backend's truth, after the run)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from moc.errors import ConfigError
from moc.fileio import atomic_write_bytes
from moc.geometry import crane_pose, crane_yaw
from moc.robot import TruthReader
from moc.tasks.table_setting import GOAL_RADIUS_M, SettingGoal
from moc.types import Workspace

# The picture of the final table: a camera this high over the area's middle.
PICTURE_HEIGHT_M = 1.25
PICTURE_SIZE_PX = (800, 600)


def true_pose(truth: TruthReader, name: str) -> tuple[tuple[float, float], float]:
    """The object's true centre (x, y) and yaw on the table."""
    pose = truth.object_pose(name)
    return (float(pose.position_m[0]), float(pose.position_m[1])), crane_yaw(pose)


PICTURE_FOVY_DEG = 32.0


def picture(truth: TruthReader, path: Path, area: Workspace, goals: Sequence[SettingGoal]) -> Path:
    """The final table from straight above the area's middle (robot hidden), each goal
    region drawn on it: a circle of GOAL_RADIUS_M, a tick towards where the handle goes, and
    the role."""
    x = (area.x_min_m + area.x_max_m) / 2.0
    y = (area.y_min_m + area.y_max_m) / 2.0
    # A camera looking straight down with image x along the table's -y (the diner's
    # right to the right when the diner is at the bottom of the picture).
    table_T_camera = crane_pose(x, y, PICTURE_HEIGHT_M, -math.pi / 2)
    width, height = PICTURE_SIZE_PX
    rgb = truth.picture(table_T_camera, width_px=width, height_px=height, fovy_deg=PICTURE_FOVY_DEG)
    bgr = np.ascontiguousarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    focal_px = (height / 2.0) / math.tan(math.radians(PICTURE_FOVY_DEG) / 2.0)
    camera_T_table = table_T_camera.inverse().matrix()

    def pixel(px_m: float, py_m: float) -> tuple[int, int]:
        c = camera_T_table @ np.array([px_m, py_m, 0.0, 1.0])
        u = focal_px * c[0] / c[2] + (width - 1) / 2.0
        v = focal_px * c[1] / c[2] + (height - 1) / 2.0
        return round(float(u)), round(float(v))

    white = (255, 255, 255)
    for goal in goals:
        centre = pixel(goal.x_m, goal.y_m)
        edge = pixel(goal.x_m + GOAL_RADIUS_M, goal.y_m)
        radius_px = max(2, int(math.dist(centre, edge)))
        cv2.circle(bgr, centre, radius_px, white, 1, cv2.LINE_AA)
        if goal.yaw_rad is not None:
            # Towards the handle: the standard orientation's +x, turned by the goal's yaw.
            tip = pixel(
                goal.x_m + 2.0 * GOAL_RADIUS_M * math.cos(goal.yaw_rad),
                goal.y_m + 2.0 * GOAL_RADIUS_M * math.sin(goal.yaw_rad),
            )
            cv2.line(bgr, centre, tip, white, 1, cv2.LINE_AA)
        cv2.putText(
            bgr,
            goal.role,
            (centre[0] + radius_px + 3, centre[1] + 4),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            white,
            1,
            cv2.LINE_AA,
        )
    # JPEG: the finely textured table makes a PNG of it about 1 MB.
    ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 90])
    if not ok:
        raise ConfigError(f"could not encode the picture of the table for {path}")
    return atomic_write_bytes(path, data.tobytes())


def nearest_role(xy_m: tuple[float, float], truth: dict[str, np.ndarray]) -> str:
    return min(truth, key=lambda role: float(np.linalg.norm(truth[role] - np.asarray(xy_m))))


def failures(rows: list[dict[str, object]]) -> dict[str, list[str]]:
    """Which failures happened, each with the roles it hit."""
    out: dict[str, list[str]] = {}

    def add(kind: str, role: object) -> None:
        out.setdefault(kind, []).append(str(role))

    for row in rows:
        labels = row["detected_as"]
        assert isinstance(labels, list)
        if not labels:
            add("not_detected", row["role"])
        elif any(label is not None and label != row["role"] for label in labels):
            add("confused", row["role"])  # a sighting of it was taken for another object
        outcome = str(row["outcome"])
        if outcome in ("placed", "pushed"):
            if row["points"] != 3:
                add("placed_off_goal", row["role"])
            continue
        kind = outcome.split(":", 1)[0]
        if kind == "success" and row["held_at_end_truth"] is False:
            kind = "dropped"
        add(kind, row["role"])
    return out
