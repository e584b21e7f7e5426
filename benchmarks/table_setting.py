"""The YCB table-setting benchmark: scan six objects, scatter them, set the table, score it.

Each seed runs moc.jobs.table_setting.table_setting_job end to end in the simulated workcell
(basic scans by default): the scans, the operator's random layout, the robot's detection,
localization, picks and places, and the score from the simulator's final poses (3 points
an object inside its goal region, 2 near it, 1 moved toward it; 18 at most). Baseline in
the same run: the table as the operator left it, scored the same way. The reference system
scored 10 after under 60 minutes of robot time scanning.

Both world profiles by default: the lab world is the headline summary (a lab robot per seed,
robot seed = the seed), the ideal one beside it (ideal_ablation); every run records its profile.

    MOC_YCB_DIR=../shared/assets/ycb PYTHONPATH=src .venv/bin/python benchmarks/table_setting.py \
        [--seeds 0,1,2,3,4] [--scan basic|minimal] [--objects plate,fork,...] [--realism both]

Writes benchmarks/results/table_setting.json and a picture of each final table in
benchmarks/results/table_setting/<profile>/.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path
from typing import Any

from common import Stopwatch, machine_info, print_table, results_path, write_results

ROOT = Path(__file__).resolve().parent
RESULTS = results_path("table_setting")
REFERENCE_SCORE = 10
REFERENCE_SCAN_ROBOT_TIME_S = 3600.0


def _run(
    job: Any,
    seed: int,
    args: argparse.Namespace,
    roles: list[str] | None,
    pictures: Path,
    profile: str,
) -> dict[str, Any]:
    """One seed's table setting in one profile (a lab robot per seed), printed as it ends."""
    options = {"realism": profile, "robot_seed": str(seed)}
    run: dict[str, Any] = job(
        seed=seed, scan_kind=args.scan, roles=roles, out_dir=pictures, robot_options=options
    ).to_dict()
    run["profile"] = profile
    if run["picture"]:
        run["picture"] = str(Path(str(run["picture"])).relative_to(args.out.parent))
    print(
        f"{profile} seed {seed}: score {run['score']}/{run['max_score']} (untouched "
        f"{run['untouched_score']}), scan {run['scan_robot_time_s'] / 60:.1f} min, "
        f"set {run['set_robot_time_s'] / 60:.1f} min robot time, wall {run['wall_time_s']:.0f} s",
        flush=True,
    )
    return run


def _summary(runs: list[dict[str, Any]], scan_kind: str, profile: str) -> dict[str, Any]:
    """Scores, times and failures over one profile's seeds."""
    scores = [r["score"] for r in runs]
    per_role: dict[str, list[int]] = {}
    for run in runs:
        for row in run["objects"]:
            per_role.setdefault(row["role"], []).append(row["points"])
    failures: dict[str, int] = {}
    for run in runs:
        for kind, roles_hit in run["failures"].items():
            failures[kind] = failures.get(kind, 0) + len(roles_hit)
    scan_time = statistics.mean(r["scan_robot_time_s"] for r in runs)
    return {
        "profile": profile,
        "seeds": len(runs),
        "scan_kind": scan_kind,
        "mean_score": round(statistics.mean(scores), 2),
        "median_score": statistics.median(scores),
        "min_score": min(scores),
        "max_score": max(scores),
        "max_possible": runs[0]["max_score"],
        "untouched_mean_score": round(statistics.mean(r["untouched_score"] for r in runs), 2),
        "scan_robot_time_s": round(scan_time, 1),
        "set_robot_time_s": round(statistics.mean(r["set_robot_time_s"] for r in runs), 1),
        "human_time_s": round(statistics.mean(r["human_time_s"] for r in runs), 1),
        "wall_time_s": round(statistics.mean(r["wall_time_s"] for r in runs), 1),
        "mean_points_by_object": {k: round(statistics.mean(v), 2) for k, v in per_role.items()},
        "failures": failures,
        "reference": {"score": REFERENCE_SCORE, "scan_robot_time_s": REFERENCE_SCAN_ROBOT_TIME_S},
        "targets": {
            "mean_score_above_reference": statistics.mean(scores) > REFERENCE_SCORE,
            "scan_robot_time_under_reference": scan_time < REFERENCE_SCAN_ROBOT_TIME_S,
        },
    }


def main(argv: list[str] | None = None) -> int:
    """Run the seeds, print a table, write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0,1,2,3,4")
    parser.add_argument("--scan", default="basic", choices=("basic", "minimal"))
    parser.add_argument("--objects", default="", help="comma-separated roles (default: all six)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument(
        "--realism",
        choices=("lab", "ideal", "both"),
        default="both",
        help="world profile; both: lab (the headline summary) and ideal beside it",
    )
    args = parser.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    sys.path.insert(0, str(ROOT.parent / "src"))
    from moc.jobs.table_setting import table_setting_job

    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    roles = [r for r in args.objects.split(",") if r.strip()] or None
    wall = Stopwatch()
    profiles = ("lab", "ideal") if args.realism == "both" else (args.realism,)
    by_profile: dict[str, tuple[dict[str, Any], list[dict[str, Any]]]] = {}
    for profile in profiles:
        pictures = args.out.parent / "table_setting" / profile
        runs = [_run(table_setting_job, seed, args, roles, pictures, profile) for seed in seeds]
        by_profile[profile] = (_summary(runs, args.scan, profile), runs)
    summary, runs = by_profile[profiles[0]]
    result = {
        "summary": summary,
        **{
            f"{p}_ablation": {"summary": sm, "runs": rs}
            for p, (sm, rs) in by_profile.items()
            if p != profiles[0]
        },
        "runs": runs,
        "machine": machine_info("python", "platform", "cpus"),
        "wall_time_s": wall.wall_time_s(),
    }
    write_results(args.out, result, indent=1)
    print()
    print_table(
        (("object", ">8"), ("mean points", ">12.2f")), summary["mean_points_by_object"].items()
    )
    for profile, (sm, _) in by_profile.items():
        print(
            f"\n{profile}: mean score {sm['mean_score']} (min {sm['min_score']}, untouched "
            f"{sm['untouched_mean_score']}; reference {REFERENCE_SCORE}), scan robot time "
            f"{sm['scan_robot_time_s'] / 60:.1f} min (reference < 60), failures {sm['failures']}"
        )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
