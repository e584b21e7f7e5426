"""The pick and learn jobs: the model's object put at a seeded pose, found and picked with
its best grasp, or learned on for a budget of attempts (written back into the model)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from moc.jobs.common import (
    NO_TRUTH,
    ProgressCallback,
    Report,
    calibrated_station,
    grasp_summary,
    model_object,
    place_and_detect,
    require,
    truth_errors,
)
from moc.model import read_model, write_model
from moc.robot import DEFAULT_BACKEND, open_station
from moc.tasks.fingers import fit_grasps
from moc.tasks.grasping import learn_with_model, pick_with_model
from moc.tasks.learn import LearnState, best_grasp_index
from moc.tasks.pick import PickOutcome, PickResult


@dataclass(frozen=True, kw_only=True)
class PickReport(Report):
    """One pick: the robot's verdict and evidence, and (with truth) whether it was right."""

    object: str
    model_id: str
    success: bool
    outcome: PickOutcome
    attempts: int
    grasp: dict[str, Any]
    evidence: dict[str, float | bool | str | None]
    robot_time_s: float
    human_time_s: float
    truth_held: bool | str  # NO_TRUTH without a truth reader
    truth_self_label_correct: bool | str
    # Where the pick's servo put the object against the truth (truth_errors), None when it
    # found no object; NO_TRUTH without a truth reader.
    truth_localization: dict[str, Any] | str | None


@dataclass(frozen=True, kw_only=True)
class LearnReport(Report):
    """A learning run: attempts made, the learner's state, the grasp it chose."""

    object: str
    model_id: str
    algorithm: str
    success: bool
    state: LearnState
    attempts: int
    successes: int
    not_localized: int
    attempts_in_model: int
    grasp: dict[str, Any]
    robot_time_s: float
    human_time_s: float
    truth_self_label_accuracy: float | str | None  # None: no attempt; NO_TRUTH: no truth


def pick_job(
    *,
    model_path: Path,
    object_name: str | None = None,
    seed: int = 0,
    robot: str = DEFAULT_BACKEND,
    robot_options: Mapping[str, str] | None = None,
) -> PickReport:
    """Put the model's object at a random pose, find it, pick it with its best grasp, report.

    The best grasp is the learned one if learning accepted one (moc.tasks.learn.best_grasp_index).
    The robot's verdict comes from its sensors; the backend's truth is reported beside it.
    """
    model = read_model(Path(model_path))
    require(model, model_path, registration=True, grasps=True, verb="to pick")
    name = object_name or model_object(model)
    with open_station(robot, seed=seed, **dict(robot_options or {})) as opened:
        station = calibrated_station(opened)
        start = place_and_detect(station, model, name, np.random.default_rng(seed))
        model = fit_grasps(station.robot, model)
        index = best_grasp_index(model)
        truth = station.truth
        # The object stays put while the servo looks at it: its pose now is the servo's truth.
        before = None if truth is None else truth.object_pose(name)
        result, servo = pick_with_model(station.robot, station.operator, model, start, index)
        held: bool | str = NO_TRUTH if truth is None else truth.in_hand(name)
        located: dict[str, Any] | str | None = NO_TRUTH
        if truth is not None and before is not None:
            located = (
                None if servo is None else truth_errors(model, servo, before, truth, station.robot)
            )
        return PickReport(
            object=name,
            model_id=model.metadata.id,
            success=result.success,
            outcome=result.outcome,
            attempts=1,
            grasp=grasp_summary(model, index),
            evidence=result.evidence,
            robot_time_s=round(station.robot.clock.now_s, 3),
            human_time_s=round(station.operator.clock.now_s, 3),
            truth_held=held,
            truth_self_label_correct=held if isinstance(held, str) else held == result.success,
            truth_localization=located,
        )


def learn_job(
    *,
    model_path: Path,
    object_name: str | None = None,
    algorithm: str = "probably-good",
    budget: int = 20,
    seed: int = 0,
    progress: ProgressCallback | None = None,
    robot: str = DEFAULT_BACKEND,
    robot_options: Mapping[str, str] | None = None,
) -> LearnReport:
    """Learn grasps on the model's object for up to budget attempts; write them into the model.

    Earlier attempts in the model are replayed first (learning resumes); the model folder is
    replaced atomically with the new attempts and estimates. With truth, the report counts
    how often the robot's verdict agreed with it.
    """
    path = Path(model_path)
    model = read_model(path)
    require(model, path, registration=True, grasps=True, verb="to learn")
    name = object_name or model_object(model)
    agreed: list[bool] = []
    with open_station(robot, seed=seed, **dict(robot_options or {})) as opened:
        station = calibrated_station(opened)
        truth = station.truth
        start = place_and_detect(station, model, name, np.random.default_rng(seed))
        model = fit_grasps(station.robot, model)

        def attempt(number: int, result: PickResult) -> None:
            if truth is not None:
                agreed.append(truth.in_hand(name) == result.success)
            if progress is not None:
                progress("learn", number, budget)

        learned = learn_with_model(
            station.robot,
            station.operator,
            model,
            name,
            start,
            algorithm=algorithm,
            budget=budget,
            seed=seed,
            on_attempt=attempt,
        )
    write_model(learned.model, path, overwrite=True)
    chosen = learned.chosen_index
    grasp = chosen if chosen is not None else best_grasp_index(learned.model)
    accuracy: float | str | None = NO_TRUTH if truth is None else None
    if agreed:
        accuracy = round(sum(agreed) / len(agreed), 3)
    return LearnReport(
        object=name,
        model_id=model.metadata.id,
        algorithm=algorithm,
        success=chosen is not None,
        state=learned.state,
        attempts=learned.attempts,
        successes=learned.successes,
        not_localized=learned.not_localized,
        attempts_in_model=len(learned.model.grasps.attempts),
        grasp=grasp_summary(learned.model, grasp),
        robot_time_s=round(learned.robot_time_s, 3),
        human_time_s=round(learned.human_time_s, 3),
        truth_self_label_accuracy=accuracy,
    )
