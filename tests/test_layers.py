"""The layer contract (pyproject's [tool.importlinter], run by `make lint`) can fail, and
holds at run time too: importing every module below the jobs loads no simulator,
server or framework (lazy imports included, which a static check cannot see)."""

from __future__ import annotations

import pkgutil
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import moc

ROOT = Path(__file__).resolve().parents[1]
CONTRACTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"][
    "contracts"
]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def _contract(contract_id: str) -> dict[str, list[str]]:
    return next(c for c in CONTRACTS if c["id"] == contract_id)


def _modules_under(names: list[str]) -> list[str]:
    """Every module of the named modules and packages."""
    found: list[str] = []
    for name in names:
        found.append(name)
        module = __import__(name, fromlist=["_"])
        if hasattr(module, "__path__"):
            found += [m.name for m in pkgutil.walk_packages(module.__path__, prefix=f"{name}.")]
    return found


def _lint(root: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache"],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=120,
        env={"PYTHONPATH": str(root / "src"), "PATH": "/usr/bin:/bin"},
        check=False,
    )


def test_below_the_jobs_nothing_loads_a_simulator_or_server_at_run_time() -> None:
    below = _contract("below-the-jobs")
    modules = _modules_under(list(below["source_modules"]))
    forbidden = [m for m in below["forbidden_modules"] if not m.startswith("moc.")]
    forbidden += [m for m in below["forbidden_modules"] if m.startswith("moc.")]
    code = (
        "import importlib, sys\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        f"bad = [m for m in {forbidden!r} if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert len(modules) > 40
    assert result.stdout.strip() == "", f"below the jobs, loaded {result.stdout.strip()}"


def test_a_wrong_import_breaks_the_contract(tmp_path: Path) -> None:
    # That the contract holds is `make lint`'s lint-imports; here a copy of the package with
    # a task that reaches for the simulator must break it, naming the import.
    assert LINT_IMPORTS.is_file(), "import-linter is part of the dev extra"
    copy = tmp_path / "checkout"
    shutil.copytree(Path(moc.__file__).parent, copy / "src" / "moc")
    shutil.copy(ROOT / "pyproject.toml", copy / "pyproject.toml")
    servo = copy / "src" / "moc" / "tasks" / "servo.py"
    servo.write_text(servo.read_text() + "\nfrom moc.sim.workcell import Workcell  # noqa\n")
    broken = _lint(copy)
    assert broken.returncode != 0
    assert f"{len(CONTRACTS) - 1} kept, 1 broken" in broken.stdout
    assert "moc.tasks is not allowed to import moc.sim" in broken.stdout
    assert "moc.tasks.servo -> moc.sim.workcell" in broken.stdout
