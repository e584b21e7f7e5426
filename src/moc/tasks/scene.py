"""Finding known objects on the table: overhead views, proposals, the instance detector."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from moc.errors import ConfigError
from moc.geometry import crane_pose
from moc.model import BoundingBox, ObjectModel
from moc.perception.detector import Detector, Match
from moc.perception.proposals import border_sides, propose_objects
from moc.perception.registration import pixel_ray_table
from moc.robot import Robot
from moc.types import Image

# Detection views at the basic scan's crop height, so objects appear at the scale the
# detector was trained on.
DETECT_CAMERA_HEIGHT_M = 0.40
# The camera sits about this far above the fingertip point on the simulated Baxter; the
# true offset is read from each image, so this only sets the view height approximately.
_CAMERA_ABOVE_HAND_M = 0.105
# Two detections closer than this on the table are the same object seen twice.
_SAME_OBJECT_M = 0.04


@dataclass(frozen=True, kw_only=True)
class Detection:
    """An object found in an overhead view: its box, the best labels, its table position."""

    box: BoundingBox
    label: str
    score: float
    xy_m: tuple[float, float]  # where the box centre's ray meets the table plane
    matches: tuple[Match, ...]
    view: int  # index of the overhead view it came from


def add_model_to_detector(detector: Detector, model: ObjectModel, *, label: str) -> int:
    """Add a model's crops under label, reusing its cached vectors when they are compatible.

    Returns how many vectors were added. Cached word counts and colour histograms are
    recombined with this detector's settings when only the weighting differs; a different
    vocabulary means describing the crops again.
    """
    cache = model.detector
    params = dict(cache.params) if cache is not None else {}
    own = detector.cache_params()
    same_words = all(
        params.get(key) == own[key]
        for key in ("vocabulary", "words", "colour_bins", "sift_size_px", "sift_stride_px")
    )
    if cache is not None and same_words and {"word_counts", "colour"} <= set(cache.arrays):
        vectors = detector.combine(cache.arrays["word_counts"], cache.arrays["colour"])
        detector.add_vectors(label, vectors)
        return len(vectors)
    if not model.crops:
        raise ConfigError(f"model {model.metadata.id} ({label}) has no crops to detect it by")
    detector.add_object(label, [crop.rgb for crop in model.crops])
    return len(model.crops)


def overhead_view_points(
    x_range_m: tuple[float, float], y_range_m: tuple[float, float], *, spacing_m: float = 0.2
) -> list[tuple[float, float]]:
    """Hand positions for overhead views covering a rectangle of the table."""
    if spacing_m <= 0:
        raise ConfigError(f"spacing_m must be > 0, got {spacing_m}")
    points = []
    for lo, hi in (x_range_m, y_range_m):
        n = max(1, math.ceil((hi - lo) / spacing_m))
        points.append([lo + (hi - lo) * (i + 0.5) / n for i in range(n)])
    return [(x, y) for x in points[0] for y in points[1]]


def detect_in_image(
    image: Image, detector: Detector, *, view: int = 0, reference_level: float | None = None
) -> list[Detection]:
    """Detections for every proposal in one overhead image (boxes cut by the border skipped)."""
    rgb = image.rgb
    found = []
    for box in propose_objects(rgb, reference_level=reference_level):
        if border_sides(box, rgb.shape[:2]):
            continue  # cut off: another view sees it whole
        crop = rgb[box.y_px : box.y_px + box.height_px, box.x_px : box.x_px + box.width_px]
        matches = detector.predict(np.ascontiguousarray(crop), top=3)
        centre = pixel_ray_table(
            image.table_T_camera,
            image.intrinsics,
            box.x_px + box.width_px / 2.0,
            box.y_px + box.height_px / 2.0,
            0.0,
        )
        found.append(
            Detection(
                box=box,
                label=matches[0].label,
                score=matches[0].score,
                xy_m=(float(centre[0]), float(centre[1])),
                matches=tuple(matches),
                view=view,
            )
        )
    return found


def detect_objects(
    robot: Robot,
    detector: Detector,
    view_points_xy_m: Sequence[tuple[float, float]],
    *,
    camera_height_m: float = DETECT_CAMERA_HEIGHT_M,
    reference_level: float | None = None,
) -> list[Detection]:
    """Look down from each view point, detect, and merge sightings of the same object."""
    merged: list[Detection] = []
    for index, (x_m, y_m) in enumerate(view_points_xy_m):
        robot.move_hand(crane_pose(x_m, y_m, camera_height_m - _CAMERA_ABOVE_HAND_M, 0.0))
        image = robot.camera()
        for det in detect_in_image(image, detector, view=index, reference_level=reference_level):
            twin = next(
                (m for m in merged if math.dist(m.xy_m, det.xy_m) < _SAME_OBJECT_M),
                None,
            )
            if twin is None:
                merged.append(det)
            elif det.score > twin.score:
                merged[merged.index(twin)] = det
    return sorted(merged, key=lambda d: -d.score)
