"""How well a crane grasp would hold, from the height map: its contacts' angle and lever arm.

The filter score of moc.perception.grasps rewards "object under the centre, free space at
the fingers", and it is highest where the object is narrowest along the closing axis: on a
can that is a chord near the rim, on a box its corner. Fingers closing there touch faces
turned away from the closing axis and squeeze the object out (the can "missed" or "slipped"
with the localization right to a millimetre). Two properties of the object's cross-section
at the fingertips' height decide instead:

- the contact slope: where each finger first touches, how fast the section's edge moves
  along the closing axis per unit across it, sampled over the finger's width. tan of the
  angle between the contact's normal and the closing axis; a parallel gripper holds when it
  is under the friction coefficient (0 for a box's side, ~0 through a can's centre, large
  near its rim);
- the chord: how wide the section is between the first contacts, which must exceed the
  fingers' closed gap or they close on nothing (a 3 cm box between fingers closing to 4.3 cm);
- the lever arm: the distance from the object's centroid to the closing axis' line, about
  which the weight turns the object out of the fingers during the lift and the shake.

The section is the height map (bilinearly interpolated, NaN cells filled from their
neighbours) above the fingertips: a crane view sees every column solid below its top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import map_coordinates

from moc.errors import ConfigError
from moc.model import DepthData, GraspProposal
from moc.perception.grasps import GraspConfig, edge_filled, filled_grid
from moc.types import Fingers

__all__ = ["GraspQuality", "grasp_quality"]

_STEP_M = 0.001  # sampling step along the closing axis
_SOLID_ABOVE_M = 0.002  # the section: columns this far above the fingertips


@dataclass(frozen=True, kw_only=True)
class GraspQuality:
    """How a grasp would hold: its worst contact's slope, its chord and its lever arm.

    contact_slope is tan of the worst contact normal's angle to the closing axis (inf when
    the fingers close on nothing at their tips' height).
    """

    contact_slope: float
    chord_m: float  # 0 when nothing is between the fingers at their tips' height
    lever_arm_m: float

    def holds(self, fingers: Fingers, *, friction: float, min_grip_m: float) -> bool:
        """Whether the grasp holds: both contacts in the friction cone, the fingers stopped.

        The chord must stop the fingers at least min_grip_m short of closed.
        """
        return self.contact_slope <= friction and self.chord_m >= fingers.closed_gap_m + min_grip_m


def _sample(
    grid: NDArray[np.float32], depth: DepthData, x_m: NDArray[np.float64], y_m: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The grid bilinearly interpolated at table points (any shape); -inf outside the map."""
    cols_f = (x_m - depth.origin_xy_m[0]) / depth.cell_m
    rows_f = (y_m - depth.origin_xy_m[1]) / depth.cell_m
    inside = (cols_f >= 0) & (cols_f <= grid.shape[1] - 1)
    inside &= (rows_f >= 0) & (rows_f <= grid.shape[0] - 1)
    values = map_coordinates(grid.astype(np.float64), [rows_f, cols_f], order=1, mode="nearest")
    return np.where(inside, values, -np.inf)


def _contacts(solid: NDArray[np.bool_], t_m: NDArray[np.float64]) -> tuple[float, float] | None:
    """Where closing fingers first touch the section along one line: (lowest, highest) t."""
    hits = np.nonzero(solid)[0]
    if not len(hits):
        return None
    return float(t_m[hits[0]]), float(t_m[hits[-1]])


def _slope(
    centre: tuple[float, float] | None,
    sides: list[tuple[float, tuple[float, float] | None]],
) -> float:
    """The worst contact slope from the centre line's contacts and those of lines beside it."""
    if centre is None:
        return math.inf
    worst = 0.0
    for offset_m, contacts in sides:
        if contacts is None:
            continue  # the object is narrower than the finger here: the centre line decides
        for k in (0, 1):
            worst = max(worst, abs(contacts[k] - centre[k]) / offset_m)
    return worst


def grasp_quality(
    depth: DepthData,
    grasp: GraspProposal,
    fingers: Fingers,
    *,
    fingertip_z_m: float,
    centroid_xy_m: tuple[float, float],
) -> GraspQuality:
    """The quality of a model-frame grasp with its fingertips at fingertip_z_m.

    See the module docstring for the contact slope, the chord and the lever arm.
    """
    if fingers.width_m <= 0:
        raise ConfigError(f"fingers.width_m must be > 0, got {fingers.width_m}")
    # The object's edge cells without a reading are its edge (edge_filled), as for the
    # fingers' room; other empty cells take their neighbours' mean.
    grid = filled_grid(edge_filled(depth.heightmap_m, GraspConfig().min_object_height_m))
    u = np.array([math.cos(grasp.theta_rad), math.sin(grasp.theta_rad)])  # closing axis
    v = np.array([-u[1], u[0]])  # across it
    half_open_m = fingers.open_gap_m / 2.0
    t_m = np.arange(-half_open_m, half_open_m + _STEP_M / 2, _STEP_M)
    half_width_m = fingers.width_m / 2.0

    def contacts_at(across_m: float) -> tuple[float, float] | None:
        x = grasp.x_m + t_m * u[0] + across_m * v[0]
        y = grasp.y_m + t_m * u[1] + across_m * v[1]
        return _contacts(_sample(grid, depth, x, y) > fingertip_z_m + _SOLID_ABOVE_M, t_m)

    centre = contacts_at(0.0)
    slope = _slope(
        centre,
        [(half_width_m, contacts_at(half_width_m)), (half_width_m, contacts_at(-half_width_m))],
    )
    to_centroid = np.array([centroid_xy_m[0] - grasp.x_m, centroid_xy_m[1] - grasp.y_m])
    return GraspQuality(
        contact_slope=slope,
        chord_m=0.0 if centre is None else centre[1] - centre[0],
        lever_arm_m=float(abs(to_centroid @ v)),
    )
