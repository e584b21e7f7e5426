"""The detect job: objects put on the table, found with the models' detector, reported."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from moc.jobs.common import (
    NO_TRUTH,
    Report,
    calibrated_station,
    model_label,
    model_object,
    workspace_views,
)
from moc.jobs.layouts import random_placements
from moc.model import read_model
from moc.perception.detector import Detector
from moc.robot import DEFAULT_BACKEND, TruthReader, open_station
from moc.tasks.scene import (
    Detection,
    add_model_to_detector,
    detect_objects,
    survey_bare_table,
)


@dataclass(frozen=True, kw_only=True)
class DetectReport(Report):
    """What the robot found: one row per detection, and how many the truth says are right."""

    models: list[str]
    objects_on_table: list[str]
    views: int
    detections: list[dict[str, Any]]
    detected: int
    correct_labels_truth: int | str  # NO_TRUTH without a truth reader
    robot_time_s: float
    human_time_s: float


def _row(det: Detection, truth: dict[str, np.ndarray] | None) -> dict[str, Any]:
    """A detection as JSON, with the nearest object's name and distance when truth is known."""
    row: dict[str, Any] = {
        "label": det.label,
        "score": round(det.score, 3),
        "xy_m": [round(v, 4) for v in det.xy_m],
        "box_px": [det.box.x_px, det.box.y_px, det.box.width_px, det.box.height_px],
        "runner_up": det.matches[1].label if len(det.matches) > 1 else None,
    }
    if truth is None:
        row["truth_nearest_object"] = None
        row["truth_distance_m"] = None
        return row
    nearest = min(truth, key=lambda n: float(np.linalg.norm(truth[n] - det.xy_m)))
    row["truth_nearest_object"] = nearest
    row["truth_distance_m"] = round(float(np.linalg.norm(truth[nearest] - det.xy_m)), 4)
    return row


def _truth_xy(truth: TruthReader | None, names: Sequence[str]) -> dict[str, np.ndarray] | None:
    return None if truth is None else {n: truth.object_pose(n).position_m[:2] for n in names}


def detect_job(
    *,
    models: Sequence[Path],
    objects: Sequence[str] | None = None,
    seed: int = 0,
    robot: str = DEFAULT_BACKEND,
    robot_options: Mapping[str, str] | None = None,
) -> DetectReport:
    """Put objects on the table (seeded poses), find them with the models' detector, report."""
    loaded = [read_model(Path(p)) for p in models]
    detector = Detector()
    taken: set[str] = set()
    labels = []
    for model in loaded:
        label = model_label(model, taken)
        add_model_to_detector(detector, model, label=label)
        labels.append(label)
    names = list(objects) if objects else [model_object(m) for m in loaded]
    rng = np.random.default_rng(seed)
    with open_station(robot, seed=seed, **dict(robot_options or {})) as opened:
        station = calibrated_station(opened)
        placements = random_placements(len(names), rng, area=station.robot.workspace)
        # The empty table first: what appears on it after is what to detect.
        views = workspace_views(station)
        bare = survey_bare_table(station.robot, views)
        for name, (x, y, yaw) in zip(names, placements, strict=True):
            station.operator.place_object(name, x_m=x, y_m=y, yaw_rad=yaw)
        found = detect_objects(station.robot, detector, views, bare=bare)
        truth_xy = _truth_xy(station.truth, names)
        rows = [_row(det, truth_xy) for det in found]
        model_of = dict(zip([model_object(m) for m in loaded], labels, strict=True))
        correct: int | str = (
            NO_TRUTH
            if station.truth is None
            else sum(
                1 for row in rows if model_of.get(str(row["truth_nearest_object"])) == row["label"]
            )
        )
        return DetectReport(
            models=labels,
            objects_on_table=names,
            views=len(views),
            detections=rows,
            detected=len(rows),
            correct_labels_truth=correct,
            robot_time_s=round(station.robot.clock.now_s, 3),
            human_time_s=round(station.operator.clock.now_s, 3),
        )
