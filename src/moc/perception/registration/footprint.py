"""Which pixels of a registration template are the object: its height map's footprint.

A template holds the table it was scanned on around the object. Matched on another robot's
table (another wood, another cloth) that table matches nothing and drags the fix towards
whatever looks like it (a tomato can's template "found" 11-23 cm away). The model's height
map says where the object stands: each raised cell of its largest patch, projected into the
template at the table and at its top (a tall object's sides lean out from the centre), and
dilated a little for the IR's and the camera's disagreement, is the object's part of the
template; the rest is not matched.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.model import DepthData, RegistrationCrop
from moc.perception.grasps import GraspConfig, largest_patch

__all__ = ["footprint_weights"]

_MIN_SHARE, _MAX_SHARE = 0.03, 0.9  # of the template's disc, else the mask is not used


def footprint_weights(
    crop: RegistrationCrop, depth: DepthData, *, dilate_px: int = 5
) -> NDArray[np.float32] | None:
    """1 on the object's pixels of the template (n, n), 0 elsewhere; None when the footprint
    covers too little or too much of the template's disc to trust."""
    grid = np.asarray(depth.heightmap_m, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        raised = np.isfinite(grid) & (grid > GraspConfig().min_object_height_m)
    if not raised.any():
        return None
    rows, cols = np.nonzero(largest_patch(raised))
    n = crop.rgb.shape[0]
    cam = crop.table_T_camera
    to_camera = cam.inverse()
    table_z_m = float(cam.position_m[2]) - crop.height_m
    px_per_ray = crop.height_m / crop.m_per_px  # template pixels per unit of ray slope
    half_m = depth.cell_m / 2.0
    mask = np.zeros((n, n), dtype=np.uint8)
    corners = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * half_m
    for r, c in zip(rows, cols, strict=True):
        x_m = depth.origin_xy_m[0] + c * depth.cell_m
        y_m = depth.origin_xy_m[1] + r * depth.cell_m
        points = []
        for z_m in (table_z_m, table_z_m + float(grid[r, c])):
            for dx_m, dy_m in corners:
                p = to_camera.transform_point(np.array([x_m + dx_m, y_m + dy_m, z_m]))
                if p[2] <= 1e-6:
                    continue
                points.append(
                    (
                        (n - 1) / 2.0 + px_per_ray * p[0] / p[2],
                        (n - 1) / 2.0 + px_per_ray * p[1] / p[2],
                    )
                )
        if len(points) >= 3:
            hull = cv2.convexHull(np.asarray(points, dtype=np.float32)).astype(np.int32)
            cv2.fillConvexPoly(mask, hull, 1)
    if dilate_px > 0:
        kernel = np.ones((2 * dilate_px + 1, 2 * dilate_px + 1), np.uint8)
        mask = np.asarray(cv2.dilate(mask, kernel), dtype=np.uint8)
    centre = (n - 1) / 2.0
    yy, xx = np.mgrid[0:n, 0:n]
    disc = (xx - centre) ** 2 + (yy - centre) ** 2 <= (centre - 1.0) ** 2
    share = float(np.count_nonzero(mask.astype(bool) & disc)) / float(np.count_nonzero(disc))
    if not _MIN_SHARE <= share <= _MAX_SHARE:
        return None
    return mask.astype(np.float32)
