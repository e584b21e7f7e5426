"""The views' camera: a simulated robot's own wrist camera, calibrated by the robot, sent to
each view pose.

Every view is what the robot delivers: its arm moves the hand so that its calibrated camera
sits at the asked pose (so the lab arm's joint errors and play move the real view), the image
comes through the robot's lens, exposure and noise, and is undistorted by the lens the robot
measured (moc.robot.calibrated), its own fingers marked invalid. The simulator's truth is
read only to score: the true camera pose of each image (for the object's projected box).

One profile's robots (view_robots): in "lab", one robot per table surface a lab robot may
stand at (the first robot seed from LAB_ROBOT_SEED0 that draws it); in "ideal", the ideal
robot. Objects are shared among them round-robin (robot_of).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from moc.geometry import Pose

# Apart from the other benchmarks' lab robots (moc's realism 1-8, 101-108, 201-240, 301-,
# 401-, 501-; grasp learning 601-; localization 701).
LAB_ROBOT_SEED0 = 801
# Bare views for the proposals' reference level: the scan and held-out heights (m).
REFERENCE_HEIGHTS_M = (0.35, 0.40, 0.45)
REFERENCE_XY_M = (0.03, -0.03)  # the middle of the benchmark's object area


@dataclass(frozen=True, kw_only=True)
class RobotSpec:
    """One simulated robot of the benchmark: its profile, seed and the table it stands at."""

    realism: str
    robot_seed: int
    table_surface: str

    def to_dict(self) -> dict[str, Any]:
        """Plain form for the results file."""
        return {
            "realism": self.realism,
            "robot_seed": self.robot_seed,
            "table_surface": self.table_surface,
        }


def view_robots(realism: str) -> tuple[RobotSpec, ...]:
    """The robots whose cameras take one profile's views (see the module docstring)."""
    from moc.sim.realism import TABLE_SURFACES, draw_imperfections

    if realism == "ideal":
        return (RobotSpec(realism="ideal", robot_seed=0, table_surface="procedural"),)
    specs: list[RobotSpec] = []
    for surface in TABLE_SURFACES:
        seed = LAB_ROBOT_SEED0
        # A robot's table is its own (drawn from robot_seed alone, not the episode).
        while draw_imperfections(realism, robot_seed=seed, episode_seed=0).table_surface != surface:
            seed += 1
        specs.append(RobotSpec(realism=realism, robot_seed=seed, table_surface=surface))
    return tuple(specs)


def robot_of(robots: tuple[RobotSpec, ...], index: int) -> RobotSpec:
    """The robot whose camera takes object index's views."""
    return robots[index % len(robots)]


@dataclass(frozen=True, kw_only=True, eq=False)
class Look:
    """One view as the robot took it, and where its camera truly was (for scoring only)."""

    image: Any  # moc.types.Image: undistorted, the calibrated intrinsics, the believed pose
    true_table_T_camera: Pose


class RobotCamera:
    """One simulated robot, calibrated (or its cached calibration loaded), as a camera."""

    def __init__(self, spec: RobotSpec, *, seed: int, calibration_dir: Path) -> None:
        """The robot of spec in episode seed; its calibration cached in calibration_dir."""
        from moc.robot.calibrated import calibrated
        from moc.scan.self_calibration import load_or_calibrate
        from moc.sim.config import SimConfig
        from moc.sim.robot import SimRobot

        self.spec = spec
        self.sim = SimRobot(SimConfig(realism=spec.realism, robot_seed=spec.robot_seed, seed=seed))
        calibration, _ = load_or_calibrate(
            self.sim,
            robot_id=self.sim.identity,
            cache_dir=calibration_dir,
            operator=self.sim.operator,
        )
        self.calibration = calibration
        self.robot = calibrated(self.sim, calibration.camera)
        self.intrinsics = self.robot.intrinsics
        self.reference_level = self._reference_level()

    @property
    def workcell(self) -> Any:
        """The simulated workcell the robot stands in (objects are put there directly)."""
        return self.sim.workcell

    def look(self, table_T_camera: Pose, light: Any = None) -> Look:
        """Move the hand so the calibrated camera is at table_T_camera; capture under light.

        Raises moc's UnreachableError when the arm cannot get there."""
        from moc.sim import views

        self.robot.move_hand(table_T_camera @ self.robot.hand_T_camera.inverse())
        with views.lighting(self.workcell, light or views.DEFAULT_LIGHTING):
            image = self.robot.camera()
        true_camera = (
            self.sim.ik.forward(self.workcell.arm_q()) @ self.sim.wrist_truth.hand_T_camera
        )
        return Look(image=image, true_table_T_camera=true_camera)

    def _reference_level(self) -> float:
        """The proposals' level for this robot's table, from bare views (as the scan does)."""
        from moc.perception.proposals import calibrate_reference_level
        from moc.sim import views

        x_m, y_m = REFERENCE_XY_M
        bare = [self.look(views.camera_pose(x_m, y_m, h, 0.0)).image for h in REFERENCE_HEIGHTS_M]
        return calibrate_reference_level([b.rgb for b in bare], valid_mask=bare[0].valid_mask)

    def summary(self) -> dict[str, Any]:
        """The robot and what its calibration cost, for the results file."""
        cal = self.calibration
        return {
            **self.spec.to_dict(),
            "identity": self.sim.identity,
            "calibration_robot_time_s": round(float(cal.robot_time_s), 1),
            "calibration_human_time_s": round(float(cal.human_time_s), 1),
            "reference_level": round(float(self.reference_level), 4),
        }


def project_points(
    points_table: np.ndarray, table_T_camera: Pose, intrinsics: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, depth) of table points (N, 3) seen from table_T_camera through intrinsics."""
    homog = np.c_[points_table, np.ones(len(points_table))]
    points_camera = (table_T_camera.inverse().matrix() @ homog.T)[:3]
    z = points_camera[2]
    u = intrinsics.fx_px * points_camera[0] / z + intrinsics.cx_px
    v = intrinsics.fy_px * points_camera[1] / z + intrinsics.cy_px
    return u, v, z
