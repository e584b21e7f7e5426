"""Tasks and jobs need only the interfaces: scan, pick, learn and one table-setting object on
a second Robot that is not a SimRobot, registered as its own backend, with no truth reader."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import pytest

from moc.geometry import Pose
from moc.jobs.common import NO_TRUTH
from moc.jobs.pick import learn_job, pick_job
from moc.jobs.scan import scan_job
from moc.model import read_model
from moc.robot import (
    Operator,
    Robot,
    Station,
    available_backends,
    open_station,
    register_backend,
)
from moc.robot.clock import Clock
from moc.robot.lifecycle import Closes
from moc.sim.config import SimConfig
from moc.sim.robot import SimOperator, SimRobot
from moc.tasks.fingers import fit_grasps
from moc.tasks.learn import best_grasp_index
from moc.tasks.setting_one import MAX_ATTEMPTS, SettingOutcome, set_one
from moc.tasks.table_setting import SettingGoal
from moc.types import CameraIntrinsics, Fingers, GripResult, Image, RangeSample, Workspace

BOX = "proc:box:6"  # textured, so the servo localizes it (see test_pick.py)


class ForwardingRobot(Closes):
    """A Robot by composition, not inheritance: only the interface reaches the workcell."""

    def __init__(self, inner: SimRobot) -> None:
        self._inner = inner
        self.clock: Clock = inner.clock

    @property
    def identity(self) -> str:
        return f"forwarding-{self._inner.identity}"

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self._inner.intrinsics

    @property
    def hand_T_camera(self) -> Pose:
        return self._inner.hand_T_camera

    @property
    def workspace(self) -> Workspace:
        return self._inner.workspace

    @property
    def max_hand_z_m(self) -> float:
        return self._inner.max_hand_z_m

    @property
    def fingers(self) -> Fingers:
        return self._inner.fingers

    @property
    def finger_slots(self) -> Mapping[str, Fingers]:
        return self._inner.finger_slots

    def hand_pose(self) -> Pose:
        return self._inner.hand_pose()

    def move_hand(self, table_T_hand: Pose, *, speed: float = 1.0) -> None:
        self._inner.move_hand(table_T_hand, speed=speed)

    def camera(self) -> Image:
        return self._inner.camera()

    def crane_yaw_range_rad(self, table_T_hand: Pose) -> tuple[float, float]:
        return self._inner.crane_yaw_range_rad(table_T_hand)

    def sweep_camera(self, waypoints: Sequence[Pose], *, speed: float = 1.0) -> list[Image]:
        return self._inner.sweep_camera(waypoints, speed=speed)

    def range_m(self) -> float | None:
        return self._inner.range_m()

    def sweep_range(
        self, table_T_hand_goal: Pose, *, speed: float = 1.0, rate_hz: float = 30.0
    ) -> list[RangeSample]:
        return self._inner.sweep_range(table_T_hand_goal, speed=speed, rate_hz=rate_hz)

    def open_gripper(self) -> None:
        self._inner.open_gripper()

    def close_gripper(self) -> GripResult:
        return self._inner.close_gripper()

    def close(self) -> None:
        self._inner.close()


class ForwardingOperator:
    """An Operator by composition over the simulated one."""

    def __init__(self, inner: SimOperator) -> None:
        self._inner = inner
        self.clock: Clock = inner.clock

    def place_object(self, name: str, *, x_m: float, y_m: float, yaw_rad: float) -> None:
        self._inner.place_object(name, x_m=x_m, y_m=y_m, yaw_rad=yaw_rad)

    def place_anywhere(self, name: str, *, x_m: float, y_m: float) -> None:
        self._inner.place_anywhere(name, x_m=x_m, y_m=y_m)

    def reset_object(self, name: str) -> None:
        self._inner.reset_object(name)

    def remove_object(self, name: str) -> None:
        self._inner.remove_object(name)

    def change_fingers(self, slot: str) -> None:
        self._inner.change_fingers(slot)


# The simulated robots the forwarding backend opened: the test reads their truth itself.
OPENED: list[SimRobot] = []


@pytest.fixture(scope="module")
def backend(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A `forwarding` backend in the registry: forwarding robots, no truth reader."""
    cache = str(tmp_path_factory.mktemp("forwarding_cache"))

    def open_forwarding(*, seed: int = 0, **_: Any) -> Station:
        inner = SimRobot(SimConfig(realism="ideal", seed=seed, cache_dir=cache))
        OPENED.append(inner)
        return Station(
            backend="forwarding",
            robot=ForwardingRobot(inner),
            operator=ForwardingOperator(inner.operator),
            truth=None,
        )

    if "forwarding" not in available_backends():
        register_backend("forwarding", lambda: open_forwarding)
    yield "forwarding"


@pytest.fixture(scope="module")
def model_dir(
    backend: str, tmp_path_factory: pytest.TempPathFactory, monkeypatch_module: pytest.MonkeyPatch
) -> Path:
    """A basic scan of the box made by the scan job on the forwarding backend."""
    root = tmp_path_factory.mktemp("any_robot")
    monkeypatch_module.setenv("MOC_CACHE_DIR", str(root / "cache"))
    report = scan_job(object_name=BOX, kind="basic", out=root / "box", seed=2, robot=backend)
    assert report.truth == NO_TRUTH  # no truth reader: the scan says so, keeps no truth
    return Path(report.model)


@pytest.fixture(scope="module")
def monkeypatch_module() -> Iterator[pytest.MonkeyPatch]:
    """A monkeypatch for module-scoped fixtures."""
    with pytest.MonkeyPatch.context() as patch:
        yield patch


def test_the_forwarding_robot_is_a_robot_and_not_a_sim_robot(backend: str) -> None:
    with open_station(backend) as station:
        assert isinstance(station.robot, Robot) and not isinstance(station.robot, SimRobot)
        assert isinstance(station.operator, Operator)
        assert station.truth is None


@pytest.mark.slow
def test_learn_and_pick_jobs_run_on_the_forwarding_robot(backend: str, model_dir: Path) -> None:
    learned = learn_job(model_path=model_dir, budget=4, seed=6, robot=backend)
    assert learned.attempts + learned.not_localized == 4
    assert learned.truth_self_label_accuracy == NO_TRUTH
    assert len(read_model(model_dir).grasps.attempts) == learned.attempts_in_model

    picked = pick_job(model_path=model_dir, seed=5, robot=backend)
    assert picked.truth_held == NO_TRUTH == picked.truth_self_label_correct
    assert picked.truth_localization == NO_TRUTH
    inner = OPENED[-1]  # the test, not the job, reads the simulator's truth
    truly_held = inner.workcell.in_hand(inner.operator.instance(BOX))
    assert picked.success == truly_held, (picked.outcome, picked.evidence)
    assert picked.grasp["index"] == best_grasp_index(read_model(model_dir))


@pytest.mark.slow
def test_one_table_setting_object_is_set_by_the_forwarding_robot(
    backend: str, model_dir: Path
) -> None:
    goal = SettingGoal(role="box", object_name=BOX, x_m=0.05, y_m=-0.15, yaw_rad=None)
    with open_station(backend, seed=7) as station:
        station.operator.place_object(BOX, x_m=0.0, y_m=0.1, yaw_rad=0.4)
        model = fit_grasps(station.robot, read_model(model_dir))
        handled = set_one(station.robot, station.operator, model, goal, (0.0, 0.1))
        assert isinstance(handled.outcome, SettingOutcome)
        assert 1 <= handled.attempts <= MAX_ATTEMPTS
        inner = OPENED[-1]
        final = inner.workcell.object_pose(inner.operator.instance(BOX)).position_m[:2]
        moved = math.dist(final, goal.xy_m)
        if handled.outcome is SettingOutcome.PLACED:
            assert moved < 0.03, handled.facts  # where the robot put it, truly
        else:
            assert math.dist(final, (0.0, 0.1)) < 0.05, handled  # it stayed where it lay
