"""`moc bench table-setting` in the simulator: layouts, the score from final poses, a short run."""

from __future__ import annotations

import json
import math
from contextlib import redirect_stdout
from io import StringIO
from pathlib import Path

import cv2
import numpy as np
import pytest

from moc.cli import main
from moc.errors import ConfigError
from moc.jobs.layouts import _Footprint, _separated, random_layout
from moc.jobs.table_setting import table_setting_job
from moc.scan.data import ScanConfig
from moc.sim.robot import SimRobot
from moc.tasks.place import push
from moc.tasks.setting_run import setting_order
from moc.tasks.table_setting import score_object, setting_goal
from moc.types import Workspace


def test_random_layouts_keep_footprints_apart_inside_the_area() -> None:
    halves = [(0.131, 0.131), (0.081, 0.081), (0.1, 0.015), (0.094, 0.042), (0.108, 0.011)]
    area = Workspace(x_min_m=-0.12, x_max_m=0.30, y_min_m=-0.40, y_max_m=0.34)
    rng = np.random.default_rng(3)
    for _ in range(5):
        layout = random_layout(halves, rng, area=area)
        boxes = [
            _Footprint(x_m=x, y_m=y, yaw_rad=t, half_x_m=h[0], half_y_m=h[1])
            for (x, y, t), h in zip(layout, halves, strict=True)
        ]
        for box in boxes:
            corners = box.corners()
            assert corners[:, 0].min() >= area.x_min_m - 1e-9
            assert corners[:, 1].max() <= area.y_max_m + 1e-9
        for i, a in enumerate(boxes):
            for b in boxes[i + 1 :]:
                assert _separated(a, b, 0.019)
    with pytest.raises(ConfigError, match="no layout"):
        random_layout([(0.3, 0.3)], rng, area=area)


def test_an_object_lying_on_anothers_goal_is_moved_first() -> None:
    goals = [setting_goal("plate"), setting_goal("fork")]
    plate_x, plate_y = setting_goal("plate").xy_m
    at_goal = {
        "plate": (plate_x - 0.13, plate_y - 0.13, plate_x + 0.13, plate_y + 0.13),
        "fork": (-0.06, 0.145, 0.14, 0.175),
    }
    # The fork lies across where the plate must go: it goes first.
    on_plate_goal = {"plate": (0.15, 0.2, 0.3, 0.34), "fork": (0.0, -0.05, 0.2, -0.02)}
    assert setting_order(goals, on_plate_goal, at_goal) == ["fork", "plate"]
    apart = {"plate": (0.15, 0.2, 0.3, 0.34), "fork": (0.1, -0.38, 0.3, -0.35)}
    assert setting_order(goals, apart, at_goal) == ["plate", "fork"]
    # Each on the other's goal: a cycle, broken in setting order.
    crossed = {"plate": (-0.05, 0.15, 0.1, 0.17), "fork": (0.0, -0.05, 0.2, -0.02)}
    assert setting_order(goals, crossed, at_goal) == ["plate", "fork"]


def test_the_operator_takes_objects_away_and_puts_them_back(robot: SimRobot) -> None:
    robot.operator.place_object("ycb:030_fork", x_m=0.0, y_m=0.0, yaw_rad=0.0)
    robot.operator.remove_object("ycb:030_fork")
    assert robot.workcell.objects() == []
    with pytest.raises(ConfigError, match="never placed"):
        robot.operator.instance("ycb:030_fork")
    robot.operator.place_object("ycb:030_fork", x_m=0.05, y_m=0.1, yaw_rad=1.0)
    pose = robot.workcell.object_pose(robot.operator.instance("ycb:030_fork"))
    assert pose.position_m[:2] == pytest.approx([0.05, 0.1], abs=0.01)


def test_a_plate_too_wide_to_grasp_is_pushed_to_its_goal(robot: SimRobot) -> None:
    robot.operator.place_object("ycb:029_plate", x_m=0.18, y_m=-0.15, yaw_rad=0.3)
    goal = setting_goal("plate").xy_m
    seconds = push(robot, from_xy_m=(0.18, -0.15), to_xy_m=goal, contact_radius_m=0.131)
    assert seconds > 0
    pose = robot.workcell.object_pose(robot.operator.instance("ycb:029_plate"))
    assert math.dist(pose.position_m[:2], goal) < 0.03
    assert robot.hand_pose().position_m[2] > 0.1  # the hand went back up
    with pytest.raises(ConfigError, match="contact_radius_m > 0"):
        push(robot, from_xy_m=(0.0, 0.0), to_xy_m=goal, contact_radius_m=0.0)


def test_the_scan_placement_yaw_is_checked() -> None:
    assert ScanConfig(placement_yaw_rad=0.0, placement_yaw_error_rad=0.1).placement_yaw_rad == 0.0
    with pytest.raises(ConfigError, match="placement_yaw_error_rad"):
        ScanConfig(placement_yaw_rad=0.0, placement_yaw_error_rad=-0.1)


def _check_scored_from_final_poses(result: dict) -> None:
    total = 0
    for row in result["objects"]:
        again = score_object(
            setting_goal(row["role"]),
            start_xy_m=tuple(row["start_xy_m_truth"]),
            final_xy_m=tuple(row["final_xy_m_truth"]),
            final_yaw_rad=math.radians(row["final_yaw_deg_truth"]),
        )
        assert again.points == row["points"], row
        total += again.points
    assert result["score"] == total


@pytest.mark.slow
def test_minimal_scans_give_no_grasps_so_the_table_is_scored_as_it_was_left(
    tmp_path: Path,
) -> None:
    """Reduced size: two objects, minimal scans (no height map, so no grasps): nothing
    moves, and the score is the untouched table's, computed from the final poses."""
    buffer = StringIO()
    with redirect_stdout(buffer):
        code = main(
            [
                "bench",
                "table-setting",
                "--seed",
                "2",
                "--scan",
                "minimal",
                "--objects",
                "fork,mug",
                "--out",
                str(tmp_path),
                "--json",
                "--robot-option",
                "realism=ideal",
            ]
        )
    assert code == 0
    result = json.loads(buffer.getvalue())
    assert json.loads((tmp_path / "table_setting_2.json").read_text()) == result
    assert result["scan_kind"] == "minimal" and result["max_score"] == 6
    for row in result["objects"]:
        assert row["outcome"].startswith("no_grasp")
        assert row["final_xy_m_truth"] == pytest.approx(row["start_xy_m_truth"], abs=0.005)
        # Seen as itself (a second region of what appeared, left unassigned, may be None).
        assert set(row["detected_as"]) - {None} == {row["role"]}
    assert result["score"] == result["untouched_score"]
    _check_scored_from_final_poses(result)
    assert set(result["failures"]) == {"no_grasp"}
    assert 0 < result["scan_robot_time_s"] < 2 * 400
    picture = cv2.imread(result["picture"])
    assert picture is not None and picture.shape == (600, 800, 3)


@pytest.mark.slow
def test_basic_scans_set_the_fork_and_the_mug_in_their_goals(tmp_path: Path) -> None:
    result = table_setting_job(
        seed=0, roles=("fork", "mug"), out_dir=tmp_path, robot_options={"realism": "ideal"}
    ).to_dict()
    _check_scored_from_final_poses(result)
    by_role = {row["role"]: row for row in result["objects"]}
    for role in ("fork", "mug"):
        row = by_role[role]
        assert row["outcome"] == "placed", row
        assert row["points"] == 3, row
        assert row["final_distance_m"] < 0.03 and row["yaw_error_deg"] < 15.0
        assert row["start_distance_m"] > 0.1  # it really was moved there
    assert result["score"] == 6 > result["untouched_score"]
    assert result["set_robot_time_s"] > 0 and result["human_time_s"] > 0
    assert Path(result["picture"]).is_file()


@pytest.mark.slow
def test_a_lab_robot_finds_what_the_operator_scattered_on_its_table(tmp_path: Path) -> None:
    """The lab world: the set phase looks through the camera the scans calibrated and
    proposes what appeared since it saw the area empty (before both, lab robot 8 found
    neither the mug nor the bowl here and scored 6 of 9)."""
    result = table_setting_job(
        seed=8,
        roles=("fork", "mug", "bowl"),
        out_dir=tmp_path,
        robot_options={"realism": "lab", "robot_seed": "8"},
    ).to_dict()
    _check_scored_from_final_poses(result)
    for row in result["objects"]:
        assert row["role"] in row["detected_as"], row
        assert row["outcome"] != "not_detected", row
    assert result["score"] >= 6 > result["untouched_score"]
