"""Setting one object of the table: pick it, place it at its goal, look, try again, push.

Everything here decides from the robot's own sensors and the object's model; the grasps
come from the robot's finger slots (moc.tasks.fingers) and the servo heights from its reach
(moc.tasks.heights).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from moc.errors import CollisionError, LocalizationError, MocError, UnreachableError
from moc.geometry import crane_yaw
from moc.model import GraspData, ObjectModel
from moc.perception.registration import registered_frame
from moc.robot import Operator, Robot
from moc.tasks.fingers import finger_groups, fit_grasps, pick_config
from moc.tasks.grasping import pick_with_model
from moc.tasks.heights import servo_heights_m
from moc.tasks.pick import (
    PickOutcome,
    PickResult,
    servo_at_heights,
    table_T_model_from_servo,
)
from moc.tasks.place import place, push
from moc.tasks.servo import ServoResult
from moc.tasks.table_setting import (
    SCAN_YAW_RAD,
    SettingGoal,
    footprint_cells_xy_m,
    goal_model_pose,
    model_centre_xy_m,
)

MAX_ATTEMPTS = 3
# What no grasp lifts is pushed, at most this often, until the robot sees it this close.
MAX_PUSHES = 2
PUSH_TOLERANCE_M = 0.02
# After a place the robot looks: farther off its goal than this, it picks and places again.
PLACE_TOLERANCE_M = 0.015
PLACE_TOLERANCE_RAD = math.radians(8.0)


class SettingOutcome(StrEnum):
    """How setting one object ended (a str, so reports carry the plain word)."""

    PLACED = "placed"  # put down at its goal (and looked at, where it was seen again)
    PUSHED = "pushed"  # no grasp lifted it: pushed towards its goal
    NO_GRASP = "no_grasp"  # no grasp of any finger slot fits it (facts["no_grasp"]: why)
    UNREACHABLE_GOAL = "unreachable_goal"  # picked, but its goal is out of reach
    NOT_TRIED = "not_tried"
    # Why the last pick failed (moc.tasks.pick.PickOutcome), when it ended there.
    NOT_DETECTED = "not_detected"
    UNREACHABLE = "unreachable"
    JAMMED = "jammed"
    MISSED = "missed"
    SLIPPED = "slipped"
    SUCCESS = "success"  # the last pick held it, and nothing else happened after

    @classmethod
    def of_pick(cls, outcome: PickOutcome) -> SettingOutcome:
        """The setting outcome of ending on a pick that ended so."""
        return cls(outcome.value)


@dataclass(frozen=True, kw_only=True)
class Handled:
    """What the robot did with one object."""

    role: str
    outcome: SettingOutcome
    attempts: int
    robot_time_s: float
    facts: dict[str, object] = dataclasses.field(default_factory=dict)  # what the robot saw


def _place_target(
    model: ObjectModel, picked: PickResult, servo_template: int, goal: SettingGoal
) -> tuple[float, float, float]:
    """(x, y, yaw) for place(): where the held object's registered frame must go."""
    assert picked.table_T_model is not None
    table_T_model_goal = goal_model_pose(goal, model_centre_xy_m(model), picked.table_T_model)
    frame = table_T_model_goal @ registered_frame(model.registration[servo_template])
    return float(frame.position_m[0]), float(frame.position_m[1]), crane_yaw(frame)


def _robot_error(
    model: ObjectModel, servo: ServoResult, goal: SettingGoal
) -> tuple[tuple[float, float], float | None]:
    """Where the robot sees the object against its goal: ((dx, dy) metres, signed yaw
    radians or None). The yaw is modulo the template's symmetry (None when the goal or the
    template has no yaw)."""
    cx, cy = _centre_seen(model, servo)
    offset = (cx - goal.x_m, cy - goal.y_m)
    if goal.yaw_rad is None or not servo.yaw_defined:
        return offset, None
    yaw = crane_yaw(table_T_model_from_servo(model, servo)) + SCAN_YAW_RAD
    period = 2.0 * math.pi / servo.symmetry_order
    return offset, math.remainder(yaw - goal.yaw_rad, period)


def look_again(robot: Robot, model: ObjectModel, xy_m: tuple[float, float]) -> ServoResult | str:
    """Servo onto the object near xy_m (its goal after a place); why not, when not found."""
    try:
        return servo_at_heights(robot, model, xy_m, servo_heights_m(robot, model))
    except (LocalizationError, UnreachableError) as error:
        return str(error)[:160]


def set_one(
    robot: Robot,
    operator: Operator,
    model: ObjectModel,
    goal: SettingGoal,
    start_xy_m: tuple[float, float],
) -> Handled:
    """Pick the object seen at start_xy_m and place it at its goal, then look: an object
    the robot sees off its goal (PLACE_TOLERANCE_M, PLACE_TOLERANCE_RAD) is picked and
    placed again. At most MAX_ATTEMPTS picks, each with the next grasp after a failed one."""
    t0 = robot.clock.now_s
    try:
        model = fit_grasps(robot, model)
    except MocError as error:
        model = dataclasses.replace(model, grasps=GraspData())
        reason = str(error)[:120]
    else:
        reason = "the model has no grasp proposals (a minimal scan has no depth)"
    facts: dict[str, object] = {}

    def handled(outcome: SettingOutcome, attempts: int) -> Handled:
        return Handled(
            role=goal.role,
            outcome=outcome,
            attempts=attempts,
            robot_time_s=robot.clock.now_s - t0,
            facts=facts,
        )

    if not model.grasps.proposals:
        facts["no_grasp"] = reason
        return handled(SettingOutcome.NO_GRASP, 0)
    # fit_grasps lists the best-fitting fingers first, each group in score order.
    order = [i for _gap, members in finger_groups(model) for i in members]
    outcome, start, grasp, aim = SettingOutcome.NOT_TRIED, start_xy_m, 0, goal
    last_servo: ServoResult | None = None
    for attempt in range(1, MAX_ATTEMPTS + 1):
        picked, servo = pick_with_model(
            robot, operator, model, start, order[grasp % len(order)], shake=False
        )
        outcome = SettingOutcome.of_pick(picked.outcome)
        if servo is None:
            return handled(outcome, attempt)  # not found (or out of reach) where it was
        facts["symmetry_order"] = servo.symmetry_order
        last_servo = servo
        start = (
            float(servo.table_T_object.position_m[0]),
            float(servo.table_T_object.position_m[1]),
        )
        if not picked.success:
            grasp += 1
            if attempt == MAX_ATTEMPTS:
                # No grasp lifts it (a plate wider than the open fingers): push it there.
                return _push_to_goal(robot, model, goal, last_servo, facts, handled, picked.outcome)
            continue
        placed = _place_and_look(robot, model, picked, servo, aim, goal, facts)
        if isinstance(placed, SettingOutcome):
            return handled(placed, attempt)
        outcome = SettingOutcome.PLACED
        aim, start = placed
    return handled(outcome, MAX_ATTEMPTS)


def _place_and_look(
    robot: Robot,
    model: ObjectModel,
    picked: PickResult,
    servo: ServoResult,
    aim: SettingGoal,
    goal: SettingGoal,
    facts: dict[str, object],
) -> SettingOutcome | tuple[SettingGoal, tuple[float, float]]:
    """Place the held object aiming at aim, then look where it went: the outcome when it is
    done, else the next aim and where the robot sees the object now."""
    template = servo.registration.template_index
    x, y, yaw = _place_target(model, picked, template, aim)
    try:
        place(
            robot,
            picked,
            model=model,
            servo_template_index=template,
            x_m=x,
            y_m=y,
            yaw_rad=yaw,
            config=pick_config(robot),
        )
    except UnreachableError:
        robot.open_gripper()  # it drops where the hand was stopped
        return SettingOutcome.UNREACHABLE_GOAL
    seen = look_again(robot, model, goal.xy_m)
    if isinstance(seen, str):
        # Not found where it was put: it was placed, but nothing here says how well.
        facts["not_seen_after_place"] = seen
        return SettingOutcome.PLACED
    (dx, dy), yaw_error = _robot_error(model, seen, goal)
    distance = math.hypot(dx, dy)
    facts["seen_error_m"] = round(distance, 4)
    facts["seen_yaw_error_deg"] = None if yaw_error is None else round(math.degrees(yaw_error), 1)
    if distance <= PLACE_TOLERANCE_M and (
        yaw_error is None or abs(yaw_error) <= PLACE_TOLERANCE_RAD
    ):
        return SettingOutcome.PLACED
    # The same grasp tends to land the same way off (the object turns or slides as it is
    # lifted and let go): aim the next place that much the other way.
    next_aim = dataclasses.replace(
        aim,
        x_m=aim.x_m - dx,
        y_m=aim.y_m - dy,
        yaw_rad=None if aim.yaw_rad is None or yaw_error is None else aim.yaw_rad - yaw_error,
    )
    position = seen.table_T_object.position_m
    return next_aim, (float(position[0]), float(position[1]))


def _centre_seen(model: ObjectModel, servo: ServoResult) -> tuple[float, float]:
    """The object's centre in the table frame as the servo sees it."""
    cx, cy = model_centre_xy_m(model)
    centre = table_T_model_from_servo(model, servo).matrix() @ np.array([cx, cy, 0.0, 1.0])
    return float(centre[0]), float(centre[1])


def _back_edge_m(
    model: ObjectModel,
    servo: ServoResult,
    centre_xy_m: tuple[float, float],
    goal_xy_m: tuple[float, float],
) -> float:
    """How far behind its centre (away from the goal) the object reaches, from its height map."""
    assert model.depth is not None
    cells = footprint_cells_xy_m(model)
    if len(cells) == 0:
        return 0.01
    homogeneous = np.column_stack([cells, np.zeros(len(cells)), np.ones(len(cells))]).T
    table_xy = (table_T_model_from_servo(model, servo).matrix() @ homogeneous)[:2].T
    u = np.asarray(goal_xy_m) - np.asarray(centre_xy_m)
    u = u / max(float(np.linalg.norm(u)), 1e-9)
    behind = (np.asarray(centre_xy_m) - table_xy) @ u
    return max(0.01, float(np.max(behind)) + model.depth.cell_m / 2.0)


def _min_width_m(model: ObjectModel) -> float:
    """The object's width across its narrowest principal axis, from its height map."""
    assert model.depth is not None
    xy = footprint_cells_xy_m(model)
    if len(xy) < 3:
        return 0.0
    xy = xy - xy.mean(axis=0)
    _values, vectors = np.linalg.eigh(xy.T @ xy)
    across = xy @ vectors[:, 0]  # the eigenvector of the smallest spread
    return float(across.max() - across.min()) + model.depth.cell_m


def _push_to_goal(
    robot: Robot,
    model: ObjectModel,
    goal: SettingGoal,
    servo: ServoResult | None,
    facts: dict[str, object],
    handled: Callable[[SettingOutcome, int], Handled],
    pick_outcome: PickOutcome,
) -> Handled:
    """Push an object no grasp lifted toward its goal (up to MAX_PUSHES, looking after each)."""
    widest = max(f.open_gap_m for f in robot.finger_slots.values())
    if servo is None or model.depth is None or _min_width_m(model) <= widest:
        # It fits between the fingers: no push.
        return handled(SettingOutcome.of_pick(pick_outcome), MAX_ATTEMPTS)
    facts["picks_failed"] = pick_outcome.value
    for pushes in range(1, MAX_PUSHES + 1):
        centre = _centre_seen(model, servo)
        if math.dist(centre, goal.xy_m) <= PUSH_TOLERANCE_M:
            break
        reach = _back_edge_m(model, servo, centre, goal.xy_m)
        try:
            push(robot, from_xy_m=centre, to_xy_m=goal.xy_m, contact_radius_m=reach)
        except (UnreachableError, CollisionError) as error:
            facts["push_error"] = str(error)[:160]
            return handled(SettingOutcome.UNREACHABLE, MAX_ATTEMPTS)
        facts["pushes"] = pushes
        seen = look_again(robot, model, goal.xy_m)
        if isinstance(seen, str):
            facts["not_seen_after_push"] = seen
            return handled(SettingOutcome.PUSHED, MAX_ATTEMPTS)
        servo = seen
        facts["seen_error_m"] = round(math.dist(_centre_seen(model, servo), goal.xy_m), 4)
    return handled(SettingOutcome.PUSHED, MAX_ATTEMPTS)
