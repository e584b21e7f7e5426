"""Every object's training, dev and test views rendered and described, in worker processes.

Crops are rendered by moc.sim.views (the wrist camera model placed directly) and described
with their scale on the table, as the robot's scan and detect step do; each worker keeps
one Workcell and one Detector (_worker_init).
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import time
from pathlib import Path
from typing import Any

import numpy as np

from common import one_thread_per_worker
from moc.errors import ProposalError
from moc.progress import TerminalProgress

from .methods import PREVIOUS_COLOUR
from .scene import frame_window, projected_centre, scene_query, second_look_pose

_STATE: dict[str, Any] = {}


def _worker_init(crop: str) -> None:
    from moc.perception.detector import Detector
    from moc.sim.config import SimConfig
    from moc.sim.workcell import Workcell

    # The ideal world only (its views are rendered by the workcell, without the wrist
    # camera's lab errors; issue 18 re-measures it in the lab world): pinned.
    _STATE["cell"] = Workcell(SimConfig(realism="ideal"))
    _STATE["detector"] = Detector()
    _STATE["crop"] = crop


class ObjectViews:
    """One object's views as a worker renders and describes them, and what they found."""

    def __init__(self, index: int, name: str, keep_crops: bool, save_cache: str) -> None:
        from moc.sim import views

        self.cell, self.det, self.crop = _STATE["cell"], _STATE["detector"], _STATE["crop"]
        self.keep_crops, self.save_cache = keep_crops, save_cache
        self.intrinsics = views.workcell_intrinsics(self.cell)
        self.parts: dict[str, dict[str, list[np.ndarray]]] = {}
        self.crops: list[tuple[np.ndarray, float]] = []  # test crops and scales (latency)
        self.cache: dict[str, list[dict[str, Any]]] = {
            key: [] for split in ("train", "dev", "test") for key in (split, f"{split}_described")
        }
        self.out: dict[str, Any] = {
            "index": index,
            "name": name,
            "sources": set(),
            "errors": {"train": 0, "dev": 0, "test": 0},
            "spurious": {"dev": 0, "test": 0},
            "test_in_frame": [],  # per test query: the object lies wholly inside the frame
            "test_failed_in_frame": 0,
            "error_kinds": {},
            "second_looks": {"dev": 0, "test": 0},  # queries cut by the border at first
            "second_look_recovered": {"dev": 0, "test": 0},  # ... proposed whole at the second
        }

    def add(self, split: str, view: Any) -> None:
        """Describe one view's crop into split (with the baseline's colour cells)."""
        from moc.perception.detector_config import PART_NAMES
        from moc.perception.features import colour_histogram, object_mask
        from moc.perception.metric_shape import table_metres_per_px

        # The robot knows each view's camera pose: the crop's scale on the table.
        scale = table_metres_per_px(view.table_T_camera, self.intrinsics, view.bbox_px)
        described = self.det.describe_parts(view.crop, metres_per_px=scale)
        described["word_counts"] = described["word_counts"].astype(np.uint16)
        # The previous default's hard 16 x 16 colour cells, for the baseline detector.
        described[PREVIOUS_COLOUR] = colour_histogram(
            view.crop, bins=16, mask=object_mask(view.crop)
        )
        rows = self.parts.setdefault(split, {part: [] for part in (*PART_NAMES, PREVIOUS_COLOUR)})
        for part, value in described.items():
            rows[part].append(value)
        self.out["sources"].add(view.box_source)
        if self.keep_crops and split == "test":
            self.crops.append((view.crop, scale))
        if self.save_cache:
            # The described crop itself and its camera, for offline descriptor trials.
            box = view.bbox_px
            self.cache[f"{split}_described"].append(
                {
                    "crop": view.crop,
                    "table_T_camera": view.table_T_camera.matrix(),
                    "bbox_px": (box.x_px, box.y_px, box.width_px, box.height_px),
                    "parts": described,
                }
            )

    def count_error(self, kind: str) -> None:
        """One more view lost to kind (split:reason)."""
        self.out["error_kinds"][kind] = self.out["error_kinds"].get(kind, 0) + 1

    def cache_window(self, split: str, inst: str, pose: Any, frame: Any) -> dict[str, Any]:
        """Keep the frame around the object for --save-cache (fully scanned objects only)."""
        record = frame_window(frame)
        record["centre_px"] = projected_centre(self.cell, inst, pose)
        self.cache[split].append(record)
        return record

    def scan(self, inst: str, rng: np.random.Generator, n_positions: int) -> None:
        """The training views: the basic scan's camera poses over the object."""
        from moc.perception.proposals import single_object
        from moc.sim import views

        pos = self.cell.object_pose(inst).position_m
        for pose in views.scan_camera_poses((pos[0], pos[1]), rng, n_positions=n_positions):
            # One render: the truth box kept for --save-cache, the scan's own box (as
            # views.render_view(crop="proposal")) cropped from the same frame.
            frame = views.render_view(self.cell, inst, pose, crop="truth", keep_image=True)
            if self.save_cache and self.keep_crops:  # windows only of the fully scanned objects
                self.cache_window("train", inst, pose, frame)
            try:
                assert frame.image is not None  # keep_image=True
                if self.crop == "proposal":
                    box = single_object(frame.image)
                    patch = frame.image[
                        box.y_px : box.y_px + box.height_px, box.x_px : box.x_px + box.width_px
                    ]
                    frame = views.ObjectView(
                        crop=np.ascontiguousarray(patch),
                        bbox_px=box,
                        table_T_camera=pose,
                        box_source="proposal",
                    )
                self.add("train", frame)
            except ProposalError as error:  # a view the scan would also skip
                self.out["errors"]["train"] += 1
                self.count_error(f"train:{type(error).__name__}")

    def held_out(
        self, inst: str, rng: np.random.Generator, pos: np.ndarray, split: str, n: int
    ) -> None:
        """n held-out views of split: new camera poses and lighting around pos."""
        from moc.sim import views

        for pose in views.heldout_camera_poses((pos[0], pos[1]), rng, n=n):
            light = views.random_lighting(rng)
            if self.crop == "truth":
                self.add(split, views.render_view(self.cell, inst, pose, light=light, crop="truth"))
                continue
            self.detect(inst, split, pose, light)

    def look(self, inst: str, pose: Any, light: Any) -> tuple[Any, Any, str, int]:
        """One full held-out frame from pose: (frame, query view or None, outcome, spurious)."""
        from moc.sim import views

        frame = views.render_view(self.cell, inst, pose, light=light, crop="truth", keep_image=True)
        query, outcome, spurious = scene_query(self.cell, inst, pose, frame)
        return frame, query, outcome, spurious

    def detect(self, inst: str, split: str, pose: Any, light: Any) -> None:
        """One held-out view as the robot detects (moc.tasks.scene.detect_in_image): every
        proposal not cut by the border is a query; the object's is the one covering its
        projected centre. No such box is a miss, counted, not hidden."""
        frame, query, outcome, spurious = self.look(inst, pose, light)
        looks = [(pose, frame, outcome)]
        if outcome == "cut_by_border":
            # The robot's second look (moc.tasks.scene): re-centre over the cut box.
            self.out["second_looks"][split] += 1
            again = second_look_pose(self.cell, inst, pose, frame)
            if again is not None:
                pose = again
                frame, query, outcome, spurious2 = self.look(inst, pose, light)
                spurious += spurious2
                outcome = f"second_look_{outcome}"
                looks.append((pose, frame, outcome))
                if query is not None:
                    self.out["second_look_recovered"][split] += 1
        if self.save_cache and self.keep_crops:
            for look_pose, look_frame, look_outcome in looks:
                record = self.cache_window(split, inst, look_pose, look_frame)
                record["outcome"] = look_outcome
                record["second_look"] = look_frame is not looks[0][1]
        self.out["spurious"][split] += spurious
        self.score(split, frame, query, outcome)

    def score(self, split: str, frame: Any, query: Any, outcome: str) -> None:
        """Describe the query, or count the miss (and whether the object was in the frame)."""
        assert frame.image is not None  # keep_image=True
        tb, (h_px, w_px) = frame.bbox_px, frame.image.shape[:2]
        in_frame = (
            tb.x_px > 0
            and tb.y_px > 0
            and tb.x_px + tb.width_px < w_px
            and tb.y_px + tb.height_px < h_px
        )
        if query is None:
            self.out["errors"][split] += 1
            if split == "test" and in_frame:
                self.out["test_failed_in_frame"] += 1
            self.count_error(f"{split}:{outcome}")
        else:
            self.add(split, query)
            if split == "test":
                self.out["test_in_frame"].append(in_frame)

    def result(self, t0: float) -> dict[str, Any]:
        """What the parent gets: the counts, each split's stacked parts, the test crops (and
        the --save-cache file written)."""
        out = self.out
        for split, rows in self.parts.items():
            out[f"{split}_parts"] = {part: np.stack(values) for part, values in rows.items()}
        out["test_crops"] = self.crops
        out["seconds"] = time.perf_counter() - t0
        if self.save_cache:
            import pickle

            path = Path(self.save_cache) / f"{out['index']:04d}.pkl"
            record = {"name": out["name"], "index": out["index"], "errors": out["errors"]}
            path.write_bytes(pickle.dumps({**record, **self.cache}, protocol=5))
        return out


def render_object(task: tuple[int, str, int, int, int, int, bool, str]) -> dict[str, Any]:
    """Render and describe one object's training, dev and test views (in a worker)."""
    index, name, n_positions, n_dev, n_test, seed, keep_crops, save_cache = task
    rng = np.random.default_rng([seed, index])
    t0 = time.perf_counter()
    seen = ObjectViews(index, name, keep_crops, save_cache)
    cell = seen.cell
    xa, ya = float(rng.uniform(-0.04, 0.10)), float(rng.uniform(-0.25, 0.19))
    inst = cell.add_object(name, x_m=xa, y_m=ya, yaw_rad=float(rng.uniform(-math.pi, math.pi)))
    try:
        seen.scan(inst, rng, n_positions)
        # Held out: the object moved to a new pose, new camera poses and lighting.
        xb, yb = float(rng.uniform(-0.04, 0.10)), float(rng.uniform(-0.25, 0.19))
        cell.set_object_pose(inst, cell.resting_pose(xb, yb, float(rng.uniform(-math.pi, math.pi))))
        pos = cell.object_pose(inst).position_m
        for split, n in (("dev", n_dev), ("test", n_test)):
            seen.held_out(inst, rng, pos, split, n)
    finally:
        cell.remove_object(inst)
    return seen.result(t0)


def render_all(args: argparse.Namespace, tasks: list[tuple[Any, ...]]) -> list[dict[str, Any]]:
    """render_object of every task in --workers processes (progress on stderr), by index."""
    data: list[dict[str, Any]] = []
    one_thread_per_worker()
    ctx = mp.get_context("spawn")
    progress = TerminalProgress()  # objects rendered, and how fast
    with ctx.Pool(args.workers, initializer=_worker_init, initargs=(args.crop,)) as pool:
        for item in pool.imap(render_object, tasks, chunksize=1):
            data.append(item)
            progress("rendered", len(data), len(tasks))
    progress.close()
    return data


def render_findings(data: list[dict[str, Any]]) -> dict[str, Any]:
    """What rendering found over all objects: box sources, proposal errors, spurious boxes,
    second looks."""
    proposal_errors: dict[str, int] = {
        split: sum(d["errors"][split] for d in data) for split in ("train", "dev", "test")
    }
    for d in data:
        for kind, count in d["error_kinds"].items():
            proposal_errors[kind] = proposal_errors.get(kind, 0) + count
    return {
        "sources": sorted(set().union(*(d["sources"] for d in data))),
        "proposal_errors": proposal_errors,
        "spurious": {split: sum(d["spurious"][split] for d in data) for split in ("dev", "test")},
        "second_looks": {
            split: {
                "needed": sum(d["second_looks"][split] for d in data),
                "recovered": sum(d["second_look_recovered"][split] for d in data),
            }
            for split in ("dev", "test")
        },
    }
