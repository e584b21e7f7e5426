"""Grasp-learning benchmark: pick success before and after learning, per object and algorithm.

For each object (YCB found in MOC_YCB_DIR, else the packaged ones, then procedural ones) a
fresh simulated robot scans it (basic scan; in each world profile of --realism: a lab robot
of its own per object, seed LAB_ROBOT_SEED0 + index, looking through the camera it
calibrated, and the ideal one beside it), the operator puts it at a seeded pose, and the
robot finds it with the model's detector. The scan's proposals are narrowed to the grasps
whose open fingers come down beside the object, for each of Baxter's finger slots that fits
(moc.tasks.fingers.fit_grasps). Then, on the same placement for every algorithm:
- before: 10 picks with the top proposal (proposal 0: the best-fitting slot's best);
- learning: moc.tasks.grasping.learn_with_model with each algorithm (budget --budget, 50 by
  default), from the same model with no attempts, one finger slot at a time (the operator
  moves the fingers, human time, after 8 tries that lift nothing);
- after: 10 picks with the grasp that learning settled on (best_grasp_index).
A pick's success is the simulator's truth (Workcell.in_hand: the object hangs in the closed
gripper, off the table); the robot's own verdict (finger opening after a lift and a shake,
then a look with the camera) is scored against it as the self-labelling accuracy.
Successful picks are put back down by the robot, failures are reset by the operator (human
time). An object counts as liftable when any try on it, by any algorithm or before
learning, truly lifted it.

    MOC_YCB_DIR=../shared/assets/ycb MUJOCO_GL=egl PYTHONPATH=src \
        .venv/bin/python benchmarks/grasp_learning.py [--objects 32] [--only NAME ...] [--quick]

Writes benchmarks/results/grasp_learning.json.
"""

from __future__ import annotations

import argparse
import dataclasses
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

RESULTS = results_path("grasp_learning")
ALGORITHMS = ("pcb", "thompson", "probably-good")
OURS = "probably-good"
TRIES = 10
# Lab robot of object i: robot seed LAB_ROBOT_SEED0 + i (apart from benchmarks/realism.py's).
LAB_ROBOT_SEED0 = 601


def object_names(count: int) -> list[str]:
    """YCB objects first, then procedural seeds 0, 1, ..."""
    from moc.sim.ycb import available_ycb_objects

    ycb = [f"ycb:{n}" for n in available_ycb_objects()]
    return (ycb + [f"proc:{i}" for i in range(max(0, count - len(ycb)))])[:count]


def _try(
    robot: Any, sim: Any, model: Any, name: str, start: tuple[float, float], index: int
) -> dict[str, Any]:
    """One pick with proposal index by robot (as it sees itself) on sim (the truth): the
    robot's verdict, the truth, then the table made ready."""
    from moc.tasks.grasping import pick_with_model
    from moc.tasks.place import put_back

    instance = sim.operator.instance(name)
    result, servo = pick_with_model(robot, sim.operator, model, start, index)
    held = sim.workcell.in_hand(instance)
    if result.success and servo is not None:
        put_back(robot, result, servo, model)
    robot.open_gripper()
    sim.operator.reset_object(name)  # the same known pose for the next try
    return {"said": result.success, "truth": bool(held), "outcome": result.outcome}


def _learn(
    robot: Any,
    sim: Any,
    model: Any,
    name: str,
    start: tuple[float, float],
    algorithm: str,
    budget: int,
    seed: int,
    tries: int,
) -> dict[str, Any]:
    """One algorithm learns from the model with no attempts, then tries its grasp tries times."""
    from moc.tasks.grasping import learn_with_model
    from moc.tasks.learn import best_grasp_index

    sim.operator.reset_object(name)
    checks: list[dict[str, Any]] = []
    instance = sim.operator.instance(name)

    def check(number: int, result: Any) -> None:
        checks.append({"said": result.success, "truth": bool(sim.workcell.in_hand(instance))})

    learned = learn_with_model(
        robot,
        sim.operator,
        model,
        name,
        start,
        algorithm=algorithm,
        budget=budget,
        seed=seed,
        on_attempt=check,
    )
    grasp = best_grasp_index(learned.model)
    after = [_try(robot, sim, learned.model, name, start, grasp) for _ in range(tries)]
    return {
        "attempts": learned.attempts,
        "not_localized": learned.not_localized,
        "robot_time_s": round(learned.robot_time_s, 1),
        "human_time_s": round(learned.human_time_s, 1),
        "state": learned.state,
        "grasp": grasp,
        "learning_checks": checks,
        "after": after,
    }


def run_object(task: tuple[int, str, int, int, bool, str]) -> dict[str, Any]:
    """Scan one object, then before / learning / after for every algorithm (in a worker)."""
    from moc.errors import MocError
    from moc.jobs.common import calibrated_station, place_and_detect
    from moc.model import GraspData
    from moc.robot import open_station
    from moc.scan.basic import scan_object
    from moc.sim.config import SimConfig
    from moc.tasks.fingers import finger_groups, fit_grasps, slot_for_gap

    index, name, seed, budget, quick, profile = task
    t0 = time.perf_counter()
    out: dict[str, Any] = {"object": name, "index": index}
    # In the lab each object has its own robot, with its own drawn errors.
    robot_seed = LAB_ROBOT_SEED0 + index if profile == "lab" else 0
    out["robot_seed"] = robot_seed
    with tempfile.TemporaryDirectory() as cache:
        config = SimConfig(realism=profile, robot_seed=robot_seed, seed=seed, cache_dir=cache)
        station = open_station("sim", config=config)
        sim: Any = station.robot  # the SimRobot: its workcell is the truth of each try
        try:
            scan = scan_object(
                sim,
                sim.operator,
                name,
                kind="basic",
                seed=seed,
                calibration_cache_dir=Path(cache) / "cal",
            )
            model = dataclasses.replace(
                scan.model, grasps=GraspData(proposals=scan.model.grasps.proposals)
            )
            # From here the robot looks through the camera its scan calibrated.
            station = calibrated_station(station, Path(cache) / "cal")
            robot: Any = station.robot
            rng = np.random.default_rng([seed, index])
            # The scan left the object on its spot: the operator takes it off, so that the
            # robot's survey of the table is bare (else the spot it leaves is a change too,
            # and the robot may go for that).
            station.operator.remove_object(name)
            start = place_and_detect(station, model, name, rng)
            model = fit_grasps(robot, model)
            out["finger_slots"] = [slot_for_gap(robot, gap) for gap, _ in finger_groups(model)]
            tries = 3 if quick else TRIES
            before = [_try(robot, sim, model, name, start, 0) for _ in range(tries)]
            out["before"] = before
            out["algorithms"] = {
                a: _learn(robot, sim, model, name, start, a, budget, seed, tries)
                for a in ALGORITHMS
            }
        except MocError as error:
            out["error"] = f"{type(error).__name__}: {error}"[:300]
        finally:
            station.close()
    out["seconds"] = round(time.perf_counter() - t0, 1)
    return out


def _agreement(tries: list[dict[str, Any]]) -> float | None:
    """The fraction of tries whose robot verdict matches the simulator's truth."""
    return round(sum(t["said"] == t["truth"] for t in tries) / len(tries), 4) if tries else None


def _rate(tries: list[dict[str, Any]]) -> float | None:
    return round(sum(t["truth"] for t in tries) / len(tries), 3) if tries else None


def every_try(row: dict[str, Any]) -> list[dict[str, Any]]:
    """Every pick on one object: before learning, and each algorithm's after and learning checks."""
    return row["before"] + [
        t for a in row["algorithms"].values() for t in a["after"] + a["learning_checks"]
    ]


def run_objects(args: argparse.Namespace, tasks: list[tuple[Any, ...]]) -> list[dict[str, Any]]:
    """run_object of every task in --workers processes (progress on stderr), by index."""
    rows: list[dict[str, Any]] = []
    with mp.get_context("spawn").Pool(args.workers) as pool:
        for row in pool.imap_unordered(run_object, tasks):
            rows.append(row)
            print(
                f"  {len(rows)}/{len(tasks)} {row['object']} ({row['seconds']} s)",
                file=sys.stderr,
                flush=True,
            )
    rows.sort(key=lambda r: r["index"])
    return rows


def object_summary(r: dict[str, Any]) -> dict[str, Any]:
    """One object: success before, after each algorithm's learning, self-labelling accuracy."""
    tries = every_try(r)
    return {
        "object": r["object"],
        "before_success": _rate(r["before"]),
        "liftable": any(t["truth"] for t in tries),
        "finger_slots": r.get("finger_slots"),
        "selflabel_accuracy": _agreement(tries),
        "selflabel_tries": len(tries),
        **{
            name: {
                "after_success": _rate(a["after"]),
                "attempts": a["attempts"],
                "not_localized": a["not_localized"],
                "robot_time_s": a["robot_time_s"],
                "human_time_s": a["human_time_s"],
                "state": a["state"],
            }
            for name, a in r["algorithms"].items()
        },
    }


def algorithm_summary(per_object: list[dict[str, Any]], name: str) -> dict[str, Any]:
    """One algorithm over the objects: mean and worst success after, attempts, robot time."""
    after = [o[name]["after_success"] for o in per_object]
    return {
        "after_success": round(float(np.mean(after)), 3) if after else None,
        "min_after_success": min(after) if after else None,
        "learning_attempts_mean": round(
            float(np.mean([o[name]["attempts"] for o in per_object])), 2
        )
        if per_object
        else None,
        "robot_time_s_mean": round(float(np.mean([o[name]["robot_time_s"] for o in per_object])), 1)
        if per_object
        else None,
        "zero_after_but_liftable": [
            o["object"] for o in per_object if o[name]["after_success"] == 0 and o["liftable"]
        ],
    }


def make_summary(
    args: argparse.Namespace,
    rows: list[dict[str, Any]],
    per_object: list[dict[str, Any]],
    by_algorithm: dict[str, dict[str, Any]],
    labels: list[dict[str, Any]],
) -> dict[str, Any]:
    """Ours (OURS) before and after learning, against Thompson sampling; self-labelling."""
    ours = by_algorithm[OURS]
    same = [o for o in per_object if o[OURS]["after_success"] == o["thompson"]["after_success"]]
    return {
        "objects": len(per_object),
        "before_success": round(float(np.mean([o["before_success"] for o in per_object])), 3)
        if per_object
        else None,
        "after_success": ours["after_success"],
        "min_after_success": ours["min_after_success"],
        "learning_attempts_mean": ours["learning_attempts_mean"],
        "thompson_learning_attempts_mean": by_algorithm["thompson"]["learning_attempts_mean"],
        "thompson_after_success": by_algorithm["thompson"]["after_success"],
        "selflabel_accuracy": _agreement(labels),
        "selflabel_tries": len(labels),
        "algorithm": OURS,
        "zero_after_but_liftable": ours["zero_after_but_liftable"],
        "failed_objects": [r["object"] for r in rows if "error" in r],
        # Attempts where ours and Thompson sampling end on the same success, object by object.
        "same_success_objects": len(same),
        "same_success_attempts_mean": {
            name: round(float(np.mean([o[name]["attempts"] for o in same])), 2) if same else None
            for name in (OURS, "thompson")
        },
        "after_success_standard_error": round(
            float(
                np.sqrt(
                    ours["after_success"]
                    * (1 - ours["after_success"])
                    / ((3 if args.quick else TRIES) * len(per_object))
                )
            ),
            3,
        )
        if per_object and ours["after_success"] is not None
        else None,
    }


def print_report(per_object: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    """Per object: success before, and after / attempts of each algorithm; the summary."""
    print(
        f"{'object':28s} {'before':>6s} "
        + " ".join(f"{a[:10]:>10s}" for a in ALGORITHMS)
        + "   (after success / attempts)"
    )
    for o in per_object:
        cells = " ".join(
            f"{o[a]['after_success']:>5.1f}/{o[a]['attempts']:<4d}" for a in ALGORITHMS
        )
        print(f"{o['object']:28s} {o['before_success']:>6.2f} {cells}")
    print(json.dumps(summary))


def measure(
    args: argparse.Namespace, names: list[str], budget: int, profile: str
) -> dict[str, Any]:
    """Every object in one world profile: the summary, per algorithm, per object, errors."""
    tasks = [(i, n, args.seed, budget, args.quick, profile) for i, n in enumerate(names)]
    rows = run_objects(args, tasks)
    ok = [r for r in rows if "error" not in r]
    per_object = [object_summary(r) for r in ok]
    labels = [t for r in ok for t in every_try(r)]
    by_algorithm = {name: algorithm_summary(per_object, name) for name in ALGORITHMS}
    return {
        "summary": {
            "profile": profile,
            **make_summary(args, rows, per_object, by_algorithm, labels),
        },
        "by_algorithm": by_algorithm,
        "per_object": per_object,
        "errors": {r["object"]: r["error"] for r in rows if "error" in r},
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print a table, write benchmarks/results/grasp_learning.json."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=30)
    parser.add_argument(
        "--only", nargs="+", metavar="NAME", help="these objects instead (e.g. ycb:014_lemon)"
    )
    parser.add_argument("--budget", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--quick", action="store_true", help="4 objects, budget 10, 3 tries")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument(
        "--realism",
        choices=("lab", "ideal", "both"),
        default="both",
        help="world profile; both: lab (the headline summary) and ideal beside it",
    )
    args = parser.parse_args(argv)
    count, budget = (4, 10) if args.quick else (args.objects, args.budget)
    if count < 1 or budget < 1:
        parser.error("--objects and --budget must be >= 1")
    names = list(args.only) if args.only else object_names(count)
    profiles = ("lab", "ideal") if args.realism == "both" else (args.realism,)
    one_thread_per_worker()
    wall = Stopwatch()
    measured = {p: measure(args, names, budget, p) for p in profiles}
    headline = measured[profiles[0]]
    result = {
        **headline,
        **{f"{p}_ablation": m for p, m in measured.items() if p != profiles[0]},
        "setup": {
            "budget": budget,
            "tries_before_and_after": 3 if args.quick else TRIES,
            "algorithms": list(ALGORITHMS),
            "profiles": list(profiles),
            "lab_robot_seeds": f"{LAB_ROBOT_SEED0} + object index (one robot per object)",
            "success": "simulator truth (Workcell.in_hand): the gripper is closed and the object "
            "hangs off the table, lifted over 3 cm, within 12 cm of the hand across",
            "selflabel": "the robot's verdict (finger opening after lift and shake, then the "
            "camera's look) vs that truth, over every try (before, learning, after)",
            "quick": args.quick,
            "seed": args.seed,
        },
        "machine": machine_info("platform", "cpus"),
        "wall_time_s": wall.wall_time_s(),
    }
    write_results(args.out, result)
    for profile, m in measured.items():
        print(f"== {profile}")
        print_report(m["per_object"], m["summary"])
    print(f"wall {result['wall_time_s']} s -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
