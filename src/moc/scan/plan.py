"""Plans of scan motions: crop views (positions × gears) and IR raster lines, ordered cheaply.

Robot time is mostly joint travel plus a settle per stop, so the plans keep consecutive
stops close in joint space: crop views visit positions along a short tour and spin the
wrist through the gears in alternating directions (the wrist never unwinds a full turn),
and raster lines run back and forth (boustrophedon) so no line starts with a long return.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from moc.errors import ConfigError


@dataclass(frozen=True, kw_only=True)
class CropPlanConfig:
    """The views of the crop phase: camera positions around the object and 8 gears each."""

    camera_height_m: float = 0.40  # above the table
    gears: int = 8
    gear_jitter_rad: float = math.radians(22.5)
    # Rings of view centres around the object: (radius in m, count); 1 + 6 + 11 = 18 views
    # per gear, 144 crops, every view centre within 0.07 m of the object.
    rings: tuple[tuple[float, int], ...] = ((0.0, 1), (0.035, 6), (0.065, 11))
    # The gears of one position are taken in one turn of the wrist about its own axis held
    # over the position, without stopping (Robot.sweep_camera), at this joint speed ratio:
    # 0.25 turns the wrist at 1 rad/s, so the object's pixels (~40-150 px from the turn's
    # axis) smear by ~1-4 px in a 10-25 ms exposure; the camera, mounted ~4 cm off that
    # axis, circles the position. None: the camera centred on the position, a stop, settle
    # and capture at every crop, as the reference system did.
    spin_speed: float | None = 0.25

    def __post_init__(self) -> None:
        if self.gears < 1:
            raise ConfigError(f"gears must be >= 1, got {self.gears}")
        if self.spin_speed is not None and not 0.0 < self.spin_speed <= 1.0:
            raise ConfigError(f"spin_speed must be in (0, 1] or None, got {self.spin_speed}")
        for radius, count in self.rings:
            if radius < 0 or count < 1:
                raise ConfigError(f"rings need radius >= 0 and count >= 1, got {self.rings}")

    @property
    def view_count(self) -> int:
        """Number of crops the plan takes."""
        return self.gears * sum(count for _, count in self.rings)


@dataclass(frozen=True, kw_only=True)
class CropView:
    """One crop view: camera centre (x, y) in the table frame and the camera yaw."""

    x_m: float
    y_m: float
    yaw_rad: float
    position_index: int
    gear: int


def _tour(points: list[tuple[float, float]]) -> list[int]:
    """A short open tour from the first point: nearest neighbour, then 2-opt."""
    n = len(points)
    if n <= 2:
        return list(range(n))
    xy = np.asarray(points)
    order = [0]
    left = set(range(1, n))
    while left:
        last = xy[order[-1]]
        nxt = min(left, key=lambda j: float(np.hypot(*(xy[j] - last))))
        order.append(nxt)
        left.remove(nxt)

    def dist(a: int, b: int) -> float:
        return float(np.hypot(*(xy[a] - xy[b])))

    improved = True
    while improved:
        improved = False
        for i in range(1, n - 1):
            for j in range(i + 1, n):
                a, b = order[i - 1], order[i]
                c = order[j]
                d = order[j + 1] if j + 1 < n else None
                before = dist(a, b) + (dist(c, d) if d is not None else 0.0)
                after = dist(a, c) + (dist(b, d) if d is not None else 0.0)
                if after < before - 1e-12:
                    order[i : j + 1] = order[i : j + 1][::-1]
                    improved = True
    return order


# Gears stay this far inside the wrist's reach (its joint limit is a hard stop).
YAW_MARGIN_RAD = math.radians(3.0)


def gear_yaws(
    gears: int,
    jitter_rad: float,
    rng: np.random.Generator,
    yaw_range_rad: tuple[float, float] = (-math.pi, math.pi),
) -> list[float]:
    """One spin's gear yaws (rad, unwrapped, in gear order): a turn split into gears,
    each jittered, centred on the middle of the wrist's reach and kept inside it so that
    one spin in place never runs into the last joint's limit and swings the whole arm."""
    lo, hi = yaw_range_rad
    centre = 0.5 * (lo + hi)
    step = 2.0 * math.pi / gears
    return [
        min(
            max(
                centre - math.pi + step * (g + 0.5) + float(rng.uniform(-1.0, 1.0)) * jitter_rad,
                lo + YAW_MARGIN_RAD,
            ),
            hi - YAW_MARGIN_RAD,
        )
        for g in range(gears)
    ]


def plan_crop_views(
    centre_xy_m: tuple[float, float],
    config: CropPlanConfig,
    rng: np.random.Generator,
    yaw_range_rad: tuple[float, float] = (-math.pi, math.pi),
) -> list[CropView]:
    """Every crop view around the object, in the order the robot visits them; the gears
    within yaw_range_rad (Robot.crane_yaw_range_rad over the object)."""
    cx, cy = centre_xy_m
    positions: list[tuple[float, float]] = []
    for ring_index, (radius, count) in enumerate(config.rings):
        phase = 0.5 * ring_index  # stagger the rings so views do not line up radially
        for k in range(count):
            angle = 2.0 * math.pi * (k + phase) / count
            positions.append((cx + radius * math.cos(angle), cy + radius * math.sin(angle)))
    views: list[CropView] = []
    for visit, p in enumerate(_tour(positions)):
        yaws = gear_yaws(config.gears, config.gear_jitter_rad, rng, yaw_range_rad)
        gears = sorted(range(config.gears), key=lambda g: yaws[g])
        if visit % 2 == 1:
            gears.reverse()
        x, y = positions[p]
        views.extend(
            CropView(x_m=x, y_m=y, yaw_rad=yaws[g], position_index=p, gear=g) for g in gears
        )
    return views


@dataclass(frozen=True, kw_only=True)
class RasterConfig:
    """The IR raster: lines over a square around the object, readings into a fine map."""

    half_width_m: float = 0.105  # 21 cells of 1 cm centred on the object
    line_spacing_m: float = 0.01
    reading_spacing_m: float = 0.001  # target distance between readings along a line
    rate_hz: float = 30.0
    clearance_m: float = 0.02  # fingertips above the object's top during the raster
    coarse_hand_z_m: float = 0.26  # first pass: the IR beam reaches the table from here
    coarse_speed: float = 0.3

    def __post_init__(self) -> None:
        if self.half_width_m <= 0 or self.line_spacing_m <= 0 or self.reading_spacing_m <= 0:
            raise ConfigError("raster sizes must be > 0")


def plan_raster_lines(
    centre_xy_m: tuple[float, float], config: RasterConfig
) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Boustrophedon raster lines along x, one every line_spacing_m in y: (start, end) xy.

    The points are where the IR beam should pass, not hand positions.
    """
    cx, cy = centre_xy_m
    half = config.half_width_m
    # Lines reach a little beyond the map so every map cell is crossed at cruise speed.
    reach = half + 0.5 * config.line_spacing_m
    # One line through the middle of each row of map cells (21 rows of 1 cm).
    count = max(1, round(2 * half / config.line_spacing_m))
    lines = []
    for i in range(count):
        y = cy - half + (i + 0.5) * config.line_spacing_m
        x0, x1 = (cx - reach, cx + reach) if i % 2 == 0 else (cx + reach, cx - reach)
        lines.append(((x0, y), (x1, y)))
    return lines
