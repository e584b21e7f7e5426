"""Realism benchmark: does the robot cope with a lab's world as well as with the ideal one?

Three parts, in one run:

1. First pick, lab vs ideal (8 objects x 5 placements). Per object a fresh robot of each
   profile scans it (`moc scan`, basic, calibrating first), then, 5 times, the operator puts it
   at a seeded placement (the same asked-for placements in both profiles; the lab operator
   puts it down within a few cm and tens of degrees of them) and the robot finds it and picks
   it with its top grasp (`moc pick`: no learning). Success is the simulator's truth (the
   object hangs in the closed gripper). The pick's servo estimate is scored against the truth
   too (mm, the registered frame's position).
2. Another robot (lab): a second lab robot with its own drawn errors calibrates itself
   (`moc calibrate`) and picks the same object with the first lab robot's model at the same
   placements: the cross-robot position error against the same-robot one.
3. Calibration (>= 20 lab robot seeds): each robot calibrates with its own careless operator;
   success is a calibration that finishes and whose result is good enough to pick with,
   scored against the truth (moc.sim.scoring): the gripper sent where the camera sees a
   point misses it by at most TOLERANCE_MM (median), the IR and the camera put a table point
   within IR_TOLERANCE_MM of each other (median), the lens is within LENS_* of the truth.

A failed scan or detection scores 0 for each of its picks and is listed with its reason.

    MOC_YCB_DIR=../shared/assets/ycb PYTHONPATH=src .venv/bin/python benchmarks/realism.py \
        [--objects 8] [--placements 5] [--calibration-seeds 20] [--workers 2] [--quick]

Writes benchmarks/results/realism.json.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from common import Stopwatch, machine_info, one_thread_per_worker, results_path, write_results

RESULTS = results_path("realism")
PROFILES = ("lab", "ideal")
# Robot seeds: the scanning lab robot of object i is LAB_SEED0 + i, the other lab robot
# CROSS_SEED0 + i, the calibration robots CALIBRATION_SEED0 + k (all different robots). These
# are the test split; the dev split (robot seeds 1-8 (1-5 in the tests), 101-108, 201-220)
# is what development looked at. Placements too: PLACEMENT_SEED0 + (0 for test, 50000 dev).
SEEDS = {  # split: (LAB_SEED0, CROSS_SEED0, CALIBRATION_SEED0)
    "test": (401, 501, 301),
    "dev": (1, 101, 201),
}
PLACEMENT_SEED0 = 5000  # placement p of object i: seed PLACEMENT_SEED0 + 100 * i + p
DEV_PLACEMENT_SHIFT = 50000
# What a calibration good enough to pick with is (against the truth).
TOLERANCE_MM = 3.0  # median miss of the gripper sent where the calibrated camera says
# Median distance between where the IR and the camera put a table point: the IR and the
# camera of a lab robot with its arm's joint errors disagree by ~1-2 mm even with the IR's
# true mount known (their views are taken in different arm poses).
IR_TOLERANCE_MM = 2.5
LENS_FOCAL = 0.01  # relative focal-length error
LENS_DISTORTION_PX = 1.5  # worst distortion error inside the board's reach


def object_names(count: int) -> list[str]:
    """YCB objects first (MOC_YCB_DIR, else the packaged ones), then procedural seeds."""
    from moc.sim.ycb import available_ycb_objects

    ycb = [f"ycb:{n}" for n in available_ycb_objects()]
    return (ycb + [f"proc:{i}" for i in range(max(0, count - len(ycb)))])[:count]


def _options(profile: str, robot_seed: int) -> dict[str, str]:
    return {"realism": profile, "robot_seed": str(robot_seed)}


def _pick(model: Path, seed: int, options: dict[str, str]) -> dict[str, Any]:
    """One `moc pick`: success by the truth, the servo's error; a failure keeps its reason."""
    from moc.errors import MocError
    from moc.jobs.pick import pick_job

    try:
        report = pick_job(model_path=model, seed=seed, robot_options=options)
    except MocError as error:
        return {"seed": seed, "success": False, "reason": f"{type(error).__name__}: {error}"}
    located = report.truth_localization
    pos = located.get("truth_pos_err_mm") if isinstance(located, dict) else None
    return {
        "seed": seed,
        "success": bool(report.truth_held is True),
        "said": report.success,
        "outcome": str(report.outcome),
        "grasp": report.grasp["index"],
        "finger_gap_m": report.grasp["finger_gap_m"],
        "pos_err_mm": pos,
        "servo_error": report.evidence.get("servo_error"),  # why it was not found
        "reason": None if report.truth_held is True else _pick_failure(report.outcome),
    }


def _pick_failure(outcome: Any) -> str:
    """Why a pick the truth says failed: the robot's outcome; a pick the robot judged a
    success that the simulator saw drop (or never lift) says so."""
    if str(outcome) == "success":
        return "pick: the robot said success, the object was not held"
    return f"pick: {outcome}"


def _scan(name: str, out: Path, seed: int, options: dict[str, str]) -> dict[str, Any]:
    """One `moc scan` (basic); the model folder at out, or the reason it failed."""
    from moc.errors import MocError
    from moc.jobs.scan import scan_job

    t0 = time.perf_counter()
    try:
        report = scan_job(object_name=name, kind="basic", out=out, seed=seed, robot_options=options)
    except MocError as error:
        return {"ok": False, "reason": f"scan: {type(error).__name__}: {error}"}
    summary: dict[str, Any] = dict(report.summary)
    return {
        "ok": True,
        "robot_time_s": summary["robot_time_s"],
        "calibration_robot_s": summary["phases"].get("calibration"),
        "grasp_proposals": summary["grasp_proposals"],
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def run_object(task: tuple[int, str, int, str]) -> dict[str, Any]:
    """Scan and pick one object in both profiles, then on a second lab robot (in a worker)."""
    from moc.errors import MocError
    from moc.jobs.calibrate import calibrate_job

    index, name, placements, split = task
    lab_seed0, cross_seed0, _ = SEEDS[split]
    first = PLACEMENT_SEED0 + (DEV_PLACEMENT_SHIFT if split == "dev" else 0)
    t0 = time.perf_counter()
    seeds = [first + 100 * index + p for p in range(placements)]
    out: dict[str, Any] = {"object": name, "index": index, "placements": seeds}
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["MOC_CACHE_DIR"] = str(Path(tmp) / "cache")  # calibrations of this worker
        for profile in PROFILES:
            options = _options(profile, lab_seed0 + index if profile == "lab" else 0)
            model = Path(tmp) / profile / "model"
            scan = _scan(name, model, index, options)
            picks = [_pick(model, s, options) for s in seeds] if scan["ok"] else []
            out[profile] = {"robot": options, "scan": scan, "picks": picks}
        cross = _options("lab", cross_seed0 + index)
        entry: dict[str, Any] = {"robot": cross, "picks": []}
        try:
            entry["calibration"] = calibrate_job(robot_options=cross).to_dict()
        except MocError as error:
            entry["calibration_error"] = f"{type(error).__name__}: {error}"
        if out["lab"]["scan"]["ok"]:
            entry["picks"] = [_pick(Path(tmp) / "lab" / "model", s, cross) for s in seeds]
        out["cross"] = entry
    out["seconds"] = round(time.perf_counter() - t0, 1)
    return out


def _scored(robot: Any, cal: Any) -> dict[str, Any]:
    """A finished calibration against the robot's drawn truth: the figures and the checks."""
    from moc.sim.scoring import gripper_vs_camera_mm, lens_errors, range_vs_camera_mm

    camera = cal.camera
    lens = lens_errors(robot, camera)
    camera_mm = float(np.median(gripper_vs_camera_mm(robot, camera)))

    def ir_mm(xy: tuple[float, float] | None) -> float:
        errors = range_vs_camera_mm(
            robot,
            camera,
            xy_offset_m=xy,
            range_offset_m=cal.range_offset_m,
            table_z_m=cal.table_z_camera_m,
        )
        return float(np.median(errors))

    ir_cal_mm, ir_raw_mm = ir_mm(cal.range_xy_offset_m), ir_mm(None)
    checks = {
        "camera_to_gripper": camera_mm <= TOLERANCE_MM,
        "ir_to_camera": ir_cal_mm <= IR_TOLERANCE_MM,
        "focal": lens.focal <= LENS_FOCAL,
        "distortion": lens.distortion_px <= LENS_DISTORTION_PX,
    }
    failed = [k for k, ok in checks.items() if not ok]
    return {
        "success": not failed,
        "reason": None if not failed else "out of tolerance: " + ", ".join(failed),
        "camera_to_gripper_mm": round(camera_mm, 2),
        "ir_to_camera_mm": round(ir_cal_mm, 2),
        "ir_to_camera_uncorrected_mm": round(ir_raw_mm, 2),
        "focal_error": round(lens.focal, 5),
        "distortion_px": round(lens.distortion_px, 3),
    }


def run_calibration(robot_seed: int) -> dict[str, Any]:
    """One lab robot calibrates itself with its operator; scored against the truth."""
    from moc.errors import MocError
    from moc.scan.self_calibration import calibrate
    from moc.sim.config import SimConfig
    from moc.sim.robot import SimRobot

    t0 = time.perf_counter()
    row: dict[str, Any] = {"robot_seed": robot_seed}
    with SimRobot(SimConfig(realism="lab", robot_seed=robot_seed, seed=robot_seed)) as robot:
        row["table_surface"] = robot.workcell.imperfections.table_surface
        try:
            cal = calibrate(robot, robot_id=robot.identity, operator=robot.operator)
        except MocError as error:
            row.update(success=False, reason=f"{type(error).__name__}: {error}")
            return row
        row.update(_scored(robot, cal))
    row.update(
        robot_time_s=round(cal.robot_time_s, 1),
        human_time_s=round(cal.human_time_s, 1),
        wall_s=round(time.perf_counter() - t0, 1),
    )
    return row


def _pool_map(workers: int, function: Any, tasks: list[Any], label: str) -> list[dict[str, Any]]:
    """function over tasks in workers processes (spawned), progress on stderr, task order."""
    rows: list[dict[str, Any]] = []
    with mp.get_context("spawn").Pool(workers) as pool:
        for row in pool.imap(function, tasks):
            rows.append(row)
            print(f"  {label} {len(rows)}/{len(tasks)}", file=sys.stderr, flush=True)
    return rows


def _rate(picks: list[dict[str, Any]], placements: int) -> float:
    """Success fraction over the placements asked for (a missing pick scores 0)."""
    return sum(bool(p["success"]) for p in picks) / placements


def _median(values: list[float]) -> float | None:
    return round(float(np.median(values)), 2) if values else None


def _errors(rows: list[dict[str, Any]], key: str) -> list[float]:
    return [
        float(p["pos_err_mm"])
        for r in rows
        for p in (r[key]["picks"] if key in r else [])
        if p.get("pos_err_mm") is not None
    ]


def per_object(rows: list[dict[str, Any]], placements: int) -> list[dict[str, Any]]:
    """Each object's success and position error per condition, and why anything failed."""
    table = []
    for r in rows:
        entry: dict[str, Any] = {"object": r["object"]}
        for key in ("lab", "ideal", "cross"):
            picks = r[key]["picks"]
            errors = [p["pos_err_mm"] for p in picks if p.get("pos_err_mm") is not None]
            entry[key] = {
                "success": round(_rate(picks, placements), 3),
                "pos_err_mm_median": _median(errors),
                "failures": [p["reason"] for p in picks if not p["success"]],
            }
            scan = r[key].get("scan")
            if scan is not None and not scan["ok"]:
                entry[key]["failures"] = [scan["reason"]] * placements
        table.append(entry)
    return table


def make_summary(
    rows: list[dict[str, Any]], cal_rows: list[dict[str, Any]], placements: int
) -> dict[str, Any]:
    """The headline (lab) numbers, the ideal ablation beside them, the calibration's."""
    objects = per_object(rows, placements)

    def mean_success(key: str) -> float:
        return round(float(np.mean([o[key]["success"] for o in objects])), 3)

    lab, ideal = mean_success("lab"), mean_success("ideal")
    same, cross = _median(_errors(rows, "lab")), _median(_errors(rows, "cross"))
    ok = [c for c in cal_rows if c["success"]]
    return {
        "profile": "lab (headline); ideal beside it as the ablation",
        "objects": len(rows),
        "placements": placements,
        "first_pick_success_lab": lab,
        "first_pick_success_ideal": ideal,
        "first_pick_lab_minus_ideal": round(lab - ideal, 3),
        "first_pick_goal_met": abs(lab - ideal) <= 0.05,
        "first_pick_success_cross_robot": mean_success("cross"),
        "same_robot_pos_mm_median": same,
        "cross_robot_pos_mm_median": cross,
        "ideal_pos_mm_median": _median(_errors(rows, "ideal")),
        "cross_robot_goal_met": None if same is None or cross is None else cross - same <= 2.0,
        "calibration_success_fraction": round(len(ok) / len(cal_rows), 3) if cal_rows else None,
        "calibration_seeds": len(cal_rows),
        "calibration_goal_met": bool(cal_rows) and len(cal_rows) >= 20 and len(ok) == len(cal_rows),
        "calibration_robot_time_s_median": _median([c["robot_time_s"] for c in ok]),
        "calibration_human_time_s_median": _median([c["human_time_s"] for c in ok]),
        "statistic": "success: mean over objects of the fraction of its placements picked "
        "(a failed scan or detection scores 0); position: median over every pick's servo",
    }


def print_report(
    objects: list[dict[str, Any]], cal_rows: list[dict[str, Any]], summary: dict[str, Any]
) -> None:
    """Per object: success and median position error in each condition; the calibrations."""
    print(f"{'object':28s} {'lab':>5s} {'ideal':>5s} {'cross':>5s}   pos mm: lab / ideal / cross")
    for o in objects:
        cells = " ".join(f"{o[k]['success']:>5.2f}" for k in ("lab", "ideal", "cross"))
        pos = " / ".join(str(o[k]["pos_err_mm_median"]) for k in ("lab", "ideal", "cross"))
        print(f"{o['object']:28s} {cells}   {pos}")
    print(
        f"{'robot':>6s} {'ok':>3s} {'cam mm':>7s} {'IR mm':>6s} {'IR raw':>6s} {'focal':>7s} {'dist px':>7s}"
    )
    for c in cal_rows:
        if "camera_to_gripper_mm" not in c:
            print(f"{c['robot_seed']:>6d}  no  {c['reason']}")
            continue
        print(
            f"{c['robot_seed']:>6d} {'yes' if c['success'] else 'no':>3s} "
            f"{c['camera_to_gripper_mm']:>7.2f} {c['ir_to_camera_mm']:>6.2f} "
            f"{c['ir_to_camera_uncorrected_mm']:>6.2f} {c['focal_error']:>7.4f} {c['distortion_px']:>7.2f}"
        )
    print(json.dumps(summary))


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print tables, write benchmarks/results/realism.json."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=8)
    parser.add_argument("--placements", type=int, default=5)
    parser.add_argument("--calibration-seeds", type=int, default=20)
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--quick", action="store_true", help="2 objects, 2 placements, 3 seeds")
    parser.add_argument(
        "--split", choices=sorted(SEEDS), default="test", help="robot and placement seeds"
    )
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    count, placements, seeds = (
        (2, 2, 3) if args.quick else (args.objects, args.placements, args.calibration_seeds)
    )
    if min(count, placements, seeds) < 1:
        parser.error("--objects, --placements and --calibration-seeds must be >= 1")
    one_thread_per_worker()
    lab_seed0, cross_seed0, cal_seed0 = SEEDS[args.split]
    wall = Stopwatch()
    names = object_names(count)
    cal_rows = _pool_map(
        args.workers, run_calibration, [cal_seed0 + k for k in range(seeds)], "calibration"
    )
    rows = _pool_map(
        args.workers,
        run_object,
        [(i, n, placements, args.split) for i, n in enumerate(names)],
        "object",
    )
    summary = make_summary(rows, cal_rows, placements)
    objects = per_object(rows, placements)
    result = {
        "summary": summary,
        "per_object": objects,
        "calibrations": cal_rows,
        "runs": rows,
        "setup": {
            "profiles": list(PROFILES),
            "robot_seeds": {
                "lab_scanner": f"{lab_seed0} + object index",
                "lab_other": f"{cross_seed0} + object index",
                "calibration": f"{cal_seed0}..{cal_seed0 + seeds - 1}",
                "ideal": 0,
            },
            "split": args.split,
            "placement_seeds": f"{rows[0]['placements'][0] if rows else None} + 100 * object "
            "index + placement",
            "tolerances": {
                "camera_to_gripper_median_mm": TOLERANCE_MM,
                "ir_to_camera_median_mm": IR_TOLERANCE_MM,
                "focal": LENS_FOCAL,
                "distortion_px": LENS_DISTORTION_PX,
            },
            "quick": args.quick,
        },
        "machine": machine_info("platform", "cpus", "load_average"),
        "wall_time_s": wall.wall_time_s(),
    }
    write_results(args.out, result)
    print_report(objects, cal_rows, summary)
    print(f"wall {result['wall_time_s']} s -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
