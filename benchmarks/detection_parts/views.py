"""Every object's training, dev and test views taken and described, in worker processes.

Views are taken by a simulated robot's own calibrated wrist camera (detection_parts.camera:
its arm sent so the camera is at each pose; lab or ideal) and described with their scale on
the table, as the robot's scan and detect step do. Each worker keeps its robots (built and
calibrated once, the calibration cached for every worker) and one Detector (_worker_init).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import multiprocessing as mp
import time
from pathlib import Path
from typing import Any

import numpy as np

from common import one_thread_per_worker
from moc.errors import NoObjectError, ProposalError, UnreachableError
from moc.geometry import Pose
from moc.progress import TerminalProgress

from .camera import Look, RobotCamera, RobotSpec, project_points
from .methods import PREVIOUS_COLOUR
from .scene import frame_window, projected_centre, scene_boxes, scene_query, second_look_pose

_STATE: dict[str, Any] = {}

# The area objects are put down in (table frame, m), as the robot's workspace allows.
OBJECT_X_M = (-0.04, 0.10)
OBJECT_Y_M = (-0.25, 0.19)
# Where an object waits, off the table and out of every view, while the table is seen bare.
PARKED = Pose.from_rotation(np.eye(3), np.array([5.0, 5.0, 0.0]))


def _worker_init(crop: str, seed: int, calibration_dir: str) -> None:
    from moc.perception.detector import Detector

    _STATE["cameras"] = {}
    _STATE["detector"] = Detector()
    _STATE["crop"] = crop
    _STATE["seed"] = seed
    _STATE["calibration_dir"] = Path(calibration_dir)


def robot_camera(spec: RobotSpec) -> RobotCamera:
    """This worker's camera of spec's robot (built, and calibrated or loaded, at first use)."""
    cameras: dict[RobotSpec, RobotCamera] = _STATE["cameras"]
    if spec not in cameras:
        cameras[spec] = RobotCamera(
            spec, seed=_STATE["seed"], calibration_dir=_STATE["calibration_dir"]
        )
    return cameras[spec]


def calibrate_robot(spec: RobotSpec) -> dict[str, Any]:
    """Calibrate one robot into the shared folder (before any view: the others load it)."""
    return robot_camera(spec).summary()


class ObjectViews:
    """One object's views as a worker takes and describes them, and what they found."""

    def __init__(
        self, index: int, name: str, keep_crops: bool, save_cache: str, camera: RobotCamera
    ) -> None:
        self.camera = camera
        self.cell, self.det, self.crop = camera.workcell, _STATE["detector"], _STATE["crop"]
        self.keep_crops, self.save_cache = keep_crops, save_cache
        self.parts: dict[str, dict[str, list[np.ndarray]]] = {}
        self.crops: list[tuple[np.ndarray, float]] = []  # test crops and scales (latency)
        self.cache: dict[str, list[dict[str, Any]]] = {
            key: [] for split in ("train", "dev", "test") for key in (split, f"{split}_described")
        }
        self.out: dict[str, Any] = {
            "index": index,
            "name": name,
            "robot_seed": camera.spec.robot_seed,
            "table_surface": camera.spec.table_surface,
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

        # The robot knows each view's camera pose (its belief): the crop's scale on the table.
        scale = table_metres_per_px(view.table_T_camera, self.camera.intrinsics, view.bbox_px)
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

    def truth_box(self, inst: str, look: Look) -> Any:
        """The object's projected ground-truth box in the view (the true camera pose)."""
        from moc.sim import views

        return views.footprint_box(
            self.cell, inst, look.true_table_T_camera, intrinsics=look.image.intrinsics
        )

    def cache_window(self, split: str, inst: str, look: Look) -> dict[str, Any]:
        """Keep the frame around the object for --save-cache (fully scanned objects only)."""
        record = frame_window(look.image.rgb, self.truth_box(inst, look))
        record["centre_px"] = projected_centre(self.cell, inst, look)
        self.cache[split].append(record)
        return record

    def crop_view(self, look: Look, box: Any, source: str) -> Any:
        """The view of box in look's image, posed where the robot believes its camera was."""
        from moc.sim import views

        rgb = look.image.rgb
        patch = rgb[box.y_px : box.y_px + box.height_px, box.x_px : box.x_px + box.width_px]
        return views.ObjectView(
            crop=np.ascontiguousarray(patch),
            bbox_px=box,
            table_T_camera=look.image.table_T_camera,
            box_source=source,
        )

    def locate(self, bare: Look, pose: Any) -> tuple[tuple[float, float], float] | None:
        """Where the robot finds the object put down, as the scan's locate step: what
        appeared since the spot was seen bare, its centre on the table and radius (m);
        None when nothing stood out whole."""
        from moc.errors import MocError
        from moc.perception.change import appeared_box, changed_mask
        from moc.perception.registration import pixel_ray_table

        look = self.camera.look(pose)
        image, cal = look.image, self.camera.calibration
        try:
            box = appeared_box(changed_mask(bare.image.rgb, image.rgb, valid_mask=image.valid_mask))
        except MocError:
            return None
        u, v = box.x_px + box.width_px / 2.0, box.y_px + box.height_px / 2.0
        point = pixel_ray_table(image.table_T_camera, image.intrinsics, u, v, cal.table_z_camera_m)
        m_per_px = cal.m_per_px_at(float(image.table_T_camera.position_m[2]))
        return (float(point[0]), float(point[1])), 0.5 * math.hypot(
            box.width_px, box.height_px
        ) * m_per_px

    def footprint(self, look: Look, located: tuple[tuple[float, float], float]) -> Any:
        """The located footprint projected into a view (the scan's crop when its proposals
        cannot say)."""
        from moc.model import BoundingBox

        (x_m, y_m), radius_m = located
        image, cal = look.image, self.camera.calibration
        z_m = cal.table_z_camera_m
        u, v, _ = project_points(
            np.array([[x_m, y_m, z_m]]), image.table_T_camera, image.intrinsics
        )
        half = radius_m / cal.m_per_px_at(float(image.table_T_camera.position_m[2]))
        h_px, w_px = image.rgb.shape[:2]
        x0, y0 = max(0, round(float(u[0]) - half)), max(0, round(float(v[0]) - half))
        x1, y1 = min(w_px, round(float(u[0]) + half)), min(h_px, round(float(v[0]) + half))
        if x1 - x0 < 2 or y1 - y0 < 2:
            raise NoObjectError("the located footprint is outside the view")
        return BoundingBox(x_px=x0, y_px=y0, width_px=x1 - x0, height_px=y1 - y0)

    def scan(
        self, inst: str, poses: list[Any], located: tuple[tuple[float, float], float] | None
    ) -> None:
        """The training views: the basic scan's camera poses over the object; each crop's box
        from the proposals, else the located footprint (moc.scan.scanner's crop_of)."""
        from moc.perception.proposals import single_object

        for pose in poses:
            try:
                look = self.camera.look(pose)
                if self.save_cache and self.keep_crops:  # windows only of the fully scanned
                    self.cache_window("train", inst, look)
                if self.crop == "truth":
                    self.add("train", self.crop_view(look, self.truth_box(inst, look), "truth"))
                    continue
                image = look.image
                try:
                    box, source = (
                        single_object(
                            image.rgb,
                            reference_level=self.camera.reference_level,
                            valid_mask=image.valid_mask,
                        ),
                        "proposal",
                    )
                except ProposalError:
                    if located is None:
                        raise
                    box, source = self.footprint(look, located), "footprint"
                self.add("train", self.crop_view(look, box, source))
            except (ProposalError, UnreachableError) as error:  # a view the scan would skip
                self.out["errors"]["train"] += 1
                self.count_error(f"train:{type(error).__name__}")

    def bare_look(self, inst: str, pose: Any, light: Any) -> Look:
        """The table at pose without the object (the detect step's survey), the arm then
        left there: a seven-joint arm's configuration at a pose depends on where it came
        from, and with it the arm's shadow, which survey and detection share when they
        repeat one path (moc.tasks.scene)."""
        here = self.cell.object_pose(inst)
        self.cell.set_object_pose(inst, PARKED, settle=False)
        try:
            return self.camera.look(pose, light)
        finally:
            self.cell.set_object_pose(inst, here, settle=False)

    def held_out(self, inst: str, split: str, views_: list[tuple[Any, Any]]) -> None:
        """The held-out views of split: (camera pose, lighting) each."""
        for pose, light in views_:
            try:
                if self.crop == "truth":
                    look = self.camera.look(pose, light)
                    self.add(split, self.crop_view(look, self.truth_box(inst, look), "truth"))
                    continue
                self.detect(inst, split, pose, light, self.bare_look(inst, pose, light))
            except UnreachableError:
                self.out["errors"][split] += 1
                self.count_error(f"{split}:unreachable")

    def detect(self, inst: str, split: str, pose: Any, light: Any, bare: Look | None) -> None:
        """One held-out view as the robot detects (moc.tasks.scene.detect_objects): what
        appeared since the bare view from the same pose, boxes cut by the border skipped;
        the object's is the one covering its projected centre. No such box is a miss,
        counted, not hidden."""
        look = self.camera.look(pose, light)
        boxes = scene_boxes(look, bare, self.camera.reference_level)
        query, outcome, spurious = scene_query(self.cell, inst, look, boxes)
        looks = [(look, outcome)]
        if outcome == "cut_by_border":
            # The robot's second look (moc.tasks.scene): re-centre over the cut box; that
            # view has no bare one (edge proposals at the table's level).
            self.out["second_looks"][split] += 1
            again = second_look_pose(self.cell, inst, look, boxes, pose)
            if again is not None:
                look = self.camera.look(again, light)
                boxes = scene_boxes(look, None, self.camera.reference_level)
                query, outcome, spurious2 = scene_query(self.cell, inst, look, boxes)
                spurious += spurious2
                outcome = f"second_look_{outcome}"
                looks.append((look, outcome))
                if query is not None:
                    self.out["second_look_recovered"][split] += 1
        if self.save_cache and self.keep_crops:
            for seen, seen_outcome in looks:
                record = self.cache_window(split, inst, seen)
                record["outcome"] = seen_outcome
                record["second_look"] = seen is not looks[0][0]
        self.out["spurious"][split] += spurious
        self.score(split, inst, look, query, outcome)

    def score(self, split: str, inst: str, look: Look, query: Any, outcome: str) -> None:
        """Describe the query, or count the miss (and whether the object was in the frame)."""
        from moc.errors import ConfigError

        h_px, w_px = look.image.rgb.shape[:2]
        try:
            tb = self.truth_box(inst, look)
            in_frame = (
                tb.x_px > 0
                and tb.y_px > 0
                and tb.x_px + tb.width_px < w_px
                and tb.y_px + tb.height_px < h_px
            )
        except ConfigError:  # the object is wholly outside the view
            in_frame = False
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


def _spot(rng: np.random.Generator) -> tuple[float, float, float]:
    """A random (x, y, yaw) in the object area."""
    return (
        float(rng.uniform(*OBJECT_X_M)),
        float(rng.uniform(*OBJECT_Y_M)),
        float(rng.uniform(-math.pi, math.pi)),
    )


def render_object(task: tuple[Any, ...]) -> dict[str, Any]:
    """Take and describe one object's training, dev and test views (in a worker)."""
    from moc.sim import views

    index, name, n_positions, n_dev, n_test, seed, keep_crops, save_cache, spec = task
    rng = np.random.default_rng([seed, index])
    t0 = time.perf_counter()
    camera = robot_camera(spec)
    seen = ObjectViews(index, name, keep_crops, save_cache, camera)
    cell = camera.workcell
    (xa, ya, yaw_a), (xb, yb, yaw_b) = _spot(rng), _spot(rng)
    train = views.scan_camera_poses((xa, ya), rng, n_positions=n_positions)
    held = {
        split: [
            (p, views.random_lighting(rng)) for p in views.heldout_camera_poses((xb, yb), rng, n=n)
        ]
        for split, n in (("dev", n_dev), ("test", n_test))
    }
    # The scan spot seen bare first from the locate view over it, the object put down, the
    # arm still there (moc.scan.scanner).
    locate_pose = views.camera_pose(xa, ya, views.SCAN_HEIGHT_M, 0.0)
    bare_spot = None
    if seen.crop == "proposal":
        with contextlib.suppress(UnreachableError):
            bare_spot = camera.look(locate_pose)
    inst = cell.add_object(name, x_m=xa, y_m=ya, yaw_rad=yaw_a)
    try:
        located = seen.locate(bare_spot, locate_pose) if bare_spot is not None else None
        seen.out["located"] = located is not None
        seen.scan(inst, train, located)
        # Held out: the object moved to a new pose, new camera poses and lighting.
        cell.set_object_pose(inst, cell.resting_pose(xb, yb, yaw_b))
        for split in ("dev", "test"):
            seen.held_out(inst, split, held[split])
    finally:
        cell.remove_object(inst)
    return seen.result(t0)


def render_all(
    args: argparse.Namespace,
    tasks: list[tuple[Any, ...]],
    robots: tuple[RobotSpec, ...],
    calibration_dir: Path,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Calibrate the robots, then render_object of every task in --workers processes
    (progress on stderr): (the objects' data, the robots' summaries)."""
    data: list[dict[str, Any]] = []
    one_thread_per_worker()
    ctx = mp.get_context("spawn")
    progress = TerminalProgress()  # objects rendered, and how fast
    init = (args.crop, args.seed, str(calibration_dir))
    with ctx.Pool(args.workers, initializer=_worker_init, initargs=init) as pool:
        summaries = pool.map(calibrate_robot, robots, chunksize=1)
        for item in pool.imap(render_object, tasks, chunksize=1):
            data.append(item)
            progress("rendered", len(data), len(tasks))
    progress.close()
    return data, summaries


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
