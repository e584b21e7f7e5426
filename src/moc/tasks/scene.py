"""Finding known objects on the table: overhead views, proposals, the instance detector."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from moc.errors import ConfigError, UnreachableError
from moc.geometry import crane_pose
from moc.model import BoundingBox, ObjectModel
from moc.perception.change import appeared_regions, changed_mask
from moc.perception.detector import Detector, Match
from moc.perception.detector_config import PART_NAMES
from moc.perception.metric_shape import table_metres_per_px
from moc.perception.proposals import border_sides, calibrate_reference_level, propose_objects
from moc.perception.registration import pixel_ray_table
from moc.robot import Robot
from moc.tasks.heights import camera_above_hand_m
from moc.types import Image

# Detection views at the basic scan's crop height, so objects appear at the scale the
# detector was trained on.
DETECT_CAMERA_HEIGHT_M = 0.40
# Two detections closer than this on the table are the same object seen twice.
_SAME_OBJECT_M = 0.04
# ... and so are two whose table footprints overlap this much (intersection over union):
# box centres of one object seen from two views drift with perspective by more than
# _SAME_OBJECT_M, while distinct objects resting side by side barely overlap.
_SAME_OBJECT_IOU = 0.5
# Table bounds of a whole sighting's box are widened by this before a cut box's point is
# taken to be that object: box edges fall a few pixels off the object's outline.
_FOOTPRINT_MARGIN_M = 0.01


@dataclass(frozen=True, kw_only=True)
class Detection:
    """An object found in an overhead view: its box, the best labels, its table position."""

    box: BoundingBox
    label: str
    score: float
    xy_m: tuple[float, float]  # where the box centre's ray meets the table plane
    # Table bounds (x_min, y_min, x_max, y_max) of the box's corners' rays on the table plane.
    footprint_xy_m: tuple[float, float, float, float]
    matches: tuple[Match, ...]
    view: int  # index of the overhead view it came from (second looks follow the planned)


def add_model_to_detector(detector: Detector, model: ObjectModel, *, label: str) -> int:
    """Add a model's crops under label, reusing its cached vectors when they are compatible.

    Returns how many vectors were added. Cached parts (words, histograms, outline) are
    recombined with this detector's settings when only the weighting differs; any other
    difference (vocabulary, colour space, masking, SIFT grid) means describing the crops again.
    """
    cache = model.detector
    params = dict(cache.params) if cache is not None else {}
    # Every setting the cached parts depend on must match; the weighting may differ.
    same_parts = all(params.get(key) == value for key, value in detector.parts_params().items())
    if cache is not None and same_parts and set(PART_NAMES) <= set(cache.arrays):
        vectors = detector.combine({name: cache.arrays[name] for name in PART_NAMES})
        detector.add_vectors(label, vectors)
        return len(vectors)
    if not model.crops:
        raise ConfigError(f"model {model.metadata.id} ({label}) has no crops to detect it by")
    # Re-described as the scan's build does: each crop's scale from its camera pose.
    intrinsics = model.metadata.intrinsics
    scales: list[float | None] = [
        table_metres_per_px(crop.table_T_camera, intrinsics, crop.bbox_px) for crop in model.crops
    ]
    detector.add_object(label, [crop.rgb for crop in model.crops], metres_per_px=scales)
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


def _box_centre_px(box: BoundingBox) -> tuple[float, float]:
    # Pixel indices have their centres on whole numbers (cx = (W - 1) / 2).
    return box.x_px + (box.width_px - 1) / 2.0, box.y_px + (box.height_px - 1) / 2.0


def recentre_point_m(
    image: Image, box: BoundingBox, *, table_z_m: float = 0.0
) -> tuple[float, float]:
    """Table (x, y) to look again from for a box cut by the image border.

    Where the ray through the box centre meets the table plane: the visible part of the
    object, so an overhead view centred there holds the whole object unless it is wider
    than about half the view.
    """
    u, v = _box_centre_px(box)
    point = pixel_ray_table(image.table_T_camera, image.intrinsics, u, v, table_z_m)
    return float(point[0]), float(point[1])


def footprint_bounds_m(
    image: Image, box: BoundingBox, *, table_z_m: float = 0.0
) -> tuple[float, float, float, float]:
    """Table bounds (x_min, y_min, x_max, y_max) of a box's corners projected to the table."""
    x0, y0 = box.x_px - 0.5, box.y_px - 0.5
    x1, y1 = x0 + box.width_px, y0 + box.height_px
    corners = np.array(
        [
            pixel_ray_table(image.table_T_camera, image.intrinsics, u, v, table_z_m)[:2]
            for u, v in ((x0, y0), (x1, y0), (x0, y1), (x1, y1))
        ]
    )
    low, high = corners.min(axis=0), corners.max(axis=0)
    return float(low[0]), float(low[1]), float(high[0]), float(high[1])


def second_look_points(
    points_xy_m: Sequence[tuple[float, float]], whole: Sequence[Detection]
) -> list[tuple[float, float]]:
    """The re-centring points (recentre_point_m) that still need a look, in order.

    A point needs one unless a whole sighting covers it (it lies within that box's table
    footprint or _SAME_OBJECT_M of its centre) or an earlier point within _SAME_OBJECT_M
    already gets a look: each cut object is looked at once.
    """
    chosen: list[tuple[float, float]] = []
    for point in points_xy_m:
        covered = any(
            math.dist(point, det.xy_m) < _SAME_OBJECT_M
            or (
                det.footprint_xy_m[0] - _FOOTPRINT_MARGIN_M
                <= point[0]
                <= det.footprint_xy_m[2] + _FOOTPRINT_MARGIN_M
                and det.footprint_xy_m[1] - _FOOTPRINT_MARGIN_M
                <= point[1]
                <= det.footprint_xy_m[3] + _FOOTPRINT_MARGIN_M
            )
            for det in whole
        )
        if not covered and all(math.dist(point, c) >= _SAME_OBJECT_M for c in chosen):
            chosen.append(point)
    return chosen


@dataclass(frozen=True, kw_only=True)
class BareTable:
    """The table seen empty from each detection view, before anything was put down on it."""

    views: tuple[Image, ...]  # one per view point, in the order they were planned
    # The proposals' level for this table (calibrate_reference_level over the views): a
    # busy wood or cloth needs a higher one than moc's default table.
    reference_level: float


def survey_bare_table(
    robot: Robot,
    view_points_xy_m: Sequence[tuple[float, float]],
    *,
    camera_height_m: float = DETECT_CAMERA_HEIGHT_M,
) -> BareTable:
    """Look at the empty table from each detection view (robot time: one move and one
    capture each), for detect_objects to compare with once objects are down."""
    above_hand_m = camera_above_hand_m(robot)
    views = []
    for x_m, y_m in view_points_xy_m:
        robot.move_hand(crane_pose(x_m, y_m, camera_height_m - above_hand_m, 0.0))
        views.append(robot.camera())
    level = calibrate_reference_level([v.rgb for v in views], valid_mask=views[0].valid_mask)
    return BareTable(views=tuple(views), reference_level=level)


def _boxes(
    image: Image, reference_level: float | None, bare: Image | None
) -> list[tuple[BoundingBox, bool]]:
    """(box, cut by the border) of each object proposal in one overhead image: what appeared
    since the bare view from the same place when there is one, else edge proposals."""
    if bare is not None:
        change = changed_mask(bare.rgb, image.rgb, valid_mask=image.valid_mask)
        return [(box, bool(sides)) for box, sides in appeared_regions(change)]
    boxes = propose_objects(image.rgb, reference_level=reference_level, valid_mask=image.valid_mask)
    return [(box, bool(border_sides(box, image.rgb.shape[:2]))) for box in boxes]


def _detect_and_cut(
    image: Image,
    detector: Detector,
    *,
    view: int,
    reference_level: float | None,
    bare: Image | None = None,
) -> tuple[list[Detection], list[BoundingBox]]:
    """(detections of the whole boxes, the boxes cut by the border) of one overhead image."""
    rgb = image.rgb
    found = []
    cut = []
    for box, is_cut in _boxes(image, reference_level, bare):
        if is_cut:
            cut.append(box)
            continue
        crop = rgb[box.y_px : box.y_px + box.height_px, box.x_px : box.x_px + box.width_px]
        scale = table_metres_per_px(image.table_T_camera, image.intrinsics, box)
        matches = detector.predict(np.ascontiguousarray(crop), top=3, metres_per_px=scale)
        found.append(
            Detection(
                box=box,
                label=matches[0].label,
                score=matches[0].score,
                xy_m=recentre_point_m(image, box),
                footprint_xy_m=footprint_bounds_m(image, box),
                matches=tuple(matches),
                view=view,
            )
        )
    return found, cut


def detect_in_image(
    image: Image, detector: Detector, *, view: int = 0, reference_level: float | None = None
) -> list[Detection]:
    """Detections for every proposal in one overhead image (boxes cut by the border skipped)."""
    return _detect_and_cut(image, detector, view=view, reference_level=reference_level)[0]


def footprint_iou(a: Detection, b: Detection) -> float:
    """Intersection over union of two detections' table footprints (0 when disjoint)."""
    (ax0, ay0, ax1, ay1), (bx0, by0, bx1, by1) = a.footprint_xy_m, b.footprint_xy_m
    inter = max(0.0, min(ax1, bx1) - max(ax0, bx0)) * max(0.0, min(ay1, by1) - max(ay0, by0))
    union = (ax1 - ax0) * (ay1 - ay0) + (bx1 - bx0) * (by1 - by0) - inter
    return inter / union if union > 0 else 0.0


def same_object(a: Detection, b: Detection) -> bool:
    """Whether two sightings are one object: centres close, or footprints overlapping."""
    return math.dist(a.xy_m, b.xy_m) < _SAME_OBJECT_M or footprint_iou(a, b) >= _SAME_OBJECT_IOU


def _merge(merged: list[Detection], found: Sequence[Detection]) -> None:
    """Add detections to merged; of two sightings of one object the higher score stays."""
    for det in found:
        twin = next((m for m in merged if same_object(m, det)), None)
        if twin is None:
            merged.append(det)
        elif det.score > twin.score:
            merged[merged.index(twin)] = det


def detect_objects(
    robot: Robot,
    detector: Detector,
    view_points_xy_m: Sequence[tuple[float, float]],
    *,
    camera_height_m: float = DETECT_CAMERA_HEIGHT_M,
    reference_level: float | None = None,
    second_look: bool = True,
    bare: BareTable | None = None,
) -> list[Detection]:
    """Look down from each view point, detect, and merge sightings of the same object.

    With second_look, an object cut by the border of every view it appeared in is looked
    at once more from over its visible part (recentre_point_m, second_look_points); what a
    second look cuts is not followed further. With bare (survey_bare_table over the same
    view points), the planned views propose what appeared since, and second looks use the
    bare table's reference level.
    """
    if bare is not None:
        if len(bare.views) != len(view_points_xy_m):
            raise ConfigError(
                f"the bare table was seen from {len(bare.views)} views, detection plans "
                f"{len(view_points_xy_m)}: survey the same view points"
            )
        reference_level = bare.reference_level
    merged: list[Detection] = []
    whole: list[Detection] = []
    camera_off_hand_xy = np.zeros(2)  # where the camera sits beside the hand (yaw 0)
    # The robot's nominal camera mount sets the view height; each image reports where the
    # camera really was.
    above_hand_m = camera_above_hand_m(robot)

    def look(x_m: float, y_m: float, view: int) -> list[tuple[float, float]]:
        """Detect with the hand over (x, y); the re-centring points of the boxes it cut."""
        nonlocal camera_off_hand_xy
        robot.move_hand(crane_pose(x_m, y_m, camera_height_m - above_hand_m, 0.0))
        image = robot.camera()
        camera_off_hand_xy = image.table_T_camera.position_m[:2] - robot.hand_pose().position_m[:2]
        empty = bare.views[view] if bare is not None and view < len(bare.views) else None
        found, cut = _detect_and_cut(
            image, detector, view=view, reference_level=reference_level, bare=empty
        )
        whole.extend(found)
        _merge(merged, found)
        return [recentre_point_m(image, box) for box in cut]

    cut_points: list[tuple[float, float]] = []
    for index, (x_m, y_m) in enumerate(view_points_xy_m):
        cut_points += look(x_m, y_m, index)
    if second_look:
        view = len(view_points_xy_m)
        for point in second_look_points(cut_points, whole):
            # Skipped when an earlier second look already saw this object whole.
            if second_look_points([point], whole):
                # The camera, not the hand, over the point; what this view cuts is not
                # followed.
                hand_xy = np.asarray(point) - camera_off_hand_xy
                try:
                    look(float(hand_xy[0]), float(hand_xy[1]), view)
                except UnreachableError:
                    continue  # beyond the arm's reach: the planned views are all there is
                view += 1
    return sorted(merged, key=lambda d: -d.score)
