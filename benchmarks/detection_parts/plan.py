"""The benchmark's plan: its objects, the corpus sizes and how many views each object gets."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Any


def object_names(count: int) -> list[str]:
    """YCB objects first (table-setting six first), then procedural seeds 0, 1, ..."""
    from moc.sim.ycb import available_ycb_objects

    first = ["025_mug", "024_bowl", "029_plate", "030_fork", "031_spoon", "032_knife"]
    ycb = [f"ycb:{n}" for n in first if n in available_ycb_objects()]
    ycb += [f"ycb:{n}" for n in available_ycb_objects() if f"ycb:{n}" not in ycb]
    procs = [f"proc:{i}" for i in range(max(0, count - len(ycb)))]
    return (ycb + procs)[:count]


@dataclass(frozen=True, kw_only=True)
class Plan:
    """The corpus sizes and how many views each object gets."""

    sizes: tuple[int, ...]  # N measured
    full_n: int  # the first full_n objects are scanned with full_positions x 8 views
    full_positions: int
    n_test_full: int  # test and dev views of those (the others: 2 and --large-dev)
    n_dev_full: int
    large_positions: int  # scan positions of the objects beyond full_n
    names: list[str]

    def views_per_object(self, n: int) -> int | None:
        """Training views per object in the index scored at N = n (None: all of them)."""
        return None if n <= self.full_n else self.large_positions * 8


def make_plan(args: argparse.Namespace) -> Plan:
    """--quick: N = 10 and 40 with few views; else N = 10, 100, 1000 (up to --max-n)."""
    sizes = (10, 40) if args.quick else tuple(n for n in (10, 100, 1000) if n <= args.max_n)
    n_test_full, n_dev_full = (3, 2) if args.quick else (5, 6)
    return Plan(
        sizes=sizes,
        full_n=40 if args.quick else 100,  # objects scanned with the full 144 views
        full_positions=6 if args.quick else 18,
        n_test_full=n_test_full,
        n_dev_full=n_dev_full,
        large_positions=args.large_positions,
        names=object_names(max(sizes)),
    )


def render_tasks(
    args: argparse.Namespace, plan: Plan, robots: tuple[Any, ...]
) -> list[tuple[Any, ...]]:
    """render_object's task of each object (its robot: detection_parts.camera.robot_of)."""
    from .camera import robot_of

    tasks = []
    for i, name in enumerate(plan.names):
        full = i < plan.full_n
        tasks.append(
            (
                i,
                name,
                plan.full_positions if full else args.large_positions,
                plan.n_dev_full if full else args.large_dev,
                plan.n_test_full if full else 2,
                args.seed,
                i < plan.full_n,
                str(args.save_cache) if args.save_cache is not None else "",
                robot_of(robots, i),
            )
        )
    return tasks
