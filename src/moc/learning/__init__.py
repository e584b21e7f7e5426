"""Learning from the robot's own attempts: grasp bandits over crane-grasp arms."""

from moc.learning.bandits import (
    BANDITS,
    Bandit,
    Outcome,
    StopRule,
    make_bandit,
)

__all__ = ["BANDITS", "Bandit", "Outcome", "StopRule", "make_bandit"]
