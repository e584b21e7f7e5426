"""A tracker's prior for the localizer: where the object was a view ago.

The servo flies the camera over its last estimate, so the object is seen near the image
centre. Searching the whole image there invites what moves with the camera (the arm's
shadow on the table), and the estimate walks off view by view. With a prior the localizer
searches only a window around the predicted place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from moc.errors import ConfigError, LocalizationError
from moc.types import Image

__all__ = ["SearchPrior", "search_window"]


@dataclass(frozen=True, kw_only=True)
class SearchPrior:
    """Where the registered frame is expected (table frame) and how far off it may be."""

    xy_m: tuple[float, float]
    radius_m: float = 0.03

    def __post_init__(self) -> None:
        if not self.radius_m > 0:
            raise ConfigError(f"SearchPrior.radius_m must be > 0, got {self.radius_m}")


def search_window(
    image: Image,
    work_shape: tuple[int, ...],
    prior: SearchPrior,
    table_z_m: float,
    m_per_px: float,
    side_px: int,
) -> tuple[int, int, int, int]:
    """The window (x0, y0, x1, y1) of the working image where the template may sit.

    The working image has m_per_px at the table and shape work_shape; the template, side_px
    wide, may have its centre up to the prior's radius along either image axis (a square)
    from where the prior's point is seen. LocalizationError when that place is out of view.
    """
    cam, intr = image.table_T_camera, image.intrinsics
    point = cam.inverse().transform_point(np.array([prior.xy_m[0], prior.xy_m[1], table_z_m]))
    if point[2] <= 1e-6:
        raise LocalizationError(f"the predicted place {prior.xy_m} is behind the camera")
    u_px = intr.fx_px * point[0] / point[2] + intr.cx_px
    v_px = intr.fy_px * point[1] / point[2] + intr.cy_px
    # Full-resolution pixel -> working pixel (cv2.resize maps pixel centres this way).
    work_x_px = (u_px + 0.5) * work_shape[1] / image.rgb.shape[1] - 0.5
    work_y_px = (v_px + 0.5) * work_shape[0] / image.rgb.shape[0] - 0.5
    half_px = prior.radius_m / m_per_px + side_px / 2.0 + 2.0
    x0, x1 = (
        max(0, int(work_x_px - half_px)),
        min(work_shape[1], math.ceil(work_x_px + half_px) + 1),
    )
    y0, y1 = (
        max(0, int(work_y_px - half_px)),
        min(work_shape[0], math.ceil(work_y_px + half_px) + 1),
    )
    if x1 - x0 < side_px or y1 - y0 < side_px:
        raise LocalizationError(
            f"the predicted place ({prior.xy_m[0]:.3f}, {prior.xy_m[1]:.3f}) m is out of view"
        )
    return x0, y0, x1, y1
