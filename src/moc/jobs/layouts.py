"""Random layouts: where a job asks the operator to put objects down (seeded), inside the
robot's workspace or a task's area."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from moc.errors import ConfigError
from moc.types import Workspace

# Objects put down by random_placements stay this far apart (centre to centre).
MIN_SEPARATION_M = 0.14
# Footprints of a random_layout stay this far apart.
PLACEMENT_GAP_M = 0.02


def random_placements(
    count: int,
    rng: np.random.Generator,
    *,
    area: Workspace,
    margin_m: float = 0.04,
) -> list[tuple[float, float, float]]:
    """count (x, y, yaw) placements inside area, at least MIN_SEPARATION_M apart."""
    placed: list[tuple[float, float, float]] = []
    for _ in range(2000):
        if len(placed) == count:
            return placed
        x = float(rng.uniform(area.x_min_m + margin_m, area.x_max_m - margin_m))
        y = float(rng.uniform(area.y_min_m + margin_m, area.y_max_m - margin_m))
        if all(math.dist((x, y), p[:2]) >= MIN_SEPARATION_M for p in placed):
            placed.append((x, y, float(rng.uniform(-math.pi, math.pi))))
    raise ConfigError(f"cannot place {count} objects {MIN_SEPARATION_M} m apart in {area}")


@dataclass(frozen=True, kw_only=True)
class _Footprint:
    """An object's bounding-box rectangle on the table: centre, yaw, half sizes."""

    x_m: float
    y_m: float
    yaw_rad: float
    half_x_m: float
    half_y_m: float

    def corners(self) -> np.ndarray:
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64) * np.array(
            [self.half_x_m, self.half_y_m]
        )
        return np.asarray(local @ np.array([[c, s], [-s, c]]) + np.array([self.x_m, self.y_m]))


def _separated(a: _Footprint, b: _Footprint, gap_m: float) -> bool:
    """Whether two rectangles are at least gap_m apart along some axis (separating axes)."""
    pa, pb = a.corners(), b.corners()
    for poly in (pa, pb):
        for k in range(4):
            edge = poly[(k + 1) % 4] - poly[k]
            axis = np.array([-edge[1], edge[0]]) / np.linalg.norm(edge)
            ra, rb = pa @ axis, pb @ axis
            if ra.max() + gap_m <= rb.min() or rb.max() + gap_m <= ra.min():
                return True
    return False


def random_layout(
    half_sizes_m: Sequence[tuple[float, float]], rng: np.random.Generator, *, area: Workspace
) -> list[tuple[float, float, float]]:
    """(x, y, yaw) per object: footprints inside area, PLACEMENT_GAP_M apart; the largest
    first. ConfigError when no layout is found."""
    order = sorted(range(len(half_sizes_m)), key=lambda i: -math.prod(half_sizes_m[i]))
    for _restart in range(50):
        placed: dict[int, _Footprint] = {}
        for i in order:
            hx, hy = half_sizes_m[i]
            for _try in range(400):
                yaw = float(rng.uniform(-math.pi, math.pi))
                candidate = _Footprint(x_m=0.0, y_m=0.0, yaw_rad=yaw, half_x_m=hx, half_y_m=hy)
                ext = np.abs(candidate.corners()).max(axis=0)
                if (
                    ext[0] * 2 > area.x_max_m - area.x_min_m
                    or ext[1] * 2 > area.y_max_m - area.y_min_m
                ):
                    continue
                x = float(rng.uniform(area.x_min_m + ext[0], area.x_max_m - ext[0]))
                y = float(rng.uniform(area.y_min_m + ext[1], area.y_max_m - ext[1]))
                candidate = dataclasses.replace(candidate, x_m=x, y_m=y)
                if all(_separated(candidate, other, PLACEMENT_GAP_M) for other in placed.values()):
                    placed[i] = candidate
                    break
            else:
                break  # this object did not fit: start the layout again
        if len(placed) == len(half_sizes_m):
            return [(placed[i].x_m, placed[i].y_m, placed[i].yaw_rad) for i in range(len(placed))]
    raise ConfigError(f"no layout of {len(half_sizes_m)} objects fits in {area}")
