"""What every benchmark does the same way: machine facts, the results file, tables, timing.

The benchmarks are scripts (`python benchmarks/NAME.py`), so this folder is the first entry
of sys.path when one runs and `from common import ...` finds this module.

Each benchmark keeps the machine keys its results file has always had: machine_info takes
the names of the facts to record, in the order the file lists them.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def git_commit() -> str:
    """The checkout's commit (with -dirty when files differ from it)."""

    def git(*words: str) -> str:
        return subprocess.run(
            ["git", *words],
            capture_output=True,
            text=True,
            check=False,
            cwd=RESULTS_DIR.parent.parent,
        ).stdout.strip()

    commit = git("rev-parse", "--short", "HEAD") or "unknown"
    return commit + ("-dirty" if git("status", "--porcelain", "--", "src", "benchmarks") else "")


def results_path(name: str) -> Path:
    """Where a benchmark writes its results by default: benchmarks/results/NAME.json."""
    return RESULTS_DIR / f"{name}.json"


# ---------------------------------------------------------------------- the machine
def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (else what platform knows)."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def memory_gb() -> float:
    """Physical memory in GiB, one decimal."""
    return round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages (the machine is shared: context for the numbers)."""
    return [round(x, 2) for x in os.getloadavg()]


def package_version(name: str) -> str:
    """An importable package's __version__."""
    return str(importlib.import_module(name).__version__)


def package_versions(required: Sequence[str], optional: Sequence[str] = ()) -> dict[str, str]:
    """{package: version} of the required packages and of those optional ones installed."""
    versions = {name: package_version(name) for name in required}
    for name in optional:
        with contextlib.suppress(ImportError):
            versions[name] = package_version(name)
    return versions


MACHINE_FACTS: dict[str, Callable[[], Any]] = {
    "platform": platform.platform,
    "processor": lambda: platform.processor() or platform.machine(),
    "cpu": cpu_model,
    "cpus": os.cpu_count,
    "memory_gb": memory_gb,
    "python": platform.python_version,
    "mujoco": lambda: package_version("mujoco"),
    "gl": lambda: os.environ.get("MUJOCO_GL", ""),
    "load_average": load_average,
}


def machine_info(*facts: str) -> dict[str, Any]:
    """The named facts of MACHINE_FACTS about this machine, in the order given."""
    return {name: MACHINE_FACTS[name]() for name in facts}


def machine_line() -> str:
    """The machine in one line: host, architecture, processor, cores, Python."""
    return (
        f"{platform.node()} {platform.machine()} {platform.processor() or ''} "
        f"{os.cpu_count()} cpus, python {platform.python_version()}"
    )


# ---------------------------------------------------------------------- the results file
def write_results(
    path: Path, result: dict[str, Any], *, indent: int = 2, default: Any = None
) -> None:
    """Write a benchmark's results as JSON, atomically (a reader never sees half a file).

    Every results file leads with its `summary`, the headline numbers the docs quote.
    """
    if "summary" not in result:
        raise ValueError("a benchmark's results need a 'summary'")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(result, indent=indent, default=default) + "\n", encoding="utf-8")
    os.replace(tmp, path)


# ---------------------------------------------------------------------- tables
Column = tuple[str, str]  # (title, format spec of its cells, e.g. ">8.1f")


def _title_spec(spec: str) -> str:
    """The alignment and width of a cell format spec (a title takes no precision or type)."""
    align = spec[0] if spec and spec[0] in "<>^" else ""
    width = ""
    for char in spec[len(align) :]:
        if not char.isdigit():
            break
        width += char
    return align + width


def table_row(columns: Sequence[Column], cells: Sequence[Any], sep: str = " ") -> str:
    """One row: each cell in its column's format; None is a blank cell of the column's width."""
    out = []
    for (_title, spec), cell in zip(columns, cells, strict=True):
        out.append(format("", _title_spec(spec)) if cell is None else format(cell, spec))
    return sep.join(out)


def table_header(columns: Sequence[Column], sep: str = " ") -> str:
    """The titles, each aligned and as wide as its column."""
    return sep.join(format(title, _title_spec(spec)) for title, spec in columns)


def print_table(columns: Sequence[Column], rows: Iterable[Sequence[Any]], sep: str = " ") -> None:
    """The header, then one line a row."""
    print(table_header(columns, sep))
    for cells in rows:
        print(table_row(columns, cells, sep))


# ---------------------------------------------------------------------- timing and progress
class Stopwatch:
    """Seconds since it was made (time.perf_counter)."""

    def __init__(self) -> None:
        self.start = time.perf_counter()

    def s(self) -> float:
        """Seconds elapsed."""
        return time.perf_counter() - self.start

    def wall_time_s(self) -> float:
        """Seconds elapsed, one decimal (the results' wall_time_s)."""
        return round(self.s(), 1)


def log(message: str) -> None:
    """A progress line on stderr, with the time of day."""
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def one_thread_per_worker() -> None:
    """One BLAS/OpenMP thread per process: worker processes already use every core."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
