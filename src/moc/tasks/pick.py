"""Pick and place with crane grasps: localize, grasp, lift, judge success from the robot's sensors.

A grasp proposal (x, y, θ) lives in the model frame (the table frame at scan time). The servo
gives where the object's registered frame is now, so the model frame maps to the table by
table_T_model = table_T_registered · (model_T_registered)⁻¹ and the grasp maps through it.
The fingertips go grasp_depth_m below the object's top at the grasp (from the model's height
map), the gripper closes, the hand lifts and shakes, and the grasp is judged a success only
from what the robot itself measures: the finger opening after the lift and the shake (an
object between the fingers keeps them apart), then a look with the camera from where the
servo last saw the object (still there: the fingers hold something else); the range
sensor's reading is kept as evidence. Every way it can end is a distinct outcome
(PICK_OUTCOMES), each with its evidence.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.errors import (
    CollisionError,
    ConfigError,
    LocalizationError,
    UnreachableError,
)
from moc.geometry import Pose, crane_pose, crane_yaw, wrap_angle
from moc.model import GraspProposal, ObjectModel
from moc.perception.grasps import object_frame, top_height_m
from moc.perception.registration import (
    OTHER_TABLE_EDGE_PX,
    SAME_TABLE_EDGE_PX,
    footprint_weights,
    registered_frame,
)
from moc.robot import Robot
from moc.tasks.servo import ServoResult, servo_to_object
from moc.types import Fingers


class PickOutcome(StrEnum):
    """How a pick ended (a str, so reports and YAML carry the plain word)."""

    SUCCESS = "success"  # held after the lift and the shake
    NOT_DETECTED = "not_detected"  # the object was not found (or not localized)
    UNREACHABLE = "unreachable"  # the arm cannot reach the grasp
    JAMMED = "jammed"  # the hand was stopped on the way down (a finger on the object)
    MISSED = "missed"  # the fingers closed on nothing
    SLIPPED = "slipped"  # held at first and lost during the lift or the shake


PICK_OUTCOMES: tuple[str, ...] = tuple(PickOutcome)


@dataclass(frozen=True, kw_only=True)
class PickConfig:
    """Heights and checks of a crane pick; lengths in metres."""

    # The fingertips go this far below the object's top at the grasp point (never below
    # min_grasp_z_m above the table).
    grasp_depth_m: float = 0.025
    min_grasp_z_m: float = 0.002
    # The gripper's fingers (gap range, size): where "between the fingers" is.
    fingers: Fingers = field(default_factory=Fingers)
    # "The top" is the highest height-map cell between the open fingertips: within
    # top_half_span_m (just inside half the open gap) of the grasp centre along the closing
    # axis and top_half_width_m across it.
    top_half_width_m: float = 0.006
    # A grasp whose open finger would come down this far onto the object is not tried; each
    # finger's footprint is widened by finger_margin_m for localization error, and a grasp
    # that fits with comfort_margin_m is preferred (fit_fingers).
    min_finger_clearance_m: float = -0.003
    finger_margin_m: float = 0.003
    comfort_margin_m: float = 0.005
    # Grasps whose contacts lie in the friction cone of this coefficient, on a chord at least
    # min_grip_m wider than the closed fingers, come first, those whose line passes nearer
    # the object's centroid (in lever_arm_step_m steps) before others
    # (moc.perception.grasp_quality); rubber pads on cardboard or tin hold at ~0.5.
    grasp_friction: float = 0.5
    min_grip_m: float = 0.01  # a cell of the height map: chords read off it blur by that
    # Objects whose top is under grasp_depth_m + min_grasp_z_m + min_body_m keep the
    # filter's order (fit_fingers: flat objects).
    min_body_m: float = 0.005
    lever_arm_step_m: float = 0.01
    # Look with the camera from where the servo last saw the object, before the grasp and
    # after a lift the fingers say holds: if under look_back_min_change of the view changed,
    # the object still stands there, the fingers hold something else and the pick is "missed".
    look_back: bool = True
    look_back_min_change: float = 0.03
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
            "top_half_width_m",
            "approach_clearance_m",
            "lift_m",
        ):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"PickConfig.{name} must be > 0, got {getattr(self, name)}")
        if not self.min_grasp_z_m >= 0.0:
            raise ConfigError(f"PickConfig.min_grasp_z_m must be >= 0, got {self.min_grasp_z_m}")
        if not (
            self.grasp_friction > 0.0
            and self.lever_arm_step_m > 0.0
            and self.min_grip_m >= 0.0
            and self.min_body_m >= 0.0
        ):
            raise ConfigError(
                "PickConfig.grasp_friction and lever_arm_step_m must be > 0, min_grip_m and "
                "min_body_m >= 0"
            )
        if not self.jam_tolerance_m > 0.0 or not self.shake_m >= 0.0:
            raise ConfigError("PickConfig.jam_tolerance_m must be > 0 and shake_m >= 0")
        if not 0.0 <= self.look_back_min_change < 1.0:
            raise ConfigError(
                f"PickConfig.look_back_min_change must be in [0, 1), got {self.look_back_min_change}"
            )

    @property
    def top_half_span_m(self) -> float:
        """Half the span between the open fingers searched for the top."""
        return self.fingers.inner_half_span_m


@dataclass(frozen=True, kw_only=True)
class PickResult:
    """How a pick ended, the grasp it used (in the table frame), its robot time and evidence."""

    outcome: PickOutcome
    grasp_index: int | None
    table_T_grasp: Pose | None  # hand pose at the grasp (crane, fingertips at its z)
    table_T_model: Pose | None  # the model frame now, from the servo
    robot_time_s: float
    evidence: dict[str, float | bool | str | None] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        """Whether the robot judged that it holds the object."""
        return self.outcome is PickOutcome.SUCCESS


def table_T_model_from_servo(model: ObjectModel, servo: ServoResult) -> Pose:
    """The model frame in the table frame now: the servo's registered frame over the scan's."""
    template = model.registration[servo.registration.template_index]
    return servo.table_T_object @ registered_frame(template).inverse()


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


def raised(pose: Pose, dz_m: float) -> Pose:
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
) -> tuple[PickOutcome, dict[str, float | bool | str | None]]:
    """Open, approach above the object, descend, close, lift and shake; (outcome, evidence).

    The outcome is judged from the finger opening only (pick adds a look with the camera);
    the object is left held on success, on the table otherwise (the gripper open).
    """
    cfg = config or PickConfig()
    grasp_z = float(table_T_grasp.position_m[2])
    approach = raised(table_T_grasp, object_top_z_m + cfg.approach_clearance_m - grasp_z)
    evidence: dict[str, float | bool | str | None] = {"grasp_z_m": round(grasp_z, 4)}
    robot.open_gripper()
    try:
        robot.move_hand(approach)
    except UnreachableError:
        return PickOutcome.UNREACHABLE, evidence
    try:
        robot.move_hand(table_T_grasp, speed=0.5)
    except UnreachableError:
        return PickOutcome.UNREACHABLE, evidence
    except CollisionError:
        robot.move_hand(approach)
        return PickOutcome.JAMMED, evidence
    reached_z = float(robot.hand_pose().position_m[2])
    evidence["descent_gap_m"] = round(reached_z - grasp_z, 4)
    if reached_z - grasp_z > cfg.jam_tolerance_m:
        robot.move_hand(approach)
        return PickOutcome.JAMMED, evidence
    grip = robot.close_gripper()
    evidence["closed_width_m"] = round(grip.width_m, 4)
    if not grip.holding:
        robot.open_gripper()
        robot.move_hand(approach)
        return PickOutcome.MISSED, evidence
    lifted = raised(table_T_grasp, cfg.lift_m)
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
        return PickOutcome.SLIPPED, evidence
    return PickOutcome.SUCCESS, evidence


def servo_view(robot: Robot, servo: ServoResult) -> NDArray[np.float32]:
    """A grey image (H, W) from the servo's last camera pose (the hand goes back if it left)."""
    here = robot.hand_pose()
    there = servo.table_T_hand
    if not (
        np.allclose(here.position_m, there.position_m, atol=1e-4)
        and np.allclose(here.rotation, there.rotation, atol=1e-4)
    ):
        robot.move_hand(there)
    rgb = robot.camera().rgb
    return np.asarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), dtype=np.float32)


def view_change(
    before: NDArray[np.float32],
    after: NDArray[np.float32],
    *,
    window_fraction: float = 0.5,
    threshold: float = 25.0,
    blur_sigma_px: float = 3.0,
    max_shift_px: float = 8.0,
) -> float:
    """The fraction of the central window's pixels whose grey level changed by > threshold.

    The window (window_fraction of the shorter side, square) is where the servo centred the
    object: an object lifted away, or hanging in front of the camera, changes much of it;
    one still standing there changes almost nothing.
    """
    if before.shape != after.shape:
        raise ConfigError(f"views differ in size: {before.shape} vs {after.shape}")
    # The arm comes back to the view within a fraction of a millimetre, but on a finely
    # textured table even a pixel's shift changes many pixels: compare the views blurred
    # (an object is tens of pixels across) after undoing the shift between them.
    a = np.asarray(cv2.GaussianBlur(before, (0, 0), blur_sigma_px), dtype=np.float32)
    b = np.asarray(cv2.GaussianBlur(after, (0, 0), blur_sigma_px), dtype=np.float32)
    (dx, dy), _ = cv2.phaseCorrelate(a.astype(np.float64), b.astype(np.float64))
    if math.hypot(dx, dy) <= max_shift_px:
        shift = np.array([[1.0, 0.0, -dx], [0.0, 1.0, -dy]], dtype=np.float32)
        b = np.asarray(
            cv2.warpAffine(b, shift, (b.shape[1], b.shape[0]), borderMode=cv2.BORDER_REPLICATE),
            dtype=np.float32,
        )
    before, after = a, b
    rows, cols = before.shape
    half = max(1, int(min(rows, cols) * window_fraction / 2))
    r0, c0 = rows // 2 - half, cols // 2 - half
    diff = np.abs(
        after[r0 : r0 + 2 * half, c0 : c0 + 2 * half]
        - before[r0 : r0 + 2 * half, c0 : c0 + 2 * half]
    )
    return float(np.mean(diff > threshold))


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
    before = servo_view(robot, servo) if cfg.look_back else None
    outcome, evidence = execute_grasp(robot, target, object_top_z_m=top_z, config=cfg)
    if outcome is PickOutcome.SUCCESS and before is not None:
        change = view_change(before, servo_view(robot, servo))
        evidence["camera_view_change"] = round(change, 4)
        if change < cfg.look_back_min_change:
            robot.open_gripper()
            outcome = PickOutcome.MISSED
    return PickResult(
        outcome=outcome,
        grasp_index=grasp_index,
        table_T_grasp=target,
        table_T_model=table_T_model,
        robot_time_s=robot.clock.now_s - t0,
        evidence=evidence,
    )


# How far from where detection saw it the servo's first fix may be (servo_to_object's gate).
START_OFFSET_M = 0.08


def start_gate_m(object_top_z_m: float | None, camera_height_m: float) -> float:
    """How far from the detected point the servo may find a first fix of an object whose top
    stands object_top_z_m high, seen from camera_height_m: START_OFFSET_M widened by the
    top's parallax h / (h - t), at most twice; START_OFFSET_M when the top is unknown."""
    if object_top_z_m is None or not 0.0 < object_top_z_m < camera_height_m:
        return START_OFFSET_M
    parallax = camera_height_m / (camera_height_m - object_top_z_m)
    return START_OFFSET_M * min(parallax, 2.0)


def template_masks(
    model: ObjectModel, robot_identity: str
) -> list[NDArray[np.float32] | None] | None:
    """Each template's object pixels from the model's height map (None without one): the
    scanning robot's table around the object would not match another robot's, so on the
    robot that scanned it the mask reaches past the footprint, elsewhere it lies inside
    (registration.footprint)."""
    if model.depth is None:
        return None
    own = model.metadata.robot == robot_identity
    edge = SAME_TABLE_EDGE_PX if own else OTHER_TABLE_EDGE_PX
    return [footprint_weights(crop, model.depth, edge_px=edge) for crop in model.registration]


def servo_at_heights(
    robot: Robot, model: ObjectModel, start_xy_m: tuple[float, float], heights_m: Sequence[float]
) -> ServoResult:
    """servo_to_object at the first of heights_m where it finds the object; else the last error.

    The servo refuses a first fix farther than START_OFFSET_M from the start point; for a
    tall object that gate is widened by the parallax of its top: seen off-centre from a
    camera h above the table, a top t high lands h / (h - t) times as far out on the table
    plane as a point on the table would.
    """
    top = model.metadata.attributes.get("object_top_z_m")
    masks = template_masks(model, robot.identity)
    error: LocalizationError | None = None
    for height in heights_m:
        gate_m = start_gate_m(float(top) if isinstance(top, int | float) else None, height)
        try:
            return servo_to_object(
                robot,
                model.registration,
                object_masks=masks,
                start_xy_m=start_xy_m,
                yaw_rad=0.0,
                height_m=height,
                max_start_offset_m=gate_m,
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
        servo = servo_at_heights(robot, model, start_xy_m, [height_m, *fallback_heights_m])
    except (LocalizationError, UnreachableError) as error:
        outcome = (
            PickOutcome.NOT_DETECTED
            if isinstance(error, LocalizationError)
            else PickOutcome.UNREACHABLE
        )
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
