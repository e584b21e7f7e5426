"""The simulator's truth, read by jobs to report how well the robot did (never to decide)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from moc.geometry import Pose
from moc.sim.objects import load_object
from moc.sim.robot import SimRobot


class SimTruth:
    """moc.robot.TruthReader on a workcell: true object poses, what is held, pictures."""

    def __init__(self, robot: SimRobot) -> None:
        """Truth about robot's workcell, its arm and the objects its operator placed."""
        self._robot = robot
        self._workcell = robot.workcell
        self._operator = robot.operator

    def hand_pose_reached(self, table_T_hand: Pose) -> Pose:
        """Where the hand truly goes when the robot sends it to table_T_hand (its belief)."""
        return self._robot.true_hand_pose(table_T_hand)

    def object_pose(self, name: str) -> Pose:
        """Where the named object truly is now (table_T_object of its body)."""
        return self._workcell.object_pose(self._operator.instance(name))

    def in_hand(self, name: str) -> bool:
        """Whether the fingers truly hold the named object."""
        return self._workcell.in_hand(self._operator.instance(name))

    def object_extents_m(self, name: str) -> tuple[float, float, float]:
        """The object's bounding box (x, y, z) from its simulator asset."""
        return load_object(name).extents_m

    def picture(
        self, table_T_camera: Pose, *, width_px: int, height_px: int, fovy_deg: float
    ) -> NDArray[np.uint8]:
        """An RGB render (H, W, 3) from table_T_camera with the robot hidden."""
        return self._workcell.render(
            table_T_camera,
            width_px=width_px,
            height_px=height_px,
            fovy_deg=fovy_deg,
            show_robot=False,
        )
