"""The detection benchmark's report: the settings recorded with the results, the printout."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from common import print_table

from .methods import PREVIOUS_WEIGHTS
from .plan import Plan


def describe_settings(
    args: argparse.Namespace,
    plan: Plan,
    chosen: Any,
    dev_sizes: list[int],
    found: dict[str, Any],
    render_s: float,
) -> dict[str, Any]:
    """The results' settings: the chosen detector and how every number was made."""
    names = plan.names
    return {
        "detector": {k: getattr(chosen, k) for k in chosen.__dataclass_fields__},
        "chosen_on": "dev split (held-out views not in the test split): the mean of dev "
        f"top-1 at N = {' and '.join(str(n) for n in dev_sizes)}, each with the index that "
        "N is scored with (dev_sweep)",
        "shape_blocks": "mask principal lengths, width profile and radial histogram in "
        "metres: each crop's scale on the table from "
        "its table_T_camera and the intrinsics (moc.perception.metric_shape.table_metres_per_px), "
        "for training and query crops alike; top1_without_shape = those blocks off",
        "previous_detector": "top1_previous_detector: the previous default (words, hard "
        f"16 x 16 rg cells, size; weights {PREVIOUS_WEIGHTS}) on the same crops",
        "vocabulary": "shipped generic vocabulary (moc/assets/vocabulary), never retrained",
        "objects": {
            "ycb": sum(n.startswith("ycb:") for n in names),
            "procedural": sum(n.startswith("proc:") for n in names),
        },
        "train_views": f"first {plan.full_n} objects: {plan.full_positions * 8} scan views each; "
        f"beyond: {args.large_positions * 8} (fewer for time; the N = 1000 "
        f"index uses {args.large_positions * 8} views for every object)",
        "test_views": f"first {plan.full_n} objects: {plan.n_test_full} each "
        f"(+{plan.n_dev_full} dev); beyond: 2 (+{args.large_dev} dev)",
        "rendering": "views taken by a simulated robot's own wrist camera "
        "(detection_parts.camera): the arm sends the calibrated camera to each pose (its "
        "joint errors and play move the real view), the image comes through its lens, "
        "exposure and noise, undistorted by the lens the robot calibrated, its fingers "
        "masked; full 640x400 frames",
        "crop_boxes": found["sources"],
        "crop_box_note": "truth = projected ground-truth bounding box of the object (fallback); "
        "proposal = single_object for training views, the scene query path for held-out ones",
        "proposal_errors": found["proposal_errors"],
        "spurious_proposals": found["spurious"],
        "second_looks": found["second_looks"],
        "second_look": "as moc.tasks.scene's detect step: when the box covering the "
        "object's projected centre touches the border, the camera moves over the table "
        "point under that box's centre (same height, yaw and lighting) and the query is "
        "the second view's (test:second_look_* error kinds: still cut or not proposed)",
        "query_path": "held-out views as the robot detects (moc.tasks.scene.detect_objects): "
        "what appeared since the bare table seen from the same pose before the object was "
        "put down (a second look: edge proposals at the table's reference level), boxes "
        "touching the border skipped; the query is the box covering the object's projected "
        "centre (true camera pose); none = a miss (test:not_proposed, test:cut_by_border); "
        "spurious_proposals = other non-border boxes in those frames (the robot would "
        "classify them too); training views = single_object at the table's reference level "
        "(bare views at 0.35/0.40/0.45 m), as the scan without its bare spot",
        "heldout": "object moved to a new pose; camera any yaw, within 10 cm, height 0.35-0.45 m; "
        "random lighting (moc.sim.views.random_lighting)",
        "render_and_describe_s": round(render_s, 1),
        "workers": args.workers,
    }


def print_report(
    result: dict[str, Any], chosen: Any, best: dict[str, Any], utensil_top1: float, out: Path
) -> None:
    """The table per N, the chosen settings, the utensils, the second looks."""
    print_table(
        (
            ("N", ">5"),
            ("train", ">7"),
            ("queries", ">7"),
            ("top1", ">6.3f"),
            ("colour", ">6.3f"),
            ("bow", ">6.3f"),
            ("p50 ms", ">7.1f"),
            ("p95 ms", ">7.1f"),
            ("knn p50", ">8.2f"),
        ),
        (
            (
                r["objects"],
                r["train_vectors"],
                r["queries"],
                r["top1"],
                r["top1_colour_only"],
                r["top1_bow_only"],
                r["latency_p50_ms"],
                r["latency_p95_ms"],
                r["knn_p50_ms"],
            )
            for r in result["per_n"]
        ),
    )
    utensils, settings = result["utensils"], result["settings"]
    print(f"chosen: k={chosen.k} {json.dumps(chosen.block_shares())} (dev top1 {json.dumps(best)})")
    print(
        f"utensils (N={utensils['confusion_n']}): top1 {utensil_top1:.3f}; "
        f"confusion {json.dumps(utensils['confusion'])}"
    )
    print(f"second looks (border-cut queries re-viewed): {json.dumps(settings['second_looks'])}")
    print(
        f"crop boxes: {', '.join(settings['crop_boxes'])}; wall {result['wall_time_s']} s -> {out}"
    )
