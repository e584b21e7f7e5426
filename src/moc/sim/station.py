"""The `sim` backend of the robot registry: a simulated Baxter, its operator and its truth."""

from __future__ import annotations

from dataclasses import replace

from moc.errors import ConfigError
from moc.robot.clock import TimeModel
from moc.robot.station import Station
from moc.sim.config import SimConfig
from moc.sim.robot import SimRobot
from moc.sim.truth import SimTruth

# Settings a station's caller may give by name (the command line's --robot-option).
SIM_OPTIONS = ("realism", "robot_seed")


def open_sim_station(
    *,
    seed: int = 0,
    config: SimConfig | None = None,
    time_model: TimeModel | None = None,
    **options: object,
) -> Station:
    """A simulated workcell (config, or the default one with seed) as a Station; options
    (SIM_OPTIONS, given as text or values) change the config's profile and robot."""
    unknown = sorted(set(options) - set(SIM_OPTIONS))
    if unknown:
        raise ConfigError(
            f"unknown sim option(s) {', '.join(unknown)}; valid: {', '.join(SIM_OPTIONS)}"
        )
    chosen = config or SimConfig(seed=seed)
    if "realism" in options:
        chosen = replace(chosen, realism=str(options["realism"]))
    if "robot_seed" in options:
        try:
            robot_seed = int(str(options["robot_seed"]))
        except ValueError:
            raise ConfigError(
                f"robot_seed must be an integer, got {options['robot_seed']!r}"
            ) from None
        chosen = replace(chosen, robot_seed=robot_seed)
    robot = SimRobot(chosen, time_model=time_model)
    return Station(
        backend="sim",
        robot=robot,
        operator=robot.operator,
        truth=SimTruth(robot),
    )
