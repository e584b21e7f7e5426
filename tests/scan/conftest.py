"""Fixtures for the scan tests: a simulated robot with the table texture cached per session."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from moc.sim.config import SimConfig
from moc.sim.robot import SimRobot


@pytest.fixture(scope="session")
def scan_cache_dir(tmp_path_factory: pytest.TempPathFactory) -> str:
    """A per-session cache folder for the table texture."""
    return str(tmp_path_factory.mktemp("moc_scan_cache"))


@pytest.fixture()
def robot(scan_cache_dir: str) -> Iterator[SimRobot]:
    """A fresh ideal-world robot at home, gripper open, no objects (exact mechanics)."""
    sim = SimRobot(SimConfig(realism="ideal", cache_dir=scan_cache_dir))
    yield sim
    sim.workcell.close()
