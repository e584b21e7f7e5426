"""IR lines at the edge of the arm's reach: pulled in until the arm can run them."""

from __future__ import annotations

import contextlib
from collections.abc import Callable

import numpy as np

from moc.errors import UnreachableError
from moc.geometry import Pose
from moc.robot.interface import Robot
from moc.types import RangeSample

# How far (m) each end of a line is pulled in per try, and at most: the scan area is 21 cm
# across and an object's outline rarely reaches its outer 3 cm.
PULL_STEP_M = 0.01
MAX_PULL_M = 0.03


def sweep_line(
    robot: Robot,
    hand_at: Callable[[float, float], Pose],
    start_xy_m: tuple[float, float],
    end_xy_m: tuple[float, float],
    *,
    speed: float,
    rate_hz: float = 30.0,
) -> list[RangeSample]:
    """Move to the line's start and sweep the IR to its end (hand_at gives the hand pose
    for a beam point); when the arm cannot reach an end, both ends are pulled in by
    PULL_STEP_M, up to MAX_PULL_M, before the UnreachableError is raised.

    A lab arm's reach at the scan area's far corner depends on its own joint errors and on
    where the object was put: one line 1.5 mm out of reach stopped a whole scan.
    """
    a, b = np.asarray(start_xy_m, dtype=np.float64), np.asarray(end_xy_m, dtype=np.float64)
    along = (b - a) / max(float(np.linalg.norm(b - a)), 1e-9)

    def run(pull_m: float) -> list[RangeSample]:
        s, e = a + pull_m * along, b - pull_m * along
        robot.move_hand(hand_at(float(s[0]), float(s[1])))
        return robot.sweep_range(hand_at(float(e[0]), float(e[1])), speed=speed, rate_hz=rate_hz)

    pulls = np.arange(0.0, MAX_PULL_M + 1e-9, PULL_STEP_M)
    for pull in pulls[:-1]:
        with contextlib.suppress(UnreachableError):
            return run(float(pull))
    return run(float(pulls[-1]))  # out of reach even so: its UnreachableError names the pose
