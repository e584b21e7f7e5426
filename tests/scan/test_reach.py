"""IR lines at the edge of the arm's reach are pulled in, not the end of the scan."""

from __future__ import annotations

from typing import cast

import pytest

from moc.errors import UnreachableError
from moc.geometry import Pose, crane_pose
from moc.robot.interface import Robot
from moc.scan.reach import MAX_PULL_M, sweep_line
from moc.types import RangeSample


class _ShortArm:
    """Reaches hand x from -limit to +limit only; records where it was sent."""

    def __init__(self, limit_m: float) -> None:
        self.limit_m = limit_m
        self.moves: list[float] = []
        self.sweeps: list[float] = []

    def _check(self, pose: Pose) -> float:
        x = float(pose.position_m[0])
        if abs(x) > self.limit_m + 1e-9:
            raise UnreachableError(f"x = {x:.3f} m is out of reach")
        return x

    def move_hand(self, table_T_hand: Pose, *, speed: float = 1.0) -> None:
        self.moves.append(self._check(table_T_hand))

    def sweep_range(
        self, table_T_hand_goal: Pose, *, speed: float = 1.0, rate_hz: float = 30.0
    ) -> list[RangeSample]:
        self.sweeps.append(self._check(table_T_hand_goal))
        return []


def _hand_at(x_m: float, y_m: float) -> Pose:
    return crane_pose(x_m, y_m, 0.3, 0.0)


def test_a_line_out_of_reach_is_pulled_in_by_centimetres() -> None:
    arm = _ShortArm(0.1)
    # The start 1.5 mm beyond the reach (a lab robot's cracker-box scan stopped there).
    sweep_line(cast(Robot, arm), _hand_at, (-0.1015, 0.0), (0.1015, 0.0), speed=0.5)
    assert arm.moves[-1] == pytest.approx(-0.0915) and arm.sweeps == [pytest.approx(0.0915)]
    arm = _ShortArm(0.1)
    sweep_line(cast(Robot, arm), _hand_at, (-0.09, 0.0), (0.09, 0.0), speed=0.5)
    assert arm.moves == [pytest.approx(-0.09)]  # within reach: the line as planned


def test_a_line_far_out_of_reach_still_fails_by_name() -> None:
    arm = _ShortArm(0.1)
    far = 0.1 + MAX_PULL_M + 0.005
    with pytest.raises(UnreachableError, match="out of reach"):
        sweep_line(cast(Robot, arm), _hand_at, (-far, 0.0), (far, 0.0), speed=0.5)
    assert len(arm.moves) == 0 and len(arm.sweeps) == 0
