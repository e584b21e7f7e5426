"""The benchmark's objects, and each one as the robot's own scan captures it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from moc.geometry import Pose, crane_pose
from moc.jobs.common import REACH_Z_M
from moc.model import RegistrationCrop
from moc.perception.registration import registered_frame
from moc.robot.interface import Robot
from moc.sim.robot import SimRobot
from moc.sim.truth import SimTruth
from moc.sim.ycb import available_ycb_objects

from .symmetry import judge_symmetry


def objects(quick: bool, seed: int) -> list[str]:
    """The benchmark's objects: all available YCB objects plus procedural ones."""
    ycb = [f"ycb:{name}" for name in available_ycb_objects()]
    n_proc = max(0, 30 - len(ycb)) + 6
    procs = [f"proc:{seed * 1000 + k}" for k in range(n_proc)]
    names = ycb + procs
    if quick:
        names = names[:4] + procs[:2]
    return names


def select(names: list[str], patterns: list[str] | None) -> list[str]:
    """The names containing any of the patterns (all names when there are none)."""
    if not patterns:
        return names
    chosen = [n for n in names if any(p in n for p in patterns)]
    if not chosen:
        raise SystemExit(f"no benchmark object matches {patterns}; objects: {', '.join(names)}")
    return chosen


@dataclass(frozen=True, kw_only=True)
class Scanned:
    """One object as the robot captured it at the scan spot: templates, symmetry, servo height."""

    inst: str
    top: float | None  # the object's top as the scan's height map has it (None: unknown)
    crops: list[RegistrationCrop]
    scan_T_object: Pose  # the simulator's pose of the object at the scan spot (for scoring)
    judged: dict[str, object]  # judge_symmetry's verdict on the declared symmetry
    order: int  # the symmetry the model records
    scored_order: int  # the symmetry yaw is scored modulo
    # Per crop: where the hand truly went (x, y, z) sent over its registered frame at scan
    # time, the spot a later estimate's hand should reach once moved with the object.
    reached_m: tuple[tuple[float, float, float], ...]
    servo_h: float  # the servo template's camera height


def scan_object(sim: SimRobot, name: str, *, seed: int, cache_dir: Path) -> tuple[Robot, Scanned]:
    """The robot's own basic scan of the object at the scan spot (moc.scan.basic: it
    calibrates first, once per robot, and the operator puts the object down as precisely as
    the profile has it); the robot as it sees itself from then on and the object's crops,
    symmetry and servo template. sim is the simulated robot, for the truth."""
    from moc.robot.calibrated import calibrated, sent_pose
    from moc.scan.basic import scan_object as robot_scan
    from moc.scan.calibration import calibration_path, load_calibration
    from moc.tasks.heights import servo_height_m

    result = robot_scan(
        sim, sim.operator, name, kind="basic", seed=seed, calibration_cache_dir=cache_dir
    )
    model = result.model
    robot = calibrated(sim, load_calibration(calibration_path(cache_dir, sim.identity)).camera)
    inst = sim.operator.instance(name)
    crops = sorted(model.registration, key=lambda c: c.height_m)
    judged = judge_symmetry(sim, inst, crops[0])
    order = crops[0].rotational_symmetry
    truth = SimTruth(sim)
    reached = []
    for crop in crops:
        x_m, y_m = (float(v) for v in registered_frame(crop).position_m[:2])
        sent = sent_pose(robot, crane_pose(x_m, y_m, REACH_Z_M, 0.0))
        hand = truth.hand_pose_reached(sent).position_m
        reached.append((float(hand[0]), float(hand[1]), float(hand[2])))
    top = model.metadata.attributes.get("object_top_z_m")
    return robot, Scanned(
        inst=inst,
        top=float(top) if isinstance(top, int | float) else None,
        crops=crops,
        scan_T_object=sim.workcell.object_pose(inst),
        judged=judged,
        order=order,
        # A symmetry the object does not really have must not excuse flips: score raw.
        scored_order=order if judged["true"] in (None, True) else 1,
        servo_h=servo_height_m(robot, model),
        reached_m=tuple(reached),
    )
