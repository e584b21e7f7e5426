"""A Station: the robot, the person beside it and, where the backend knows it, the truth."""

from __future__ import annotations

from dataclasses import dataclass

from moc.robot.interface import Operator, Robot, TruthReader
from moc.robot.lifecycle import Closes


@dataclass(frozen=True, kw_only=True)
class Station(Closes):
    """What a job runs on: a Robot, its Operator, and a TruthReader (None on a real arm,
    whose reports then say the truth is unknown)."""

    backend: str
    robot: Robot
    operator: Operator
    truth: TruthReader | None = None

    def close(self) -> None:
        """Close the robot (and with it what the backend opened)."""
        self.robot.close()
