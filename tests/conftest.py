"""Test-session set-up shared by every test folder."""

import os
import shutil
import tempfile

import pytest

# Importing moc.sim picks headless GL (EGL, else OSMesa) before any test module imports
# MuJoCo; MuJoCo reads MUJOCO_GL once, at import.
import moc.sim  # noqa: F401

_made: list[str] = []  # the cache folders this process made


def pytest_configure(config: pytest.Config) -> None:
    """Give each test process (each xdist worker) its own moc cache, unless one is set.

    Calibrations are cached per robot identity: two workers calibrating the same seed into
    one folder would each see the other's file, and a test run must not touch the user's
    ~/.cache/moc either. Tests that need their own cache still set MOC_CACHE_DIR themselves.
    """
    if "MOC_CACHE_DIR" not in os.environ:
        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        _made.append(tempfile.mkdtemp(prefix=f"moc-test-cache-{worker}-"))
        os.environ["MOC_CACHE_DIR"] = _made[-1]


def pytest_unconfigure(config: pytest.Config) -> None:
    """Remove the cache folder pytest_configure made."""
    for path in _made:
        shutil.rmtree(path, ignore_errors=True)
        os.environ.pop("MOC_CACHE_DIR", None)


def pytest_collection_modifyitems(session: pytest.Session, items: list[pytest.Item]) -> None:
    """Run the modules that hold slow tests first (order otherwise kept).

    `make test` spreads whole modules over two workers; a slow module handed out last would
    leave one worker idle while the other finishes it.
    """
    slow_modules = {item.module.__name__ for item in items if item.get_closest_marker("slow")}  # type: ignore[attr-defined]
    items.sort(key=lambda item: item.module.__name__ not in slow_modules)  # type: ignore[attr-defined]
