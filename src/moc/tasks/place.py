"""Putting a held object down (at a target, or back where it was found), and pushing an
object no grasp lifts."""

from __future__ import annotations

import math

import numpy as np

from moc.errors import CollisionError, ConfigError
from moc.geometry import crane_pose, crane_yaw, wrap_angle
from moc.model import ObjectModel
from moc.perception.registration import planar_pose, registered_frame
from moc.robot import Robot
from moc.tasks.pick import PickConfig, PickResult, raised
from moc.tasks.servo import ServoResult

# Heights above the grasp height to put a held object down at, in turn (the first: 2 mm).
PLACE_RAISES_M = (0.002, 0.006, 0.012, 0.02, 0.03)


def place(
    robot: Robot,
    picked: PickResult,
    *,
    model: ObjectModel,
    servo_template_index: int,
    x_m: float,
    y_m: float,
    yaw_rad: float,
    config: PickConfig | None = None,
) -> float:
    """Put a held object down with its registered frame at table (x, y, yaw); robot seconds.

    The hand keeps the grasp it picked with: the object's registered frame goes to the target,
    so the hand goes to target · registered_T_hand, is lowered to the grasp height (plus 2 mm),
    opens and withdraws straight up. Where the fingers would touch the table on the way down
    (a lab arm's joint errors put the hand lower here than where it picked), it is lowered
    to PLACE_RAISES_M higher in turn, the first one clear.
    """
    if not picked.success or picked.table_T_grasp is None or picked.table_T_model is None:
        raise ConfigError(f"place needs a successful pick; this one ended {picked.outcome!r}")
    cfg = config or PickConfig()
    t0 = robot.clock.now_s
    table_T_registered = picked.table_T_model @ registered_frame(
        model.registration[servo_template_index]
    )
    registered_T_hand = table_T_registered.inverse() @ picked.table_T_grasp
    # The registered frame is planar (z up), unlike the crane hand pose (z down).
    target_T = planar_pose(x_m, y_m, float(table_T_registered.position_m[2]), yaw_rad)
    goal = target_T @ registered_T_hand
    goal = crane_pose(
        float(goal.position_m[0]),
        float(goal.position_m[1]),
        float(picked.table_T_grasp.position_m[2]),
        crane_yaw(goal),
    )
    robot.move_hand(raised(goal, cfg.lift_m))
    for dz_m in PLACE_RAISES_M:
        try:
            robot.move_hand(raised(goal, dz_m), speed=0.5)
        except CollisionError:
            continue
        goal = raised(goal, dz_m)
        break
    else:
        goal = raised(goal, cfg.lift_m)  # nowhere clear below: it drops from the lift
    robot.open_gripper()
    robot.move_hand(raised(goal, cfg.lift_m))
    return robot.clock.now_s - t0


def put_back(
    robot: Robot,
    picked: PickResult,
    servo: ServoResult,
    model: ObjectModel,
    *,
    config: PickConfig | None = None,
) -> float:
    """Put a picked object down where the servo found it; robot seconds (the table is ready)."""
    frame = servo.table_T_object
    return place(
        robot,
        picked,
        model=model,
        servo_template_index=servo.registration.template_index,
        x_m=float(frame.position_m[0]),
        y_m=float(frame.position_m[1]),
        yaw_rad=crane_yaw(frame),
        config=config,
    )


def push(
    robot: Robot,
    *,
    from_xy_m: tuple[float, float],
    to_xy_m: tuple[float, float],
    contact_radius_m: float,
    fingertip_z_m: float = 0.012,
    clearance_m: float = 0.03,
    approach_z_m: float = 0.12,
    speed: float = 0.3,
) -> float:
    """Push an object whose centre is at from_xy_m toward to_xy_m with the closed fingers;
    robot seconds.

    For what the gripper cannot lift (a plate wider than the open fingers): the hand comes
    down clearance_m behind the object's edge (contact_radius_m from its centre, on the far
    side from the goal), the closed fingers across the direction of the push, and moves in
    a straight line until the object's centre should be at the goal, then goes back up.
    UnreachableError or CollisionError (the fingers would hit the table) propagate.
    """
    if contact_radius_m <= 0.0 or clearance_m < 0.0 or fingertip_z_m <= 0.0:
        raise ConfigError("push needs contact_radius_m > 0, clearance_m >= 0, fingertip_z_m > 0")
    t0 = robot.clock.now_s
    start = np.asarray(from_xy_m, dtype=np.float64)
    goal = np.asarray(to_xy_m, dtype=np.float64)
    distance = float(np.linalg.norm(goal - start))
    if distance < 1e-3:
        return 0.0
    u = (goal - start) / distance
    # The fingers close along hand x: across the push, so they meet the edge side by side.
    yaw = wrap_angle(math.atan2(float(u[1]), float(u[0])) + math.pi / 2)
    behind = start - u * (contact_radius_m + clearance_m)
    end = behind + u * (distance + clearance_m)
    robot.close_gripper()
    robot.move_hand(crane_pose(float(behind[0]), float(behind[1]), approach_z_m, yaw))
    try:
        robot.move_hand(
            crane_pose(float(behind[0]), float(behind[1]), fingertip_z_m, yaw), speed=0.5
        )
        robot.move_hand(crane_pose(float(end[0]), float(end[1]), fingertip_z_m, yaw), speed=speed)
    finally:
        here = robot.hand_pose().position_m
        robot.move_hand(crane_pose(float(here[0]), float(here[1]), approach_z_m, yaw))
        robot.open_gripper()
    return robot.clock.now_s - t0
