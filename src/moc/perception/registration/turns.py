"""Telling a near-symmetric view's turns apart: the residual turn sweep and the wedge score.

When turns more than 10° apart score within tie_margin of each other (a near-symmetric view,
whose whole-disc NCC hardly sees the detail that tells them apart, or one whose shading,
which stays with the light while the object turns, favours a wrong turn), every turn is
swept at once on what the template has beyond its rotational average: both images
(high-passed lightness plus weighted Lab chroma) are resampled on polar grids about the
point the template is most symmetric about, each ring's mean and first angular harmonic
(the shading of a surface of revolution by a fixed light) are dropped, and one FFT along
the angle correlates all turns (`turn_sweep`). The sweep's turn replaces the grey one unless
they agree within sweep_agree_deg; the grey image then only places the object at that turn.
tie_criterion="colour" re-ranks the near-tie turns by their NCC on the colour image instead,
"wedge" by their worst wedge's grey NCC (`wedge_score`).
"""

from __future__ import annotations

import hashlib
import math

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.perception.registration.config import RegistrationConfig
from moc.perception.registration.match import Candidate, parabola_offset, rotated
from moc.perception.registration.prepare import circle_mask


def _polar(
    image: NDArray[np.float32],
    centre: tuple[float, float],
    radius_px: float,
    rings: int,
    turns: int,
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """image (H, W, C) resampled on a polar grid about centre: (turns, rings, C), row k at the
    angle 2πk/turns from +u towards +v, ring j at radius (j + 0.5) / rings · radius_px; and
    (turns, rings) True where the sample lies inside the image."""
    angles = 2.0 * math.pi * np.arange(turns) / turns
    radii = (np.arange(rings) + 0.5) / rings * radius_px
    map_x = (centre[0] + np.cos(angles)[:, None] * radii[None, :]).astype(np.float32)
    map_y = (centre[1] + np.sin(angles)[:, None] * radii[None, :]).astype(np.float32)
    out = cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    h, w = image.shape[:2]
    inside = (map_x >= 0) & (map_x <= w - 1) & (map_y >= 0) & (map_y <= h - 1)
    return np.asarray(out.reshape(turns, rings, -1), dtype=np.float32), inside


def _deviation(
    polar: NDArray[np.float32], valid: NDArray[np.bool_], axes: tuple[int, ...]
) -> NDArray[np.float32]:
    """A polar image (turns, rings, C) minus its mean over axes (valid samples only), zero
    where not valid, weighted by sqrt(radius) so every ring counts by its area."""
    rings = polar.shape[1]
    w = valid.astype(np.float32)[..., None]
    mean = (polar * w).sum(axis=axes, keepdims=True) / np.maximum(
        w.sum(axis=axes, keepdims=True), 1.0
    )
    weight = np.sqrt((np.arange(rings) + 0.5) / rings).astype(np.float32)[None, :, None]
    return np.asarray((polar - mean) * w * weight, dtype=np.float32)


def _residual(polar: NDArray[np.float32], valid: NDArray[np.bool_]) -> NDArray[np.float32]:
    """What a polar image (turns, rings, C) has beyond its rotational average (each ring's
    mean), as _deviation weights it."""
    return _deviation(polar, valid, (0,))


# Symmetry centres by (side, search radius, template digest): the search costs a few hundred
# polar resamplings, and a servo locates the same template again and again.
_SYMMETRY_CENTRES: dict[tuple[int, int, bytes], tuple[float, float]] = {}


def _most_symmetric_offset(template: NDArray[np.float32], search_px: int) -> tuple[float, float]:
    """The offset (du, dv) from the template centre of the point the template (N, N, C) is
    most nearly rotationally symmetric about (least residual energy, as a share of all,
    over the disc of the template's inscribed radius; samples off the template ignored)."""
    digest = hashlib.blake2b(template.tobytes(), digest_size=16).digest()
    key = (template.shape[0], search_px, digest)
    if key in _SYMMETRY_CENTRES:
        return _SYMMETRY_CENTRES[key]
    n = template.shape[0]
    c0 = (n - 1) / 2.0
    radius = c0 - 1.0
    rings = max(4, int(radius) // 2)

    def share(du: float, dv: float) -> float:
        polar, valid = _polar(template, (c0 + du, c0 + dv), radius, rings, 72)
        total = float(np.square(_deviation(polar, valid, (0, 1))).sum())
        return float(np.square(_residual(polar, valid)).sum()) / max(total, 1e-9)

    best = (share(0.0, 0.0), (0.0, 0.0))
    for step, span in ((3, search_px), (1, 2)):
        du0, dv0 = best[1]
        for du in np.arange(du0 - span, du0 + span + 0.5, step):
            for dv in np.arange(dv0 - span, dv0 + span + 0.5, step):
                if math.hypot(du, dv) <= search_px:
                    value = share(float(du), float(dv))
                    if value < best[0]:
                        best = (value, (float(du), float(dv)))
    if len(_SYMMETRY_CENTRES) > 256:
        _SYMMETRY_CENTRES.clear()
    _SYMMETRY_CENTRES[key] = best[1]
    return best[1]


def turn_sweep(
    image_c: NDArray[np.float32],
    template_c: NDArray[np.float32],
    best: Candidate,
    weights: NDArray[np.float32] | None,
    cfg: RegistrationConfig,
) -> tuple[float, float, float]:
    """The template's turn in the image from a sweep of every turn: (angle_rad, x_px, y_px).

    x_px, y_px is the template centre at that turn. Both images (colour-prepared, see
    prepare.prepare_colour) are resampled on polar grids about the point the template is
    most symmetric about (in the image: where best puts it) and reduced to their residuals,
    what differs from their rotational average (a ring's mean). A near-symmetric object's
    whole-disc NCC is dominated by its symmetric part, which matches at any turn, so shading
    decides; the residual is what tells its turns apart (a handle, a label, the tip of a
    lemon). One FFT along the angle correlates every turn at once; static table pixels (the
    template pixels where weights, the moving weights, are 0) do not count.
    """
    n = template_c.shape[0]
    c0 = (n - 1) / 2.0
    du, dv = _most_symmetric_offset(template_c, cfg.sweep_centre_search_px)
    radius = c0 - 1.0
    rings, turns = max(4, int(radius)), cfg.sweep_turns
    cos_a, sin_a = math.cos(best.angle_rad), math.sin(best.angle_rad)
    s = best.scale
    px = best.x_px + s * (cos_a * du - sin_a * dv)
    py = best.y_px + s * (sin_a * du + cos_a * dv)
    centre_t = (c0 + du, c0 + dv)
    polar_t, valid_t = _polar(template_c, centre_t, radius, rings, turns)
    if weights is not None:
        moving = _polar(weights[..., None], centre_t, radius, rings, turns)[0]
        valid_t &= moving[..., 0] > 0.5
    tpl = _residual(polar_t, valid_t)
    polar_i, valid_i = _polar(image_c, (px, py), radius * s, rings, turns)
    img = _residual(polar_i, valid_i)
    angle = _strongest_turn(tpl, img, turns)
    cos_b, sin_b = math.cos(angle), math.sin(angle)
    x = px - s * (cos_b * du - sin_b * dv)
    y = py - s * (sin_b * du + cos_b * dv)
    return angle, x, y


def _strongest_turn(tpl: NDArray[np.float32], img: NDArray[np.float32], turns: int) -> float:
    """The turn (rad, sub-step) of the best circular correlation of two residuals along angle."""
    # Angular harmonics 0 and 1 are dropped: a light that stays put while the object
    # turns shades a surface of revolution as cos(angle - light) about its axis (n · l),
    # which is harmonic 1 alone; what turns with the object (a handle, a label, a tip)
    # has most of its energy in higher harmonics.
    f_tpl = np.fft.rfft(tpl, axis=0)
    f_img = np.fft.rfft(img, axis=0)
    f_tpl[:2] = 0.0
    f_img[:2] = 0.0
    corr = np.fft.irfft(np.conj(f_tpl) * f_img, n=turns, axis=0).sum(axis=(1, 2))
    energy = float(np.sqrt(np.sum(np.abs(f_tpl) ** 2) * np.sum(np.abs(f_img) ** 2)))
    corr *= turns / max(2.0 * energy, 1e-9)
    k = int(np.argmax(corr))
    step = 2.0 * math.pi / turns
    return k * step + step * parabola_offset(
        float(corr[k - 1]), float(corr[k]), float(corr[(k + 1) % turns])
    )


def wedge_score(
    image: NDArray[np.float32],
    template: NDArray[np.float32],
    cand: Candidate,
    weights: NDArray[np.float32] | None,
    wedges: int,
) -> float:
    """The worst NCC of a wedge of the template's disc, posed as cand, against the image.

    The template is turned and scaled as cand and compared with the image around cand in
    each of `wedges` wedges of its disc, static table (weights 0) masked out.
    """
    tpl = rotated(template, cand.angle_rad, cand.scale, "circle")
    side = tpl.shape[0]
    patch = cv2.getRectSubPix(image, (side, side), (cand.x_px, cand.y_px))
    keep = circle_mask(side) > 0
    if weights is not None:
        keep &= rotated(weights, cand.angle_rad, cand.scale, "circle") > 0.5
    c = (side - 1) / 2.0
    yy, xx = np.mgrid[0:side, 0:side]
    wedge = (
        np.floor((np.arctan2(yy - c, xx - c) + math.pi) * wedges / (2 * math.pi)).astype(int)
        % wedges
    )
    worst = 1.0
    for k in range(wedges):
        m = keep & (wedge == k)
        if np.count_nonzero(m) < 20:
            continue
        # Per channel means, then one correlation over every channel (as matchTemplate).
        a = (patch[m] - patch[m].mean(axis=0)).ravel()
        b = (tpl[m] - tpl[m].mean(axis=0)).ravel()
        denom = float(np.linalg.norm(a) * np.linalg.norm(b))
        if denom > 0:
            worst = min(worst, float(a @ b) / denom)
    return worst
