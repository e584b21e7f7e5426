"""Scan benchmark: robot time of moc's scan plan against the reference's plan, same model.

For each object (YCB + procedural) a fresh simulated robot calibrates itself, the operator
places the object, and the robot runs a basic and a minimal scan with each scan plan: moc's
own ("moc") and the reference system's stop-and-go procedure ("reference",
moc.scan.reference). Both run on the same simulated Baxter, so the same
moc.robot.TimeModel charges every move, stop, capture and IR reading of both; the model is
built and its build time measured. Writes benchmarks/results/scan.json.

The claim is the ratio of moc's plan to the reference plan measured in the same run
(summary: basic_vs_reference_plan, minimal_vs_reference_plan; goals ≤ 0.5 and ≤ 0.85),
over the scan proper (calibration excluded: it is per robot, cached, and the same in both
plans). The reference's measured robot times (REFERENCE.md "Scan": basic ≈ 23 min = 1380 s,
minimal ≈ 5.5 min = 330 s) say how well the model reproduces the reference plan
(reference_plan_basic_s, reference_plan_minimal_s); moc's modelled time against those
measured times (basic_vs_reference_measured) is context, not the claim.

Both profiles by default (--realism both): the lab world (each object scanned by its own lab
robot, robot seed = the object's seed) is the headline summary, the ideal world beside it
(ideal_ablation); every run records its profile.

Usage: python benchmarks/scan.py [--objects ycb:025_mug,proc:1,...] [--seed N] [--quick]
                                 [--plans moc,reference] [--realism lab|ideal|both] [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

from common import machine_info, results_path, write_results
from moc.model import write_model
from moc.robot.clock import TimeModel
from moc.scan.basic import scan_object
from moc.scan.data import SCAN_PLANS, ScanConfig
from moc.scan.reference_plan import ReferencePlanConfig
from moc.sim.config import SimConfig
from moc.sim.realism import REALISMS
from moc.sim.robot import SimRobot

REFERENCE_S = {"basic": 1380.0, "minimal": 330.0}
GOALS = {"basic": 0.5, "minimal": 0.85}  # moc's plan / the reference plan, at most
KINDS = ("basic", "minimal")
DEFAULT_OBJECTS = ("ycb:025_mug", "ycb:024_bowl", "ycb:031_spoon", "proc:1", "proc:2", "proc:3")
RESULTS = results_path("scan")
WITHOUT_CAL = "robot_time_without_calibration_s"
Row = dict[str, Any]  # one scan's record in the results


def notes() -> list[str]:
    """What the numbers are, with the robot-time model's constants as they ran."""
    model = ", ".join(f"{f.name}={getattr(TimeModel(), f.name):.4g}" for f in fields(TimeModel))
    ref = ReferencePlanConfig()
    return [
        "every scan calibrates from scratch (no cached calibration), so robot_time_s "
        "includes the calibration phase; the plan comparison excludes it (same in both plans, "
        "per robot and cached on a real one; the reference's 23 min excludes its calibration)",
        f"robot time comes from moc.robot.TimeModel ({model}; sources in docs/realism.md "
        "'Robot time') and Baxter's URDF joint speed limits (1.5 rad/s S0-E1, 4.0 rad/s "
        "W0-W2); a move's speed is Baxter's joint position speed ratio",
        f"the reference plan (moc.scan.reference_plan): {ref.view_count} stop-and-go crops "
        f"({ref.grid_walks} walks of a 3x3 grid {ref.grid_step_m * 100:.0f} cm apart, a "
        f"photospin of {ref.gears} gears at each position, one stop per crop) at speed ratio "
        f"{ref.cruise_speed}, 4 registration stops, an IR raster of {ref.raster_line_count} "
        f"lines {ref.raster_cell_m * 100:.0f} cm apart swept out and back at speed ratio "
        f"{ref.raster_speed} in {ref.raster_passes} passes, {ref.clearance_m * 100:.0f} cm "
        f"above the object's top, readings at {ref.rate_hz:.0f} Hz",
        "not charged to either plan: computation (the reference ran its detect step at ~2 Hz "
        "during the crops), human pauses (the reference's person set the raster height)",
    ]


def _one(
    name: str, kind: str, plan: str, seed: int, cache_dir: str, out_dir: Path, realism: str
) -> Row:
    # A lab robot per object (its own drawn errors); the ideal robot is every robot.
    config = SimConfig(cache_dir=cache_dir, seed=seed, realism=realism, robot_seed=seed)
    robot = SimRobot(config)
    try:
        result = scan_object(
            robot, robot.operator, name, kind=kind, seed=seed, config=ScanConfig(plan=plan)
        )
    finally:
        robot.workcell.close()
    write_start = time.perf_counter()
    write_model(result.model, out_dir / f"{name.replace(':', '_')}-{kind}-{plan}")
    write_s = time.perf_counter() - write_start
    data = result.data
    phases = {p: round(t.robot_time_s, 2) for p, t in data.phases.items()}
    return {
        "object": name,
        "kind": kind,
        "plan": plan,
        "robot_time_s": round(data.robot_time_s, 2),
        WITHOUT_CAL: round(data.robot_time_s - data.phases["calibration"].robot_time_s, 2),
        "human_time_s": round(data.human_time_s, 2),
        "phases_robot_s": phases,
        "wall_time_s": round(result.wall_time_s, 2),
        "scan_wall_time_s": round(result.wall_time_s - result.build_time_s, 2),
        "build_time_s": round(result.build_time_s, 2),
        "write_time_s": round(write_s, 2),
        "crops": len(result.model.crops),
        "crop_fallbacks": data.crop_fallbacks,
        "registration_crops": len(result.model.registration),
        "has_depth": result.model.depth is not None,
        "grasp_proposals": len(result.model.grasps.proposals),
        "reference_robot_time_s": REFERENCE_S[kind],
    }


def _rows(runs: list[Row], kind: str, plan: str) -> list[Row]:
    return [r for r in runs if r["kind"] == kind and r["plan"] == plan]


def phase_medians(runs: list[Row], plan: str) -> dict[str, dict[str, float]]:
    """Per scan kind, the median robot time of each phase of a plan over objects."""
    phase_names = sorted({p for r in runs for p in r["phases_robot_s"]})
    return {
        kind: {
            p: round(
                statistics.median(
                    float(r["phases_robot_s"].get(p, 0.0)) for r in _rows(runs, kind, plan)
                ),
                2,
            )
            for p in phase_names
        }
        for kind in KINDS
        if _rows(runs, kind, plan)
    }


def plan_comparison(runs: list[Row]) -> list[Row]:
    """Per object and kind: moc's plan and the reference plan (same seed) and their ratio."""
    out: list[Row] = []
    for mine in (r for r in runs if r["plan"] == "moc"):
        theirs = [
            r
            for r in runs
            if r["plan"] == "reference"
            and (r["object"], r["kind"]) == (mine["object"], mine["kind"])
        ]
        if not theirs:
            continue
        moc_s, ref_s = float(mine[WITHOUT_CAL]), float(theirs[0][WITHOUT_CAL])
        out.append(
            {
                "object": mine["object"],
                "kind": mine["kind"],
                "moc_plan_s": moc_s,
                "reference_plan_s": ref_s,
                "ratio": round(moc_s / ref_s, 3),
            }
        )
    return out


def _median(values: list[float]) -> float | None:
    return round(statistics.median(values), 3) if values else None


def make_summary(runs: list[Row], objects: int) -> Row:
    """Medians over objects: moc's plan, the reference plan, their ratio, wall and build time."""

    def med(kind: str, key: str, plan: str = "moc") -> float | None:
        return _median([float(r[key]) for r in _rows(runs, kind, plan)])

    def ratio(kind: str) -> float | None:
        return _median([float(c["ratio"]) for c in plan_comparison(runs) if c["kind"] == kind])

    def vs_measured(value: float | None, kind: str) -> float | None:
        return None if value is None else round(value / REFERENCE_S[kind], 3)

    moc_plan = [r for r in runs if r["plan"] == "moc"]
    summary: Row = {
        "basic_vs_reference_plan": ratio("basic"),
        "minimal_vs_reference_plan": ratio("minimal"),
        "reference_plan_basic_s": med("basic", WITHOUT_CAL, "reference"),
        "reference_plan_minimal_s": med("minimal", WITHOUT_CAL, "reference"),
        "reference_plan_basic_vs_measured": vs_measured(
            med("basic", WITHOUT_CAL, "reference"), "basic"
        ),
        "reference_plan_minimal_vs_measured": vs_measured(
            med("minimal", WITHOUT_CAL, "reference"), "minimal"
        ),
        "basic_robot_time_s": med("basic", "robot_time_s"),
        "minimal_robot_time_s": med("minimal", "robot_time_s"),
        "basic_robot_time_without_calibration_s": med("basic", WITHOUT_CAL),
        "minimal_robot_time_without_calibration_s": med("minimal", WITHOUT_CAL),
        "basic_wall_time_s": med("basic", "wall_time_s"),
        "minimal_wall_time_s": med("minimal", "wall_time_s"),
        "build_time_s": _median([float(r["build_time_s"]) for r in moc_plan]),
        "build_time_max_s": max((float(r["build_time_s"]) for r in moc_plan), default=None),
        "basic_vs_reference_measured": vs_measured(med("basic", WITHOUT_CAL), "basic"),
        "minimal_vs_reference_measured": vs_measured(med("minimal", WITHOUT_CAL), "minimal"),
        "objects": objects,
        "statistic": "median over objects (ratios: median of per-object ratios, same seed)",
    }
    for kind in KINDS:
        value = summary[f"{kind}_vs_reference_plan"]
        summary[f"{kind}_goal_met"] = None if value is None else value <= GOALS[kind]
    return summary


def _profile_runs(profile: str, objects: list[str], plans: list[str], seed: int) -> list[Row]:
    """Every object, kind and plan scanned in one profile, a line printed per scan."""
    runs: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="moc_scan_bench_") as tmp:
        for i, name in enumerate(objects):
            for kind in KINDS:
                for plan in plans:
                    row = _one(name, kind, plan, seed + i, tmp, Path(tmp) / "models", profile)
                    runs.append({"profile": profile, **row})
                    print(
                        f"{profile:5s} {name:16s} {kind:8s} {plan:9s} robot "
                        f"{row['robot_time_s']:8.1f} s (w/o calibration {row[WITHOUT_CAL]:7.1f}) "
                        f"wall {row['wall_time_s']:6.1f} s  phases {row['phases_robot_s']}",
                        flush=True,
                    )
    return runs


def main(argv: list[str] | None = None) -> int:
    """Scan each object with each plan (basic, then minimal), print a line each, write JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", default=",".join(DEFAULT_OBJECTS))
    parser.add_argument("--plans", default=",".join(SCAN_PLANS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="one object only")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument(
        "--realism",
        choices=(*REALISMS, "both"),
        default="both",
        help="the simulated world's profile; both: lab (the headline) and ideal beside it",
    )
    args = parser.parse_args(argv)
    objects = args.objects.split(",")[: 1 if args.quick else None]
    plans = args.plans.split(",")
    profiles = ("lab", "ideal") if args.realism == "both" else (args.realism,)
    by_profile = {p: _profile_runs(p, objects, plans, args.seed) for p in profiles}
    headline = profiles[0]
    runs = by_profile[headline]
    summary = {"profile": headline, **make_summary(runs, len(objects))}
    report = {
        "summary": summary,
        **{
            f"{p}_ablation": {
                "summary": {"profile": p, **make_summary(r, len(objects))},
                "plan_comparison": plan_comparison(r),
                "runs": r,
            }
            for p, r in by_profile.items()
            if p != headline
        },
        "plan_comparison": plan_comparison(runs),
        "phases_robot_s_median": {plan: phase_medians(runs, plan) for plan in plans},
        "time_model": asdict(TimeModel()),
        "reference_plan": asdict(ReferencePlanConfig()),
        "baseline": {
            "source": "REFERENCE.md 'Scan' (Oberlin et al. 2015), measured on a real Baxter",
            "basic_robot_time_s": REFERENCE_S["basic"],
            "minimal_robot_time_s": REFERENCE_S["minimal"],
        },
        "targets": {
            "basic_vs_reference_plan_max": GOALS["basic"],
            "minimal_vs_reference_plan_max": GOALS["minimal"],
            "build_time_s_max": 10.0,
        },
        "notes": notes(),
        "runs": runs,
        "seed": args.seed,
        "machine": machine_info("platform", "processor", "cpus", "python", "mujoco", "gl"),
    }
    write_results(args.out, report)
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
