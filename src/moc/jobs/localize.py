"""The localize job: the model's object put at a seeded pose, found, servoed onto, reported."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from moc.geometry import crane_yaw
from moc.jobs.common import (
    NO_TRUTH,
    Report,
    calibrated_station,
    model_object,
    place_and_detect,
    require,
    truth_errors,
)
from moc.model import CONTINUOUS_SYMMETRY, read_model
from moc.robot import DEFAULT_BACKEND, open_station
from moc.tasks.heights import servo_height_m
from moc.tasks.servo import servo_to_object


@dataclass(frozen=True, kw_only=True)
class LocalizeReport(Report):
    """Where the servo puts the object's registered frame, and (with truth) how far off."""

    object: str
    model_id: str
    detected_at_xy_m: list[float]
    x_m: float
    y_m: float
    theta_deg: float | None  # modulo the model's rotational symmetry; None when continuous
    rotational_symmetry: str
    template_height_m: float
    servo_iterations: int
    converged: bool
    score: float
    robot_time_s: float
    human_time_s: float
    truth: dict[str, Any] | str  # errors against the truth, or NO_TRUTH

    def to_dict(self) -> dict[str, Any]:
        """The report, the truth's errors as truth_* fields beside the rest."""
        out = super().to_dict()
        truth = out.pop("truth")
        if isinstance(truth, dict):
            out.update(truth)
        else:
            out["truth"] = truth
        return out


def symmetry_name(order: int) -> str:
    """none, continuous or N-fold."""
    return {1: "none", CONTINUOUS_SYMMETRY: "continuous"}.get(order, f"{order}-fold")


def localize_job(
    *,
    model_path: Path,
    object_name: str | None = None,
    seed: int = 0,
    robot: str = DEFAULT_BACKEND,
    robot_options: Mapping[str, str] | None = None,
) -> LocalizeReport:
    """Put the model's object at a random pose; find it, servo onto it, report the estimate."""
    model = read_model(Path(model_path))
    require(model, model_path, registration=True, grasps=False, verb="to localize with")
    name = object_name or model_object(model)
    with open_station(robot, seed=seed, **dict(robot_options or {})) as opened:
        station = calibrated_station(opened)
        start = place_and_detect(station, model, name, np.random.default_rng(seed))
        servo = servo_to_object(
            station.robot,
            model.registration,
            start_xy_m=start,
            yaw_rad=0.0,
            height_m=servo_height_m(station.robot, model),
        )
        estimate = servo.table_T_object
        return LocalizeReport(
            object=name,
            model_id=model.metadata.id,
            detected_at_xy_m=[round(v, 4) for v in start],
            x_m=round(float(estimate.position_m[0]), 4),
            y_m=round(float(estimate.position_m[1]), 4),
            theta_deg=round(math.degrees(crane_yaw(estimate)), 2) if servo.yaw_defined else None,
            rotational_symmetry=symmetry_name(servo.symmetry_order),
            template_height_m=round(
                model.registration[servo.registration.template_index].height_m, 3
            ),
            servo_iterations=servo.iterations,
            converged=servo.converged,
            score=round(servo.registration.score, 3),
            robot_time_s=round(station.robot.clock.now_s, 3),
            human_time_s=round(station.operator.clock.now_s, 3),
            truth=NO_TRUTH
            if station.truth is None
            else truth_errors(
                model, servo, station.truth.object_pose(name), station.truth, station.robot
            ),
        )
