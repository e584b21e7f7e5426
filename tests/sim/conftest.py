"""Shared fixtures for the MuJoCo simulator tests: headless GL, a cached texture, robots."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator

import pytest

# Headless rendering: EGL first; fall back to OSMesa when no EGL context can be created.
# MuJoCo picks its GL backend at import time, so the probe runs in a child process.
os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] == "egl":
    _probe = subprocess.run(
        [sys.executable, "-c", "import mujoco; mujoco.GLContext(16, 16).make_current()"],
        capture_output=True,
        check=False,
        env=dict(os.environ),
    )
    if _probe.returncode != 0:
        os.environ["MUJOCO_GL"] = "osmesa"
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

from moc.sim.robot import SimRobot
from moc.sim.workcell import SimConfig


@pytest.fixture(scope="session")
def sim_cache_dir(tmp_path_factory: pytest.TempPathFactory) -> str:
    """A per-session cache folder for the table texture."""
    return str(tmp_path_factory.mktemp("moc_cache"))


@pytest.fixture()
def sim_config(sim_cache_dir: str) -> SimConfig:
    """Default simulator settings with the texture cached in the session folder."""
    return SimConfig(cache_dir=sim_cache_dir)


@pytest.fixture()
def robot(sim_config: SimConfig) -> Iterator[SimRobot]:
    """A fresh simulated robot at home, gripper open, no objects."""
    sim = SimRobot(sim_config)
    yield sim
    sim.workcell.close()
