"""Tests of the robot-time model and clocks."""

from __future__ import annotations

import numpy as np
import pytest

from moc.errors import ConfigError
from moc.robot import Clock, TimeModel, available_backends, joint_move_time_s, open_station


def test_long_move_time_is_set_by_the_slowest_joint() -> None:
    model = TimeModel(speed_fraction=0.5, accel_time_s=0.2, settle_time_s=0.1)
    limits = np.array([2.0, 1.0])
    # joint 1 at 0.5 rad/s cruise needs 1.0 / 0.5 + accel = 2.2 s; joint 0 less.
    t = joint_move_time_s(np.array([1.0, -1.0]), limits, model)
    assert t == pytest.approx(1.0 / 0.5 + 0.2 + 0.1)


def test_short_move_uses_a_triangular_profile() -> None:
    model = TimeModel(speed_fraction=1.0, accel_time_s=0.5, settle_time_s=0.0)
    dq = 0.1  # below v * ta = 0.5: never reaches cruise speed
    t = joint_move_time_s(np.array([dq]), np.array([1.0]), model)
    assert t == pytest.approx(2.0 * np.sqrt(dq * 0.5 / 1.0))
    assert t < dq / 1.0 + 0.5


def test_zero_move_costs_nothing_and_speed_scales() -> None:
    model = TimeModel()
    limits = np.ones(7)
    assert joint_move_time_s(np.zeros(7), limits, model) == 0.0
    fast = joint_move_time_s(np.full(7, 1.0), limits, model, speed=1.0)
    slow = joint_move_time_s(np.full(7, 1.0), limits, model, speed=0.5)
    assert slow > fast
    with pytest.raises(ValueError, match="speed"):
        joint_move_time_s(np.ones(7), limits, model, speed=0.0)


def test_clock_accounts_time_per_phase() -> None:
    clock = Clock()
    clock.advance(1.5)
    clock.set_phase("crops")
    clock.advance(2.0)
    clock.advance(0.5)
    assert clock.now_s == pytest.approx(4.0)
    assert clock.by_phase() == {"other": 1.5, "crops": 2.5}
    with pytest.raises(ValueError):
        clock.advance(-1.0)


def test_registry_lists_backends_and_rejects_unknown() -> None:
    assert "sim" in available_backends()
    with pytest.raises(ConfigError, match=r"valid choices: .*sim"):
        open_station("nope")


def test_time_model_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="speed_fraction"):
        TimeModel(speed_fraction=1.5)
