"""The Robot and Operator interfaces, the robot-time model and the registry of backends."""

from moc.robot.clock import Clock, TimeModel, joint_move_time_s
from moc.robot.interface import Operator, Robot, TruthReader
from moc.robot.registry import (
    DEFAULT_BACKEND,
    available_backends,
    open_station,
    register_backend,
)
from moc.robot.station import Station

__all__ = [
    "DEFAULT_BACKEND",
    "Clock",
    "Operator",
    "Robot",
    "Station",
    "TimeModel",
    "TruthReader",
    "available_backends",
    "joint_move_time_s",
    "open_station",
    "register_backend",
]
