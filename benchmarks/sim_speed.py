"""Simulator speed: wrist-camera render fps, physics steps/s with the arm and an object, IK/s.

Render and physics are measured in both world profiles: the lab world (the headline: its
camera remaps the lens, adds noise and gain) and the ideal one beside it (ideal_ablation);
IK and the arm-only physics baseline do not depend on the profile.

Targets: >= 10 fps at 640x400, >= 2000 physics steps/s, >= 50 IK solves/s.
Prints a table and writes benchmarks/results/sim_speed.json.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

import moc.sim  # noqa: F401  (picks headless GL before MuJoCo loads)

# isort: split

import mujoco
import numpy as np

from common import machine_info, print_table, results_path, write_results
from moc.geometry import crane_pose
from moc.sim.baxter import WORKSPACE, WORKSPACE_MAX_HAND_Z_M
from moc.sim.config import SimConfig
from moc.sim.robot import SimRobot
from moc.sim.workcell import Workcell

TARGETS = {"render_fps_640x400": 10.0, "physics_steps_per_s": 2000.0, "ik_solves_per_s": 50.0}


def _steps_per_s(workcell: Workcell, steps: int, repeats: int) -> float:
    """Median physics steps per second over repeats of steps mj_step calls."""
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        mujoco.mj_step(workcell.model, workcell.data, nstep=steps)
        runs.append(steps / (time.perf_counter() - start))
    return statistics.median(runs)


def render_fps(robot: SimRobot, frames: int, repeats: int) -> float:
    """Median wrist-camera frames per second over repeats of frames renders."""
    robot.camera()  # first frame builds the GL context
    fps_runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(frames):
            robot.camera()
        fps_runs.append(frames / (time.perf_counter() - start))
    return statistics.median(fps_runs)


def squeezing_steps_per_s(robot: SimRobot, steps: int, repeats: int) -> float:
    """Physics with the arm servoing and the gripper squeezing the mug's rim (contacts on
    the 32-part convex decomposition); closes the robot's workcell."""
    robot.move_hand(crane_pose(0.03, -0.03 - 0.035, 0.05, 0.0))
    robot.workcell.set_gripper_target(closed=True)
    loaded = _steps_per_s(robot.workcell, steps, repeats)
    robot.workcell.close()
    return loaded


def arm_only_steps_per_s(seed: int, steps: int, repeats: int) -> float:
    """Physics of the arm alone: this run's baseline."""
    bare = Workcell(SimConfig(seed=seed))
    baseline = _steps_per_s(bare, steps, repeats)
    bare.close()
    return baseline


def ik_solves_per_s(seed: int, solves: int, repeats: int) -> float:
    """Median IK solves per second over seeded targets in the workspace, each from the last."""
    robot = SimRobot(SimConfig(seed=seed))
    rng = np.random.default_rng(seed)
    targets = [
        crane_pose(
            float(rng.uniform(WORKSPACE.x_min_m, WORKSPACE.x_max_m)),
            float(rng.uniform(WORKSPACE.y_min_m, WORKSPACE.y_max_m)),
            float(rng.uniform(0.02, WORKSPACE_MAX_HAND_Z_M)),
            float(rng.uniform(-math.pi, math.pi)),
        )
        for _ in range(solves)
    ]
    ik_runs = []
    for _ in range(repeats):
        q = robot.joint_positions()
        start = time.perf_counter()
        for target in targets:
            q = robot.ik.solve(target, seed=q)
        ik_runs.append(solves / (time.perf_counter() - start))
    robot.workcell.close()
    return statistics.median(ik_runs)


def _profile_speed(profile: str, args: argparse.Namespace) -> tuple[float, float]:
    """(render fps, physics steps/s with the mug squeezed) in one world profile."""
    config = SimConfig(seed=args.seed, image_width_px=640, image_height_px=400, realism=profile)
    robot = SimRobot(config)
    robot.workcell.add_object("ycb:025_mug", x_m=0.03, y_m=-0.03, yaw_rad=0.3)
    robot.move_hand(crane_pose(0.03, -0.03, 0.30, 0.0))
    fps = render_fps(robot, args.frames, args.repeats)
    return fps, squeezing_steps_per_s(robot, args.steps, args.repeats)


def main() -> None:
    """Run the three measurements and write the results file."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--solves", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", default=str(results_path("sim_speed")))
    args = parser.parse_args()

    measured = {profile: _profile_speed(profile, args) for profile in ("lab", "ideal")}
    baseline = arm_only_steps_per_s(args.seed, args.steps, args.repeats)
    ik_rate = ik_solves_per_s(args.seed, args.solves, args.repeats)
    fps, physics_steps_per_s = measured["lab"]

    summary = {
        "profile": "lab",
        "render_fps_640x400": round(fps, 1),
        "physics_steps_per_s": round(physics_steps_per_s, 0),
        "ik_solves_per_s": round(ik_rate, 1),
        # The lab camera's extra work (lens remap, noise, gain) against the ideal render.
        "render_lab_vs_ideal": round(fps / measured["ideal"][0], 3),
    }
    ideal = {
        "profile": "ideal",
        "render_fps_640x400": round(measured["ideal"][0], 1),
        "physics_steps_per_s": round(measured["ideal"][1], 0),
    }
    baseline_info = {
        "physics_steps_per_s_arm_only": round(baseline, 0),
        "physics_ratio_with_mug_vs_arm_only": round(physics_steps_per_s / baseline, 3),
        "scene": "right arm servoing, gripper closing on the rim of ycb:025_mug (32 convex parts)",
        "statistic": f"median of {args.repeats} repeats",
    }
    print_table(
        (("measure", "<22"), ("value", ">12"), ("target", ">10"), ("  ok", "")),
        (
            (key, value, TARGETS[key], f"  {'yes' if value >= TARGETS[key] else 'NO'}")
            for key, value in summary.items()
            if key in TARGETS
        ),
        sep="",
    )
    print(
        f"baseline: arm-only physics {baseline_info['physics_steps_per_s_arm_only']:.0f} steps/s; "
        f"with the mug {baseline_info['physics_ratio_with_mug_vs_arm_only']:.2f}x of that"
    )
    print(
        f"ideal world (ablation): render {ideal['render_fps_640x400']} fps, physics "
        f"{ideal['physics_steps_per_s']:.0f} steps/s; lab render {summary['render_lab_vs_ideal']}x"
    )
    result = {
        "summary": summary,
        "ideal_ablation": ideal,
        "targets": TARGETS,
        "baseline": baseline_info,
        "seed": args.seed,
        "settings": {
            "frames": args.frames,
            "steps": args.steps,
            "solves": args.solves,
            "repeats": args.repeats,
        },
        "machine": machine_info("platform", "processor", "cpus", "python", "mujoco", "gl"),
    }
    write_results(Path(args.out), result)


if __name__ == "__main__":
    main()
