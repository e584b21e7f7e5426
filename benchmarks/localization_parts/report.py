"""The localization benchmark's report: per-object summaries, the summary's parts, tables."""

from __future__ import annotations

from typing import Any

import numpy as np

from .methods import ABLATIONS
from .scan import Scanned
from .scoring import pct, symmetry_name
from .symmetry import GT_SYMMETRY_MIN_IOU, GT_SYMMETRY_MIN_NCC


def object_summary(
    name: str, scanned: Scanned, obj_rows: list[dict[str, object]]
) -> dict[str, object]:
    """One object over its placements: symmetry, errors, failures."""
    ok = [rw for rw in obj_rows if "pos_err_mm" in rw]
    scored_yaw = [float(rw["yaw_err_deg"]) for rw in ok if rw["yaw_err_deg"] is not None]  # type: ignore[arg-type]
    judged = scanned.judged
    return {
        "object": name,
        "symmetry_detected": symmetry_name(scanned.order),
        "symmetry_judged_true": judged["true"],
        "symmetry_judge_top_view_min_ncc": judged["top_view_min_ncc"],
        "symmetry_judge_oblique_silhouette_min_iou": judged["oblique_silhouette_min_iou"],
        "yaw_scored_modulo": symmetry_name(scanned.scored_order),
        "yaw_err_deg_raw_max": float(np.max([rw["yaw_err_deg_raw"] for rw in ok])) if ok else None,
        "top_m": scanned.top,
        "templates": len(scanned.crops),
        "servo_camera_height_m": scanned.servo_h,
        "placements": len(obj_rows),
        "failures": len(obj_rows) - len(ok),
        "pos_err_mm_median": float(np.median([rw["pos_err_mm"] for rw in ok])) if ok else None,
        "pos_err_mm_max": float(np.max([rw["pos_err_mm"] for rw in ok])) if ok else None,
        "yaw_err_deg_median": float(np.median(scored_yaw)) if scored_yaw else None,
        "yaw_err_deg_max": float(np.max(scored_yaw)) if scored_yaw else None,
        "iterations_median": float(np.median([rw["iterations"] for rw in ok])) if ok else None,
    }


def print_object(summary_obj: dict[str, object], scanned: Scanned, seconds: float) -> None:
    """One line per object: symmetry, top, servo height, errors, iterations, failures."""
    s, top = summary_obj, scanned.top
    print(
        f"{s['object']!s:28s} sym {symmetry_name(scanned.order):10s} "
        f"true {scanned.judged['true']!s:5s} "
        f"top {f'{top:.3f}' if top is not None else '  -  '} "
        f"h {scanned.servo_h:.3f}  pos med {s['pos_err_mm_median'] or float('nan'):6.2f} "
        f"max {s['pos_err_mm_max'] or float('nan'):6.2f} mm  yaw med "
        f"{s['yaw_err_deg_median'] or float('nan'):6.2f} max "
        f"{s['yaw_err_deg_max'] or float('nan'):7.2f} deg  it "
        f"{s['iterations_median']}  fail {s['failures']}  "
        f"({seconds:.0f} s)",
        flush=True,
    )


def ablation_summary(ok: list[dict[str, object]]) -> dict[str, dict[str, float | None]]:
    """Per localizer on the final views of the placements that servoed: errors and time."""
    ablation = {}
    for key in ABLATIONS:
        pe = [float(r[f"final_view_{key}"]["pos_err_mm"]) for r in ok]  # type: ignore[index]
        ye = [float(r[f"final_view_{key}"]["yaw_err_deg"]) for r in ok]  # type: ignore[index]
        ms = [float(r[f"final_view_{key}"]["ms"]) for r in ok]  # type: ignore[index]
        ablation[key] = {
            "pos_err_mm_median": pct(pe, 50),
            "pos_err_mm_p95": pct(pe, 95),
            "yaw_err_deg_median": pct(ye, 50),
            "yaw_err_deg_p95": pct(ye, 95),
            "ms_median": pct(ms, 50),
        }
    return ablation


def symmetry_summary(per_object: list[dict[str, object]]) -> dict[str, object]:
    """The symmetries the robot declared, and how many the simulator judged true."""
    symmetric = [o for o in per_object if o["symmetry_detected"] != "none"]
    return {
        "declared": {str(o["object"]): o["symmetry_detected"] for o in symmetric},
        "judged_true": sum(o["symmetry_judged_true"] is True for o in symmetric),
        "judged_false": [str(o["object"]) for o in symmetric if o["symmetry_judged_true"] is False],
        "judge": "simulator renders of the object really turned by each allowed angle "
        "about the registered origin, against the unturned object: template camera masked "
        f"NCC >= {GT_SYMMETRY_MIN_NCC} (appearance) and 4 oblique cameras silhouette IoU "
        f">= {GT_SYMMETRY_MIN_IOU} (shape, e.g. a mug's handle)",
    }


def single_shot_summary(ok: list[dict[str, object]]) -> dict[str, object]:
    """The single-shot baseline (the estimate after the first view) on the placements that servoed."""
    single_pos = [float(r["single_shot_pos_err_mm"]) for r in ok]  # type: ignore[arg-type]
    single_yaw = [
        float(r["single_shot_yaw_err_deg"])  # type: ignore[arg-type]
        for r in ok
        if r["single_shot_yaw_err_deg"] is not None
    ]
    return {
        "what": "estimate after the first view (hand over the start point), no servoing",
        "pos_err_mm_median": pct(single_pos, 50),
        "pos_err_mm_p95": pct(single_pos, 95),
        "yaw_err_deg_median": pct(single_yaw, 50),
        "yaw_err_deg_p95": pct(single_yaw, 95),
    }


def print_summary(s: dict[str, Any]) -> None:
    """The summary's tables: ours against the single shot and the targets, the ablations."""
    print()
    print(f"{'metric':34s} {'ours (servo)':>14s} {'single shot':>12s} {'target':>8s}")
    b = s["baseline_single_shot"]
    for key, tgt in (
        ("pos_err_mm_median", 2),
        ("pos_err_mm_p95", 5),
        ("yaw_err_deg_median", 2),
        ("yaw_err_deg_p95", 5),
    ):
        print(f"{key:34s} {s[key]:14.2f} {b[key]:12.2f} {tgt:8}")
    print(
        f"{'yaw_err_deg_raw_median / p95':34s} {s['yaw_err_deg_raw_median']:14.2f} "
        f"{s['yaw_err_deg_raw_p95']:12.2f}  (symmetry-blind)"
    )
    print(
        f"yaw scored on {s['yaw_scored_placements']} placements, undefined (continuous) on "
        f"{s['yaw_undefined_placements']}; symmetry {s['symmetry']}"
    )
    print(f"{'servo_iterations_median':34s} {s['servo_iterations_median']:14.1f}")
    print(
        f"objects {s['objects']}, placements {s['placements']}, failures {s['failures']}, "
        f"converged {s['converged_fraction']:.2f}"
    )
    print("\nfinal-view ablation (same image, camera over the object):")

    def num(value: object, digits: int = 3) -> str:
        return "-" if not isinstance(value, int | float) else f"{value:.{digits}f}"

    for key, v in s["final_view_ablation"].items():
        print(
            f"  {key:16s} pos med {num(v['pos_err_mm_median'])} p95 {num(v['pos_err_mm_p95'])} mm"
            f"  yaw med {num(v['yaw_err_deg_median'])} p95 {num(v['yaw_err_deg_p95'])} deg"
            f"  {num(v['ms_median'], 0)} ms"
        )
