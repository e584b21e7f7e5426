"""The reference system's scan plan: its crop stops and IR raster lines (REFERENCE.md).

The reference (Oberlin et al. 2015; its software h2r/ein, the version whose ScanObject takes
2 × "72 way scan" = 144 crops) scanned stop-and-go and rastered its IR sensor slowly:
- crops: a 3 × 3 grid of hand positions 5 cm apart (Ein RgbScan: 5 steps of GRID_COARSE,
  0.01 m), walked twice (18 positions); at each an 8-gear photospin (Ein PhotoSpin): the
  hand turns in place to each gear, randomly perturbed by up to ±22.5°, stops and the camera
  captures, one crop per stop; every photospin starts again from the first gear;
- registration: one stop and capture at each of the 4 registration heights, lowest first;
- IR raster (basic scans; Ein NeutralScan / scanXdirection): lines 1 cm apart over the map
  (21 cells of 1 cm plus 1 cell of padding each side: 23 lines of 23 cm), each swept out
  and back at the raster speed ratio with the IR streaming at its rate, a 1 cm step with a
  stop between lines, the hand ≈ 2 cm above the object's top, and a second pass at the next
  gear.
moc.scan.reference runs this plan on a robot. Speeds are Baxter joint position speed ratios
(moc.robot.TimeModel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from moc.errors import ConfigError
from moc.scan.plan import gear_yaws

# Ein RgbScan's hand moves, in grid steps from the first position: the centre, then once
# round its 8 neighbours ('q' = -x, 'a' = -y, 'e' = +x, 'd' = +y).
_GRID_WALK: tuple[tuple[int, int], ...] = (
    (0, 0),
    (-1, 0),
    (-1, -1),
    (0, -1),
    (1, -1),
    (1, 0),
    (1, 1),
    (0, 1),
    (-1, 1),
)


@dataclass(frozen=True, kw_only=True)
class ReferencePlanConfig:
    """The reference system's scan procedure (defaults: REFERENCE.md and h2r/ein)."""

    camera_height_m: float = 0.40  # above the table, as moc's crop views (REFERENCE: one height)
    grid_step_m: float = 0.05  # Ein RgbScan: pushCopies of 5 GRID_COARSE (0.01 m) steps
    grid_walks: int = 2  # Ein ScanObject: two "72 way scan"s, 2 × 9 × 8 = 144 crops
    gears: int = 8
    gear_jitter_rad: float = math.radians(22.5)  # Ein SetRandomOrientationForPhotospin
    cruise_speed: float = 1.0  # Ein CruisingSpeed: moves between views
    # Ein RasterScanningSpeed in the version with the 144-crop ScanObject (later versions,
    # with 360 crops recentred after every gear, used 0.1).
    raster_speed: float = 0.1
    raster_cells: int = 21  # Ein rmWidth: the 21 × 21 map of 1 cm cells
    raster_cell_m: float = 0.01  # Ein rmDelta: 1 cm line spacing and map cells
    raster_padding_cells: int = 1  # Ein scanXdirection's scanPadding
    raster_passes: int = 2  # Ein NeutralScan: scanXdirection twice, at two gears
    clearance_m: float = 0.02  # hand above the object's top (REFERENCE.md "IR raster")
    rate_hz: float = 30.0  # IR readings per second (REFERENCE.md "IR raster")

    def __post_init__(self) -> None:
        if self.gears < 1 or self.grid_walks < 1 or self.raster_passes < 1:
            raise ConfigError("gears, grid_walks and raster_passes must be >= 1")
        if self.raster_cells < 1 or self.raster_padding_cells < 0 or self.raster_cell_m <= 0:
            raise ConfigError("the raster needs >= 1 cell of positive size, padding >= 0")
        for name in ("cruise_speed", "raster_speed"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ConfigError(f"{name} must be in (0, 1], got {getattr(self, name)}")

    @property
    def view_count(self) -> int:
        """Number of crops the plan takes."""
        return self.grid_walks * len(_GRID_WALK) * self.gears

    @property
    def raster_line_count(self) -> int:
        """Lines per raster pass (each swept out and back)."""
        return self.raster_cells + 2 * self.raster_padding_cells


@dataclass(frozen=True, kw_only=True)
class ReferenceView:
    """One stop of the reference's photospins: the hand's (x, y) offset and its yaw."""

    dx_m: float
    dy_m: float
    yaw_rad: float
    position_index: int
    gear: int


def plan_reference_views(
    config: ReferencePlanConfig,
    rng: np.random.Generator,
    yaw_range_rad: tuple[float, float] = (-math.pi, math.pi),
) -> list[ReferenceView]:
    """Every crop stop in order: grid walks × positions × gears (each spin from gear 0),
    the gears inside the wrist's reach as moc's plan has them (moc.scan.plan.gear_yaws)."""
    views: list[ReferenceView] = []
    for walk in range(config.grid_walks):
        for k, (gx, gy) in enumerate(_GRID_WALK):
            yaws = gear_yaws(config.gears, config.gear_jitter_rad, rng, yaw_range_rad)
            views.extend(
                ReferenceView(
                    dx_m=gx * config.grid_step_m,
                    dy_m=gy * config.grid_step_m,
                    yaw_rad=yaws[g],
                    position_index=walk * len(_GRID_WALK) + k,
                    gear=g,
                )
                for g in range(config.gears)
            )
    return views


def plan_reference_raster(
    centre_xy_m: tuple[float, float], config: ReferencePlanConfig
) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """One pass of Ein's scanXdirection: (start, end) xy of each line, 1 cm apart in y.

    Each line is swept from start to end and back; the points are where the IR beam passes.
    """
    cx, cy = centre_xy_m
    n = config.raster_line_count
    half = 0.5 * n * config.raster_cell_m  # lines as long as the padded map is wide
    ys = [cy + (i - (n - 1) / 2) * config.raster_cell_m for i in range(n)]
    return [((cx - half, y), (cx + half, y)) for y in ys]
