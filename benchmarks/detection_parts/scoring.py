"""The chosen detector scored once on the test split at each N, with its baselines."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .methods import PREVIOUS_WEIGHTS, ablation, build, evaluate, queries
from .plan import Plan

UTENSILS_YCB = ("ycb:030_fork", "ycb:031_spoon", "ycb:032_knife")


def ablations(config: Any, subset: list[dict[str, Any]], vpo: int | None) -> dict[str, float]:
    """Test top-1 given a box of the same crops with blocks switched off, and of the previous
    default detector."""
    from moc.perception.detector_config import BLOCKS

    off = {field: 0.0 for _, field in BLOCKS.values()}
    return {
        "colour_only": ablation(config, subset, vpo, **{**off, "colour_weight": 1.0}),
        "bow_only": ablation(config, subset, vpo, **{**off, "bow_weight": 1.0}),
        # The same crops without the metric blocks (as when the camera's scale is unknown).
        "without_shape": ablation(
            config, subset, vpo, size_weight=0.0, width_weight=0.0, radial_weight=0.0
        ),
        # The previous default detector: words, hard 16 x 16 colour cells and size.
        "previous_detector": ablation(config, subset, vpo, True, **PREVIOUS_WEIGHTS),
    }


def top1_by_category(preds: list[str], truth: list[str]) -> dict[str, dict[str, Any]]:
    """Top-1 given a box per kind of object: YCB or the procedural category."""
    from moc.sim.procedural import procedural_category

    per_category: dict[str, list[int]] = {}
    for p, t in zip(preds, truth, strict=True):
        kind = "ycb" if t.startswith("ycb:") else procedural_category(int(t[5:]))
        tally = per_category.setdefault(kind, [0, 0])
        tally[0] += p == t
        tally[1] += 1
    return {
        kind: {"top1": round(h / q, 4), "queries": q}
        for kind, (h, q) in sorted(per_category.items())
    }


def latencies_ms(
    det: Any, subset: list[dict[str, Any]], vecs: np.ndarray
) -> tuple[list[float], list[float]]:
    """End-to-end query latency (describe + kNN) on up to 300 real crops, and kNN alone on
    up to 300 query vectors, in this process."""
    crops = [c for d in subset for c in d["test_crops"]][:300]
    lat = []
    for c, scale in crops:
        t = time.perf_counter()
        det.predict(c, top=5, metres_per_px=scale)
        lat.append((time.perf_counter() - t) * 1000)
    knn = []
    for v in vecs[:300]:
        t = time.perf_counter()
        det.predict_vectors(v[None, :], top=5)
        knn.append((time.perf_counter() - t) * 1000)
    return lat, knn


def top1_by_table(
    subset: list[dict[str, Any]], preds: list[str], truth: list[str]
) -> dict[str, dict[str, Any]]:
    """End-to-end top-1 per table surface the views were taken on (a failed proposal is a
    miss), with the queries and misses behind it."""
    table_of = {d["name"]: d["table_surface"] for d in subset}
    tally: dict[str, list[int]] = {}
    for d in subset:
        tally.setdefault(d["table_surface"], [0, 0, 0])[2] += d["errors"]["test"]
    for p, t in zip(preds, truth, strict=True):
        row = tally[table_of[t]]
        row[0] += p == t
        row[1] += 1
    return {
        table: {
            "top1": round(hits / max(1, queries + missed), 4),
            "queries": queries,
            "proposal_failures": missed,
        }
        for table, (hits, queries, missed) in sorted(tally.items())
    }


def in_frame_top1(
    subset: list[dict[str, Any]], preds: list[str], truth: list[str]
) -> tuple[float | None, int]:
    """(top-1 over the queries that show the whole object, those queries): a robot's other
    views would see a cut-off object whole; None when the boxes are ground truth."""
    in_frame = np.array([f for d in subset for f in d["test_in_frame"]], dtype=bool)
    hits = np.array([p == t for p, t in zip(preds, truth, strict=True)])
    failed_in = sum(d["test_failed_in_frame"] for d in subset)
    acc = (
        float(hits[in_frame].sum()) / max(1, int(in_frame.sum()) + failed_in)
        if len(in_frame) == len(hits)
        else None
    )
    return acc, int(in_frame.sum()) + failed_in


def score_size(
    plan: Plan, chosen: Any, data: list[dict[str, Any]], n: int
) -> tuple[dict[str, Any], tuple[list[str], list[str]]]:
    """The chosen detector over the first n objects, on the test split: (its per_n entry,
    (true labels, predicted labels))."""
    subset = data[:n]
    vpo = plan.views_per_object(n)
    det = build(chosen, subset, vpo)
    vecs, truth = queries(det, subset, "test")
    acc, preds = evaluate(det, vecs, truth)
    # End to end, a held-out view whose proposal failed is a miss.
    failed = sum(d["errors"]["test"] for d in subset)
    acc_e2e = acc * len(truth) / max(1, len(truth) + failed)
    acc_in_frame, queries_in_frame = in_frame_top1(subset, preds, truth)
    off = ablations(chosen, subset, vpo)
    by_category = top1_by_category(preds, truth)
    lat, knn = latencies_ms(det, subset, vecs)
    return {
        "objects": n,
        "train_vectors": len(det),
        "train_views_per_object": vpo or plan.full_positions * 8,
        "queries": len(truth),
        "top1": round(acc_e2e, 4),
        "top1_given_a_box": round(acc, 4),
        "top1_object_in_frame": None if acc_in_frame is None else round(acc_in_frame, 4),
        "queries_object_in_frame": queries_in_frame,
        "proposal_failures": failed,
        # Queries whose first view cut the object's box at the border, so the robot
        # looked again re-centred on it; recovered = whole in the second view.
        "second_looks": sum(d["second_looks"]["test"] for d in subset),
        "second_look_recovered": sum(d["second_look_recovered"]["test"] for d in subset),
        "spurious_proposals": sum(d["spurious"]["test"] for d in subset),
        "top1_colour_only": round(off["colour_only"], 4),
        "top1_bow_only": round(off["bow_only"], 4),
        "top1_without_shape": round(off["without_shape"], 4),
        "top1_previous_detector": round(off["previous_detector"], 4),
        "top1_given_a_box_by_category": by_category,
        "top1_by_table": top1_by_table(subset, preds, truth),
        "latency_p50_ms": round(float(np.percentile(lat, 50)), 2),
        "latency_p95_ms": round(float(np.percentile(lat, 95)), 2),
        "knn_p50_ms": round(float(np.percentile(knn, 50)), 3),
        "knn_p95_ms": round(float(np.percentile(knn, 95)), 3),
        "latency_queries": len(lat),
    }, (truth, preds)


def utensil_confusion(
    names: list[str], full_n: int, truth: list[str], preds: list[str]
) -> tuple[dict[str, Any], float]:
    """The shiny utensils at N = full_n: (which labels they got, their top-1)."""
    from moc.sim.procedural import procedural_category

    utensils = [u for u in UTENSILS_YCB if u in names[:full_n]]
    utensils += [
        nm
        for nm in names[:full_n]
        if nm.startswith("proc:") and procedural_category(int(nm[5:])) == "utensil"
    ]
    confusion: dict[str, dict[str, int]] = {}
    for t, p in zip(truth, preds, strict=True):
        if t in utensils:
            row = confusion.setdefault(t, {})
            key = p if p in utensils else "other"
            row[key] = row.get(key, 0) + 1
    top1 = sum(row.get(t, 0) for t, row in confusion.items()) / max(
        1, sum(sum(r.values()) for r in confusion.values())
    )
    return {"labels": utensils, "confusion_n": full_n, "confusion": confusion}, top1
