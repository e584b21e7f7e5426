"""Localization benchmark: position and yaw error after visual servoing, ≥ 30 objects × 10 placements.

Per object (YCB from $MOC_YCB_DIR when set, else the packaged six, plus procedural objects):
the robot scans it with its own basic scan (moc.scan.basic: the first scan calibrates the
robot; the operator puts the object on the scan mark as precisely as the profile has it;
the model's 4 registration crops and its height map's top), and servos with the template
the pick would use (moc.tasks.heights.servo_height_m). Then, 10 times, the operator places
the object at a random pose in the workspace (uniform x, y, yaw) and the robot, looking
through the camera it calibrated, servos starting with the hand over the operator's mark
plus a uniform random offset of up to START_RADIUS_M (a stand-in for an object proposal's
centre). Errors are scored against the simulator's ground truth of the registered frame's
motion from the scan spot (never used by the robot; localization_parts.placement).

Baselines in the same run, on the same images:
- single-shot: the estimate after the first view, without servoing;
- reference search: the reference's 37 rotations × 3 scales (step 1.02), integer peaks,
  run on the final servo view; plus ablations on that view (no near-tie re-ranking, the
  previous re-rankings (by worst wedge within 0.03; by the colour image's NCC), no sub-pixel
  refinement, 72 coarse rotations, square support).

World profiles (--realism, both by default): the lab robot (LAB_ROBOT_SEED: its own drawn
errors) and the ideal one run the same procedure; the lab summary is the headline, the
ideal world's is beside it as ideal_ablation.

Symmetry: the robot decides each object's rotational symmetry from its own templates at
capture time (moc.perception.registration.detect_rotational_symmetry; the crops are centred
on the rotation centre). Yaw is scored modulo the symmetry the MODEL records: n-fold →
modulo 360/n, continuous → yaw not scored (counted apart). The raw, symmetry-blind yaw
errors are kept next to them. A declared symmetry is judged against the simulator: the
object is really turned by each allowed angle about the registered origin and rendered from
the template's camera and four oblique cameras; if any render differs from the unturned one
(masked NCC below GT_SYMMETRY_MIN_NCC), the declaration is wrong and that object's yaw is
scored symmetry-blind (its flips count as errors).

Usage: MUJOCO_GL=egl PYTHONPATH=src python benchmarks/localization.py [--quick] [--seed N]
       [--objects NAME_SUBSTRING ...] [--placements N] [--realism lab|ideal|both]
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing as mp
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from common import Stopwatch, machine_line, one_thread_per_worker, results_path, write_results
from localization_parts.methods import ABLATIONS
from localization_parts.placement import START_RADIUS_M, placement
from localization_parts.report import (
    ablation_summary,
    object_summary,
    print_object,
    print_summary,
    single_shot_summary,
    symmetry_summary,
)
from localization_parts.scan import objects, scan_object, select
from localization_parts.scoring import pct
from moc.perception.registration import Localizer
from moc.sim.config import SimConfig
from moc.sim.robot import SimRobot

RESULTS = results_path("localization")
LAB_ROBOT_SEED = 701  # the lab robot (apart from the other benchmarks' robot seeds)


_WORKER: dict[str, object] = {}


def _worker_init(profile: str, seed: int, cache_dir: str | None, cal_root: str) -> None:
    """One simulated robot per worker process (the same drawn robot in every worker), with
    its own calibration folder: its first scan calibrates it."""
    robot_seed = LAB_ROBOT_SEED if profile == "lab" else 0
    config = SimConfig(realism=profile, robot_seed=robot_seed, seed=seed)
    _WORKER["sim"] = SimRobot(dataclasses.replace(config, cache_dir=cache_dir or config.cache_dir))
    _WORKER["cal"] = tempfile.mkdtemp(prefix="worker-", dir=cal_root)
    _WORKER["localizers"] = {k: Localizer(c) for k, c in ABLATIONS.items()}


def run_object(
    task: tuple[int, str, int, int],
) -> tuple[dict[str, object], list[dict[str, object]]]:
    """Scan one object and servo to it at its placements (in a worker): (summary, rows)."""
    index, name, seed, placements = task
    sim = _WORKER["sim"]
    assert isinstance(sim, SimRobot)
    localizers = _WORKER["localizers"]
    assert isinstance(localizers, dict)
    rng = np.random.default_rng([seed, index])  # the same placements whatever the workers
    t_obj = time.perf_counter()
    robot, scanned = scan_object(sim, name, seed=seed, cache_dir=Path(str(_WORKER["cal"])))
    rows = [placement(robot, sim, rng, name, p, scanned, localizers) for p in range(placements)]
    summary = object_summary(name, scanned, rows)
    print_object(summary, scanned, time.perf_counter() - t_obj)
    sim.operator.remove_object(name)
    return summary, rows


def run(args: argparse.Namespace, profile: str) -> dict[str, object]:
    """Run the benchmark in one world profile over --workers processes; its document."""
    names = select(objects(args.quick, args.seed), args.objects)
    placements = 3 if args.quick else args.placements
    tasks = [(i, n, args.seed, placements) for i, n in enumerate(names)]
    clock = Stopwatch()
    one_thread_per_worker()
    context = mp.get_context("spawn")
    with tempfile.TemporaryDirectory() as cal_root:
        init = (profile, args.seed, args.cache_dir, cal_root)
        with context.Pool(args.workers, initializer=_worker_init, initargs=init) as pool:
            done = pool.map(run_object, tasks, chunksize=1)
    per_object = [summary for summary, _ in done]
    rows = [row for _, object_rows in done for row in object_rows]
    doc = assemble(rows, per_object, names, args, clock.s(), profile)
    doc["robot"] = {
        "realism": profile,
        "robot_seed": LAB_ROBOT_SEED if profile == "lab" else 0,
        "note": "one simulated robot per worker, the same drawn one; each calibrates itself",
    }
    return doc


def assemble(
    rows: list[dict[str, object]],
    per_object: list[dict[str, object]],
    names: list[str],
    args: argparse.Namespace,
    wall_s: float,
    profile: str,
) -> dict[str, object]:
    """The results document with its summary."""
    ok = [r for r in rows if "pos_err_mm" in r]
    pos = [float(r["pos_err_mm"]) for r in ok]  # type: ignore[arg-type]
    # Yaw modulo the model's (judged-true) symmetry; None = continuous, not scored.
    yaw = [float(r["yaw_err_deg"]) for r in ok if r["yaw_err_deg"] is not None]  # type: ignore[arg-type]
    yaw_raw = [float(r["yaw_err_deg_raw"]) for r in ok]  # type: ignore[arg-type]
    fails = [r for r in rows if "pos_err_mm" not in r]
    # Failed placements count as misses at infinite error in the percentiles.
    pos_all = pos + [float("inf")] * len(fails)
    yaw_all = yaw + [float("inf")] * len(fails)
    yaw_raw_all = yaw_raw + [float("inf")] * len(fails)

    def pct_all(values: list[float], q: float) -> float:
        return float(np.percentile(np.asarray(values), q)) if values else float("nan")

    ablation = ablation_summary(ok)
    summary = {
        "profile": profile,
        "command": "benchmarks/localization.py " + " ".join(sys.argv[1:]),
        "objects": len(names),
        "placements": len(rows),
        "failures": len(fails),
        "yaw_scoring": "yaw error modulo the rotational symmetry the model records (detected "
        "by the robot from its templates), n-fold: modulo 360/n, continuous: not scored; a "
        "symmetry the simulator judges false is scored symmetry-blind. *_raw: symmetry-blind.",
        "pos_err_mm_median": pct_all(pos_all, 50),
        "pos_err_mm_p95": pct_all(pos_all, 95),
        "yaw_err_deg_median": pct_all(yaw_all, 50),
        "yaw_err_deg_p95": pct_all(yaw_all, 95),
        "yaw_scored_placements": len(yaw),
        "yaw_undefined_placements": sum(r["yaw_err_deg"] is None for r in ok),
        "yaw_err_deg_raw_median": pct_all(yaw_raw_all, 50),
        "yaw_err_deg_raw_p95": pct_all(yaw_raw_all, 95),
        "flips_over_90deg_raw": sum(v > 90.0 for v in yaw_raw),
        "flips_over_90deg_scored": sum(v > 90.0 for v in yaw),
        "symmetry": symmetry_summary(per_object),
        "servo_iterations_median": pct([float(r["iterations"]) for r in ok], 50),  # type: ignore[arg-type]
        "servo_iterations_max": max((int(r["iterations"]) for r in ok), default=0),  # type: ignore[call-overload]
        "converged_fraction": (sum(bool(r["converged"]) for r in ok) / len(ok)) if ok else 0.0,
        "servo_robot_time_s_median": pct([float(r["robot_time_s"]) for r in ok], 50),  # type: ignore[arg-type]
        "servo_wall_time_s_median": pct([float(r["wall_time_s"]) for r in ok], 50),  # type: ignore[arg-type]
        "baseline_single_shot": single_shot_summary(ok),
        "final_view_ablation": ablation,
        "start": f"hand over the operator's placement mark + uniform offset within {START_RADIUS_M} m",
        "targets": {
            "pos_err_mm_median": 2,
            "pos_err_mm_p95": 5,
            "yaw_err_deg_median": 2,
            "yaw_err_deg_p95": 5,
        },
        "seed": args.seed,
        "quick": args.quick,
        "machine": machine_line(),
        "wall_time_s": wall_s,
        "ycb_dir": os.environ.get("MOC_YCB_DIR", "(packaged six)"),
    }
    return {"summary": summary, "per_object": per_object, "placements": rows}


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The command line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="6 objects × 3 placements")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--placements", type=int, default=10)
    parser.add_argument(
        "--objects", nargs="*", default=None, help="only objects whose name contains one of these"
    )
    parser.add_argument("--cache-dir", default=None)
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument(
        "--realism",
        choices=("lab", "ideal", "both"),
        default="both",
        help="world profile; both: lab (the headline summary) and ideal beside it",
    )
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    args = parse_args(argv)
    profiles = ("lab", "ideal") if args.realism == "both" else (args.realism,)
    docs = {p: run(args, p) for p in profiles}
    doc = {**docs[profiles[0]], **{f"{p}_ablation": d for p, d in docs.items() if p != profiles[0]}}
    for profile, d in docs.items():
        s = d["summary"]
        assert isinstance(s, dict)
        print(f"== {profile}")
        print_summary(s)
    write_results(args.out, doc, indent=1, default=float)
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
