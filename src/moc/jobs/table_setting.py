"""`moc bench table-setting`: scan the six YCB objects, then set the table, on a robot
built by name (the simulated workcell by default).

1. Scans: the operator puts each object down on the scan mark in its standard orientation
   (moc.tasks.table_setting.SCAN_YAW_RAD, within a few degrees), the robot scans it, and the
   operator takes it away again. The robot calibrates once (in the first scan).
2. The robot, seeing through the camera it calibrated, looks at the empty setting area;
   the operator puts all of them down at random poses in SETTING_AREA, their footprints
   (bounding boxes) apart by at least moc.jobs.layouts.PLACEMENT_GAP_M.
3. The robot sets the table (moc.tasks.setting_run.set_table): it detects what appeared
   since with a detector made of all six models, gives each detection one role, and sets
   each object in turn.
4. The score comes from the backend's truth (read only here, after the robot decided): each
   object's centre (body origin: the middle of its bounding box's bottom face) and yaw.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from moc.errors import ConfigError
from moc.jobs.common import ProgressCallback, Report, calibrated_station
from moc.jobs.layouts import random_layout
from moc.jobs.setting_report import failures, nearest_role, picture, true_pose
from moc.model import ObjectModel
from moc.robot import DEFAULT_BACKEND, Station, TruthReader, open_station
from moc.scan.basic import scan_object
from moc.scan.data import ScanConfig
from moc.tasks.scene import Detection, survey_bare_table
from moc.tasks.setting_one import Handled
from moc.tasks.setting_run import SettingRun, set_table, setting_views
from moc.tasks.table_setting import (
    PLACE_SETTING,
    SCAN_YAW_RAD,
    SETTING_AREA,
    ObjectScore,
    SettingGoal,
    max_score,
    score_object,
)

# The operator sets an object down for its scan within this yaw of its standard orientation.
SCAN_YAW_ERROR_RAD = math.radians(4.0)

Truth = dict[str, tuple[tuple[float, float], float]]  # role -> true (x, y), yaw


@dataclass(frozen=True, kw_only=True)
class TableSettingReport(Report):
    """One table setting: the score (from truth), each object's story, times, the plan."""

    seed: int
    scan_kind: str
    score: int
    max_score: int
    untouched_score: int
    objects: list[dict[str, Any]]
    failures: dict[str, list[str]]
    scans: list[dict[str, object]]
    scan_robot_time_s: float
    scan_human_time_s: float
    set_robot_time_s: float
    set_human_time_s: float
    robot_time_s: float
    human_time_s: float
    wall_time_s: float
    detections: int
    redetections: int
    order: list[str]
    plans: list[dict[str, object]]
    views: int
    picture: str | None


def select_goals(roles: Sequence[str] | None) -> list[SettingGoal]:
    """The goals of the named roles (all of PLACE_SETTING for None), in setting order."""
    if roles is None:
        return list(PLACE_SETTING)
    known = {g.role: g for g in PLACE_SETTING}
    unknown = [r for r in roles if r not in known]
    if unknown or not roles:
        raise ConfigError(f"unknown or no objects {unknown}; choose from {', '.join(known)}")
    return [known[r] for r in dict.fromkeys(roles)]


def _scan_all(
    station: Station,
    goals: Sequence[SettingGoal],
    *,
    seed: int,
    scan_kind: str,
    progress: ProgressCallback | None,
) -> tuple[Station, dict[str, ObjectModel], list[dict[str, object]]]:
    """Scan each goal's object in its standard orientation: the station seen through the
    camera the first scan calibrated (the models were built from its views), the models,
    and one row each."""
    robot, operator = station.robot, station.operator
    scans: dict[str, ObjectModel] = {}
    rows: list[dict[str, object]] = []
    config = ScanConfig(
        kind=scan_kind,
        placement_yaw_rad=SCAN_YAW_RAD,
        placement_yaw_error_rad=SCAN_YAW_ERROR_RAD,
    )
    with tempfile.TemporaryDirectory(prefix="moc-table-setting-cal-") as cal_dir:
        for k, goal in enumerate(goals):
            r0, h0 = robot.clock.now_s, operator.clock.now_s
            result = scan_object(
                robot,
                operator,
                goal.object_name,
                kind=scan_kind,
                seed=seed * 100 + k,
                config=config,
                calibration_cache_dir=cal_dir,
            )
            operator.remove_object(goal.object_name)
            scans[goal.role] = result.model
            rows.append(
                {
                    "role": goal.role,
                    "model_id": result.model.metadata.id,
                    "robot_time_s": round(robot.clock.now_s - r0, 1),
                    "human_time_s": round(operator.clock.now_s - h0, 1),
                    "grasp_proposals": len(result.model.grasps.proposals),
                }
            )
            if progress is not None:
                progress("scan", k + 1, len(goals))
        seen = calibrated_station(station, cal_dir)
    return seen, scans, rows


def _object_row(
    goal: SettingGoal,
    scored: ObjectScore,
    start: Truth,
    final: tuple[tuple[float, float], float],
    did: Handled | None,
    detected_as: list[str | None],
    held: bool,
) -> dict[str, Any]:
    """One object's line of the report: goal, truth, score, what the robot did and saw."""
    final_xy, final_yaw = final
    return {
        "role": goal.role,
        "object": goal.object_name,
        "points": scored.points,
        "region": scored.region,
        "goal_xy_m": [goal.x_m, goal.y_m],
        "goal_yaw_deg": None if goal.yaw_rad is None else round(math.degrees(goal.yaw_rad), 1),
        "start_xy_m_truth": [round(v, 4) for v in start[goal.role][0]],
        "final_xy_m_truth": [round(v, 4) for v in final_xy],
        "final_yaw_deg_truth": round(math.degrees(final_yaw), 1),
        "start_distance_m": round(scored.start_distance_m, 4),
        "final_distance_m": round(scored.final_distance_m, 4),
        "yaw_error_deg": None
        if scored.yaw_error_rad is None
        else round(math.degrees(scored.yaw_error_rad), 1),
        "detected_as": detected_as,
        "outcome": "not_detected" if did is None else did.outcome,
        "attempts": 0 if did is None else did.attempts,
        "robot_time_s": 0.0 if did is None else round(did.robot_time_s, 1),
        "robot_saw": {} if did is None else did.facts,
        "held_at_end_truth": held,
    }


def _score_rows(
    truth: TruthReader,
    goals: Sequence[SettingGoal],
    start: Truth,
    run: SettingRun,
    sightings: list[tuple[str | None, Detection, Truth]],
) -> tuple[list[dict[str, Any]], int]:
    """Each object's row and the total score, from where the truth says it ended."""
    rows = []
    total = 0
    for goal in goals:
        final = true_pose(truth, goal.object_name)
        scored = score_object(
            goal, start_xy_m=start[goal.role][0], final_xy_m=final[0], final_yaw_rad=final[1]
        )
        total += scored.points
        detected_as = [
            label
            for label, det, seen in sightings
            if nearest_role(det.xy_m, {r: np.array(t[0]) for r, t in seen.items()}) == goal.role
        ]
        held = truth.in_hand(goal.object_name)
        rows.append(
            _object_row(goal, scored, start, final, run.handled.get(goal.role), detected_as, held)
        )
    return rows, total


def _scatter(
    station: Station, truth: TruthReader, goals: Sequence[SettingGoal], rng: np.random.Generator
) -> Truth:
    """The operator scatters the objects in SETTING_AREA (footprints from the truth's
    extents); where they truly lie then."""
    halves = [
        (e[0] / 2.0, e[1] / 2.0) for e in (truth.object_extents_m(g.object_name) for g in goals)
    ]
    layout = random_layout(halves, rng, area=SETTING_AREA)
    for goal, (x, y, yaw) in zip(goals, layout, strict=True):
        station.operator.place_object(goal.object_name, x_m=x, y_m=y, yaw_rad=yaw)
    return {g.role: true_pose(truth, g.object_name) for g in goals}


def _untouched(goals: Sequence[SettingGoal], start: Truth) -> int:
    """The baseline: the table as the operator left it, scored the same way."""
    return sum(
        score_object(
            goal,
            start_xy_m=start[goal.role][0],
            final_xy_m=start[goal.role][0],
            final_yaw_rad=start[goal.role][1],
        ).points
        for goal in goals
    )


def _set_phase(
    seen: Station,
    truth: TruthReader,
    goals: Sequence[SettingGoal],
    rng: np.random.Generator,
    scans: dict[str, ObjectModel],
    progress: ProgressCallback | None,
) -> tuple[Truth, SettingRun, list[tuple[str | None, Detection, Truth]], float]:
    """The robot looks at the empty setting area, the operator scatters the objects, the
    robot sets the table: (where they started, the run, every sighting with the role the
    robot gave it and where the objects truly were then, the human clock after the
    scatter)."""
    bot, operator = seen.robot, seen.operator
    # What appears on the area since it was seen empty is an object (charged to the set).
    bare = survey_bare_table(bot, setting_views(SETTING_AREA))
    start = _scatter(seen, truth, goals, rng)
    human_t0 = operator.clock.now_s
    sightings: list[tuple[str | None, Detection, Truth]] = []

    def sighted(label: str | None, det: Detection) -> None:
        sightings.append((label, det, {g.role: true_pose(truth, g.object_name) for g in goals}))

    run = set_table(
        bot,
        operator,
        scans,
        goals,
        area=SETTING_AREA,
        on_sighting=sighted,
        progress=progress,
        bare=bare,
    )
    return start, run, sightings, human_t0


def table_setting_job(
    *,
    seed: int = 0,
    scan_kind: str = "basic",
    roles: Sequence[str] | None = None,
    out_dir: Path | None = None,
    progress: ProgressCallback | None = None,
    robot: str = DEFAULT_BACKEND,
    robot_options: Mapping[str, str] | None = None,
) -> TableSettingReport:
    """Scan the objects, have the operator scatter them, set the table; the scored result.

    roles picks a subset of the setting (moc.tasks.table_setting.PLACE_SETTING) for a
    shorter run; out_dir receives the picture of the final table (table_setting_<seed>.jpg).
    The score needs the backend's truth: a backend without a truth reader is refused.
    """
    goals = select_goals(roles)
    wall0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    with open_station(robot, seed=seed, **dict(robot_options or {})) as station:
        truth = station.truth
        if truth is None:
            raise ConfigError(
                f"the table setting is scored from the truth; robot backend {robot!r} has "
                "no truth reader (choose a simulated backend)"
            )
        seen, scans, scan_rows = _scan_all(
            station, goals, seed=seed, scan_kind=scan_kind, progress=progress
        )
        bot, operator = seen.robot, seen.operator
        scan_robot_s, scan_human_s = bot.clock.now_s, operator.clock.now_s
        set_r0 = bot.clock.now_s
        start, run, sightings, set_h0 = _set_phase(seen, truth, goals, rng, scans, progress)
        set_robot_s = bot.clock.now_s - set_r0
        set_human_s = operator.clock.now_s - set_h0

        rows, total = _score_rows(truth, goals, start, run, sightings)
        shot = None
        if out_dir is not None:
            path = Path(out_dir) / f"table_setting_{seed}.jpg"
            shot = str(picture(truth, path, SETTING_AREA, goals))
        return TableSettingReport(
            seed=seed,
            scan_kind=scan_kind,
            score=total,
            max_score=max_score(goals),
            untouched_score=_untouched(goals, start),
            objects=rows,
            failures=failures(rows),
            scans=scan_rows,
            scan_robot_time_s=round(scan_robot_s, 1),
            scan_human_time_s=round(scan_human_s, 1),
            set_robot_time_s=round(set_robot_s, 1),
            set_human_time_s=round(set_human_s, 1),
            robot_time_s=round(bot.clock.now_s, 1),
            human_time_s=round(operator.clock.now_s, 1),
            wall_time_s=round(time.perf_counter() - wall0, 1),
            detections=run.detections,
            redetections=run.redetections,
            order=run.order,
            plans=run.plans,
            views=run.views,
            picture=shot,
        )
