"""The reference system's scan plan: its structure, and the same robot-time model as moc's."""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from moc.errors import ConfigError
from moc.geometry import Pose, wrap_angle
from moc.robot.clock import TimeModel
from moc.scan.basic import run_scan
from moc.scan.calibration import CalibrationConfig
from moc.scan.data import ScanConfig, ScanData
from moc.scan.plan import CropPlanConfig, RasterConfig
from moc.scan.reference_plan import (
    ReferencePlanConfig,
    plan_reference_raster,
    plan_reference_views,
)
from moc.sim.config import SimConfig
from moc.sim.robot import SimRobot
from moc.types import Image, RangeSample

MUG = "ycb:025_mug"
# Small versions of both plans (18 crops each) so the robot tests stay quick.
SMALL_REFERENCE = ReferencePlanConfig(grid_walks=1, gears=2, raster_cells=3)
SMALL_MOC_CROPS = CropPlanConfig(gears=2, rings=((0.0, 1), (0.035, 8)))


def test_reference_plan_takes_144_crops_in_8_gears_on_a_5_cm_grid() -> None:
    cfg = ReferencePlanConfig()
    views = plan_reference_views(cfg, np.random.default_rng(0))
    assert len(views) == cfg.view_count == 144
    by_position: dict[int, list[int]] = {}
    for v in views:
        by_position.setdefault(v.position_index, []).append(v.gear)
        nominal = -math.pi + 2.0 * math.pi / 8 * (v.gear + 0.5)
        assert abs(wrap_angle(v.yaw_rad - nominal)) <= math.radians(22.5) + 1e-9
    # 2 walks of the 3 x 3 grid; every photospin runs through the 8 gears from the first.
    assert len(by_position) == 18
    assert all(gears == list(range(8)) for gears in by_position.values())
    offsets = [(round(v.dx_m, 6), round(v.dy_m, 6)) for v in views[::8]]
    grid = {(dx, dy) for dx in (-0.05, 0.0, 0.05) for dy in (-0.05, 0.0, 0.05)}
    assert set(offsets[:9]) == set(offsets[9:]) == grid
    # The walk goes one 5 cm step at a time round the centre.
    hops = [math.dist(a, b) for a, b in itertools.pairwise(offsets[:9])]
    assert hops == pytest.approx([0.05] * 8)
    other = plan_reference_views(cfg, np.random.default_rng(1))
    assert [v.yaw_rad for v in other] != [v.yaw_rad for v in views]


def test_reference_raster_lines_are_1_cm_apart_over_the_padded_map() -> None:
    cfg = ReferencePlanConfig()
    lines = plan_reference_raster((0.1, 0.2), cfg)
    assert len(lines) == cfg.raster_line_count == 23
    ys = [start[1] for start, _ in lines]
    assert np.diff(ys) == pytest.approx([0.01] * 22)
    assert np.mean(ys) == pytest.approx(0.2)
    for start, end in lines:
        assert start[1] == end[1] and end[0] - start[0] == pytest.approx(0.23)
        assert (start[0] + end[0]) / 2 == pytest.approx(0.1)
    # Every row of the 21 x 21 map of 1 cm cells has a line through it.
    rows = 0.2 + (np.arange(21) - 10) * 0.01
    assert all(min(abs(y - r) for y in ys) < 0.005 for r in rows)


def test_reference_plan_defaults_and_selection() -> None:
    cfg = ReferencePlanConfig()
    assert cfg.cruise_speed == 1.0 and cfg.raster_speed == 0.1
    assert cfg.raster_passes == 2 and cfg.clearance_m == 0.02 and cfg.rate_hz == 30.0
    heights = CalibrationConfig().camera_heights_m
    assert len(heights) == 4 and heights[0] == pytest.approx(0.255)
    assert heights[-1] == pytest.approx(0.655)
    assert ScanConfig().plan == "moc" and ScanConfig(plan="reference").plan == "reference"
    with pytest.raises(ConfigError, match="valid choices: moc, reference"):
        ScanConfig(plan="fast")
    with pytest.raises(ConfigError, match="raster_speed"):
        ReferencePlanConfig(raster_speed=0.0)


class _CountingRobot(SimRobot):
    """A simulated robot that records each motion and capture with the phase it fell in."""

    def __init__(self, config: SimConfig, time_model: TimeModel) -> None:
        super().__init__(config, time_model=time_model)
        self.calls: list[tuple[str, str, float, Pose]] = []

    def move_hand(self, table_T_hand: Pose, *, speed: float = 1.0) -> None:
        self.calls.append((self.clock.phase, "move", speed, table_T_hand))
        super().move_hand(table_T_hand, speed=speed)

    def sweep_range(
        self, table_T_hand_goal: Pose, *, speed: float = 1.0, rate_hz: float = 30.0
    ) -> list[RangeSample]:
        self.calls.append((self.clock.phase, "sweep", speed, table_T_hand_goal))
        return super().sweep_range(table_T_hand_goal, speed=speed, rate_hz=rate_hz)

    def camera(self) -> Image:
        self.calls.append((self.clock.phase, "camera", 0.0, self.hand_pose()))
        return super().camera()

    def sweep_camera(self, waypoints: Sequence[Pose], *, speed: float = 1.0) -> list[Image]:
        self.calls.append((self.clock.phase, "spin", speed, waypoints[-1]))
        return super().sweep_camera(waypoints, speed=speed)

    def counts(self, phase: str) -> Counter[str]:
        """How many moves, sweeps and captures a phase made."""
        return Counter(kind for p, kind, _, _ in self.calls if p == phase)


def _scan(
    plan: str, kind: str, cache: Path, time_model: TimeModel
) -> tuple[_CountingRobot, ScanData]:
    robot = _CountingRobot(SimConfig(realism="ideal", cache_dir=str(cache)), time_model)
    config = ScanConfig(plan=plan, reference=SMALL_REFERENCE, crops=SMALL_MOC_CROPS)
    try:
        data = run_scan(
            robot,
            robot.operator,
            MUG,
            kind=kind,
            seed=2,
            config=config,
            calibration_cache_dir=cache / "calibration",
        )
    finally:
        robot.close()
    return robot, data


@pytest.mark.slow
def test_reference_scan_stops_once_per_crop_and_rasters_slowly(scan_cache_dir: str) -> None:
    robot, data = _scan("reference", "basic", Path(scan_cache_dir), TimeModel())
    assert data.plan == "reference" and len(data.crops) == SMALL_REFERENCE.view_count == 18
    assert len(data.registration) == 4
    # Stop-and-go: one move (ending in one settle) and one capture per crop, no streaming.
    assert robot.counts("crops") == Counter(move=18, camera=18)
    assert robot.counts("registration") == Counter(move=4, camera=4)
    # The raster: one reading where the hand is (the IR mount), the 2 coarse sweeps, then
    # per pass 5 lines each swept out and back at the raster speed ratio, 2 cm above the top.
    sweeps = [(speed, pose) for p, k, speed, pose in robot.calls if p == "raster" and k == "sweep"]
    coarse = RasterConfig().coarse_speed
    assert Counter(speed for speed, _ in sweeps) == {1.0: 1, coarse: 2, 0.1: 2 * 5 * 2}
    assert data.object_top_z_m is not None
    hand_z = max(data.object_top_z_m, data.calibration.table_z_m) + 0.02
    fine = [pose for speed, pose in sweeps if speed == SMALL_REFERENCE.raster_speed]
    # (the arm is sent where its corrected kinematics put that height: within millimetres)
    assert all(float(pose.position_m[2]) == pytest.approx(hand_z, abs=0.004) for pose in fine)
    # Readings stream at the sensor's rate while the hand moves.
    times = np.array([s.robot_time_s for s in data.raster_samples[-20:]])
    assert np.diff(times) == pytest.approx(1.0 / 30.0)
    assert len(data.raster_points_m) > 0


@pytest.mark.slow
def test_both_plans_are_charged_by_the_same_time_model(scan_cache_dir: str) -> None:
    """Doubling the settle time adds one settle per crop stop to both plans' crop phase."""
    base = TimeModel()
    slow = TimeModel(settle_time_s=2 * base.settle_time_s)
    for plan, kind, count in (("moc", "spin", 9), ("reference", "move", 18)):
        robot, fast_data = _scan(plan, "minimal", Path(scan_cache_dir), base)
        _, slow_data = _scan(plan, "minimal", Path(scan_cache_dir), slow)
        # moc's plan stops once per position (one spin through its gears), the reference
        # once per crop.
        stops = robot.counts("crops")[kind]
        assert stops == count and len(fast_data.crops) == 18
        assert sum(robot.counts("crops").values()) == stops + (kind == "move") * stops
        added = slow_data.phases["crops"].robot_time_s - fast_data.phases["crops"].robot_time_s
        assert added == pytest.approx(stops * base.settle_time_s, rel=1e-6), plan
