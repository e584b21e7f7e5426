"""What every job shares: reports as dataclasses, the model's object, finding it on the table."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from moc.errors import ConfigError, MocError, NotFoundError, UnreachableError
from moc.fileio import moc_cache_dir
from moc.geometry import Pose, crane_pose, crane_yaw
from moc.jobs.layouts import random_placements
from moc.model import CONTINUOUS_SYMMETRY, ObjectModel
from moc.perception.detector import Detector
from moc.perception.registration import registered_frame
from moc.robot import Robot, Station, TruthReader
from moc.robot.calibrated import calibrated, sent_pose
from moc.scan.calibration import calibration_path, load_calibration
from moc.tasks.scene import (
    add_model_to_detector,
    detect_objects,
    overhead_view_points,
    survey_bare_table,
)
from moc.tasks.servo import ServoResult

ProgressCallback = Callable[[str, int, int], None]

# Where a scan on a backend with truth records the object's true pose (for scoring later
# runs, never for decisions).
TRUTH_KEY = "sim_truth"
# Hand height (table frame) at which truth_errors asks where the hand truly goes.
REACH_Z_M = 0.05
# What a report says in place of truth on a backend that has none (a real arm).
NO_TRUTH = "unknown: the robot backend has no truth reader"


class Report:
    """A job's result: a frozen dataclass whose fields are its report (to_dict for JSON)."""

    def to_dict(self) -> dict[str, Any]:
        """The report as plain JSON values, fields in their declared order."""
        assert dataclasses.is_dataclass(self)
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            out[f.name] = value.to_dict() if isinstance(value, Report) else value
        return out


def model_object(model: ObjectModel) -> str:
    """The object a model was scanned of (its `object` attribute, else its name)."""
    return str(model.metadata.attributes.get("object", model.metadata.name))


def model_label(model: ObjectModel, taken: set[str]) -> str:
    """A detector label for the model: its name, made unique with its id's start."""
    label = model.metadata.name
    if label in taken:
        label = f"{label}#{model.metadata.id[:8]}"
    taken.add(label)
    return label


def calibration_cache_dir() -> Path:
    """Where jobs cache each robot's calibration (one file per robot identity)."""
    return moc_cache_dir() / "calibration"


def calibrated_station(station: Station, cache_dir: Path | str | None = None) -> Station:
    """The station with its robot seen through the camera it calibrated last (the
    calibration a scan cached for the robot's identity), or as it is when there is none.

    Models are built from the calibrated camera's views; a later pick, localization or
    detection must look through the same camera or its images will not match theirs.
    """
    folder = Path(cache_dir) if cache_dir is not None else calibration_cache_dir()
    path = calibration_path(folder, station.robot.identity)
    if not path.is_file():
        return station
    try:
        camera = load_calibration(path).camera
    except MocError:
        return station  # an older calibration: the next scan measures it anew
    return dataclasses.replace(station, robot=calibrated(station.robot, camera))


def workspace_views(station: Station) -> list[tuple[float, float]]:
    """The overhead view points covering the robot's workspace."""
    area = station.robot.workspace
    return overhead_view_points((area.x_min_m, area.x_max_m), (area.y_min_m, area.y_max_m))


def place_and_detect(
    station: Station, model: ObjectModel, name: str, rng: np.random.Generator
) -> tuple[float, float]:
    """The operator puts name at a random pose; the robot finds it with the model's detector.

    The robot looks at the empty workspace first (survey_bare_table): on a busy table what
    appeared is the object, where edge proposals see wood grain everywhere.
    """
    views = workspace_views(station)
    bare = survey_bare_table(station.robot, views)
    (x, y, yaw) = random_placements(1, rng, area=station.robot.workspace, margin_m=0.05)[0]
    station.operator.place_object(name, x_m=x, y_m=y, yaw_rad=yaw)
    detector = Detector()
    add_model_to_detector(detector, model, label=model.metadata.name)
    found = detect_objects(station.robot, detector, views, bare=bare)
    if not found:
        raise NotFoundError(f"no object found on the table where {name} was put")
    return found[0].xy_m


def grasp_summary(model: ObjectModel, index: int) -> dict[str, object]:
    """A proposal as JSON: its index and model-frame (x, y, θ), score and learned estimate."""
    grasp = model.grasps.proposals[index]
    estimate = next((e for e in model.grasps.estimates if e.grasp_index == index), None)
    return {
        "index": index,
        "x_m": round(grasp.x_m, 4),
        "y_m": round(grasp.y_m, 4),
        "theta_deg": round(math.degrees(grasp.theta_rad), 1),
        "score": round(grasp.score, 3),
        "finger_gap_m": None if grasp.finger_gap_m is None else list(grasp.finger_gap_m),
        "learned": None
        if estimate is None
        else {
            "successes": estimate.successes,
            "failures": estimate.failures,
            "mean": round(estimate.mean, 3),
        },
    }


def require(
    model: ObjectModel, path: object, *, registration: bool, grasps: bool, verb: str
) -> None:
    """ConfigError naming what the model at path lacks for the job (verb: to pick, ...)."""
    missing = []
    if registration and not model.registration:
        missing.append("registration crops")
    if grasps and not model.grasps.proposals:
        missing.append("grasp proposals")
    if missing:
        raise ConfigError(f"model {path} needs {' and '.join(missing)} {verb}")


def truth_errors(
    model: ObjectModel,
    servo: ServoResult,
    table_T_object: Pose,
    truth: TruthReader,
    robot: Robot,
) -> dict[str, Any] | str:
    """Position and yaw errors of the servo's estimate against the simulator's truth
    (table_T_object: the object's true pose while the servo looked at it).

    truth_pos_err_mm is where the hand truly goes when sent to the estimate (the robot acts
    in its own frame, which a lab arm's joint errors put a few millimetres off the world's),
    against where the hand truly went sent to the registered frame at scan time (moved with
    the object since); truth_pos_err_belief_mm compares the estimate itself with the world.
    """
    truth_info = model.metadata.attributes.get(TRUTH_KEY)
    if not isinstance(truth_info, dict) or "table_T_object" not in truth_info:
        return "unknown: the model records no true pose at scan time"
    estimate = servo.table_T_object
    scan_T = Pose.from_dict(truth_info["table_T_object"])  # type: ignore[arg-type]
    index = servo.registration.template_index
    frame = registered_frame(model.registration[index])
    true_frame = table_T_object @ scan_T.inverse() @ frame
    # The spot the scanning robot's frame truly was (its arm's errors moved it off the
    # world's), moved with the object since: the hand should go there.
    reached_at_scan = truth_info.get("registered_reached_m")
    target = true_frame.position_m
    if isinstance(reached_at_scan, list) and len(reached_at_scan) == len(model.registration):
        spot = np.asarray(reached_at_scan[index], dtype=np.float64)
        target = (table_T_object @ scan_T.inverse()).transform_point(spot)
    x_m, y_m = (float(v) for v in estimate.position_m[:2])
    # The hand just above the table there (it cannot go lower; the xy error barely changes).
    try:
        sent = sent_pose(robot, crane_pose(x_m, y_m, REACH_Z_M, 0.0))
        reached = truth.hand_pose_reached(sent).position_m
    except UnreachableError:
        reached = estimate.position_m  # out of the arm's reach: the estimate's own miss
    pos_err = float(np.linalg.norm(target[:2] - reached[:2]))
    belief_err = float(np.linalg.norm(true_frame.position_m[:2] - estimate.position_m[:2]))
    yaw_diff = crane_yaw(true_frame) - crane_yaw(estimate)
    order = servo.symmetry_order
    return {
        "truth_pos_err_mm": round(pos_err * 1000.0, 2),
        "truth_pos_err_belief_mm": round(belief_err * 1000.0, 2),
        "truth_yaw_err_deg_raw": round(math.degrees(abs(math.remainder(yaw_diff, 2 * math.pi))), 2),
        "truth_yaw_err_deg": None
        if order == CONTINUOUS_SYMMETRY
        else round(math.degrees(abs(math.remainder(yaw_diff, 2 * math.pi / order))), 2),
    }
