"""SimOperator: the person beside the simulated robot, as precise as the profile makes them."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from moc.errors import ConfigError
from moc.geometry import Pose, rot_z
from moc.robot.clock import Clock
from moc.sim import baxter
from moc.sim.workcell import Workcell

# Procedural objects from this seed on are distractors: never scanned by a benchmark.
DISTRACTOR_SEED0 = 900_000
# How a person lays an object down other than upright: on one of four sides, or upside down.
_TIPS = tuple(
    Pose.from_rotation(Rotation.from_rotvec(axis).as_matrix(), np.zeros(3))
    for axis in (
        (math.pi / 2, 0.0, 0.0),
        (-math.pi / 2, 0.0, 0.0),
        (0.0, math.pi / 2, 0.0),
        (0.0, -math.pi / 2, 0.0),
        (math.pi, 0.0, 0.0),
    )
)


class SimOperator:
    """A simulated human beside the robot; every action advances its own human-time clock.

    Times are plausible seconds for a person standing at the table: PLACE_TIME_S to pick an
    object up from a bin and set it down at a marked spot, RESET_TIME_S to walk over, pick up a
    knocked-over or dropped object and put it back where it was.
    """

    PLACE_TIME_S = 6.0
    RESET_TIME_S = 10.0
    REMOVE_TIME_S = 4.0  # pick an object up off the table and put it aside
    # Unscrew both fingers, move them to other slots, screw them back (chosen, not measured).
    FINGER_CHANGE_TIME_S = 120.0

    def __init__(self, workcell: Workcell) -> None:
        """An operator working on workcell."""
        self.clock = Clock()
        self._workcell = workcell
        self._errors = workcell.imperfections.operator
        self._hand = np.random.default_rng([workcell.config.seed, 43])
        self._instances: dict[str, str] = {}
        # Where each object was asked to go, and where it was really put.
        self._placed: dict[str, tuple[float, float, float]] = {}
        self._at: dict[str, tuple[float, float, float]] = {}
        # The workcell starts with the fingers in the innermost slot.
        self.innermost_gap_m = workcell.config.finger_closed_width_m

    def instance(self, name: str) -> str:
        """The workcell instance name of an object this operator placed (or the name itself)."""
        if name in self._instances:
            return self._instances[name]
        if name in self._workcell.objects():
            return name
        raise ConfigError(
            f"object {name!r} was never placed; placed: {', '.join(self._instances) or '(none)'}"
        )

    def _where(self, x_m: float, y_m: float, yaw_rad: float) -> tuple[float, float, float]:
        """Where a person asked for (x, y, yaw) really puts the object down."""
        e = self._errors
        if e.place_max_m <= 0.0 and e.yaw_max_rad <= 0.0:
            return x_m, y_m, yaw_rad
        dx, dy = np.clip(self._hand.normal(0.0, e.place_sigma_m, 2), -e.place_max_m, e.place_max_m)
        dyaw = float(
            np.clip(self._hand.normal(0.0, e.yaw_sigma_rad), -e.yaw_max_rad, e.yaw_max_rad)
        )
        return x_m + float(dx), y_m + float(dy), yaw_rad + dyaw

    def place_object(self, name: str, *, x_m: float, y_m: float, yaw_rad: float) -> None:
        """Put the named object (library name or instance) upright at about (x, y) with
        about yaw: exactly in the ideal world, within a person's precision in a lab."""
        self._placed[name] = (x_m, y_m, yaw_rad)
        x_m, y_m, yaw_rad = self._where(x_m, y_m, yaw_rad)
        wc = self._workcell
        if name in self._instances or name in wc.objects():
            wc.set_object_pose(self.instance(name), wc.resting_pose(x_m, y_m, yaw_rad))
        else:
            self._instances[name] = wc.add_object(name, x_m=x_m, y_m=y_m, yaw_rad=yaw_rad)
        self._at[name] = (x_m, y_m, yaw_rad)
        self.clock.advance(self.PLACE_TIME_S)

    def place_anywhere(self, name: str, *, x_m: float, y_m: float) -> None:
        """Put the named object down near (x, y), any way up and any yaw: asked not to mind,
        a person in a lab now and then lays it on a side or upside down (the profile's
        other_pose_fraction), and physics brings it to rest in whatever pose it falls into;
        the ideal operator sets it upright."""
        self.place_object(
            name, x_m=x_m, y_m=y_m, yaw_rad=float(self._hand.uniform(-math.pi, math.pi))
        )
        if float(self._hand.uniform()) < self._errors.other_pose_fraction:
            tip = _TIPS[int(self._hand.integers(len(_TIPS)))]
            instance = self.instance(name)
            self._workcell.set_object_pose(instance, self._dropped(instance, *self._at[name], tip))

    def _dropped(self, instance: str, x_m: float, y_m: float, yaw_rad: float, tip: Pose) -> Pose:
        """The object turned by tip then yaw_rad, its lowest corner 5 mm over the table."""
        ex, ey, ez = self._workcell.object_spec(instance).extents_m
        rotation = rot_z(yaw_rad) @ tip.rotation
        corners = np.array(
            [[sx * ex / 2, sy * ey / 2, z] for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, ez)]
        )  # the body frame's origin is the bottom centre
        lowest = float((corners @ rotation.T)[:, 2].min())
        return Pose.from_rotation(rotation, np.array([x_m, y_m, 0.005 - lowest]))

    def leave_distractors(self, count: int, *, seed: int = 0) -> list[str]:
        """Leave count objects the robot has never scanned at free spots on the table (what a
        lab's table has on it besides the object of interest); their instance names.

        They are procedural objects from a seed range no benchmark scans (DISTRACTOR_SEED0).
        """
        if not 0 <= count <= 12:
            raise ConfigError(f"leave_distractors takes 0 to 12 objects, got {count}")
        rng = np.random.default_rng([seed, 47])
        names = []
        for k in range(count):
            name = f"proc:{DISTRACTOR_SEED0 + seed * 16 + k}"
            self._instances[name] = self._workcell.add_object(name, rng=rng)
            names.append(self._instances[name])
            self.clock.advance(self.PLACE_TIME_S)
        return names

    def remove_object(self, name: str) -> None:
        """Take the named object off the table (it can be placed again later)."""
        instance = self.instance(name)
        self._workcell.remove_object(instance)
        self._instances.pop(name, None)
        self._placed.pop(name, None)
        self._at.pop(name, None)
        self.clock.advance(self.REMOVE_TIME_S)

    def change_fingers(self, slot: str) -> None:
        """Move the gripper's fingers to another slot (moc.sim.baxter.FINGER_SLOTS)."""
        gap = baxter.finger_slot_gap_m(slot, innermost_closed_gap_m=self.innermost_gap_m)
        if abs(gap - self._workcell.config.finger_closed_width_m) < 1e-9:
            return
        self._workcell.set_finger_closed_width(gap)
        self.clock.advance(self.FINGER_CHANGE_TIME_S)

    def reset_object(self, name: str) -> None:
        """Put the named object back where it was last placed (in a lab: near there)."""
        if name not in self._placed:
            raise ConfigError(
                f"cannot reset {name!r}: it was never placed; placed: "
                f"{', '.join(self._placed) or '(none)'}"
            )
        # A person puts it back roughly where it belongs, a little differently each time;
        # the ideal operator puts it exactly where it last stood.
        where = self._where(*self._placed[name]) if self._errors.reset_anew else self._at[name]
        self._at[name] = where
        wc = self._workcell
        wc.set_object_pose(self.instance(name), wc.resting_pose(*where))
        self.clock.advance(self.RESET_TIME_S)
