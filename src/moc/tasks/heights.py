"""Which registration heights a robot servos at: reachable, clear of the object, fallbacks."""

from __future__ import annotations

from moc.errors import ConfigError
from moc.model import ObjectModel
from moc.perception.registration import servo_template
from moc.robot import Robot

# The hand clears the object's top by this much when servoing above it.
SERVO_CLEARANCE_M = 0.04


def camera_above_hand_m(robot: Robot) -> float:
    """How far the wrist camera sits above the hand in a crane pose (the hand's z points
    down, so the camera's offset along it is negative)."""
    return -float(robot.hand_T_camera.position_m[2])


def _reachable(robot: Robot, model: ObjectModel) -> list[float]:
    """The model's registration heights the robot's hand reaches, lowest first."""
    above = camera_above_hand_m(robot)
    return sorted(
        c.height_m for c in model.registration if c.height_m - above <= robot.max_hand_z_m
    )


def servo_height_m(robot: Robot, model: ObjectModel) -> float:
    """The height of the template to servo with: among those the hand reaches and whose
    hand clears the object's top (the highest when the top is not known), the lowest that
    shows the whole object (moc.perception.registration.servo_template)."""
    top = model.metadata.attributes.get("object_top_z_m")
    above = camera_above_hand_m(robot)
    crops = sorted(model.registration, key=lambda c: c.height_m)
    reachable = [c for c in crops if c.height_m - above <= robot.max_hand_z_m]
    if not reachable:
        raise ConfigError(f"no registration height of model {model.metadata.id} is reachable")
    if not isinstance(top, int | float):
        return reachable[-1].height_m
    safe = [c for c in reachable if c.height_m - above >= top + SERVO_CLEARANCE_M]
    if not safe:
        return reachable[-1].height_m
    return safe[servo_template(safe)].height_m


def servo_fallback_heights_m(robot: Robot, model: ObjectModel) -> list[float]:
    """The reachable registration heights above servo_height_m, lowest first: where to look
    again when the servo height does not find the object."""
    first = servo_height_m(robot, model)
    return [h for h in _reachable(robot, model) if h > first + 1e-6]


def servo_heights_m(robot: Robot, model: ObjectModel) -> list[float]:
    """servo_height_m, then the fallbacks: every height a servo onto the model tries."""
    return [servo_height_m(robot, model), *servo_fallback_heights_m(robot, model)]
