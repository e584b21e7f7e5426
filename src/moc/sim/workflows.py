"""The command line's simulated jobs: scan an object, detect objects, localize, pick, learn.

The robot decides from its own sensors only; simulator ground truth is read here solely to
report how well it did, and is labelled as truth in every summary.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from moc.errors import ConfigError
from moc.fileio import moc_cache_dir
from moc.geometry import Pose
from moc.model import CONTINUOUS_SYMMETRY, GraspData, ObjectModel, read_model, write_model
from moc.perception.detector import Detector
from moc.perception.grasps import Fingers
from moc.perception.registration import registered_frame, servo_template
from moc.scan.basic import scan_object
from moc.sim import baxter
from moc.sim.baxter import WORKSPACE, WORKSPACE_MAX_HAND_Z_M
from moc.sim.robot import SimRobot
from moc.sim.workcell import SimConfig
from moc.tasks.learn import LearnResult, best_grasp_index, learn_grasps
from moc.tasks.pick import PickConfig, PickResult, fit_fingers, locate_and_pick
from moc.tasks.scene import add_model_to_detector, detect_objects, overhead_view_points
from moc.tasks.servo import ServoResult, servo_to_object

ProgressCallback = Callable[[str, int, int], None]

# Where sim scans record the object's true pose (for scoring later runs, never for decisions).
SIM_TRUTH_KEY = "sim_truth"
# Objects the operator puts down stay this far apart (centre to centre).
_MIN_SEPARATION_M = 0.14
# The hand clears the object's top by this much when servoing above it.
_SERVO_CLEARANCE_M = 0.04
_CAMERA_ABOVE_HAND_M = 0.105


def scan_in_sim(
    *,
    object_name: str,
    kind: str,
    out: Path,
    seed: int = 0,
    overwrite: bool = False,
    progress: ProgressCallback | None = None,
    supersedes: str | None = None,
) -> dict[str, object]:
    """Scan object_name on the simulated Baxter and write the model folder at out.

    supersedes: the model id of an earlier scan of the same object; the new model is then
    its next version (on the object database too).
    """
    out = Path(out)
    if out.exists() and not overwrite:
        raise ConfigError(f"{out} already exists; pass --force to replace it")
    robot = SimRobot(SimConfig(seed=seed))
    try:
        result = scan_object(
            robot,
            object_name,
            kind=kind,
            seed=seed,
            progress=progress,
            calibration_cache_dir=moc_cache_dir() / "calibration",
        )
        truth = robot.workcell.object_pose(robot.operator.instance(object_name))
    finally:
        robot.workcell.close()
    meta = result.model.metadata
    attributes = dict(meta.attributes)
    attributes[SIM_TRUTH_KEY] = {
        "note": "simulator ground truth at scan time, for scoring only",
        "table_T_object": {k: list(v) for k, v in truth.to_dict().items()},
    }
    model = dataclasses.replace(
        result.model,
        metadata=dataclasses.replace(meta, attributes=attributes, supersedes=supersedes),
    )
    path = write_model(model, out, overwrite=overwrite)
    return {"model": str(path), "model_id": meta.id, **result.summary()}


def _label(model: ObjectModel, taken: set[str]) -> str:
    label = model.metadata.name
    if label in taken:
        label = f"{label}#{model.metadata.id[:8]}"
    taken.add(label)
    return label


def _model_object(model: ObjectModel) -> str:
    name = model.metadata.attributes.get("object", model.metadata.name)
    return str(name)


def _random_placements(
    count: int, rng: np.random.Generator, *, margin_m: float = 0.04
) -> list[tuple[float, float, float]]:
    """count (x, y, yaw) placements inside WORKSPACE, at least _MIN_SEPARATION_M apart."""
    placed: list[tuple[float, float, float]] = []
    for _ in range(2000):
        if len(placed) == count:
            return placed
        x = float(rng.uniform(WORKSPACE.x_min_m + margin_m, WORKSPACE.x_max_m - margin_m))
        y = float(rng.uniform(WORKSPACE.y_min_m + margin_m, WORKSPACE.y_max_m - margin_m))
        if all(math.dist((x, y), p[:2]) >= _MIN_SEPARATION_M for p in placed):
            placed.append((x, y, float(rng.uniform(-math.pi, math.pi))))
    raise ConfigError(f"cannot place {count} objects {_MIN_SEPARATION_M} m apart in the workspace")


def detect_in_sim(
    *, models: Sequence[Path], objects: Sequence[str] | None = None, seed: int = 0
) -> dict[str, object]:
    """Put objects on the simulated table, find them with the models' detector, report."""
    loaded = [read_model(Path(p)) for p in models]
    detector = Detector()
    taken: set[str] = set()
    labels = []
    for model in loaded:
        label = _label(model, taken)
        add_model_to_detector(detector, model, label=label)
        labels.append(label)
    names = list(objects) if objects else [_model_object(m) for m in loaded]
    rng = np.random.default_rng(seed)
    robot = SimRobot(SimConfig(seed=seed))
    try:
        placements = _random_placements(len(names), rng)
        for name, (x, y, yaw) in zip(names, placements, strict=True):
            robot.operator.place_object(name, x_m=x, y_m=y, yaw_rad=yaw)
        views = overhead_view_points(
            (WORKSPACE.x_min_m, WORKSPACE.x_max_m), (WORKSPACE.y_min_m, WORKSPACE.y_max_m)
        )
        found = detect_objects(robot, detector, views)
        truth = {
            name: robot.workcell.object_pose(robot.operator.instance(name)).position_m[:2]
            for name in names
        }
        rows = []
        for det in found:
            nearest = min(truth, key=lambda n: float(np.linalg.norm(truth[n] - det.xy_m)))
            rows.append(
                {
                    "label": det.label,
                    "score": round(det.score, 3),
                    "xy_m": [round(v, 4) for v in det.xy_m],
                    "box_px": [det.box.x_px, det.box.y_px, det.box.width_px, det.box.height_px],
                    "runner_up": det.matches[1].label if len(det.matches) > 1 else None,
                    "truth_nearest_object": nearest,
                    "truth_distance_m": round(float(np.linalg.norm(truth[nearest] - det.xy_m)), 4),
                }
            )
        model_of = dict(zip([_model_object(m) for m in loaded], labels, strict=True))
        correct = sum(
            1 for row in rows if model_of.get(str(row["truth_nearest_object"])) == row["label"]
        )
        return {
            "models": labels,
            "objects_on_table": names,
            "views": len(views),
            "detections": rows,
            "detected": len(rows),
            "correct_labels_truth": correct,
            "robot_time_s": round(robot.clock.now_s, 3),
            "human_time_s": round(robot.operator.clock.now_s, 3),
        }
    finally:
        robot.workcell.close()


def servo_height_m(model: ObjectModel) -> float:
    """The height of the template to servo with: among those the hand reaches and whose
    hand clears the object's top (the highest when the top is not known), the lowest that
    shows the whole object (moc.perception.registration.servo_template)."""
    top = model.metadata.attributes.get("object_top_z_m")
    crops = sorted(model.registration, key=lambda c: c.height_m)
    reachable = [c for c in crops if c.height_m - _CAMERA_ABOVE_HAND_M <= WORKSPACE_MAX_HAND_Z_M]
    if not reachable:
        raise ConfigError(f"no registration height of model {model.metadata.id} is reachable")
    if not isinstance(top, int | float):
        return reachable[-1].height_m
    safe = [c for c in reachable if c.height_m - _CAMERA_ABOVE_HAND_M >= top + _SERVO_CLEARANCE_M]
    if not safe:
        return reachable[-1].height_m
    return safe[servo_template(safe)].height_m


def _place_and_detect(
    robot: SimRobot, model: ObjectModel, name: str, rng: np.random.Generator
) -> tuple[float, float]:
    """The operator puts name at a random pose; the robot finds it with the model's detector."""
    (x, y, yaw) = _random_placements(1, rng, margin_m=0.05)[0]
    robot.operator.place_object(name, x_m=x, y_m=y, yaw_rad=yaw)
    detector = Detector()
    add_model_to_detector(detector, model, label=model.metadata.name)
    views = overhead_view_points(
        (WORKSPACE.x_min_m, WORKSPACE.x_max_m), (WORKSPACE.y_min_m, WORKSPACE.y_max_m)
    )
    found = detect_objects(robot, detector, views)
    if not found:
        raise ConfigError(f"no object found on the table where {name} was put")
    return found[0].xy_m


def _grasp_summary(model: ObjectModel, index: int) -> dict[str, object]:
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


def pick_in_sim(
    *, model_path: Path, object_name: str | None = None, seed: int = 0
) -> dict[str, object]:
    """Put the model's object at a random pose, find it, pick it with its best grasp, report.

    The best grasp is the learned one if learning accepted one (moc.tasks.learn.best_grasp_index).
    The robot's verdict comes from its sensors; the simulator's is reported beside it as truth.
    """
    model = read_model(Path(model_path))
    if not model.registration or not model.grasps.proposals:
        raise ConfigError(
            f"model {model_path} needs registration crops and grasp proposals to pick"
        )
    name = object_name or _model_object(model)
    robot = SimRobot(SimConfig(seed=seed))
    try:
        start = _place_and_detect(robot, model, name, np.random.default_rng(seed))
        model = fit_grasps(robot, model)
        index = best_grasp_index(model)
        result, _ = pick_with_model(robot, model, start, index)
        instance = robot.operator.instance(name)
        held = robot.workcell.in_hand(instance)
        return {
            "object": name,
            "model_id": model.metadata.id,
            "success": result.success,
            "outcome": result.outcome,
            "attempts": 1,
            "grasp": _grasp_summary(model, index),
            "evidence": result.evidence,
            "robot_time_s": round(robot.clock.now_s, 3),
            "human_time_s": round(robot.operator.clock.now_s, 3),
            "truth_held": held,
            "truth_self_label_correct": held == result.success,
        }
    finally:
        robot.workcell.close()


def learn_in_sim(
    *,
    model_path: Path,
    object_name: str | None = None,
    algorithm: str = "probably-good",
    budget: int = 20,
    seed: int = 0,
    progress: ProgressCallback | None = None,
) -> dict[str, object]:
    """Learn grasps on the model's object for up to budget attempts; write them into the model.

    Earlier attempts in the model are replayed first (learning resumes); the model folder is
    replaced atomically with the new attempts and estimates. Truth counts how often the
    robot's verdict agreed with the simulator.
    """
    path = Path(model_path)
    model = read_model(path)
    if not model.registration or not model.grasps.proposals:
        raise ConfigError(f"model {path} needs registration crops and grasp proposals to learn")
    name = object_name or _model_object(model)
    robot = SimRobot(SimConfig(seed=seed))
    agreed: list[bool] = []
    try:
        start = _place_and_detect(robot, model, name, np.random.default_rng(seed))
        model = fit_grasps(robot, model)
        instance = robot.operator.instance(name)

        def attempt(number: int, result: PickResult) -> None:
            agreed.append(robot.workcell.in_hand(instance) == result.success)
            if progress is not None:
                progress("learn", number, budget)

        learned = learn_with_model(
            robot,
            model,
            name,
            start,
            algorithm=algorithm,
            budget=budget,
            seed=seed,
            on_attempt=attempt,
        )
        write_model(learned.model, path, overwrite=True)
        chosen = learned.chosen_index
        grasp = chosen if chosen is not None else best_grasp_index(learned.model)
        return {
            "object": name,
            "model_id": model.metadata.id,
            "algorithm": algorithm,
            "success": chosen is not None,
            "state": learned.state,
            "attempts": learned.attempts,
            "successes": learned.successes,
            "not_localized": learned.not_localized,
            "attempts_in_model": len(learned.model.grasps.attempts),
            "grasp": _grasp_summary(learned.model, grasp),
            "robot_time_s": round(learned.robot_time_s, 3),
            "human_time_s": round(learned.human_time_s, 3),
            "truth_self_label_accuracy": round(sum(agreed) / len(agreed), 3) if agreed else None,
        }
    finally:
        robot.workcell.close()


def servo_fallback_heights_m(model: ObjectModel) -> list[float]:
    """The reachable registration heights above servo_height_m, lowest first: where to look
    again when the servo height does not find the object."""
    first = servo_height_m(model)
    return sorted(
        c.height_m
        for c in model.registration
        if c.height_m > first + 1e-6 and c.height_m - _CAMERA_ABOVE_HAND_M <= WORKSPACE_MAX_HAND_Z_M
    )


# Learning moves to wider fingers after this many attempts with the mounted ones all fail.
ESCALATE_AFTER_FAILURES = 8


def slot_fingers(robot: SimRobot) -> dict[str, Fingers]:
    """The fingers of every slot of the robot's gripper, innermost first."""
    innermost = robot.operator.innermost_gap_m
    return {
        slot: baxter.finger_geometry(
            baxter.finger_slot_gap_m(slot, innermost_closed_gap_m=innermost)
        )
        for slot in baxter.FINGER_SLOTS
    }


def slot_for_gap(robot: SimRobot, gap_m: tuple[float, float] | None) -> str:
    """The slot whose fingers have this (closed, open) gap; None is the innermost slot."""
    options = slot_fingers(robot)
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


def fit_grasps(robot: SimRobot, model: ObjectModel) -> ObjectModel:
    """The model with grasps for the robot's finger slots.

    A fresh scan's proposals (no attempts yet, made for no fingers in particular) are
    replaced by those whose open fingers reach down beside the object, for every slot where
    any do, best-fitting slot first (moc.tasks.pick.fit_fingers). A model with attempts, or whose
    proposals already name their fingers, is returned as it is: its experiences stay valid.
    NoGraspError when the object is too wide for every slot.
    """
    grasps = model.grasps
    if model.depth is None or grasps.attempts or any(p.finger_gap_m for p in grasps.proposals):
        return model
    fitted = fit_fingers(model.depth, slot_fingers(robot))
    proposals = tuple(p for _, group in fitted for p in group)
    return dataclasses.replace(model, grasps=GraspData(proposals=proposals))


def finger_groups(model: ObjectModel) -> list[tuple[tuple[float, float] | None, list[int]]]:
    """The model's proposal indices grouped by the fingers they are for, in the order the
    model lists them (fit_grasps lists the best-fitting fingers first)."""
    groups: dict[tuple[float, float] | None, list[int]] = {}
    for index, proposal in enumerate(model.grasps.proposals):
        groups.setdefault(proposal.finger_gap_m, []).append(index)
    return list(groups.items())


def mount_fingers(robot: SimRobot, model: ObjectModel, grasp_index: int) -> None:
    """Have the operator move the fingers to the slot a proposal is for (if not there)."""
    robot.operator.change_fingers(
        slot_for_gap(robot, model.grasps.proposals[grasp_index].finger_gap_m)
    )


def pick_config(robot: SimRobot) -> PickConfig:
    """PickConfig for the fingers the robot has mounted now."""
    return PickConfig(fingers=robot.fingers)


def pick_with_model(
    robot: SimRobot,
    model: ObjectModel,
    start_xy_m: tuple[float, float],
    grasp_index: int,
    *,
    shake: bool = True,
) -> tuple[PickResult, ServoResult | None]:
    """locate_and_pick at the model's servo height, then its higher registration heights,
    with the fingers the grasp is for; shake=False skips the shake after the lift (an
    object to be placed should not swing in the fingers)."""
    mount_fingers(robot, model, grasp_index)
    config = pick_config(robot)
    return locate_and_pick(
        robot,
        model,
        start_xy_m=start_xy_m,
        height_m=servo_height_m(model),
        fallback_heights_m=servo_fallback_heights_m(model),
        grasp_index=grasp_index,
        config=config if shake else dataclasses.replace(config, shake_m=0.0),
    )


def learn_with_model(
    robot: SimRobot,
    model: ObjectModel,
    object_name: str,
    start_xy_m: tuple[float, float],
    *,
    algorithm: str,
    budget: int,
    seed: int,
    on_attempt: Callable[[int, PickResult], None] | None = None,
) -> LearnResult:
    """learn_grasps with the sim operator, at the model's servo height and its fallbacks,
    one finger slot at a time, in the model's order (finger_groups).

    Wider fingers are mounted (human time) only when ESCALATE_AFTER_FAILURES attempts with
    the narrower ones lifted nothing or their learner gave up; the budget is shared.
    """
    groups = finger_groups(model)
    robot_t0, human_t0 = robot.clock.now_s, robot.operator.clock.now_s
    current = model
    made = successes = lost = 0
    state = "budget"
    for number, (gap, indices) in enumerate(groups):
        if made + lost >= budget:
            break
        robot.operator.change_fingers(slot_for_gap(robot, gap))
        last = number == len(groups) - 1
        done = made + lost

        def forward(n: int, result: PickResult, done: int = done) -> None:
            if on_attempt is not None:
                on_attempt(done + n, result)

        learned = learn_grasps(
            robot,
            robot.operator,
            current,
            object_name=object_name,
            start_xy_m=start_xy_m,
            height_m=servo_height_m(current),
            fallback_heights_m=servo_fallback_heights_m(current),
            algorithm=algorithm,
            budget=budget - done,
            seed=seed,
            config=pick_config(robot),
            arms=indices,
            stop_after_failures=None if last else ESCALATE_AFTER_FAILURES,
            on_attempt=forward,
        )
        current = learned.model
        made += learned.attempts
        successes += learned.successes
        lost += learned.not_localized
        state = learned.state
        if state not in ("no_success", "gave_up", "exhausted"):
            break  # accepted, or the budget ran out
    return LearnResult(
        model=current,
        attempts=made,
        successes=successes,
        not_localized=lost,
        robot_time_s=robot.clock.now_s - robot_t0,
        human_time_s=robot.operator.clock.now_s - human_t0,
        state=state,
        chosen_index=current.grasps.chosen_index,
    )


def localize_in_sim(
    *, model_path: Path, object_name: str | None = None, seed: int = 0
) -> dict[str, object]:
    """Put the model's object at a random pose; find it, servo onto it, report the estimate."""
    model = read_model(Path(model_path))
    if not model.registration:
        raise ConfigError(f"model {model_path} has no registration crops to localize with")
    name = object_name or _model_object(model)
    robot = SimRobot(SimConfig(seed=seed))
    try:
        start = _place_and_detect(robot, model, name, np.random.default_rng(seed))
        servo = servo_to_object(
            robot,
            model.registration,
            start_xy_m=start,
            yaw_rad=0.0,
            height_m=servo_height_m(model),
        )
        estimate = servo.table_T_object
        summary: dict[str, object] = {
            "object": name,
            "model_id": model.metadata.id,
            "detected_at_xy_m": [round(v, 4) for v in start],
            "x_m": round(float(estimate.position_m[0]), 4),
            "y_m": round(float(estimate.position_m[1]), 4),
            # Yaw modulo the model's rotational symmetry; None when it is continuous.
            "theta_deg": round(math.degrees(crane_yaw_of(estimate)), 2)
            if servo.yaw_defined
            else None,
            "rotational_symmetry": _symmetry_name(servo.symmetry_order),
            "template_height_m": round(
                model.registration[servo.registration.template_index].height_m, 3
            ),
            "servo_iterations": servo.iterations,
            "converged": servo.converged,
            "score": round(servo.registration.score, 3),
            "robot_time_s": round(robot.clock.now_s, 3),
            "human_time_s": round(robot.operator.clock.now_s, 3),
        }
        truth_info = model.metadata.attributes.get(SIM_TRUTH_KEY)
        if isinstance(truth_info, dict) and "table_T_object" in truth_info:
            scan_T = Pose.from_dict(truth_info["table_T_object"])  # type: ignore[arg-type]
            now_T = robot.workcell.object_pose(robot.operator.instance(name))
            frame = registered_frame(model.registration[servo.registration.template_index])
            true_frame = now_T @ scan_T.inverse() @ frame
            pos_err = float(np.linalg.norm(true_frame.position_m[:2] - estimate.position_m[:2]))
            yaw_diff = crane_yaw_of(true_frame) - crane_yaw_of(estimate)
            yaw_err = math.degrees(abs(math.remainder(yaw_diff, 2 * math.pi)))
            summary["truth_pos_err_mm"] = round(pos_err * 1000.0, 2)
            summary["truth_yaw_err_deg_raw"] = round(yaw_err, 2)
            order = servo.symmetry_order
            summary["truth_yaw_err_deg"] = (
                None
                if order == CONTINUOUS_SYMMETRY
                else round(math.degrees(abs(math.remainder(yaw_diff, 2 * math.pi / order))), 2)
            )
        return summary
    finally:
        robot.workcell.close()


def _symmetry_name(order: int) -> str:
    return {1: "none", CONTINUOUS_SYMMETRY: "continuous"}.get(order, f"{order}-fold")


def crane_yaw_of(table_T_frame: Pose) -> float:
    """Yaw (rad) of a planar frame (z up): the angle of its x axis in the table plane."""
    x_axis = table_T_frame.rotation[:, 0]
    return math.atan2(float(x_axis[1]), float(x_axis[0]))
