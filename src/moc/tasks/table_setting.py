"""The YCB table-setting task: the place setting, where each object must go, and the score.

The setting is laid out for a diner on the robot's side of the table (x away from the robot,
so the diner's left is +y): the plate centred in front of the robot, the fork on its left,
the knife and then the spoon on its right, the bowl beyond the fork (top left) and the mug
beyond the knife (top right). An object's pose is that of its centre (the middle of its
footprint's bounding box, the way it lay when it was scanned) and its yaw relative to how it
lay when it was scanned: the operator sets every object down for its scan in one standard
orientation (SCAN_YAW_RAD: the utensils' handles towards +x, the mug's handle towards +x),
so the robot knows each object's axes from its own model. Round objects (plate, bowl) have
no yaw goal.

Scoring, per object, from where it finally lies (POINTS_IN_GOAL inside its goal region: within
GOAL_RADIUS_M and GOAL_YAW_RAD; POINTS_NEAR within NEAR_RADIUS_M; POINTS_TOWARD when it ended
closer to its goal than it started, by more than TOWARD_MIN_M; 0 otherwise).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from moc.errors import ConfigError
from moc.geometry import FloatArray, Pose, wrap_angle
from moc.model import ObjectModel
from moc.perception.grasps import largest_patch
from moc.perception.registration import planar_pose
from moc.types import Workspace

# The operator scans every object at this yaw of its standard orientation (see above).
SCAN_YAW_RAD = 0.0
# Where the operator may put the objects: inside the simulated Baxter's reach for the
# servo's views and the grasps (a little beyond its workspace, which holds every yaw).
SETTING_AREA = Workspace(x_min_m=-0.12, x_max_m=0.30, y_min_m=-0.40, y_max_m=0.34)
GOAL_RADIUS_M = 0.03
GOAL_YAW_RAD = math.radians(15.0)
NEAR_RADIUS_M = 0.10
TOWARD_MIN_M = 0.01
POINTS_IN_GOAL = 3
POINTS_NEAR = 2
POINTS_TOWARD = 1
# A height-map cell belongs to the object above this height (metres).
_OBJECT_CELL_M = 0.004


@dataclass(frozen=True, kw_only=True)
class SettingGoal:
    """Where one object of the setting goes: its centre's table (x, y), and its yaw relative
    to its scan orientation (None: any yaw, for round objects)."""

    role: str
    object_name: str
    x_m: float
    y_m: float
    yaw_rad: float | None

    @property
    def xy_m(self) -> tuple[float, float]:
        """The goal centre (x, y) in the table frame."""
        return (self.x_m, self.y_m)


# The diner sits at -x looking +x; the utensils' working ends point away from the diner
# (their scan orientation has the handle at +x, hence yaw π), the mug's handle to the
# diner's right (-y; scanned with the handle at +x, hence -π/2).
PLATE_XY_M = (0.06, -0.02)
PLACE_SETTING: tuple[SettingGoal, ...] = (
    SettingGoal(role="plate", object_name="ycb:029_plate", x_m=0.06, y_m=-0.02, yaw_rad=None),
    SettingGoal(role="fork", object_name="ycb:030_fork", x_m=0.04, y_m=0.16, yaw_rad=math.pi),
    SettingGoal(role="knife", object_name="ycb:032_knife", x_m=0.04, y_m=-0.19, yaw_rad=math.pi),
    SettingGoal(role="spoon", object_name="ycb:031_spoon", x_m=0.04, y_m=-0.27, yaw_rad=math.pi),
    SettingGoal(role="bowl", object_name="ycb:024_bowl", x_m=0.23, y_m=0.18, yaw_rad=None),
    SettingGoal(role="mug", object_name="ycb:025_mug", x_m=0.22, y_m=-0.22, yaw_rad=-math.pi / 2),
)


def setting_goal(role: str) -> SettingGoal:
    """The goal of a role of PLACE_SETTING; ConfigError listing the roles otherwise."""
    for goal in PLACE_SETTING:
        if goal.role == role:
            return goal
    raise ConfigError(
        f"no role {role!r} in the place setting; roles: {', '.join(g.role for g in PLACE_SETTING)}"
    )


@dataclass(frozen=True, kw_only=True)
class ObjectScore:
    """How one object ended: its points and the distances and yaw error they came from."""

    role: str
    points: int
    start_distance_m: float
    final_distance_m: float
    yaw_error_rad: float | None  # None when the goal has no yaw

    @property
    def region(self) -> str:
        """'goal', 'near', 'toward' or 'none': which rule gave the points."""
        return {POINTS_IN_GOAL: "goal", POINTS_NEAR: "near", POINTS_TOWARD: "toward"}.get(
            self.points, "none"
        )


def score_object(
    goal: SettingGoal,
    *,
    start_xy_m: tuple[float, float],
    final_xy_m: tuple[float, float],
    final_yaw_rad: float,
) -> ObjectScore:
    """Points for an object that started at start_xy_m and ended at (final_xy_m, yaw)."""
    start = math.dist(start_xy_m, goal.xy_m)
    final = math.dist(final_xy_m, goal.xy_m)
    yaw_error = None if goal.yaw_rad is None else abs(wrap_angle(final_yaw_rad - goal.yaw_rad))
    if final <= GOAL_RADIUS_M and (yaw_error is None or yaw_error <= GOAL_YAW_RAD):
        points = POINTS_IN_GOAL
    elif final <= NEAR_RADIUS_M:
        points = POINTS_NEAR
    elif final < start - TOWARD_MIN_M:
        points = POINTS_TOWARD
    else:
        points = 0
    return ObjectScore(
        role=goal.role,
        points=points,
        start_distance_m=start,
        final_distance_m=final,
        yaw_error_rad=yaw_error,
    )


def max_score(goals: Sequence[SettingGoal] = PLACE_SETTING) -> int:
    """The best possible score of a setting (every object inside its goal region)."""
    return POINTS_IN_GOAL * len(goals)


def footprint_cells_xy_m(model: ObjectModel, *, one_patch: bool = False) -> FloatArray:
    """Model-frame (x, y) centres (N, 2) of the height-map cells above _OBJECT_CELL_M (the
    largest patch of them with one_patch); none without a height map."""
    if model.depth is None:
        return np.zeros((0, 2))
    grid = np.asarray(model.depth.heightmap_m, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        above = np.isfinite(grid) & (grid > _OBJECT_CELL_M)
    rows, cols = np.nonzero(largest_patch(above) if one_patch else above)
    ox, oy = model.depth.origin_xy_m
    cell = model.depth.cell_m
    return np.stack([ox + cols * cell, oy + rows * cell], axis=1).astype(np.float64)


def model_centre_xy_m(model: ObjectModel) -> tuple[float, float]:
    """The object's centre in its model frame: the middle of its footprint's bounding box.

    Where the scan located the object (attribute scan_xy_m: the middle of its outline's box
    in the image, which holds thin parts too), else from the height map (the cells above
    _OBJECT_CELL_M, largest patch; a spoon's thin handle tip can stay below it);
    ConfigError when neither is there.
    """
    located = model.metadata.attributes.get("scan_xy_m")
    if isinstance(located, list | tuple) and len(located) == 2:
        return float(located[0]), float(located[1])  # type: ignore[arg-type]
    cells = footprint_cells_xy_m(model, one_patch=True)
    if len(cells):
        middle = (cells.min(axis=0) + cells.max(axis=0)) / 2.0
        return float(middle[0]), float(middle[1])
    raise ConfigError(
        f"model {model.metadata.id} has neither scan_xy_m nor a height map: its centre is unknown"
    )


def goal_model_pose(
    goal: SettingGoal, centre_xy_m: tuple[float, float], table_T_model_now: Pose
) -> Pose:
    """Where the model frame must be for the object's centre to sit at the goal.

    The model frame is the table at scan time, where the object lay at SCAN_YAW_RAD; a goal
    without yaw keeps the object's present yaw.
    """
    if goal.yaw_rad is None:
        x_axis = table_T_model_now.rotation[:, 0]
        yaw = math.atan2(float(x_axis[1]), float(x_axis[0]))
    else:
        yaw = goal.yaw_rad - SCAN_YAW_RAD
    table_T_centre = planar_pose(goal.x_m, goal.y_m, 0.0, yaw)
    model_T_centre = planar_pose(centre_xy_m[0], centre_xy_m[1], 0.0, 0.0)
    return table_T_centre @ model_T_centre.inverse()


def assign_labels(scores: Sequence[Mapping[str, float]], roles: Sequence[str]) -> list[str | None]:
    """One role per detection, each role at most once, maximising the summed match scores.

    scores[i] holds detection i's match score for each role it matched (missing: no match);
    a detection left without a role (more detections than roles) gets None. Two utensils
    both best matched as "fork" are split between fork and the next best label.
    """
    if not scores:
        return []
    index = {role: k for k, role in enumerate(roles)}
    gain = np.zeros((len(scores), len(roles)))
    for i, row in enumerate(scores):
        for role, value in row.items():
            if role in index:
                gain[i, index[role]] = value
    rows, cols = linear_sum_assignment(-gain)
    out: list[str | None] = [None] * len(scores)
    for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
        if gain[r, c] > 0.0:
            out[r] = roles[c]
    return out
