"""A held-out view as the robot's detect step reads it: its boxes, the object's query, the
second look."""

from __future__ import annotations

from typing import Any

import numpy as np

from .camera import Look, project_points


def scene_boxes(look: Look, bare: Look | None, reference_level: float) -> list[tuple[Any, bool]]:
    """(box, cut by the border) of what the robot proposes in one view (moc.tasks.scene).

    With the bare table seen from the same pose first (the detect step's survey): what
    appeared since. Without (a second look): edge proposals at the table's reference level.
    The robot's own fingers never count (the image's valid mask).
    """
    from moc.perception.change import appeared_regions, changed_mask
    from moc.perception.proposals import border_sides, propose_objects

    image = look.image
    if bare is not None:
        change = changed_mask(bare.image.rgb, image.rgb, valid_mask=image.valid_mask)
        return [(box, bool(sides)) for box, sides in appeared_regions(change)]
    boxes = propose_objects(image.rgb, reference_level=reference_level, valid_mask=image.valid_mask)
    return [(box, bool(border_sides(box, image.rgb.shape[:2]))) for box in boxes]


def _covers(box: Any, u: float, v: float) -> bool:
    return bool(
        box.x_px <= u < box.x_px + box.width_px and box.y_px <= v < box.y_px + box.height_px
    )


def scene_query(
    cell: Any, inst: str, look: Look, boxes: list[tuple[Any, bool]]
) -> tuple[Any, str, int]:
    """(the object's query view or None, outcome, spurious boxes) of one held-out view.

    The object's box is the whole box (not cut by the border: the robot's detection step
    skips those) covering the projection of its bounding-box centre (the smallest if
    several). Outcomes: "proposed", "cut_by_border" (only a border-cut box covers the
    centre), "not_proposed".
    """
    from moc.sim import views

    u, v = projected_centre(cell, inst, look)
    inner = [b for b, cut in boxes if not cut]
    hits = sorted((b for b in inner if _covers(b, u, v)), key=lambda b: b.width_px * b.height_px)
    spurious = len(inner) - len(hits[:1])
    if not hits:
        outcome = "cut_by_border" if any(_covers(b, u, v) for b, _ in boxes) else "not_proposed"
        return None, outcome, spurious
    box = hits[0]
    rgb = look.image.rgb
    patch = rgb[box.y_px : box.y_px + box.height_px, box.x_px : box.x_px + box.width_px]
    view = views.ObjectView(
        crop=np.ascontiguousarray(patch),
        bbox_px=box,
        table_T_camera=look.image.table_T_camera,  # where the robot believes its camera was
        box_source="scene",
        image=rgb,
    )
    return view, "proposed", spurious


def second_look_pose(
    cell: Any, inst: str, look: Look, boxes: list[tuple[Any, bool]], asked: Any
) -> Any:
    """The camera pose of the robot's second look at a border-cut object, or None.

    As moc.tasks.scene: the box covering the object's projected centre touches the border,
    so the camera moves over the table point the robot sees under that box's centre (same
    height and orientation as the view it asked for, asked).
    """
    from moc.perception.registration import pixel_ray_table

    u, v = projected_centre(cell, inst, look)
    cut = sorted(
        (b for b, is_cut in boxes if is_cut and _covers(b, u, v)),
        key=lambda b: b.width_px * b.height_px,
    )
    if not cut:
        return None
    box, image = cut[0], look.image
    point = pixel_ray_table(
        image.table_T_camera,
        image.intrinsics,
        box.x_px + box.width_px / 2.0,
        box.y_px + box.height_px / 2.0,
        0.0,
    )
    position = np.array([point[0], point[1], asked.position_m[2]])
    return type(asked).from_rotation(asked.rotation, position)


def projected_centre(cell: Any, inst: str, look: Look) -> tuple[float, float]:
    """Pixel (u, v) of the object's bounding-box centre in the view (the true camera pose,
    the calibrated intrinsics of the undistorted image)."""
    ez = cell.object_spec(inst).extents_m[2]
    centre_table = cell.object_pose(inst).matrix() @ np.array([0.0, 0.0, ez / 2.0, 1.0])
    u, v, _ = project_points(
        centre_table[None, :3], look.true_table_T_camera, look.image.intrinsics
    )
    return float(u[0]), float(v[0])


def frame_window(
    rgb: np.ndarray, truth_box: Any, margin_px: int = 40, stride_px: int = 5
) -> dict[str, Any]:
    """The frame around the object's truth box (origin on the proposal cell grid), for --save-cache."""
    tb = truth_box
    x0 = max(0, (tb.x_px - margin_px) // stride_px * stride_px)
    y0 = max(0, (tb.y_px - margin_px) // stride_px * stride_px)
    x1 = min(rgb.shape[1], tb.x_px + tb.width_px + margin_px)
    y1 = min(rgb.shape[0], tb.y_px + tb.height_px + margin_px)
    return {
        "window": np.ascontiguousarray(rgb[y0:y1, x0:x1]),
        "origin_px": (x0, y0),
        "frame_hw": rgb.shape[:2],
        "truth_box": (tb.x_px, tb.y_px, tb.width_px, tb.height_px),
    }
