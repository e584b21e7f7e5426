"""Pick and place with crane grasps: localize, grasp, lift, judge success from the robot's sensors.

A grasp proposal (x, y, θ) lives in the model frame (the table frame at scan time). The servo
gives where the object's registered frame is now, so the model frame maps to the table by
table_T_model = table_T_registered · (model_T_registered)⁻¹ and the grasp maps through it.
The fingertips go grasp_depth_m below the object's top at the grasp (from the model's height
map), the gripper closes, the hand lifts and shakes, and the grasp is judged a success only
from what the robot itself measures: the finger opening after the lift and the shake (an
object between the fingers keeps them apart) and the range sensor's reading. Every way it
can end is a distinct outcome (PICK_OUTCOMES), each with its evidence.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from moc.errors import CollisionError, ConfigError, LocalizationError, UnreachableError
from moc.geometry import Pose, crane_pose, crane_yaw, wrap_angle
from moc.model import DepthData, GraspProposal, ObjectModel
from moc.perception.grasps import object_frame
from moc.perception.registration import planar_pose, registered_frame
from moc.robot import Robot
from moc.tasks.servo import ServoResult, servo_to_object

# success: held after the lift and the shake. not_detected: the object was not found (or not
# localized); unreachable: the arm cannot reach the grasp; jammed: the hand was stopped on
# the way down (a finger on the object); missed: the fingers closed on nothing; slipped: the
# object was held at first and lost during the lift or the shake.
PICK_OUTCOMES: tuple[str, ...] = (
    "success",
    "not_detected",
    "unreachable",
    "jammed",
    "missed",
    "slipped",
)


@dataclass(frozen=True, kw_only=True)
class PickConfig:
    """Heights and checks of a crane pick; lengths in metres."""

    # The fingertips go this far below the object's top at the grasp point (never below
    # min_grasp_z_m above the table).
    grasp_depth_m: float = 0.025
    min_grasp_z_m: float = 0.002
    # "The top" is the highest height-map cell between the open fingertips: within this
    # half span of the grasp centre along the closing axis and half width across it.
    top_half_span_m: float = 0.022
    top_half_width_m: float = 0.006
    # The hand waits this far above the object's top before it descends.
    approach_clearance_m: float = 0.06
    # The hand lifts the object this far above the grasp height.
    lift_m: float = 0.12
    # The hand counts as stopped on the way down when it ends this far above the goal.
    jam_tolerance_m: float = 0.006
    # The shake after the lift: a sideways move of this size and back.
    shake_m: float = 0.03

    def __post_init__(self) -> None:
        for name in (
            "grasp_depth_m",
            "top_half_span_m",
            "top_half_width_m",
            "approach_clearance_m",
            "lift_m",
        ):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"PickConfig.{name} must be > 0, got {getattr(self, name)}")
        if not self.min_grasp_z_m >= 0.0:
            raise ConfigError(f"PickConfig.min_grasp_z_m must be >= 0, got {self.min_grasp_z_m}")
        if not self.jam_tolerance_m > 0.0 or not self.shake_m >= 0.0:
            raise ConfigError("PickConfig.jam_tolerance_m must be > 0 and shake_m >= 0")


@dataclass(frozen=True, kw_only=True)
class PickResult:
    """How a pick ended, the grasp it used (in the table frame), its robot time and evidence."""

    outcome: str  # one of PICK_OUTCOMES
    grasp_index: int | None
    table_T_grasp: Pose | None  # hand pose at the grasp (crane, fingertips at its z)
    table_T_model: Pose | None  # the model frame now, from the servo
    robot_time_s: float
    evidence: dict[str, float | bool | str | None] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        """Whether the robot judged that it holds the object."""
        return self.outcome == "success"


def table_T_model_from_servo(model: ObjectModel, servo: ServoResult) -> Pose:
    """The model frame in the table frame now: the servo's registered frame over the scan's."""
    template = model.registration[servo.registration.template_index]
    return servo.table_T_object @ registered_frame(template).inverse()


def top_height_m(
    depth: DepthData | None, grasp: GraspProposal, *, half_span_m: float, half_width_m: float
) -> float | None:
    """The highest height-map value between a grasp's open fingertips; None if unknown.

    The region is the rectangle half_span_m along the closing axis (hand x at θ) and
    half_width_m across it around the model-frame grasp centre (at least the nearest cell):
    what the fingers will close on, not what lies beside them.
    """
    if depth is None:
        return None
    rows, cols = depth.heightmap_m.shape
    ys = depth.origin_xy_m[1] + depth.cell_m * np.arange(rows)
    xs = depth.origin_xy_m[0] + depth.cell_m * np.arange(cols)
    dx, dy = xs[None, :] - grasp.x_m, ys[:, None] - grasp.y_m
    c, s_ = math.cos(grasp.theta_rad), math.sin(grasp.theta_rad)
    along, across = dx * c + dy * s_, -dx * s_ + dy * c
    half = depth.cell_m / 2
    inside = (np.abs(along) <= max(half_span_m, half)) & (np.abs(across) <= max(half_width_m, half))
    values = depth.heightmap_m[inside]
    values = values[np.isfinite(values)]
    return float(values.max()) if len(values) else None


def grasp_hand_pose(
    model: ObjectModel,
    grasp: GraspProposal,
    table_T_model: Pose,
    *,
    config: PickConfig | None = None,
) -> Pose:
    """The crane hand pose (table frame) of a model-frame grasp: fingertips below the top.

    Without a height map (minimal scan) the top comes from the model's object_top_z_m
    attribute; ConfigError when neither is known.
    """
    cfg = config or PickConfig()
    return _hand_pose_below(grasp, table_T_model, _grasp_top_m(model, grasp, cfg), cfg)


def _grasp_top_m(model: ObjectModel, grasp: GraspProposal, cfg: PickConfig) -> float:
    """The object's top under a grasp: the height map's, else object_top_z_m; ConfigError."""
    top = top_height_m(
        model.depth, grasp, half_span_m=cfg.top_half_span_m, half_width_m=cfg.top_half_width_m
    )
    if top is not None:
        return top
    value = model.metadata.attributes.get("object_top_z_m")
    if not isinstance(value, int | float):
        raise ConfigError(
            f"model {model.metadata.id} has no height map and no object_top_z_m: "
            "the grasp height is unknown"
        )
    return float(value)


def _hand_pose_below(
    grasp: GraspProposal, table_T_model: Pose, top_z_m: float, cfg: PickConfig
) -> Pose:
    """The crane hand pose of a model-frame grasp with the fingertips grasp_depth_m below top."""
    z_m = max(cfg.min_grasp_z_m, top_z_m - cfg.grasp_depth_m)
    point = table_T_model.matrix() @ np.array([grasp.x_m, grasp.y_m, 0.0, 1.0])
    yaw = wrap_angle(grasp.theta_rad + crane_yaw(table_T_model))
    return crane_pose(float(point[0]), float(point[1]), z_m, yaw)


def _raised(pose: Pose, dz_m: float) -> Pose:
    """pose moved up by dz_m along the table's z."""
    return crane_pose(
        float(pose.position_m[0]),
        float(pose.position_m[1]),
        float(pose.position_m[2]) + dz_m,
        crane_yaw(pose),
    )


def execute_grasp(
    robot: Robot,
    table_T_grasp: Pose,
    *,
    object_top_z_m: float,
    config: PickConfig | None = None,
) -> tuple[str, dict[str, float | bool | str | None]]:
    """Open, approach above the object, descend, close, lift and shake; (outcome, evidence).

    The outcome is judged from the gripper and range sensor only (see the module docstring);
    the object is left held on success, on the table otherwise (the gripper open).
    """
    cfg = config or PickConfig()
    grasp_z = float(table_T_grasp.position_m[2])
    approach = _raised(table_T_grasp, object_top_z_m + cfg.approach_clearance_m - grasp_z)
    evidence: dict[str, float | bool | str | None] = {"grasp_z_m": round(grasp_z, 4)}
    robot.open_gripper()
    try:
        robot.move_hand(approach)
    except UnreachableError:
        return "unreachable", evidence
    try:
        robot.move_hand(table_T_grasp, speed=0.5)
    except UnreachableError:
        return "unreachable", evidence
    except CollisionError:
        robot.move_hand(approach)
        return "jammed", evidence
    reached_z = float(robot.hand_pose().position_m[2])
    evidence["descent_gap_m"] = round(reached_z - grasp_z, 4)
    if reached_z - grasp_z > cfg.jam_tolerance_m:
        robot.move_hand(approach)
        return "jammed", evidence
    grip = robot.close_gripper()
    evidence["closed_width_m"] = round(grip.width_m, 4)
    if not grip.holding:
        robot.open_gripper()
        robot.move_hand(approach)
        return "missed", evidence
    lifted = _raised(table_T_grasp, cfg.lift_m)
    robot.move_hand(lifted, speed=0.5)
    if cfg.shake_m > 0:
        yaw = crane_yaw(lifted)
        side = np.array([-math.sin(yaw), math.cos(yaw), 0.0]) * cfg.shake_m
        x, y, z = (lifted.position_m + side).tolist()
        robot.move_hand(crane_pose(x, y, z, yaw))
        robot.move_hand(lifted)
    # Closing again reads the opening: an object between the fingers keeps them apart.
    held = robot.close_gripper()
    evidence["lifted_width_m"] = round(held.width_m, 4)
    reading = robot.range_m()
    evidence["lifted_range_m"] = None if reading is None else round(reading, 4)
    if not held.holding:
        robot.open_gripper()
        return "slipped", evidence
    return "success", evidence


def axis_grasp(model: ObjectModel) -> GraspProposal:
    """A grasp at the object's centre closing across its minor axis (height-map frame).

    The fingers close along hand x, so θ is the minor axis' direction: a box is taken across
    its narrow side, in its middle. Scored 1 with a weak prior; ConfigError without depth.
    """
    if model.depth is None:
        raise ConfigError(f"model {model.metadata.id} has no height map: no object axes")
    frame = object_frame(model.depth)
    return GraspProposal(
        x_m=frame.centre_xy_m[0],
        y_m=frame.centre_xy_m[1],
        theta_rad=wrap_angle(frame.major_axis_rad + math.pi / 2),
        score=1.0,
        prior_successes=1.0,
        prior_failures=0.0,
    )


def pick(
    robot: Robot,
    model: ObjectModel,
    servo: ServoResult,
    *,
    grasp_index: int | None = None,
    grasp: GraspProposal | None = None,
    config: PickConfig | None = None,
) -> PickResult:
    """Execute a grasp on the object the servo localized: the model's proposal grasp_index,
    or an explicit model-frame grasp (exactly one of the two)."""
    grasps = model.grasps.proposals
    if (grasp_index is None) == (grasp is None):
        raise ConfigError("pick needs exactly one of grasp_index and grasp")
    if grasp is None:
        assert grasp_index is not None
        if not 0 <= grasp_index < len(grasps):
            raise ConfigError(
                f"grasp_index must be in [0, {len(grasps)}) for model {model.metadata.id}, "
                f"got {grasp_index}"
            )
        grasp = grasps[grasp_index]
    cfg = config or PickConfig()
    t0 = robot.clock.now_s
    table_T_model = table_T_model_from_servo(model, servo)
    top_z = _grasp_top_m(model, grasp, cfg)
    target = _hand_pose_below(grasp, table_T_model, top_z, cfg)
    outcome, evidence = execute_grasp(robot, target, object_top_z_m=top_z, config=cfg)
    return PickResult(
        outcome=outcome,
        grasp_index=grasp_index,
        table_T_grasp=target,
        table_T_model=table_T_model,
        robot_time_s=robot.clock.now_s - t0,
        evidence=evidence,
    )


def _servo_at_heights(
    robot: Robot, model: ObjectModel, start_xy_m: tuple[float, float], heights_m: Sequence[float]
) -> ServoResult:
    """servo_to_object at the first of heights_m where it finds the object; the last error."""
    error: LocalizationError | None = None
    for height in heights_m:
        try:
            return servo_to_object(
                robot, model.registration, start_xy_m=start_xy_m, yaw_rad=0.0, height_m=height
            )
        except LocalizationError as missed:
            error = missed
    assert error is not None
    raise error


def locate_and_pick(
    robot: Robot,
    model: ObjectModel,
    *,
    start_xy_m: tuple[float, float],
    height_m: float,
    grasp_index: int | None = None,
    grasp: GraspProposal | None = None,
    config: PickConfig | None = None,
    fallback_heights_m: Sequence[float] = (),
) -> tuple[PickResult, ServoResult | None]:
    """Servo onto the object detected near start_xy_m, then pick it (grasp_index or grasp).

    height_m selects the registration template (see servo_to_object); when the servo does not
    find the object there, each of fallback_heights_m is tried in turn (a higher view sees
    more around a tall object, whose detected point is off by its parallax). An object no
    height finds is the outcome not_detected, and a view it cannot reach is unreachable.
    """
    t0 = robot.clock.now_s
    try:
        servo = _servo_at_heights(robot, model, start_xy_m, [height_m, *fallback_heights_m])
    except (LocalizationError, UnreachableError) as error:
        outcome = "not_detected" if isinstance(error, LocalizationError) else "unreachable"
        failed = PickResult(
            outcome=outcome,
            grasp_index=None,
            table_T_grasp=None,
            table_T_model=None,
            robot_time_s=robot.clock.now_s - t0,
            evidence={"servo_error": str(error)[:200]},
        )
        return failed, None
    picked = pick(robot, model, servo, grasp_index=grasp_index, grasp=grasp, config=config)
    return dataclasses.replace(
        picked,
        robot_time_s=robot.clock.now_s - t0,  # the servo's time too
        evidence={**picked.evidence, "servo_iterations": float(servo.iterations)},
    ), servo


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
    opens and withdraws straight up.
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
        float(picked.table_T_grasp.position_m[2]) + 0.002,
        crane_yaw(goal),
    )
    robot.move_hand(_raised(goal, cfg.lift_m))
    robot.move_hand(goal, speed=0.5)
    robot.open_gripper()
    robot.move_hand(_raised(goal, cfg.lift_m))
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
