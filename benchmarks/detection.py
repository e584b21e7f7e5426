"""Detection benchmark: top-1 instance accuracy and query latency on held-out views, N = 10/100/1000.

Objects: every YCB object found (MOC_YCB_DIR, else the six packaged ones), then procedural
objects proc:0, proc:1, ... Per object, training crops mimic the basic scan (camera 0.40 m
above the table, 8 yaw gears perturbed ±22.5°, view centres within 7 cm); held-out crops
come from other positions (within 10 cm), any yaw, heights 0.35-0.45 m, changed lighting and
the object moved to a new pose on the table. Views are taken by a simulated robot's own
calibrated wrist camera, its arm sent to each pose (detection_parts.camera), boxes from the
robot's proposals (or the projected ground-truth bounding box with --crop truth). The detector's settings are
chosen on a separate dev split of held-out views (6 per object), then scored once on the
test split. A held-out view whose object box is cut by the frame border gets the robot's
second look (moc.tasks.scene): one more view centred over that box, counted in the output.
Every crop, training and held out, is described with its scale on the table from its
table_T_camera (the detector's metric shape blocks), as the robot's scan and detect step do.

Beyond the first 100 objects each gets --large-positions x 8 training views (default 48,
for time; a real basic scan gives 144) and 2 test + --large-dev dev views; the block weights
are chosen on the mean of dev top-1 at N = 100 and N = 1000, each with the index it is
scored with (a coordinate search from DetectorConfig's defaults, on per-block similarities).
Also scored on the same crops: colour only, words only, without the shape blocks, and the
previous default detector (words, hard 16 x 16 colour cells, size).

World profiles (--realism, both by default): "lab" takes the views with five lab robots,
one per table surface (each its own drawn camera, arm and table; objects shared among them
round-robin), "ideal" with the ideal robot; each profile chooses its settings on its own
dev split and is scored on its test split. The lab summary is the headline, the ideal
world's is beside it as ideal_ablation.

    MUJOCO_GL=egl PYTHONPATH=src .venv/bin/python benchmarks/detection.py [--quick]

--save-cache DIR also writes, per object, every described crop with its camera pose and
its described parts, and (first 100 objects) each view's frame around the object,
so descriptor changes can be tried offline without rendering again.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from common import Stopwatch, machine_info, results_path, write_results
from detection_parts.camera import view_robots
from detection_parts.plan import Plan, make_plan, render_tasks
from detection_parts.report import describe_settings, print_report
from detection_parts.scoring import score_size, utensil_confusion
from detection_parts.settings import choose_settings
from detection_parts.views import render_all, render_findings

RESULTS = results_path("detection")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The command line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="N = 10 and 40, few views")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--crop", choices=("truth", "proposal"), default="proposal")
    parser.add_argument(
        "--max-n",
        type=int,
        choices=(100, 1000),
        default=1000,
        help="largest corpus size to measure (100 skips the ~30 min N = 1000 part)",
    )
    parser.add_argument(
        "--large-positions",
        type=int,
        default=6,
        help="scan positions (x 8 gears) per object beyond the first 100",
    )
    parser.add_argument(
        "--large-dev",
        type=int,
        default=2,
        help="dev views per object beyond the first 100 (settings for N = 1000 are chosen on them)",
    )
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument(
        "--realism",
        choices=("lab", "ideal", "both"),
        default="both",
        help="world profile; both: lab (the headline summary) and ideal beside it",
    )
    parser.add_argument(
        "--save-cache",
        type=Path,
        default=None,
        help="also write each object's frames around its box (train/dev/test) to this "
        "directory, for offline descriptor experiments",
    )
    args = parser.parse_args(argv)
    if args.save_cache is not None:
        args.save_cache.mkdir(parents=True, exist_ok=True)
    return args


def make_summary(
    args: argparse.Namespace,
    plan: Plan,
    per_n: dict[int, dict[str, Any]],
    utensil_top1: float,
    realism: str,
) -> dict[str, Any]:
    """The headline numbers (None for an N not measured)."""

    def at(n: int, key: str) -> Any:
        return per_n[n][key] if n in per_n else None

    full = per_n[plan.full_n]
    summary = {
        "profile": realism,
        "top1_n10": per_n[10]["top1"],
        "top1_n100": at(100, "top1"),
        "top1_n1000": at(1000, "top1"),
        "latency_p50_ms_n100": at(100, "latency_p50_ms"),
        "latency_p95_ms_n100": at(100, "latency_p95_ms"),
        "baseline_colour_only_top1_n100": full["top1_colour_only"],
        # Both given a box: the colour-only baseline is scored on the same query crops.
        "top1_ratio_vs_colour_only_n100": round(
            full["top1_given_a_box"] / max(1e-9, full["top1_colour_only"]), 3
        ),
        "utensil_top1": round(utensil_top1, 4),
        "second_looks_n100": at(100, "second_looks"),
        # What the N = 1000 index holds and how much the size term gave there.
        "train_views_per_object_n1000": at(1000, "train_views_per_object"),
        "top1_without_shape_given_a_box_n1000": at(1000, "top1_without_shape"),
        "top1_previous_detector_given_a_box_n1000": at(1000, "top1_previous_detector"),
        "top1_given_a_box_n1000": at(1000, "top1_given_a_box"),
    }
    if args.quick:
        summary["top1_n40"] = per_n[40]["top1"]
    return summary


def measure(args: argparse.Namespace, plan: Plan, realism: str) -> dict[str, Any]:
    """The whole benchmark in one world profile: its results document."""
    import tempfile

    robots = view_robots(realism)
    wall = Stopwatch()
    # 1. The robots calibrated, then every object's views taken and described, in workers.
    with tempfile.TemporaryDirectory(prefix="detection-calibration-") as calibration_dir:
        data, robot_summaries = render_all(
            args, render_tasks(args, plan, robots), robots, Path(calibration_dir)
        )
    render_s = wall.s()
    data.sort(key=lambda d: d["index"])
    found = render_findings(data)
    # 2. The detector's settings chosen on the dev split.
    chosen, best, sweep, dev_sizes = choose_settings(plan, data)
    # 3. Scored once on the test split at each N; the utensils' confusion at N = full_n.
    scored = {n: score_size(plan, chosen, data, n) for n in plan.sizes}
    per_n = {n: entry for n, (entry, _labels) in scored.items()}
    truth, preds = scored[plan.full_n][1]
    utensils, utensil_top1 = utensil_confusion(plan.names, plan.full_n, truth, preds)
    result = {
        "summary": make_summary(args, plan, per_n, utensil_top1, realism),
        "robots": robot_summaries,
        "settings": describe_settings(args, plan, chosen, dev_sizes, found, render_s),
        "baseline": "colour-histogram-only kNN (same k, same crops) measured in the same run; "
        "also BoW-only",
        "per_n": [per_n[n] for n in plan.sizes],
        "dev_sweep": sweep,
        "utensils": utensils,
        "wall_time_s": wall.wall_time_s(),
    }
    print(f"== {realism}")
    print_report(result, chosen, best, utensil_top1, args.out)
    return result


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print a table, write benchmarks/results/detection.json."""
    args = parse_args(argv)
    plan = make_plan(args)
    profiles = ("lab", "ideal") if args.realism == "both" else (args.realism,)
    measured = {p: measure(args, plan, p) for p in profiles}
    result = {
        **measured[profiles[0]],
        **{f"{p}_ablation": m for p, m in measured.items() if p != profiles[0]},
        "profiles": list(profiles),
        "quick": args.quick,
        "seed": args.seed,
        "machine": machine_info("platform", "processor", "cpus", "python"),
    }
    write_results(args.out, result)
    print(f"-> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
