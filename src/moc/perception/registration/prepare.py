"""Preparing images for NCC: grey and colour images, disc masks and the static-table weights."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError
from moc.model import RegistrationCrop
from moc.perception.features import object_mask
from moc.perception.registration.config import RegistrationConfig
from moc.types import Image

# The "shading" mode: the log grey level high-passed at this sigma (template pixels), times
# SHADING_GAIN (a 1 % change of light is then about one grey level of a mid-grey), beside the
# Lab chroma channels as they are.
SHADING_SIGMA_PX = 4.0
SHADING_GAIN = 100.0


def prepare(rgb: NDArray[np.uint8], channels: str, blur_sigma_px: float) -> NDArray[np.float32]:
    """An RGB image as float32 for matching, then blurred: grey, RGB, or "shading".

    "shading" is insensitive to the light: exposure, the light's strength and shadows scale
    the grey level, which in its log is an offset, smooth inside a shadow, that the high-pass
    removes (the arm's shadow across an object at scan time is left as its edge only); the
    Lab chroma (a, b) keeps what the high-pass loses, a dark can on brown wood.
    """
    if channels == "gray":
        work = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    elif channels == "shading":
        grey = np.log1p(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32))
        detail = (grey - cv2.GaussianBlur(grey, (0, 0), SHADING_SIGMA_PX)) * SHADING_GAIN
        lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
        work = np.dstack([detail, lab[..., 1], lab[..., 2]])
    else:
        work = rgb.astype(np.float32)
    if blur_sigma_px > 0:
        work = np.asarray(cv2.GaussianBlur(work, (0, 0), blur_sigma_px), dtype=np.float32)
    return np.asarray(work, dtype=np.float32)


def prepare_colour(
    rgb: NDArray[np.uint8],
    cfg: RegistrationConfig,
    *,
    highpass_sigma_px: float | None = None,
    chroma_weight: float | None = None,
) -> NDArray[np.float32]:
    """(H, W, 3) image for the tie-breaks: high-passed L, weighted a and b (Lab).

    The high-pass sigma and chroma weight default to the colour criterion's.
    """
    sigma = cfg.colour_highpass_sigma_px if highpass_sigma_px is None else highpass_sigma_px
    weight = cfg.colour_chroma_weight if chroma_weight is None else chroma_weight
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    if cfg.blur_sigma_px > 0:
        lab = np.asarray(cv2.GaussianBlur(lab, (0, 0), cfg.blur_sigma_px), dtype=np.float32)
    light = lab[..., 0]
    lab[..., 0] = light - cv2.GaussianBlur(light, (0, 0), sigma)
    lab[..., 1:] *= weight
    return np.ascontiguousarray(lab, dtype=np.float32)


def fill_unseen(
    work: NDArray[np.float32], valid: NDArray[np.bool_], sigma_px: float
) -> NDArray[np.float32]:
    """work (H, W) or (H, W, C) with its unseen pixels filled from the seen ones around them.

    valid is False where the camera sees nothing real (the robot's own fingers, the lens's
    empty corners). A dark finger is a sharp, high-contrast shape that follows the camera:
    left in, it draws the template's match, and the servo after it, towards itself. Each
    unseen pixel takes the blurred mean of the seen pixels around it, at sigma_px, then at
    4 and 16 times it where nothing was seen that near, else the mean of all seen pixels.
    """
    if valid.shape != work.shape[:2]:
        raise ConfigError(f"valid mask {valid.shape} does not match the image {work.shape[:2]}")
    if valid.all() or not valid.any():
        return work
    channels = work.reshape(work.shape[0], work.shape[1], -1)
    weight = valid.astype(np.float32)
    out = channels.copy()
    todo = ~valid
    for sigma in (sigma_px, 4.0 * sigma_px, 16.0 * sigma_px):
        spread = cv2.GaussianBlur(weight, (0, 0), sigma)
        # Only where the seen pixels weigh enough for their mean to be theirs.
        here = todo & (spread > 0.05)
        for c in range(channels.shape[2]):
            mean = cv2.GaussianBlur(channels[..., c] * weight, (0, 0), sigma) / np.maximum(
                spread, 1e-6
            )
            out[..., c][here] = mean[here]
        todo &= ~here
    if todo.any():
        out[todo] = channels[valid].mean(axis=0)
    return np.asarray(out.reshape(work.shape), dtype=np.float32)


def filled_rgb(
    rgb: NDArray[np.uint8], valid_mask: NDArray[np.bool_], sigma_px: float
) -> NDArray[np.uint8]:
    """rgb (any size) with the pixels a full-size valid_mask marks unseen filled (fill_unseen)."""
    seen = cv2.resize(
        valid_mask.astype(np.uint8), rgb.shape[1::-1], interpolation=cv2.INTER_NEAREST
    )
    filled = fill_unseen(rgb.astype(np.float32), seen > 0, sigma_px)
    return np.clip(np.rint(filled), 0, 255).astype(np.uint8)


# Masks by side, built once: every match at one template size reuses its mask (never
# modified by the callers).
_MASKS: dict[int, NDArray[np.uint8]] = {}


def circle_mask(side: int) -> NDArray[np.uint8]:
    """A side × side uint8 mask, 255 inside the circle inscribed one pixel in (cached)."""
    if side not in _MASKS:
        mask = np.zeros((side, side), dtype=np.uint8)
        c = (side - 1) // 2
        cv2.circle(mask, (c, c), c - 1, 255, -1)
        _MASKS[side] = mask
    return _MASKS[side]


def _scan_to_image_homography(
    image: Image, crop: RegistrationCrop, table_z_m: float
) -> NDArray[np.float64] | None:
    """The table plane's homography from template pixels to current image pixels, or None.

    None when a template corner's table point is not in front of the current camera.
    """
    n = crop.rgb.shape[0]
    cam0 = crop.table_T_camera
    # Template pixel -> table point at scan time -> current image pixel: a homography of the
    # table plane through four template corners.
    scan_k = crop.height_m / crop.m_per_px  # template pixels per unit of ray slope
    corners_t = np.array([[0.0, 0.0], [n - 1.0, 0.0], [n - 1.0, n - 1.0], [0.0, n - 1.0]])
    c_t = (n - 1) / 2.0
    intr = image.intrinsics
    cam1 = image.table_T_camera
    world_to_cam1 = cam1.inverse()
    pts_img = []
    for u_t, v_t in corners_t:
        d_cam = np.array([(u_t - c_t) / scan_k, (v_t - c_t) / scan_k, 1.0])
        d_table = cam0.rotation @ d_cam
        t = (table_z_m - cam0.position_m[2]) / d_table[2]
        p_cam = world_to_cam1.transform_point(cam0.position_m + t * d_table)
        if p_cam[2] <= 1e-6:
            return None
        pts_img.append(
            [
                intr.fx_px * p_cam[0] / p_cam[2] + intr.cx_px,
                intr.fy_px * p_cam[1] / p_cam[2] + intr.cy_px,
            ]
        )
    homography = cv2.getPerspectiveTransform(
        corners_t.astype(np.float32), np.asarray(pts_img, dtype=np.float32)
    )
    return np.asarray(homography, dtype=np.float64)


def moving_weights(
    image: Image, crop: RegistrationCrop, table_z_m: float, cfg: RegistrationConfig
) -> NDArray[np.float32] | None:
    """Template weights: 1 where the template differs from the current image, 0 on static table.

    1 where a template pixel differs from what the current image shows at the same table
    point (the object, or something that moved), 0 where it is unchanged table; None when
    too little would be left (the object did not move, or its old place is out of view).
    """
    homography = _scan_to_image_homography(image, crop, table_z_m)
    if homography is None:
        return None
    n = crop.rgb.shape[0]
    gray_img = cv2.GaussianBlur(
        cv2.cvtColor(image.rgb, cv2.COLOR_RGB2GRAY).astype(np.float32), (0, 0), 1.5
    )
    valid = np.full(image.rgb.shape[:2], 255, dtype=np.uint8)
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    now = cv2.warpPerspective(gray_img, homography, (n, n), flags=flags)
    seen = cv2.warpPerspective(
        valid, homography, (n, n), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
    )
    then = cv2.GaussianBlur(
        cv2.cvtColor(crop.rgb, cv2.COLOR_RGB2GRAY).astype(np.float32), (0, 0), 1.0
    )
    moving = (np.abs(now - then) > cfg.static_diff_threshold) | (seen == 0)
    moving_u8 = cv2.morphologyEx(moving.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    moving_u8 = cv2.dilate(moving_u8, np.ones((5, 5), np.uint8))
    inside = circle_mask(n if n % 2 else n - 1)
    area = float(np.count_nonzero(inside))
    kept = float(
        np.count_nonzero((moving_u8[: inside.shape[0], : inside.shape[1]] > 0) & (inside > 0))
    )
    if kept > 0.9 * area or kept < 0.03 * area:
        return None
    return np.asarray(moving_u8, dtype=np.float32)


def object_weights(crop: RegistrationCrop) -> NDArray[np.float32] | None:
    """Template weights: 1 on the template's object, 0 on the table, or None.

    The object is the proposals' mask, dilated 5 px; None when the mask is not trusted or
    leaves too little or too much of the disc.
    """
    return trusted_weights(object_mask(crop.rgb, dilate_px=5))


def trusted_weights(mask: NDArray[np.bool_] | NDArray[np.uint8]) -> NDArray[np.float32] | None:
    """An object mask (n, n) of a template as weights, or None when it covers too little
    (under 3 %) or too much (over 90 %) of the template's disc to be the object."""
    n = mask.shape[0]
    inside = circle_mask(n if n % 2 else n - 1) > 0
    share = float(np.count_nonzero(mask[: inside.shape[0], : inside.shape[1]] & inside))
    share /= float(np.count_nonzero(inside))
    if not 0.03 <= share <= 0.9:
        return None
    return mask.astype(np.float32)
