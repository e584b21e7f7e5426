"""Choosing among an object's registration templates: the one to servo with, texture height.

Which template to servo with: `servo_template` takes the lowest that shows the whole
object (its disc's outer band is table), since a template that cuts the object off can
hide what tells its turns apart (a mug's lowest template is its rim; the handle is outside).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from moc.errors import ConfigError
from moc.model import RegistrationCrop
from moc.perception.features import object_mask
from moc.perception.registration.match import parabola_offset
from moc.perception.registration.prepare import prepare

# The outer band of a template's disc (as fractions of its inscribed radius) that an object
# wholly inside the disc leaves to the table.
_CUT_BAND = (0.85, 1.0)
# servo_template's default max_cut: a template whose outer band the object covers more than
# this cuts the object off.
SERVO_MAX_CUT = 0.05


def object_cut_fraction(crop: RegistrationCrop) -> float:
    """Share of the outer band of the template's disc that the object covers.

    The object is the proposals' object mask (moc.perception.features.object_mask). About 0
    when the whole object lies inside the disc, large when the template shows only part of it.
    """
    mask = object_mask(crop.rgb, dilate_px=0)
    n = mask.shape[0]
    c0 = (n - 1) / 2.0
    yy, xx = np.mgrid[0:n, 0:n]
    r = np.hypot(yy - c0, xx - c0)
    band = (r >= _CUT_BAND[0] * c0) & (r <= _CUT_BAND[1] * c0 - 1.0)
    return float(mask[band].mean())


def servo_template(
    templates: Sequence[RegistrationCrop],
    *,
    min_height_m: float = 0.0,
    max_cut: float = SERVO_MAX_CUT,
) -> int:
    """Index of the template to servo with: the lowest that shows the whole object.

    The lowest at or above min_height_m that shows the whole object (object_cut_fraction
    <= max_cut), else the least cut (the lowest of equals). A template that cuts the object
    off can hide what tells its turns apart: a mug's lowest template is its rim, whose
    handle lies outside it.
    """
    usable = [i for i, t in enumerate(templates) if t.height_m >= min_height_m - 1e-9]
    if not usable:
        heights = ", ".join(f"{t.height_m:.3f}" for t in templates) or "none"
        raise ConfigError(
            f"no registration template at or above {min_height_m:.3f} m; heights: {heights}"
        )
    usable.sort(key=lambda i: templates[i].height_m)
    cuts = {i: object_cut_fraction(templates[i]) for i in usable}
    for i in usable:
        if cuts[i] <= max_cut:
            return i
    return min(usable, key=lambda i: (cuts[i], templates[i].height_m))


def texture_height_m(
    templates: Sequence[RegistrationCrop],
    index: int,
    *,
    max_fraction: float = 0.85,
    steps: int = 80,
    blur_sigma_px: float = 0.7,
) -> float | None:
    """Height above the table of the texture template `index` mostly shows, or None.

    Two templates taken straight over the same point from different heights see a feature at
    height z scaled by (h_a - z) / (h_b - z) relative to each other, so the scale that best
    maps template a into its neighbour b gives z. Servoing uses it to turn image offsets
    (converted at the table plane) into motion of the object's visible surface. None when
    there is no neighbour or the match is poor.
    """
    if not 0 <= index < len(templates):
        raise ConfigError(f"template index {index} is outside 0..{len(templates) - 1}")
    a = templates[index]
    others = [i for i in range(len(templates)) if abs(templates[i].height_m - a.height_m) > 0.02]
    if not others:
        return None
    # The closest other height: the two views differ least apart from scale.
    j = min(others, key=lambda i: abs(templates[i].height_m - a.height_m))
    b = templates[j]
    h_a, h_b = a.height_m, b.height_m
    ratio = (h_b * a.m_per_px) / (h_a * b.m_per_px)  # 1 for ideal m_per_px = k * height
    gray_a = prepare(a.rgb, "gray", blur_sigma_px)
    gray_b = prepare(b.rgb, "gray", blur_sigma_px)
    # Compare the smaller view inside the larger one: shrink the template of the lower camera.
    low, high, h_low, h_high, c = (
        (gray_a, gray_b, h_a, h_b, ratio) if h_a < h_b else (gray_b, gray_a, h_b, h_a, 1.0 / ratio)
    )
    z_grid = np.linspace(-0.02, max_fraction * h_low, steps)
    scores = np.full(steps, -1.0)
    for k, z in enumerate(z_grid):
        s = c * (h_low - z) / (h_high - z)
        side = round(low.shape[0] * s)
        if side < 9 or side > high.shape[0]:
            continue
        small = cv2.resize(low, (side, side), interpolation=cv2.INTER_AREA)
        res = cv2.matchTemplate(high, small, cv2.TM_CCOEFF_NORMED)
        scores[k] = float(res.max())
    best = int(np.argmax(scores))
    if scores[best] < 0.5:
        return None
    z_best = float(z_grid[best])
    if 0 < best < steps - 1:
        dz = float(z_grid[1] - z_grid[0])
        z_best += dz * parabola_offset(scores[best - 1], scores[best], scores[best + 1])
    return z_best
