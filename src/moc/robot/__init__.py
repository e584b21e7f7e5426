"""The Robot interface, the robot-time model and the registry of robot backends."""

from moc.robot.clock import Clock, TimeModel, joint_move_time_s
from moc.robot.interface import Operator, Robot
from moc.robot.registry import available_backends, create_robot, register_backend

__all__ = [
    "Clock",
    "Operator",
    "Robot",
    "TimeModel",
    "available_backends",
    "create_robot",
    "joint_move_time_s",
    "register_backend",
]
