"""The localizer under a lab's light and its own arm: shadows, fingers in view, a tracker's
prior. Synthetic overhead images, so every pixel's truth is known."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from moc.errors import ConfigError, LocalizationError
from moc.geometry import Pose
from moc.model import DepthData, RegistrationCrop
from moc.perception.registration import (
    Localizer,
    RegistrationConfig,
    SearchPrior,
    footprint_weights,
    make_registration_crop,
)
from moc.perception.registration.prepare import fill_unseen
from moc.types import CameraIntrinsics, Image

INTR = CameraIntrinsics.from_fovy(640, 400, 55.0)
# Straight down from 0.3 m: image +u is table +x, image +v is table -y.
CAM = Pose.from_rotation(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 0.3]))
M_PER_PX = 0.3 / INTR.fx_px


def table(seed: int) -> NDArray[np.uint8]:
    """A wood-brown table with a smooth random grain (400, 640, 3)."""
    rng = np.random.default_rng(seed)
    grain = cv2.resize(rng.random((40, 64)).astype(np.float32), (640, 400))
    base = np.array([150.0, 105.0, 70.0], dtype=np.float32)
    return np.clip(base * (0.8 + 0.4 * grain[..., None]), 0, 255).astype(np.uint8)


def object_patch(seed: int) -> NDArray[np.uint8]:
    """A 60 x 40 px printed box top: green with a pale label and dark print."""
    rng = np.random.default_rng(seed)
    patch = np.zeros((40, 60, 3), dtype=np.uint8)
    patch[:] = (60, 140, 50)
    patch[8:32, 10:38] = (225, 220, 190)
    print_px = rng.random((24, 28)) < 0.25
    patch[8:32, 10:38][print_px] = (40, 30, 30)
    return patch


def put(rgb: NDArray[np.uint8], patch: NDArray[np.uint8], u_px: int, v_px: int) -> None:
    """Paste patch with its centre at pixel (u, v)."""
    h, w = patch.shape[:2]
    rgb[v_px - h // 2 : v_px - h // 2 + h, u_px - w // 2 : u_px - w // 2 + w] = patch


def shadow(rgb: NDArray[np.uint8], where: NDArray[np.bool_], dim: float = 0.45) -> None:
    """Darken the pixels where (H, W): direct light blocked, ambient left."""
    rgb[where] = (rgb[where].astype(np.float32) * dim).astype(np.uint8)


def image(rgb: NDArray[np.uint8], valid: NDArray[np.bool_] | None = None) -> Image:
    """The overhead view rgb from CAM, with its seen pixels (None: all)."""
    return Image(rgb=rgb, intrinsics=INTR, table_T_camera=CAM, robot_time_s=0.0, valid_mask=valid)


def table_xy(u_px: float, v_px: float) -> tuple[float, float]:
    """The table point seen at pixel (u, v)."""
    return ((u_px - INTR.cx_px) * M_PER_PX, -(v_px - INTR.cy_px) * M_PER_PX)


def scan_crop(seed: int, *, shadowed: bool) -> tuple[RegistrationCrop, tuple[float, float]]:
    """A registration crop of the object at the image centre, the arm's shadow over its left
    half if shadowed; and the table point the crop's centre sees."""
    rgb = table(seed)
    cu, cv = round(INTR.cx_px), round(INTR.cy_px)
    put(rgb, object_patch(seed), cu, cv)
    if shadowed:
        cols = np.arange(640)[None, :] < cu
        rows = np.arange(400)[:, None] > cv - 60
        shadow(rgb, cols & rows)
    crop = make_registration_crop(image(rgb), table_z_m=0.0)
    return crop, table_xy(INTR.cx_px, INTR.cy_px)


def located(
    config: RegistrationConfig, crop: RegistrationCrop, view: Image, **kw: Any
) -> tuple[float, float]:
    """Where the localizer puts the registered frame in view (table x, y)."""
    reg = Localizer(config).locate(view, [crop], **kw)
    return reg.x_m, reg.y_m


def test_the_arms_shadow_across_the_object_at_scan_time_does_not_move_the_fix() -> None:
    crop, _ = scan_crop(11, shadowed=True)
    rgb = table(12)
    u, v = 380, 170
    put(rgb, object_patch(11), u, v)
    # Now the light comes from elsewhere: a shadow band beside the object, not over it.
    band = (np.arange(640)[None, :] > 420) & (np.arange(400)[:, None] > 120)
    shadow(rgb, np.broadcast_to(band, (400, 640)).copy())
    want = table_xy(u - 0.5, v - 0.5)  # the patch's centre lies between pixels
    shading = located(RegistrationConfig(suppress_static=False), crop, image(rgb))
    gray = located(RegistrationConfig(suppress_static=False, channels="gray"), crop, image(rgb))
    # Within 3 px (the scan's shadow edge stays, as an edge across the object) ...
    assert math.dist(shading, want) < 3 * M_PER_PX
    # ... where the grey level matches the shadowed half to the new shadow, 10 cm off.
    assert math.dist(gray, want) > 50 * M_PER_PX


def test_the_robots_own_fingers_are_not_matched() -> None:
    crop, _ = scan_crop(21, shadowed=False)
    rgb = table(22)
    scuffed = object_patch(21)
    scuffed[30:40, 40:60] = (120, 90, 60)  # the real object is partly hidden ...
    put(rgb, scuffed, 420, 260)
    # ... and a finger in view looks exactly like the template (the worst case).
    put(rgb, object_patch(21), 200, 130)
    valid = np.ones((400, 640), dtype=bool)
    valid[100:160, 160:240] = False
    cfg = RegistrationConfig(suppress_static=False)
    real, finger = table_xy(419.5, 259.5), table_xy(199.5, 129.5)
    assert math.dist(located(cfg, crop, image(rgb)), finger) < 3 * M_PER_PX  # unmasked
    assert math.dist(located(cfg, crop, image(rgb, valid)), real) < 3 * M_PER_PX


def test_unseen_pixels_are_filled_from_the_seen_ones_around_them() -> None:
    rgb = table(23).astype(np.float32)
    valid = np.ones((400, 640), dtype=bool)
    valid[100:300, 200:440] = False  # wider than the first sigma reaches
    rgb[~valid] = 0.0  # a black finger
    filled = fill_unseen(rgb, valid, 6.0)
    assert np.array_equal(filled[valid], rgb[valid])
    seen_low, seen_high = rgb[valid].min(axis=0), rgb[valid].max(axis=0)
    inside = filled[~valid]
    assert (inside >= seen_low - 1.0).all() and (inside <= seen_high + 1.0).all()
    grey = fill_unseen(rgb[..., 0], valid, 6.0)  # (H, W) too
    assert grey.shape == (400, 640) and float(grey[200, 320]) > 0.5 * float(seen_low[0])
    assert fill_unseen(rgb, np.zeros_like(valid), 6.0) is rgb  # nothing seen: nothing to fill from
    with pytest.raises(ConfigError, match="valid mask"):
        fill_unseen(rgb, valid[:10], 6.0)


def test_a_prior_keeps_the_search_near_the_tracked_object() -> None:
    crop, _ = scan_crop(31, shadowed=False)
    rgb = table(32)
    put(rgb, object_patch(31), 200, 200)
    put(rgb, object_patch(31), 450, 200)  # a twin 250 px (~10 cm) away
    cfg = RegistrationConfig(suppress_static=False)
    right = table_xy(449.5, 199.5)
    left = table_xy(199.5, 199.5)
    near_right = SearchPrior(xy_m=(right[0] + 0.01, right[1]), radius_m=0.03)
    near_left = SearchPrior(xy_m=(left[0] - 0.01, left[1]), radius_m=0.03)
    assert math.dist(located(cfg, crop, image(rgb), prior=near_right), right) < 3 * M_PER_PX
    assert math.dist(located(cfg, crop, image(rgb), prior=near_left), left) < 3 * M_PER_PX
    # A prior near the border: the window is clipped to the image and still finds it.
    rgb2 = table(33)
    put(rgb2, object_patch(31), 520, 120)  # the window is cut by the top border
    edge = table_xy(519.5, 119.5)
    near_edge = SearchPrior(xy_m=(edge[0] + 0.01, edge[1] - 0.01), radius_m=0.03)
    assert math.dist(located(cfg, crop, image(rgb2), prior=near_edge), edge) < 3 * M_PER_PX
    with pytest.raises(LocalizationError, match="out of view"):
        located(cfg, crop, image(rgb), prior=SearchPrior(xy_m=(1.0, 1.0)))
    with pytest.raises(ConfigError, match="radius_m"):
        SearchPrior(xy_m=(0.0, 0.0), radius_m=0.0)


def box_depth(centre_xy_m: tuple[float, float], size_m: tuple[float, float]) -> DepthData:
    """A 1 cm height map of a 3 cm tall box of size_m centred at centre_xy_m."""
    cell_m = 0.01
    xs = np.arange(-0.1, 0.1001, cell_m)
    grid = np.zeros((len(xs), len(xs)), dtype=np.float32)
    inside_x = np.abs(xs - centre_xy_m[0]) <= size_m[0] / 2
    inside_y = np.abs(xs - centre_xy_m[1]) <= size_m[1] / 2
    grid[np.ix_(inside_y, inside_x)] = 0.03
    grid[0, 0] = 0.02  # a noise cell on the table, away from the box
    return DepthData(heightmap_m=grid, cell_m=cell_m, origin_xy_m=(-0.1, -0.1))


def test_the_height_maps_footprint_marks_the_objects_pixels_of_a_template() -> None:
    crop, (x0_m, y0_m) = scan_crop(41, shadowed=False)
    size_m = (60 * M_PER_PX, 40 * M_PER_PX)  # the patch, in metres on the table
    mask = footprint_weights(crop, box_depth((x0_m, y0_m), size_m))
    assert mask is not None and mask.shape == crop.rgb.shape[:2]
    n = mask.shape[0]
    # The patch fills the template's middle, 30 x 20 template pixels (a template pixel is 2
    # image pixels here), pulled in by the inset (6 px) from its edge.
    assert mask[n // 2, n // 2] == 1.0 and mask[n // 2, n // 2 + 8] == 1.0
    assert mask[n // 2, n // 2 + 12] == 0.0 and mask[n // 2 + 7, n // 2] == 0.0  # the ring
    assert mask[5, 5] == 0.0 and mask[n // 2, n - 5] == 0.0  # table, and not the noise cell
    whole = footprint_weights(crop, box_depth((x0_m, y0_m), size_m), edge_px=0)
    assert whole is not None and whole[n // 2, n // 2 + 12] == 1.0  # the footprint itself
    # On the table it was scanned on, the mask reaches 5 px past the footprint instead.
    wide = footprint_weights(crop, box_depth((x0_m, y0_m), size_m), edge_px=-5)
    assert wide is not None and wide[n // 2, n // 2 + 18] == 1.0 and wide[5, 5] == 0.0
    assert footprint_weights(crop, box_depth((5.0, 5.0), size_m)) is None  # nothing raised


def test_a_thin_objects_footprint_is_kept_whole_when_the_inset_would_leave_nothing() -> None:
    crop, (x0_m, y0_m) = scan_crop(41, shadowed=False)
    # A utensil-like strip 5 x 40 template pixels: 6 px in from its edge nothing is left.
    thin = footprint_weights(crop, box_depth((x0_m, y0_m), (10 * M_PER_PX, 80 * M_PER_PX)))
    assert thin is not None
    n = thin.shape[0]
    assert thin[n // 2, n // 2] == 1.0 and thin[n // 2, n // 2 + 10] == 0.0


def test_a_handle_narrower_than_the_inset_is_kept_whole() -> None:
    crop, (x0_m, y0_m) = scan_crop(41, shadowed=False)
    body = box_depth((x0_m, y0_m), (60 * M_PER_PX, 40 * M_PER_PX))
    # A handle 8 template pixels wide (16 image pixels) sticking out along +x of the body.
    handle = box_depth((x0_m + 42 * M_PER_PX, y0_m + 12 * M_PER_PX), (24 * M_PER_PX, 16 * M_PER_PX))
    depth = dataclasses.replace(body, heightmap_m=np.maximum(body.heightmap_m, handle.heightmap_m))
    mask = footprint_weights(crop, depth)
    assert mask is not None
    n = mask.shape[0]
    assert mask[n // 2, n // 2] == 1.0 and mask[n // 2 + 7, n // 2] == 0.0  # the body, inset
    # The handle, whole (the camera's image rows run against the table's y), out to its end.
    whole = footprint_weights(crop, depth, edge_px=0)
    assert whole is not None
    handle_px = (slice(n // 2 - 13, n // 2 - 6), slice(n // 2 + 20, n // 2 + 32))
    assert whole[handle_px].sum() > 50 and np.array_equal(mask[handle_px], whole[handle_px])


def test_on_another_robots_table_only_the_objects_pixels_are_matched() -> None:
    crop, (x0_m, y0_m) = scan_crop(51, shadowed=False)
    mask = footprint_weights(crop, box_depth((x0_m, y0_m), (60 * M_PER_PX, 40 * M_PER_PX)))
    # The second robot's table: a finer, darker, greyer grain than the scan's.
    rng = np.random.default_rng(52)
    grain = cv2.resize(rng.random((100, 160)).astype(np.float32), (640, 400))
    rgb = np.clip(np.array([95.0, 90.0, 85.0]) * (0.6 + 0.8 * grain[..., None]), 0, 255)
    rgb = rgb.astype(np.uint8)
    put(rgb, object_patch(51), 300, 150)
    want = table_xy(299.5, 149.5)
    cfg = RegistrationConfig()
    masked = Localizer(cfg).locate(image(rgb), [crop], object_masks=[mask])
    assert math.dist((masked.x_m, masked.y_m), want) < 3 * M_PER_PX
