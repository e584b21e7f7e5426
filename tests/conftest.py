"""Test-session set-up shared by every test folder."""

# Importing moc.sim picks headless GL (EGL, else OSMesa) before any test module imports
# MuJoCo; MuJoCo reads MUJOCO_GL once, at import.
import moc.sim  # noqa: F401
