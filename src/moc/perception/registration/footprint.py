"""Which pixels of a registration template are the object: its height map's footprint.

A template holds the table it was scanned on around the object. Matched on another robot's
table (another wood, another cloth) that table matches nothing and drags the fix towards
whatever looks like it (a tomato can's template "found" 11-23 cm away). The model's height
map says where the object stands: each raised cell of its largest patch, projected into the
template at the table and at its top (a tall object's sides lean out from the centre), is
the object's part of the template; the rest is not matched.

On another robot's table the footprint is pulled in from its edge (edge_px > 0), not pushed
out: the IR's mixed readings at edges already widen it by a reading or two, and the
localizer's shading channel (a high-pass at 4 template pixels) carries the scan table's
texture that far into the object. A ring of the old table left in the mask took a tuna
can's best score on another robot's cloth from 0.73-0.77 (its own table) to 0.30-0.35,
under the localizer's 0.45, with the fix still on the can; pulled in 6 px, 0.72-0.81 (dev
robots 5 and 101, four heights).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.model import DepthData, RegistrationCrop
from moc.perception.grasps import GraspConfig, object_cells
from moc.perception.registration.prepare import trusted_weights

__all__ = ["footprint_weights"]


# How far the mask's edge lies inside the footprint's (template pixels; negative: outside).
# On the table the object was scanned on, the mask reaches a little past the footprint, for
# the IR's and the camera's disagreement: the object's edge against that table is its
# outline (a mug's rim). On another table that ring is the old table, so it is pulled in.
SAME_TABLE_EDGE_PX = -5
OTHER_TABLE_EDGE_PX = 6


def footprint_weights(
    crop: RegistrationCrop, depth: DepthData, *, edge_px: int = OTHER_TABLE_EDGE_PX
) -> NDArray[np.float32] | None:
    """1 on the object's pixels of the template (n, n), 0 elsewhere: the footprint pulled
    edge_px inside its edge (parts narrower than that kept whole), or pushed -edge_px out;
    the whole footprint when the pulled-in one is too small to trust, and None when that
    covers too little or too much of the template's disc (prepare.trusted_weights)."""
    grid = np.asarray(depth.heightmap_m, dtype=np.float32)
    rows, cols = np.nonzero(object_cells(grid, GraspConfig().min_object_height_m))
    if rows.size == 0:
        return None
    n = crop.rgb.shape[0]
    cam = crop.table_T_camera
    table_z_m = float(cam.position_m[2]) - crop.height_m
    px_per_ray = crop.height_m / crop.m_per_px  # template pixels per unit of ray slope
    # Each cell's 4 corners at the table and at its top: (cells, 8, 3) table points.
    half_m = depth.cell_m / 2.0
    corners = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * half_m
    centres_xy_m = np.stack(
        [depth.origin_xy_m[0] + cols * depth.cell_m, depth.origin_xy_m[1] + rows * depth.cell_m],
        axis=1,
    )
    square_xy_m = centres_xy_m[:, None, :] + corners[None]  # (cells, 4, 2)
    top_z_m = (table_z_m + grid[rows, cols])[:, None, None]
    points = np.concatenate(
        [
            np.concatenate([square_xy_m, np.full_like(square_xy_m[..., :1], table_z_m)], axis=2),
            np.concatenate([square_xy_m, np.broadcast_to(top_z_m, (rows.size, 4, 1))], axis=2),
        ],
        axis=1,
    )  # (cells, 8, 3)
    inverse = cam.inverse()
    in_camera = points @ inverse.rotation.T + inverse.position_m  # (cells, 8, 3)
    mask = np.zeros((n, n), dtype=np.uint8)
    for cell in in_camera:
        ahead = cell[cell[:, 2] > 1e-6]
        if len(ahead) >= 3:
            uv_px = (n - 1) / 2.0 + px_per_ray * ahead[:, :2] / ahead[:, 2:3]
            hull = cv2.convexHull(uv_px.astype(np.float32)).astype(np.int32)
            cv2.fillConvexPoly(mask, hull, 1)
    if edge_px < 0:
        kernel = np.ones((1 - 2 * edge_px, 1 - 2 * edge_px), np.uint8)
        return trusted_weights(np.asarray(cv2.dilate(mask, kernel), dtype=np.uint8))
    if edge_px > 0:
        kernel = np.ones((2 * edge_px + 1, 2 * edge_px + 1), np.uint8)
        body = np.asarray(cv2.erode(mask, kernel), dtype=np.uint8)
        # Parts narrower than the inset (a mug's handle, a spoon's stem) stay whole: they
        # are what tells the object's turns apart, and an inset would erase them.
        thin = mask & (1 - np.asarray(cv2.dilate(body, kernel), dtype=np.uint8))
        inset = trusted_weights(body | thin)
        if inset is not None:
            return inset
    return trusted_weights(mask)
