"""`moc bench table-setting`: scan the six YCB objects, then set the table, in the simulated workcell.

1. Scans: the operator puts each object down on the scan mark in its standard orientation
   (moc.tasks.table_setting.SCAN_YAW_RAD, within a few degrees), the robot scans it, and the
   operator takes it away again. The robot calibrates once (in the first scan).
2. The operator puts all of them down at random poses in SETTING_AREA, their footprints
   (bounding boxes) apart by at least PLACEMENT_GAP_M.
3. The robot looks over the area, detects the objects with a detector made of all six
   models, gives each detection one role (moc.tasks.table_setting.assign_labels), and for
   each object in turn (one whose goal is not taken by another object first) servos onto
   it, picks it (up to MAX_ATTEMPTS grasps) and places it at its goal.
4. The score comes from the simulator's final poses (truth, read only here): each object's
   centre (body origin: the middle of its bounding box's bottom face) and yaw.

The robot never reads the simulator's truth: its decisions come from its camera, range
sensor, gripper and models; truth is used to put objects down (the operator) and to score.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from moc.errors import (
    CollisionError,
    ConfigError,
    LocalizationError,
    MocError,
    UnreachableError,
)
from moc.fileio import atomic_write_bytes
from moc.geometry import crane_pose
from moc.model import GraspData, ObjectModel
from moc.perception.detector import Detector
from moc.perception.registration import registered_frame
from moc.scan.basic import ScanConfig, scan_object
from moc.sim.baxter import Workspace
from moc.sim.robot import SimRobot
from moc.sim.workcell import SimConfig
from moc.sim.workflows import (
    crane_yaw_of,
    finger_groups,
    fit_grasps,
    pick_config,
    pick_with_model,
    servo_fallback_heights_m,
    servo_height_m,
    slot_fingers,
)
from moc.sim.ycb import ycb_object
from moc.tasks.pick import PickResult, place, push, servo_at_heights, table_T_model_from_servo
from moc.tasks.scene import Detection, add_model_to_detector, detect_objects, overhead_view_points
from moc.tasks.servo import ServoResult
from moc.tasks.table_setting import (
    GOAL_RADIUS_M,
    PLACE_SETTING,
    SCAN_YAW_RAD,
    ObjectScore,
    SettingGoal,
    assign_labels,
    footprint_cells_xy_m,
    goal_model_pose,
    max_score,
    model_centre_xy_m,
    score_object,
)

ProgressCallback = Callable[[str, int, int], None]


# Where the operator may put the objects: inside the arm's reach for the servo's views and
# the grasps (a little beyond moc.sim.baxter.WORKSPACE, which holds every yaw up to 0.55 m).
SETTING_AREA = Workspace(x_min_m=-0.12, x_max_m=0.30, y_min_m=-0.40, y_max_m=0.34)
PLACEMENT_GAP_M = 0.02
MAX_ATTEMPTS = 3
# What no grasp lifts is pushed, at most this often, until the robot sees it this close.
MAX_PUSHES = 2
PUSH_TOLERANCE_M = 0.02
# After a place the robot looks: farther off its goal than this, it picks and places again.
PLACE_TOLERANCE_M = 0.015
PLACE_TOLERANCE_RAD = math.radians(8.0)
# The operator sets an object down for its scan within this yaw of its standard orientation.
SCAN_YAW_ERROR_RAD = math.radians(4.0)
# The picture of the final table: a camera this high over the area's middle.
PICTURE_HEIGHT_M = 1.25
PICTURE_SIZE_PX = (800, 600)
# A placed object closer than this to a still unhandled one would land on it.
_BLOCK_MARGIN_M = 0.01


@dataclass(frozen=True, kw_only=True)
class _Footprint:
    """An object's bounding-box rectangle on the table: centre, yaw, half sizes."""

    x_m: float
    y_m: float
    yaw_rad: float
    half_x_m: float
    half_y_m: float

    def corners(self) -> np.ndarray:
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64) * np.array(
            [self.half_x_m, self.half_y_m]
        )
        return np.asarray(local @ np.array([[c, s], [-s, c]]) + np.array([self.x_m, self.y_m]))


def _separated(a: _Footprint, b: _Footprint, gap_m: float) -> bool:
    """Whether two rectangles are at least gap_m apart along some axis (separating axes)."""
    pa, pb = a.corners(), b.corners()
    for poly in (pa, pb):
        for k in range(4):
            edge = poly[(k + 1) % 4] - poly[k]
            axis = np.array([-edge[1], edge[0]]) / np.linalg.norm(edge)
            ra, rb = pa @ axis, pb @ axis
            if ra.max() + gap_m <= rb.min() or rb.max() + gap_m <= ra.min():
                return True
    return False


def random_layout(
    half_sizes_m: Sequence[tuple[float, float]], rng: np.random.Generator, *, area: Workspace
) -> list[tuple[float, float, float]]:
    """(x, y, yaw) per object: footprints inside area, PLACEMENT_GAP_M apart; the largest
    first. ConfigError when no layout is found."""
    order = sorted(range(len(half_sizes_m)), key=lambda i: -math.prod(half_sizes_m[i]))
    for _restart in range(50):
        placed: dict[int, _Footprint] = {}
        for i in order:
            hx, hy = half_sizes_m[i]
            for _try in range(400):
                yaw = float(rng.uniform(-math.pi, math.pi))
                candidate = _Footprint(x_m=0.0, y_m=0.0, yaw_rad=yaw, half_x_m=hx, half_y_m=hy)
                ext = np.abs(candidate.corners()).max(axis=0)
                if (
                    ext[0] * 2 > area.x_max_m - area.x_min_m
                    or ext[1] * 2 > area.y_max_m - area.y_min_m
                ):
                    continue
                x = float(rng.uniform(area.x_min_m + ext[0], area.x_max_m - ext[0]))
                y = float(rng.uniform(area.y_min_m + ext[1], area.y_max_m - ext[1]))
                candidate = dataclasses.replace(candidate, x_m=x, y_m=y)
                if all(_separated(candidate, other, PLACEMENT_GAP_M) for other in placed.values()):
                    placed[i] = candidate
                    break
            else:
                break  # this object did not fit: start the layout again
        if len(placed) == len(half_sizes_m):
            return [(placed[i].x_m, placed[i].y_m, placed[i].yaw_rad) for i in range(len(placed))]
    raise ConfigError(f"no layout of {len(half_sizes_m)} objects fits in {area}")


@dataclass(frozen=True, kw_only=True)
class _Handled:
    """What the robot did with one object."""

    role: str
    outcome: str  # placed, or why not (a pick outcome, not_detected, unreachable_goal, ...)
    attempts: int
    robot_time_s: float
    facts: dict[str, object] = dataclasses.field(default_factory=dict)  # what the robot saw


def _select_goals(roles: Sequence[str] | None) -> list[SettingGoal]:
    if roles is None:
        return list(PLACE_SETTING)
    known = {g.role: g for g in PLACE_SETTING}
    unknown = [r for r in roles if r not in known]
    if unknown or not roles:
        raise ConfigError(f"unknown or no objects {unknown}; choose from {', '.join(known)}")
    return [known[r] for r in dict.fromkeys(roles)]


Bounds = tuple[float, float, float, float]  # x_min, y_min, x_max, y_max (table, metres)


def _overlap(a: Bounds, b: Bounds, margin_m: float) -> bool:
    return (
        a[0] - margin_m < b[2] and b[0] - margin_m < a[2]
        and a[1] - margin_m < b[3] and b[1] - margin_m < a[3]
    )  # fmt: skip


def goal_bounds(model: ObjectModel, goal: SettingGoal) -> Bounds:
    """The table bounds the object covers at its goal, from its height map (a square of
    its scan radius without one)."""
    cells = footprint_cells_xy_m(model)
    if len(cells) and model.depth is not None:
        centre = model_centre_xy_m(model)
        yaw = 0.0 if goal.yaw_rad is None else goal.yaw_rad - SCAN_YAW_RAD
        dx, dy = cells[:, 0] - centre[0], cells[:, 1] - centre[1]
        c, s = math.cos(yaw), math.sin(yaw)
        x = goal.x_m + c * dx - s * dy
        y = goal.y_m + s * dx + c * dy
        half = model.depth.cell_m / 2.0
        return (x.min() - half, y.min() - half, x.max() + half, y.max() + half)
    radius = model.metadata.attributes.get("object_radius_m")
    r = float(radius) if isinstance(radius, int | float) else 0.1
    return (goal.x_m - r, goal.y_m - r, goal.x_m + r, goal.y_m + r)


def _order(
    goals: Sequence[SettingGoal], located: dict[str, Bounds], at_goal: dict[str, Bounds]
) -> list[str]:
    """Roles in setting order, except that an object lying where another's goal footprint
    is (their table bounds overlapping, with _BLOCK_MARGIN_M) goes first; in a cycle, the
    first in setting order."""
    pending = [g.role for g in goals if g.role in located]
    done: list[str] = []
    while pending:
        for role in pending:
            blocked = any(
                _overlap(located[other], at_goal[role], _BLOCK_MARGIN_M)
                for other in pending
                if other != role
            )
            if not blocked:
                break
        else:
            role = pending[0]  # a cycle: someone has to go first
        pending.remove(role)
        done.append(role)
    return done


def _place_target(
    model: ObjectModel, picked: PickResult, servo_template: int, goal: SettingGoal
) -> tuple[float, float, float]:
    """(x, y, yaw) for place(): where the held object's registered frame must go."""
    assert picked.table_T_model is not None
    table_T_model_goal = goal_model_pose(goal, model_centre_xy_m(model), picked.table_T_model)
    frame = table_T_model_goal @ registered_frame(model.registration[servo_template])
    return float(frame.position_m[0]), float(frame.position_m[1]), crane_yaw_of(frame)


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
    yaw = crane_yaw_of(table_T_model_from_servo(model, servo)) + SCAN_YAW_RAD
    period = 2.0 * math.pi / servo.symmetry_order
    return offset, math.remainder(yaw - goal.yaw_rad, period)


def _look_again(
    robot: SimRobot, model: ObjectModel, xy_m: tuple[float, float]
) -> ServoResult | str:
    """Servo onto the object near xy_m (its goal after a place); why not, when not found."""
    try:
        return servo_at_heights(
            robot, model, xy_m, [servo_height_m(model), *servo_fallback_heights_m(model)]
        )
    except (LocalizationError, UnreachableError) as error:
        return str(error)[:160]


def _set_one(
    robot: SimRobot,
    model: ObjectModel,
    goal: SettingGoal,
    start_xy_m: tuple[float, float],
) -> _Handled:
    """Pick the object seen at start_xy_m and place it at its goal, then look: an object
    the robot sees off its goal (PLACE_TOLERANCE_M, PLACE_TOLERANCE_RAD) is picked and
    placed again. At most MAX_ATTEMPTS picks, each with the next grasp after a failed one."""
    t0 = robot.clock.now_s
    try:
        model = fit_grasps(robot, model)
    except MocError as error:
        model = dataclasses.replace(model, grasps=GraspData())
        reason = f"no_grasp: {str(error)[:120]}"
    else:
        reason = "no_grasp: the model has no grasp proposals (a minimal scan has no depth)"
    facts: dict[str, object] = {}

    def handled(outcome: str, attempts: int) -> _Handled:
        return _Handled(
            role=goal.role,
            outcome=outcome,
            attempts=attempts,
            robot_time_s=robot.clock.now_s - t0,
            facts=facts,
        )

    if not model.grasps.proposals:
        return handled(reason, 0)
    # fit_grasps lists the best-fitting fingers first, each group in score order.
    order = [i for _gap, members in finger_groups(model) for i in members]
    outcome, start, grasp, aim = "not_tried", start_xy_m, 0, goal
    last_servo: ServoResult | None = None
    for attempt in range(1, MAX_ATTEMPTS + 1):
        picked, servo = pick_with_model(robot, model, start, order[grasp % len(order)], shake=False)
        outcome = picked.outcome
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
                return _push_to_goal(robot, model, goal, last_servo, facts, handled, outcome)
            continue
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
            return handled("unreachable_goal", attempt)
        seen = _look_again(robot, model, goal.xy_m)
        if isinstance(seen, str):
            # Not found where it was put: it was placed, but nothing here says how well.
            facts["not_seen_after_place"] = seen
            return handled("placed", attempt)
        (dx, dy), yaw_error = _robot_error(model, seen, goal)
        distance = math.hypot(dx, dy)
        facts["seen_error_m"] = round(distance, 4)
        facts["seen_yaw_error_deg"] = (
            None if yaw_error is None else round(math.degrees(yaw_error), 1)
        )
        outcome = "placed"
        if distance <= PLACE_TOLERANCE_M and (
            yaw_error is None or abs(yaw_error) <= PLACE_TOLERANCE_RAD
        ):
            return handled(outcome, attempt)
        # The same grasp tends to land the same way off (the object turns or slides as it
        # is lifted and let go): aim the next place that much the other way.
        aim = dataclasses.replace(
            aim,
            x_m=aim.x_m - dx,
            y_m=aim.y_m - dy,
            yaw_rad=None if aim.yaw_rad is None or yaw_error is None else aim.yaw_rad - yaw_error,
        )
        start = (
            float(seen.table_T_object.position_m[0]),
            float(seen.table_T_object.position_m[1]),
        )
    return handled(outcome, MAX_ATTEMPTS)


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
    robot: SimRobot,
    model: ObjectModel,
    goal: SettingGoal,
    servo: ServoResult | None,
    facts: dict[str, object],
    handled: Callable[[str, int], _Handled],
    pick_outcome: str,
) -> _Handled:
    """Push an object no grasp lifted toward its goal (up to MAX_PUSHES, looking after each)."""
    widest = max(f.open_gap_m for f in slot_fingers(robot).values())
    if servo is None or model.depth is None or _min_width_m(model) <= widest:
        return handled(pick_outcome, MAX_ATTEMPTS)  # it fits between the fingers: no push
    facts["picks_failed"] = pick_outcome
    for pushes in range(1, MAX_PUSHES + 1):
        centre = _centre_seen(model, servo)
        if math.dist(centre, goal.xy_m) <= PUSH_TOLERANCE_M:
            break
        reach = _back_edge_m(model, servo, centre, goal.xy_m)
        try:
            push(robot, from_xy_m=centre, to_xy_m=goal.xy_m, contact_radius_m=reach)
        except (UnreachableError, CollisionError) as error:
            facts["push_error"] = str(error)[:160]
            return handled("unreachable", MAX_ATTEMPTS)
        facts["pushes"] = pushes
        seen = _look_again(robot, model, goal.xy_m)
        if isinstance(seen, str):
            facts["not_seen_after_push"] = seen
            return handled("pushed", MAX_ATTEMPTS)
        servo = seen
        facts["seen_error_m"] = round(math.dist(_centre_seen(model, servo), goal.xy_m), 4)
    return handled("pushed", MAX_ATTEMPTS)


def _true_pose(robot: SimRobot, name: str) -> tuple[tuple[float, float], float]:
    pose = robot.workcell.object_pose(robot.operator.instance(name))
    return (float(pose.position_m[0]), float(pose.position_m[1])), crane_yaw_of(pose)


PICTURE_FOVY_DEG = 32.0


def _picture(robot: SimRobot, path: Path, area: Workspace, goals: Sequence[SettingGoal]) -> Path:
    """The final table from straight above the area's middle (robot hidden), each goal
    region drawn on it: a circle of GOAL_RADIUS_M, a tick towards where the handle goes, and
    the role."""
    x = (area.x_min_m + area.x_max_m) / 2.0
    y = (area.y_min_m + area.y_max_m) / 2.0
    # A camera looking straight down with image x along the table's -y (the diner's
    # right to the right when the diner is at the bottom of the picture).
    table_T_camera = crane_pose(x, y, PICTURE_HEIGHT_M, -math.pi / 2)
    width, height = PICTURE_SIZE_PX
    rgb = robot.workcell.render(
        table_T_camera,
        width_px=width,
        height_px=height,
        fovy_deg=PICTURE_FOVY_DEG,
        show_robot=False,
    )
    bgr = np.ascontiguousarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    focal_px = (height / 2.0) / math.tan(math.radians(PICTURE_FOVY_DEG) / 2.0)
    camera_T_table = table_T_camera.inverse().matrix()

    def pixel(px_m: float, py_m: float) -> tuple[int, int]:
        c = camera_T_table @ np.array([px_m, py_m, 0.0, 1.0])
        u = focal_px * c[0] / c[2] + (width - 1) / 2.0
        v = focal_px * c[1] / c[2] + (height - 1) / 2.0
        return round(float(u)), round(float(v))

    white = (255, 255, 255)
    for goal in goals:
        centre = pixel(goal.x_m, goal.y_m)
        edge = pixel(goal.x_m + GOAL_RADIUS_M, goal.y_m)
        radius_px = max(2, int(math.dist(centre, edge)))
        cv2.circle(bgr, centre, radius_px, white, 1, cv2.LINE_AA)
        if goal.yaw_rad is not None:
            # Towards the handle: the standard orientation's +x, turned by the goal's yaw.
            tip = pixel(
                goal.x_m + 2.0 * GOAL_RADIUS_M * math.cos(goal.yaw_rad),
                goal.y_m + 2.0 * GOAL_RADIUS_M * math.sin(goal.yaw_rad),
            )
            cv2.line(bgr, centre, tip, white, 1, cv2.LINE_AA)
        cv2.putText(
            bgr,
            goal.role,
            (centre[0] + radius_px + 3, centre[1] + 4),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            white,
            1,
            cv2.LINE_AA,
        )
    # JPEG: the finely textured table makes a PNG of it about 1 MB.
    ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 90])
    if not ok:
        raise ConfigError(f"could not encode the picture of the table for {path}")
    return atomic_write_bytes(path, data.tobytes())


def run_table_setting(
    *,
    seed: int = 0,
    scan_kind: str = "basic",
    roles: Sequence[str] | None = None,
    out_dir: Path | None = None,
    progress: ProgressCallback | None = None,
) -> dict[str, object]:
    """Scan the objects, have the operator scatter them, set the table; the scored result.

    roles picks a subset of the setting (moc.tasks.table_setting.PLACE_SETTING) for a
    shorter run; out_dir receives the picture of the final table (table_setting_<seed>.jpg).
    """
    goals = _select_goals(roles)
    wall0 = time.perf_counter()
    robot = SimRobot(SimConfig(seed=seed))
    rng = np.random.default_rng(seed)
    try:
        scans: dict[str, ObjectModel] = {}
        scan_rows: list[dict[str, object]] = []
        config = ScanConfig(
            kind=scan_kind,
            placement_yaw_rad=SCAN_YAW_RAD,
            placement_yaw_error_rad=SCAN_YAW_ERROR_RAD,
        )
        with tempfile.TemporaryDirectory(prefix="moc-table-setting-cal-") as cal_dir:
            for k, goal in enumerate(goals):
                r0, h0 = robot.clock.now_s, robot.operator.clock.now_s
                result = scan_object(
                    robot,
                    goal.object_name,
                    kind=scan_kind,
                    seed=seed * 100 + k,
                    config=config,
                    calibration_cache_dir=cal_dir,
                )
                robot.operator.remove_object(goal.object_name)
                scans[goal.role] = result.model
                scan_rows.append(
                    {
                        "role": goal.role,
                        "model_id": result.model.metadata.id,
                        "robot_time_s": round(robot.clock.now_s - r0, 1),
                        "human_time_s": round(robot.operator.clock.now_s - h0, 1),
                        "grasp_proposals": len(result.model.grasps.proposals),
                    }
                )
                if progress is not None:
                    progress("scan", k + 1, len(goals))
        scan_robot_s, scan_human_s = robot.clock.now_s, robot.operator.clock.now_s

        # The operator scatters the objects.
        extents = [ycb_object(g.object_name.split(":", 1)[1]).extents_m for g in goals]
        halves = [(e[0] / 2.0, e[1] / 2.0) for e in extents]
        layout = random_layout(halves, rng, area=SETTING_AREA)
        for goal, (x, y, yaw) in zip(goals, layout, strict=True):
            robot.operator.place_object(goal.object_name, x_m=x, y_m=y, yaw_rad=yaw)
        start = {g.role: _true_pose(robot, g.object_name) for g in goals}
        set_r0, set_h0 = robot.clock.now_s, robot.operator.clock.now_s

        # The robot sets the table.
        detector = Detector()
        for role, model in scans.items():
            add_model_to_detector(detector, model, label=role)
        views = overhead_view_points(
            (SETTING_AREA.x_min_m, SETTING_AREA.x_max_m),
            (SETTING_AREA.y_min_m, SETTING_AREA.y_max_m),
        )
        found = detect_objects(robot, detector, views)
        labels = assign_labels(
            [{m.label: m.score for m in det.matches} for det in found], [g.role for g in goals]
        )
        located: dict[str, Detection] = {
            label: det for det, label in zip(found, labels, strict=True) if label is not None
        }
        # For the report: every sighting with the role the robot gave it and where the
        # objects truly were when it was made.
        sightings = [(label, det, start) for det, label in zip(found, labels, strict=True)]
        at_goal = {g.role: goal_bounds(scans[g.role], g) for g in goals}
        handled: dict[str, _Handled] = {}
        by_role = {g.role: g for g in goals}
        pending = _order(goals, {r: d.footprint_xy_m for r, d in located.items()}, at_goal)
        redetections = 0
        plans: list[dict[str, object]] = []

        def look_again(wanted: Sequence[str]) -> None:
            """Detect again; every role takes part (handled ones too, so that a plate already
            in place is not taken for the bowl still to be moved); wanted roles move."""
            nonlocal redetections
            redetections += 1
            again = detect_objects(robot, detector, views)
            relabelled = assign_labels(
                [{m.label: m.score for m in det.matches} for det in again],
                [g.role for g in goals],
            )
            truth_now = {g.role: _true_pose(robot, g.object_name) for g in goals}
            for det, label in zip(again, relabelled, strict=True):
                sightings.append((label, det, truth_now))
                if label is not None and label in wanted:
                    located[label] = det

        second_pass = False
        while True:
            while pending:
                role = pending.pop(0)
                handled[role] = _set_one(robot, scans[role], by_role[role], located[role].xy_m)
                if progress is not None:
                    progress("set", len(handled), len(handled) + len(pending))
                plans.append(
                    {
                        "handled": role,
                        "then": list(pending),
                        "seen_at": {r: [round(v, 3) for v in located[r].xy_m] for r in pending},
                    }
                )
                if handled[role].outcome == "pushed" and pending:
                    look_again(pending)  # a push shoves whatever was in its way
                    pending = _order(
                        [by_role[r] for r in pending],
                        {r: located[r].footprint_xy_m for r in pending},
                        at_goal,
                    )
            # Once: what was not found (hidden beside another object, or moved by the robot
            # since it was seen) is looked for again now that the table is cleared.
            missing = [
                g.role
                for g in goals
                if g.role not in handled or handled[g.role].outcome == "not_detected"
            ]
            if second_pass or not missing:
                break
            second_pass = True
            before = {r: located[r].xy_m for r in missing if r in located}
            look_again(missing)
            found_now = [r for r in missing if r in located and located[r].xy_m != before.get(r)]
            pending = _order(
                [by_role[r] for r in found_now],
                {r: located[r].footprint_xy_m for r in found_now},
                at_goal,
            )
        set_robot_s = robot.clock.now_s - set_r0
        set_human_s = robot.operator.clock.now_s - set_h0

        # Truth, for the score and the report only.
        rows = []
        scores: list[ObjectScore] = []
        for goal in goals:
            final_xy, final_yaw = _true_pose(robot, goal.object_name)
            scored = score_object(
                goal,
                start_xy_m=start[goal.role][0],
                final_xy_m=final_xy,
                final_yaw_rad=final_yaw,
            )
            scores.append(scored)
            did = handled.get(goal.role)
            detections = [
                (label, det)
                for label, det, truth in sightings
                if _nearest_role(det.xy_m, {r: np.array(t[0]) for r, t in truth.items()})
                == goal.role
            ]
            rows.append(
                {
                    "role": goal.role,
                    "object": goal.object_name,
                    "points": scored.points,
                    "region": scored.region,
                    "goal_xy_m": [goal.x_m, goal.y_m],
                    "goal_yaw_deg": None
                    if goal.yaw_rad is None
                    else round(math.degrees(goal.yaw_rad), 1),
                    "start_xy_m_truth": [round(v, 4) for v in start[goal.role][0]],
                    "final_xy_m_truth": [round(v, 4) for v in final_xy],
                    "final_yaw_deg_truth": round(math.degrees(final_yaw), 1),
                    "start_distance_m": round(scored.start_distance_m, 4),
                    "final_distance_m": round(scored.final_distance_m, 4),
                    "yaw_error_deg": None
                    if scored.yaw_error_rad is None
                    else round(math.degrees(scored.yaw_error_rad), 1),
                    "detected_as": [label for label, _ in detections],
                    "outcome": "not_detected" if did is None else did.outcome,
                    "attempts": 0 if did is None else did.attempts,
                    "robot_time_s": 0.0 if did is None else round(did.robot_time_s, 1),
                    "robot_saw": {} if did is None else did.facts,
                    "held_at_end_truth": robot.workcell.in_hand(
                        robot.operator.instance(goal.object_name)
                    ),
                }
            )
        failures = _failures(rows)
        picture = None
        if out_dir is not None:
            picture = str(
                _picture(robot, Path(out_dir) / f"table_setting_{seed}.jpg", SETTING_AREA, goals)
            )
        total = sum(s.points for s in scores)
        # The baseline: the table as the operator left it, scored the same way.
        untouched = sum(
            score_object(
                goal,
                start_xy_m=start[goal.role][0],
                final_xy_m=start[goal.role][0],
                final_yaw_rad=start[goal.role][1],
            ).points
            for goal in goals
        )
        return {
            "seed": seed,
            "scan_kind": scan_kind,
            "score": total,
            "max_score": max_score(goals),
            "untouched_score": untouched,
            "objects": rows,
            "failures": failures,
            "scans": scan_rows,
            "scan_robot_time_s": round(scan_robot_s, 1),
            "scan_human_time_s": round(scan_human_s, 1),
            "set_robot_time_s": round(set_robot_s, 1),
            "set_human_time_s": round(set_human_s, 1),
            "robot_time_s": round(robot.clock.now_s, 1),
            "human_time_s": round(robot.operator.clock.now_s, 1),
            "wall_time_s": round(time.perf_counter() - wall0, 1),
            "detections": len(found),
            "redetections": redetections,
            "order": list(handled),
            "plans": plans,
            "views": len(views),
            "picture": picture,
        }
    finally:
        robot.workcell.close()


def _nearest_role(xy_m: tuple[float, float], truth: dict[str, np.ndarray]) -> str:
    return min(truth, key=lambda role: float(np.linalg.norm(truth[role] - np.asarray(xy_m))))


def _failures(rows: list[dict[str, object]]) -> dict[str, list[str]]:
    """Which failures happened, each with the roles it hit."""
    out: dict[str, list[str]] = {}

    def add(kind: str, role: object) -> None:
        out.setdefault(kind, []).append(str(role))

    for row in rows:
        labels = row["detected_as"]
        assert isinstance(labels, list)
        if not labels:
            add("not_detected", row["role"])
        elif any(label is not None and label != row["role"] for label in labels):
            add("confused", row["role"])  # a sighting of it was taken for another object
        outcome = str(row["outcome"])
        if outcome in ("placed", "pushed"):
            if row["points"] != 3:
                add("placed_off_goal", row["role"])
            continue
        kind = outcome.split(":", 1)[0]
        if kind == "success" and row["held_at_end_truth"] is False:
            kind = "dropped"
        add(kind, row["role"])
    return out
