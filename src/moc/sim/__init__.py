"""MuJoCo simulation of the workcell: Baxter arm, gripper, wrist sensors, table, objects."""

from __future__ import annotations

import os
import subprocess
import sys


def _select_gl_backend() -> None:
    """Pick headless rendering before MuJoCo is imported: EGL, else OSMesa.

    MuJoCo reads MUJOCO_GL once at import, so a failing EGL is probed in a child process;
    an explicit MUJOCO_GL from the user is always kept.
    """
    if os.environ.get("MUJOCO_GL"):
        return
    probe = subprocess.run(
        [sys.executable, "-c", "import mujoco; mujoco.GLContext(16, 16).make_current()"],
        capture_output=True,
        check=False,
        env={**os.environ, "MUJOCO_GL": "egl"},
        timeout=120,
    )
    if probe.returncode == 0:
        os.environ["MUJOCO_GL"] = "egl"
    else:
        os.environ["MUJOCO_GL"] = "osmesa"
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")


if "mujoco" not in sys.modules:
    _select_gl_backend()
