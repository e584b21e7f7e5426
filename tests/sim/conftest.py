"""Shared fixtures for the MuJoCo simulator tests: headless GL, a cached texture, robots."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

# Importing moc.sim picks headless GL (EGL, else OSMesa) before MuJoCo loads.
from moc.sim.config import SimConfig
from moc.sim.robot import SimRobot


@pytest.fixture(scope="session")
def sim_cache_dir(tmp_path_factory: pytest.TempPathFactory) -> str:
    """A per-session cache folder for the table texture."""
    return str(tmp_path_factory.mktemp("moc_cache"))


@pytest.fixture()
def sim_config(sim_cache_dir: str) -> SimConfig:
    """The ideal world's settings (exact mechanics; the lab tests ask for realism="lab"),
    with the texture cached in the session folder."""
    return SimConfig(realism="ideal", cache_dir=sim_cache_dir)


@pytest.fixture()
def robot(sim_config: SimConfig) -> Iterator[SimRobot]:
    """A fresh simulated robot at home, gripper open, no objects."""
    sim = SimRobot(sim_config)
    yield sim
    sim.workcell.close()


@pytest.fixture()
def make_robot(sim_cache_dir: str) -> Iterator[object]:
    """A factory of robots (closed at the end) for several profiles in one test."""
    made: list[SimRobot] = []

    def make(**options: object) -> SimRobot:
        robot = SimRobot(SimConfig(cache_dir=sim_cache_dir, **options))  # type: ignore[arg-type]
        made.append(robot)
        return robot

    yield make
    for robot in made:
        robot.close()
