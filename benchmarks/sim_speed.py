"""Simulator speed: wrist-camera render fps, physics steps/s with the arm and an object, IK/s.

Targets: >= 10 fps at 640x400, >= 2000 physics steps/s, >= 50 IK solves/s.
Prints a table and writes benchmarks/results/sim_speed.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

from moc.geometry import crane_pose
from moc.sim.baxter import WORKSPACE
from moc.sim.robot import SimRobot
from moc.sim.workcell import SimConfig

TARGETS = {"render_fps_640x400": 10.0, "physics_steps_per_s": 2000.0, "ik_solves_per_s": 50.0}


def main() -> None:
    """Run the three measurements and write the results file."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--solves", type=int, default=200)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "sim_speed.json"))
    args = parser.parse_args()

    robot = SimRobot(SimConfig(seed=args.seed, image_width_px=640, image_height_px=400))
    robot.workcell.add_object("box:40x40x60", x_m=0.0, y_m=0.05, yaw_rad=0.3)
    robot.move_hand(crane_pose(0.0, 0.05, 0.30, 0.0))

    robot.camera()  # first frame builds the GL context
    start = time.perf_counter()
    for _ in range(args.frames):
        robot.camera()
    render_fps = args.frames / (time.perf_counter() - start)

    wc = robot.workcell
    start = time.perf_counter()
    mujoco.mj_step(wc.model, wc.data, nstep=args.steps)
    physics_steps_per_s = args.steps / (time.perf_counter() - start)

    rng = np.random.default_rng(args.seed)
    targets = [
        crane_pose(
            float(rng.uniform(WORKSPACE.x_min_m, WORKSPACE.x_max_m)),
            float(rng.uniform(WORKSPACE.y_min_m, WORKSPACE.y_max_m)),
            float(rng.uniform(0.02, 0.70)),
            float(rng.uniform(-math.pi, math.pi)),
        )
        for _ in range(args.solves)
    ]
    q = robot.joint_positions()
    start = time.perf_counter()
    for target in targets:
        q = robot.ik.solve(target, seed=q)
    ik_solves_per_s = args.solves / (time.perf_counter() - start)
    wc.close()

    summary = {
        "render_fps_640x400": round(render_fps, 1),
        "physics_steps_per_s": round(physics_steps_per_s, 0),
        "ik_solves_per_s": round(ik_solves_per_s, 1),
    }
    print(f"{'measure':<22}{'value':>12}{'target':>10}  ok")
    for key, value in summary.items():
        print(f"{key:<22}{value:>12}{TARGETS[key]:>10}  {'yes' if value >= TARGETS[key] else 'NO'}")
    result = {
        "summary": summary,
        "targets": TARGETS,
        "seed": args.seed,
        "settings": {"frames": args.frames, "steps": args.steps, "solves": args.solves},
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
            "mujoco": mujoco.__version__,
            "gl": os.environ.get("MUJOCO_GL", ""),
        },
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    os.replace(tmp, out)


if __name__ == "__main__":
    main()
