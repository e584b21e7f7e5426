"""Setting the table on any robot: detect the objects, give each its role, order them so
that none is put down where another still lies, set each (moc.tasks.setting_one), look
again after a push and once more for what was not found."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from moc.model import ObjectModel
from moc.perception.detector import Detector
from moc.robot import Operator, Robot
from moc.tasks.scene import (
    BareTable,
    Detection,
    add_model_to_detector,
    detect_objects,
    overhead_view_points,
)
from moc.tasks.setting_one import Handled, SettingOutcome, set_one
from moc.tasks.table_setting import (
    SCAN_YAW_RAD,
    SettingGoal,
    assign_labels,
    footprint_cells_xy_m,
    model_centre_xy_m,
)
from moc.types import Workspace

ProgressCallback = Callable[[str, int, int], None]
# Called with (role or None, detection) for every sighting, when it is made: a job records
# what it needs for its report (for example where the objects truly were) without the
# robot's decisions depending on it.
SightingCallback = Callable[[str | None, Detection], None]

# A placed object closer than this to a still unhandled one would land on it.
_BLOCK_MARGIN_M = 0.01

Bounds = tuple[float, float, float, float]  # x_min, y_min, x_max, y_max (table, metres)


def _overlap(a: Bounds, b: Bounds, margin_m: float) -> bool:
    return (
        a[0] - margin_m < b[2] and b[0] - margin_m < a[2]
        and a[1] - margin_m < b[3] and b[1] - margin_m < a[3]
    )  # fmt: skip


def goal_bounds(model: ObjectModel, goal: SettingGoal) -> Bounds:
    """The table bounds the object covers at its goal, from its height map (a square of
    its scan radius without one)."""
    cells = footprint_cells_xy_m(model)
    if len(cells) and model.depth is not None:
        centre = model_centre_xy_m(model)
        yaw = 0.0 if goal.yaw_rad is None else goal.yaw_rad - SCAN_YAW_RAD
        dx, dy = cells[:, 0] - centre[0], cells[:, 1] - centre[1]
        c, s = math.cos(yaw), math.sin(yaw)
        x = goal.x_m + c * dx - s * dy
        y = goal.y_m + s * dx + c * dy
        half = model.depth.cell_m / 2.0
        return (x.min() - half, y.min() - half, x.max() + half, y.max() + half)
    radius = model.metadata.attributes.get("object_radius_m")
    r = float(radius) if isinstance(radius, int | float) else 0.1
    return (goal.x_m - r, goal.y_m - r, goal.x_m + r, goal.y_m + r)


def setting_order(
    goals: Sequence[SettingGoal], located: dict[str, Bounds], at_goal: dict[str, Bounds]
) -> list[str]:
    """Roles in setting order, except that an object lying where another's goal footprint
    is (their table bounds overlapping, with _BLOCK_MARGIN_M) goes first; in a cycle, the
    first in setting order."""
    pending = [g.role for g in goals if g.role in located]
    done: list[str] = []
    while pending:
        for role in pending:
            blocked = any(
                _overlap(located[other], at_goal[role], _BLOCK_MARGIN_M)
                for other in pending
                if other != role
            )
            if not blocked:
                break
        else:
            role = pending[0]  # a cycle: someone has to go first
        pending.remove(role)
        done.append(role)
    return done


@dataclass(frozen=True, kw_only=True)
class SettingRun:
    """What the robot did: each role's result in the order handled, and how it looked."""

    handled: dict[str, Handled]
    detections: int  # in the first look over the area
    views: int  # view points of one look over the area
    redetections: int
    plans: list[dict[str, object]] = field(default_factory=list)

    @property
    def order(self) -> list[str]:
        """The roles in the order the robot handled them."""
        return list(self.handled)


class _Setter:
    """One table setting in progress: the detector, where each role was last seen."""

    def __init__(
        self,
        robot: Robot,
        operator: Operator,
        scans: Mapping[str, ObjectModel],
        goals: Sequence[SettingGoal],
        area: Workspace,
        on_sighting: SightingCallback | None,
        bare: BareTable | None,
    ) -> None:
        self.robot = robot
        self.bare = bare
        self.operator = operator
        self.scans = scans
        self.goals = list(goals)
        self.by_role = {g.role: g for g in goals}
        self.on_sighting = on_sighting
        self.detector = Detector()
        for role, model in scans.items():
            add_model_to_detector(self.detector, model, label=role)
        self.views = setting_views(area)
        self.at_goal = {g.role: goal_bounds(scans[g.role], g) for g in goals}
        self.located: dict[str, Detection] = {}
        self.handled: dict[str, Handled] = {}
        self.plans: list[dict[str, object]] = []
        self.looks = 0

    def look(self, wanted: Sequence[str]) -> int:
        """Detect over the area; every role takes part (handled ones too, so that a plate
        already in place is not taken for the bowl still to be moved); wanted roles move.
        The number of detections."""
        self.looks += 1
        found = detect_objects(self.robot, self.detector, self.views, bare=self.bare)
        labels = assign_labels(
            [{m.label: m.score for m in det.matches} for det in found],
            [g.role for g in self.goals],
        )
        for det, label in zip(found, labels, strict=True):
            if self.on_sighting is not None:
                self.on_sighting(label, det)
            if label is not None and label in wanted:
                self.located[label] = det
        return len(found)

    def ordered(self, roles: Sequence[str]) -> list[str]:
        """The roles (those located) in the order to set them (setting_order)."""
        return setting_order(
            [self.by_role[r] for r in roles if r in self.located],
            {r: self.located[r].footprint_xy_m for r in roles if r in self.located},
            self.at_goal,
        )

    def set_all(self, pending: list[str], progress: ProgressCallback | None) -> None:
        """Set each pending role in turn; after a push, look again and re-order the rest."""
        while pending:
            role = pending.pop(0)
            self.handled[role] = set_one(
                self.robot,
                self.operator,
                self.scans[role],
                self.by_role[role],
                self.located[role].xy_m,
            )
            if progress is not None:
                progress("set", len(self.handled), len(self.handled) + len(pending))
            self.plans.append(
                {
                    "handled": role,
                    "then": list(pending),
                    "seen_at": {r: [round(v, 3) for v in self.located[r].xy_m] for r in pending},
                }
            )
            if self.handled[role].outcome is SettingOutcome.PUSHED and pending:
                self.look(pending)  # a push shoves whatever was in its way
                pending[:] = self.ordered(pending)


def setting_views(area: Workspace) -> list[tuple[float, float]]:
    """The overhead view points the setting looks at area from (survey the bare table
    from these: survey_bare_table)."""
    return overhead_view_points((area.x_min_m, area.x_max_m), (area.y_min_m, area.y_max_m))


def set_table(
    robot: Robot,
    operator: Operator,
    scans: Mapping[str, ObjectModel],
    goals: Sequence[SettingGoal],
    *,
    area: Workspace,
    on_sighting: SightingCallback | None = None,
    progress: ProgressCallback | None = None,
    bare: BareTable | None = None,
) -> SettingRun:
    """Find the objects of the setting lying in area and set each at its goal.

    scans holds each role's model (its detector label is the role). Objects not found are
    looked for once more after the others are set (hidden beside another, or moved by the
    robot since it was seen). bare, the area seen empty from setting_views before the
    objects were put down, makes every look propose what appeared since (on a busy table
    the edge proposals see its grain).
    """
    setter = _Setter(robot, operator, scans, goals, area, on_sighting, bare)
    roles = [g.role for g in goals]
    first = setter.look(roles)
    setter.looks = 0  # the first look is not a redetection
    setter.set_all(setter.ordered(roles), progress)
    missing = [
        r
        for r in roles
        if r not in setter.handled or setter.handled[r].outcome is SettingOutcome.NOT_DETECTED
    ]
    if missing:
        before = {r: setter.located[r].xy_m for r in missing if r in setter.located}
        setter.look(missing)
        found_now = [
            r for r in missing if r in setter.located and setter.located[r].xy_m != before.get(r)
        ]
        setter.set_all(setter.ordered(found_now), progress)
    return SettingRun(
        handled=setter.handled,
        detections=first,
        views=len(setter.views),
        redetections=setter.looks,
        plans=setter.plans,
    )
