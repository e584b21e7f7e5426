"""The table-setting task's goals, score, label assignment and placement geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from moc.errors import ConfigError
from moc.geometry import Pose
from moc.perception.registration import planar_pose
from moc.tasks.table_setting import (
    GOAL_RADIUS_M,
    GOAL_YAW_RAD,
    NEAR_RADIUS_M,
    PLACE_SETTING,
    assign_labels,
    goal_model_pose,
    max_score,
    score_object,
    setting_goal,
)


def _yaw(pose: Pose) -> float:
    return math.atan2(float(pose.rotation[1, 0]), float(pose.rotation[0, 0]))


def test_the_setting_is_written_down_as_the_issue_asks() -> None:
    roles = {g.role: g for g in PLACE_SETTING}
    assert sorted(roles) == ["bowl", "fork", "knife", "mug", "plate", "spoon"]
    plate = roles["plate"]
    # The diner's left is +y: fork left of the plate, knife then spoon right of it.
    assert roles["fork"].y_m > plate.y_m > roles["knife"].y_m > roles["spoon"].y_m
    assert roles["mug"].x_m > plate.x_m and roles["mug"].y_m < plate.y_m  # top right
    assert roles["bowl"].x_m > plate.x_m and roles["bowl"].y_m > plate.y_m  # top left
    assert plate.yaw_rad is None and roles["bowl"].yaw_rad is None  # round: any yaw
    assert max_score() == 18
    with pytest.raises(ConfigError, match="roles: plate, fork"):
        setting_goal("teapot")


@pytest.mark.parametrize(
    ("final_xy", "final_yaw_deg", "points"),
    [
        ((0.02, 0.0), 178.0, 3),  # inside the goal region
        ((0.02, 0.0), 160.0, 2),  # close but turned more than 15°: near
        ((0.0, 0.09), 180.0, 2),  # near
        ((0.0, 0.15), 180.0, 1),  # moved toward the goal (started 0.30 away)
        ((0.0, 0.295), 180.0, 0),  # barely moved: no point
        ((0.0, 0.40), 180.0, 0),  # moved away
    ],
)
def test_points_by_region(final_xy: tuple[float, float], final_yaw_deg: float, points: int) -> None:
    goal = setting_goal("fork")
    offset = np.array([goal.x_m, goal.y_m])
    scored = score_object(
        goal,
        start_xy_m=tuple(offset + np.array([0.0, 0.30])),
        final_xy_m=tuple(offset + np.array(final_xy)),
        final_yaw_rad=math.radians(final_yaw_deg),
    )
    assert scored.points == points
    assert scored.final_distance_m == pytest.approx(math.hypot(*final_xy))


def test_yaw_wraps_and_round_objects_ignore_it() -> None:
    fork = setting_goal("fork")  # yaw π
    near_minus_pi = score_object(
        fork,
        start_xy_m=(0.5, 0.5),
        final_xy_m=fork.xy_m,
        final_yaw_rad=-math.pi + math.radians(10.0),
    )
    assert near_minus_pi.points == 3
    assert near_minus_pi.yaw_error_rad == pytest.approx(math.radians(10.0))
    plate = setting_goal("plate")
    any_yaw = score_object(plate, start_xy_m=(0.5, 0.5), final_xy_m=plate.xy_m, final_yaw_rad=2.0)
    assert any_yaw.points == 3 and any_yaw.yaw_error_rad is None
    edge = score_object(
        plate,
        start_xy_m=(0.5, 0.5),
        final_xy_m=(plate.x_m + GOAL_RADIUS_M + 1e-4, plate.y_m),
        final_yaw_rad=0.0,
    )
    assert edge.points == 2 and GOAL_RADIUS_M < NEAR_RADIUS_M and GOAL_YAW_RAD > 0


def test_two_utensils_both_best_matched_as_fork_are_split() -> None:
    scores = [
        {"fork": 0.9, "knife": 0.2},
        {"fork": 0.8, "spoon": 0.7},
        {"mug": 0.95},
        {"fork": 0.1},  # a fourth sighting: nothing left that it matches
    ]
    labels = assign_labels(scores, ["fork", "knife", "spoon", "mug"])
    assert labels == ["fork", "spoon", "mug", None]
    assert assign_labels([], ["fork"]) == []


def test_goal_model_pose_puts_the_centre_on_the_goal_with_its_yaw() -> None:
    goal = setting_goal("knife")
    centre = (0.031, -0.027)  # where the object's centre is in its model frame
    now = planar_pose(0.2, 0.1, 0.0, 0.7)  # wherever the object lies now
    target = goal_model_pose(goal, centre, now)
    placed = target.matrix() @ np.array([centre[0], centre[1], 0.0, 1.0])
    assert placed[:2] == pytest.approx([goal.x_m, goal.y_m], abs=1e-9)
    assert _yaw(target) == pytest.approx(math.remainder(goal.yaw_rad or 0.0, 2 * math.pi))
    # A round object's goal keeps the yaw it has now.
    bowl = goal_model_pose(setting_goal("bowl"), centre, now)
    assert _yaw(bowl) == pytest.approx(0.7)
    placed = bowl.matrix() @ np.array([centre[0], centre[1], 0.0, 1.0])
    assert placed[:2] == pytest.approx(list(setting_goal("bowl").xy_m), abs=1e-9)
