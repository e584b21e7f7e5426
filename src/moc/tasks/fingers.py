"""Which fingers a model's grasps are for: grasps fitted per finger slot, and mounting them."""

from __future__ import annotations

import dataclasses

from moc.errors import ConfigError
from moc.model import GraspData, ObjectModel
from moc.robot import Operator, Robot
from moc.tasks.pick import PickConfig, fit_fingers


def fit_grasps(robot: Robot, model: ObjectModel) -> ObjectModel:
    """The model with grasps for the robot's finger slots.

    A fresh scan's proposals (no attempts yet, made for no fingers in particular) are
    replaced by those whose open fingers reach down beside the object, for every slot where
    any do, best-fitting slot first (moc.tasks.pick.fit_fingers). A model with attempts, or
    whose proposals already name their fingers, is returned as it is: its experiences stay
    valid. NoGraspError when the object is too wide for every slot.
    """
    grasps = model.grasps
    if model.depth is None or grasps.attempts or any(p.finger_gap_m for p in grasps.proposals):
        return model
    fitted = fit_fingers(model.depth, robot.finger_slots)
    proposals = tuple(p for _, group in fitted for p in group)
    return dataclasses.replace(model, grasps=GraspData(proposals=proposals))


def finger_groups(model: ObjectModel) -> list[tuple[tuple[float, float] | None, list[int]]]:
    """The model's proposal indices grouped by the fingers they are for, in the order the
    model lists them (fit_grasps lists the best-fitting fingers first)."""
    groups: dict[tuple[float, float] | None, list[int]] = {}
    for index, proposal in enumerate(model.grasps.proposals):
        groups.setdefault(proposal.finger_gap_m, []).append(index)
    return list(groups.items())


def slot_for_gap(robot: Robot, gap_m: tuple[float, float] | None) -> str:
    """The slot whose fingers have this (closed, open) gap; None is the innermost slot."""
    options = robot.finger_slots
    if gap_m is None:
        return next(iter(options))
    for slot, fingers in options.items():
        if (
            abs(fingers.closed_gap_m - gap_m[0]) < 5e-4
            and abs(fingers.open_gap_m - gap_m[1]) < 5e-4
        ):
            return slot
    listed = ", ".join(
        f"{s} ({f.closed_gap_m * 1000:.0f}-{f.open_gap_m * 1000:.0f} mm)"
        for s, f in options.items()
    )
    raise ConfigError(
        f"no finger slot gives a {gap_m[0] * 1000:.0f}-{gap_m[1] * 1000:.0f} mm gap; "
        f"this gripper's slots: {listed}"
    )


def mount_fingers(robot: Robot, operator: Operator, gap_m: tuple[float, float] | None) -> None:
    """Have the operator move the fingers to the slot with this gap (if not there already)."""
    operator.change_fingers(slot_for_gap(robot, gap_m))


def pick_config(robot: Robot) -> PickConfig:
    """PickConfig for the fingers the robot has mounted now."""
    return PickConfig(fingers=robot.fingers)
