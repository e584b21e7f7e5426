"""The arm's published kinematics (moc.robot.kinematics) and the joint correction applied."""

from __future__ import annotations

import math

import numpy as np
import pytest

from moc.errors import ConfigError, UnreachableError
from moc.geometry import crane_pose
from moc.robot.joint_correction import JointCorrection, blend, fraction_along
from moc.robot.kinematics import JointSensing
from moc.sim import baxter
from moc.sim.config import SimConfig
from moc.sim.ik import IKSolver
from moc.sim.robot import SimRobot

CHAIN = baxter.serial_chain()


def test_baxters_published_chain_is_the_simulated_arm() -> None:
    ik = IKSolver()
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(baxter.JOINT_LOWER_RAD, baxter.JOINT_UPPER_RAD)
        position_m, angle_rad = CHAIN.forward(q).distance_to(ik.forward(q))
        assert position_m < 1e-6 and angle_rad < 1e-5


def test_the_jacobian_is_the_chains_derivative() -> None:
    q = np.asarray(baxter.HOME_Q_RAD, dtype=np.float64)
    jac = CHAIN.jacobian(q)
    here = CHAIN.forward(q)
    for joint in range(CHAIN.joints):
        step = np.zeros(CHAIN.joints)
        step[joint] = 1e-6
        moved = CHAIN.forward(q + step)
        linear = (moved.position_m - here.position_m) / 1e-6
        assert np.allclose(linear, jac[:3, joint], atol=1e-4)


def test_solve_finds_the_readings_that_reach_a_pose_with_offsets() -> None:
    seed = np.asarray(baxter.HOME_Q_RAD, dtype=np.float64)
    goal = crane_pose(0.05, -0.02, 0.2, 0.4)
    offsets = np.radians([0.1, -0.2, 0.15, 0.3, -0.1, 0.2, 0.05])
    q = CHAIN.solve(goal, seed_rad=IKSolver().solve(goal, seed=seed), offsets_rad=offsets)
    position_m, angle_rad = CHAIN.forward(q + offsets).distance_to(goal)
    assert position_m < 1e-5 and angle_rad < 1e-5
    with pytest.raises(UnreachableError):
        CHAIN.solve(crane_pose(3.0, 0.0, 0.2), seed_rad=seed)
    with pytest.raises(ConfigError, match="7 finite joint angles"):
        CHAIN.forward([0.0, 0.0])


def test_a_simulated_arm_reports_its_joints_and_kinematics() -> None:
    with SimRobot(SimConfig(realism="lab", robot_seed=3)) as robot:
        assert isinstance(robot, JointSensing)
        robot.move_hand(crane_pose(0.03, -0.03, 0.25, 0.3))
        believed = robot.kinematics.forward(robot.joint_positions())
        assert believed.distance_to(robot.hand_pose())[0] < 1e-6
        # Corrected by the drawn offsets, the hand is where the truth has it (but for where
        # this move's joints came to rest: the arm's play, which the readings do not show).
        drawn = robot.workcell.imperfections.arm.joint_offset_rad
        correction = JointCorrection(robot, drawn)
        truth = robot.workcell.hand_pose()
        corrected_m = correction.corrected(robot.hand_pose()).distance_to(truth)[0]
        believed_m = robot.hand_pose().distance_to(truth)[0]
        assert corrected_m < 1e-3 and believed_m > 3 * corrected_m, (corrected_m, believed_m)
        # Sent where the correction says, the hand truly arrives (within the arm's play).
        goal = crane_pose(0.0, 0.05, 0.2, -0.5)
        command, _ = correction.command(goal)
        robot.move_hand(command)
        reached_m = robot.workcell.hand_pose().distance_to(goal)[0]
        assert reached_m < 1e-3 and robot.hand_pose().distance_to(goal)[0] > 3 * reached_m
        # A pose no readings near the arm's reach is sent as it is (the arm's solver says).
        far = crane_pose(3.0, 0.0, 0.2)
        assert correction.command(far)[0] is far


def test_a_pose_blends_along_a_sweep() -> None:
    a, b = crane_pose(0.0, 0.0, 0.2, 0.0), crane_pose(0.1, 0.0, 0.2, 0.2)
    half = blend(a, b, 0.5)
    assert np.allclose(half.position_m, [0.05, 0.0, 0.2])
    assert math.isclose(half.distance_to(a)[1], 0.1, abs_tol=1e-9)
    p = np.array([0.025, 0.01, 0.2])
    assert math.isclose(fraction_along(p, a.position_m, b.position_m), 0.25)
    assert fraction_along(p, a.position_m, a.position_m) == 0.0
