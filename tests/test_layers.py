"""Above the Robot interface nothing imports MuJoCo (or a web framework): a fresh interpreter."""

from __future__ import annotations

import subprocess
import sys

CORE_MODULES = [
    "moc.geometry",
    "moc.types",
    "moc.errors",
    "moc.fileio",
    "moc.robot",
    "moc.model",
    "moc.model.limits",
    "moc.client",
    "moc.transfer",
    "moc.perception.proposals",
    "moc.perception.heightmap",
    "moc.perception.grasps",
    "moc.perception.detector",
    "moc.perception.registration",
    "moc.scan.basic",
    "moc.scan.build",
    "moc.tasks.servo",
    "moc.tasks.scene",
]
FORBIDDEN = ["mujoco", "fastapi", "sqlalchemy"]


def test_core_imports_no_simulator_or_server() -> None:
    code = (
        "import sys\n"
        + "".join(f"import {name}\n" for name in CORE_MODULES)
        + f"bad = [m for m in {FORBIDDEN!r} if m in sys.modules]\n"
        + "print(','.join(bad))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    assert result.stdout.strip() == "", f"core modules imported {result.stdout.strip()}"
