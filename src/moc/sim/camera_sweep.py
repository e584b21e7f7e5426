"""Frames taken while the arm moves: when each is exposed along a move, and its motion blur.

A camera sweep (SimRobot.sweep_camera) passes through hand waypoints without stopping and
takes a frame as the robot believes the hand passes each. The frame is exposed a little
later than that (the camera's latency) and over an exposure time during which the view
moves on: the simulator renders the exposure's centre and smears it along the view's motion
over the exposure, as a real moving camera records it. Nothing here decides anything.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.geometry import FloatArray, Pose
from moc.types import CameraIntrinsics

# Instants across one exposure the smear is built from, when the view moves by at least
# BLUR_MIN_PX during it.
BLUR_TAPS = 5
BLUR_MIN_PX = 0.5
_BISECT_STEPS = 48


def time_at_fraction(
    fraction: float, duration_s: float, profile: Callable[[float, float], float]
) -> float:
    """When a move of duration_s reaches fraction (0-1) of its path, by bisection on the
    move's monotone progress profile(t_s, duration_s)."""
    lo, hi = 0.0, duration_s
    for _ in range(_BISECT_STEPS):
        mid = 0.5 * (lo + hi)
        if profile(mid, duration_s) < fraction:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def path_point(path_q: NDArray[np.float64], fraction: float) -> FloatArray:
    """Joints (7,) at fraction (0-1) of a waypoint path, linear between waypoints."""
    last = len(path_q) - 1
    if last <= 0:
        return np.asarray(path_q[0], dtype=np.float64)
    s = min(max(fraction, 0.0), 1.0) * last
    i = min(int(s), last - 1)
    frac = s - i
    return np.asarray((1 - frac) * path_q[i] + frac * path_q[i + 1], dtype=np.float64)


def exposure_offsets_s(exposure_s: float) -> list[float]:
    """The instants, relative to a frame's centre, its smear is built from."""
    if exposure_s <= 0.0:
        return [0.0]
    return [float(o) for o in np.linspace(-0.5, 0.5, BLUR_TAPS) * exposure_s]


def table_homography(
    intrinsics: CameraIntrinsics, table_T_from: Pose, table_T_to: Pose
) -> NDArray[np.float64]:
    """The 3x3 map of the table plane (z = 0) from one camera's pixels to another's."""
    to_T_from = table_T_to.inverse() @ table_T_from
    normal = table_T_from.rotation.T @ np.array([0.0, 0.0, 1.0])  # the plane, from camera
    depth = -float(table_T_from.position_m[2])  # normal . X = depth on the plane
    k = intrinsics.matrix()
    plane = to_T_from.rotation + np.outer(to_T_from.position_m, normal) / depth
    return np.asarray(k @ plane @ np.linalg.inv(k), dtype=np.float64)


def smear(
    rendered: NDArray[np.uint8],
    intrinsics: CameraIntrinsics,
    table_T_centre: Pose,
    table_T_instants: Sequence[Pose],
) -> NDArray[np.uint8]:
    """A frame rendered at its exposure's centre (H, W, 3), smeared over the instants.

    Each instant's view is the centre render carried by the table plane's homography (a
    1-3 px smear does not need each object's parallax), and the sensor integrates them. A
    still view (less than BLUR_MIN_PX of motion at the corners) is returned as rendered.
    """
    h, w = rendered.shape[:2]
    corners = np.array([[0, 0, 1], [w, 0, 1], [0, h, 1], [w, h, 1]], dtype=np.float64).T
    maps = [table_homography(intrinsics, table_T_centre, pose) for pose in table_T_instants]
    moved = 0.0
    for m in maps:
        p = m @ corners
        moved = max(moved, float(np.abs(p[:2] / p[2] - corners[:2]).max()))
    if moved < BLUR_MIN_PX:
        return rendered
    total = np.zeros(rendered.shape, dtype=np.float32)
    for m in maps:
        total += cv2.warpPerspective(
            rendered, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
    return np.asarray(np.clip((total / len(maps)).round(), 0, 255), dtype=np.uint8)
