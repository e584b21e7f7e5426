"""Basic and minimal scans of a YCB mug in the simulator, and the models built from them."""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Sequence
from pathlib import Path

import mujoco
import numpy as np
import pytest

from moc.errors import ConfigError, UnreachableError
from moc.geometry import Pose
from moc.model import read_model, validate_model, write_model
from moc.perception.heightmap import accumulate_heightmap
from moc.scan.basic import scan_object
from moc.scan.data import ScanConfig, ScanResult
from moc.scan.plan import (
    YAW_MARGIN_RAD,
    CropPlanConfig,
    RasterConfig,
    gear_yaws,
    plan_crop_views,
    plan_raster_lines,
)
from moc.sim import baxter
from moc.sim.config import SimConfig
from moc.sim.objects import VISUAL_GROUP
from moc.sim.robot import SimRobot
from moc.types import Image

MUG = "ycb:025_mug"
BASIC_REFERENCE_S = 23 * 60.0
MINIMAL_REFERENCE_S = 5.5 * 60.0


def _true_heightmap(robot: SimRobot, centre_xy_m: tuple[float, float]) -> np.ndarray:
    """Ground truth: rays straight down on a 1 mm grid, reduced like the scan's map."""
    wc = robot.workcell
    groups = np.zeros(6, dtype=np.uint8)
    groups[baxter.TABLE_GROUP] = 1
    groups[VISUAL_GROUP] = 1
    geom = np.zeros(1, dtype=np.int32)
    offsets = np.arange(-0.105 + 0.0005, 0.105, 0.001)
    points = []
    for dy in offsets:
        for dx in offsets:
            x, y = centre_xy_m[0] + dx, centre_xy_m[1] + dy
            dist = mujoco.mj_ray(
                wc.model,
                wc.data,
                np.array([x, y, 0.5]),
                np.array([0.0, 0.0, -1.0]),
                groups,
                1,
                -1,
                geom,
            )
            points.append((x, y, 0.5 - dist))
    return accumulate_heightmap(np.asarray(points), centre_xy_m=centre_xy_m).heightmap_m


@pytest.fixture(scope="module")
def basic_scan(
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[tuple[SimRobot, ScanResult, list[tuple[str, int, int]]]]:
    """One basic scan of the mug, shared by the tests below (the scan is the slow part)."""
    cache = tmp_path_factory.mktemp("scan_cache")
    robot = SimRobot(SimConfig(realism="ideal", cache_dir=str(cache)))
    events: list[tuple[str, int, int]] = []
    result = scan_object(
        robot,
        robot.operator,
        MUG,
        kind="basic",
        seed=3,
        progress=lambda phase, done, total: events.append((phase, done, total)),
        calibration_cache_dir=cache / "calibration",
    )
    yield robot, result, events
    robot.workcell.close()


@pytest.mark.slow
def test_basic_scan_contents(
    basic_scan: tuple[SimRobot, ScanResult, list[tuple[str, int, int]]],
) -> None:
    robot, result, events = basic_scan
    model = result.model
    assert len(model.crops) == 144
    assert len(model.registration) == 4
    heights = [r.height_m for r in model.registration]
    assert heights == pytest.approx(list(np.linspace(0.255, 0.655, 4)), abs=0.003)
    assert {r.rgb.shape for r in model.registration} == {(100, 100, 3)}
    # Crops are the proposal boxes: variable size, each framing the mug (~12 cm across).
    sizes = {c.rgb.shape[:2] for c in model.crops}
    assert len(sizes) > 5
    for crop in model.crops:
        assert 80 <= max(crop.rgb.shape[:2]) <= 220
    assert result.data.crop_fallbacks <= 14  # the proposals found the mug in >= 90% of views
    # The scan found the mug where the operator put it (its body origin is near the centre).
    truth_xy = robot.workcell.object_pose(robot.operator.instance(MUG)).position_m[:2]
    assert np.hypot(*(np.asarray(result.data.object_xy_m) - truth_xy)) < 0.02
    # View centres within 0.07 m of the object; 8 yaw gears at each position.
    centres = np.array([c.table_T_camera.position_m[:2] for c in model.crops])
    assert np.max(np.hypot(*(centres - np.asarray(result.data.object_xy_m)).T)) < 0.071
    assert [p for p, d, n in events if d == n][:5] == [
        "calibration",
        "locate",
        "crops",
        "registration",
        "raster",
    ]


@pytest.mark.slow
def test_basic_scan_heightmap_matches_the_simulator(
    basic_scan: tuple[SimRobot, ScanResult, list[tuple[str, int, int]]],
) -> None:
    robot, result, _ = basic_scan
    depth = result.model.depth
    assert depth is not None
    assert depth.heightmap_m.shape == (21, 21) and depth.cell_m == pytest.approx(0.01)
    truth = _true_heightmap(robot, result.data.object_xy_m)
    measured = depth.heightmap_m
    assert np.isfinite(measured).mean() > 0.97
    err_mm = np.abs(measured - truth)[np.isfinite(measured)] * 1000.0
    # 5 mm sensor noise, ~10 readings per cell: typical error a few mm; the rim's mixed
    # cells are the outliers.
    assert np.median(err_mm) < 3.0
    assert np.percentile(err_mm, 90) < 8.0
    # The mug's top (its rim) and the bare table around it.
    assert np.nanmax(measured) == pytest.approx(float(truth.max()), abs=0.006)
    assert abs(float(np.nanmedian(measured[truth < 0.001]))) < 0.002
    on_mug = truth > 0.03
    assert np.mean(measured[on_mug] > 0.015) > 0.9
    assert len(depth.pointcloud_m) > 3000
    assert result.model.grasps.proposals, "a basic scan proposes grasps from its height map"


@pytest.mark.slow
def test_basic_scan_times_and_written_model(
    basic_scan: tuple[SimRobot, ScanResult, list[tuple[str, int, int]]],
    tmp_path: Path,
) -> None:
    _, result, _ = basic_scan
    phases = result.data.phases
    assert set(phases) == {"calibration", "place", "locate", "crops", "registration", "raster"}
    assert phases["place"].human_time_s > 0 and phases["place"].robot_time_s == 0
    assert all(phases[p].robot_time_s > 0 for p in phases if p != "place")
    # Robot time: no worse than the reference's ≈ 23 min; human time under its 1 min.
    assert 120.0 < result.data.robot_time_s < BASIC_REFERENCE_S
    assert result.data.human_time_s < 60.0
    summary = result.summary()
    assert summary["crops"] == 144 and summary["has_depth"] is True
    assert summary["robot_time_s"] == pytest.approx(result.data.robot_time_s, abs=0.01)
    folder = write_model(result.model, tmp_path / "mug")
    checked = validate_model(folder)
    assert checked.crop_count == 144 and checked.registration_count == 4
    assert checked.has_depth and checked.has_detector and checked.scan_kind == "basic"
    back = read_model(folder)
    assert back.detector is not None
    assert back.detector.arrays["vectors"].shape[0] == 144
    assert {p.phase for p in back.metadata.phases} == set(phases)
    assert back.metadata.robot_time_s == pytest.approx(result.data.robot_time_s)
    # The model says how the robot was calibrated: measured in this scan, IR xy offset too
    # (the simulated sensor sits where Baxter's description says, so the offset is ~0).
    calibration = back.metadata.attributes["calibration"]
    assert isinstance(calibration, dict) and calibration["measured_in_this_scan"] is True
    xy_offset = calibration["range_xy_offset_m"]
    assert isinstance(xy_offset, list) and len(xy_offset) == 2
    assert max(abs(float(v)) for v in xy_offset) < 0.0015


@pytest.mark.slow
def test_minimal_scan_has_no_depth(tmp_path: Path, scan_cache_dir: str) -> None:
    robot = SimRobot(SimConfig(realism="ideal", cache_dir=scan_cache_dir, seed=1))
    try:
        result = scan_object(
            robot,
            robot.operator,
            MUG,
            kind="minimal",
            seed=1,
            calibration_cache_dir=tmp_path / "cal",
        )
    finally:
        robot.workcell.close()
    model = result.model
    assert len(model.crops) == 144 and len(model.registration) == 4
    assert model.depth is None and not model.grasps.proposals
    assert "raster" not in result.data.phases
    # The reference's ≈ 5.5 min excludes its calibration (done once per robot).
    scan_s = result.data.robot_time_s - result.data.phases["calibration"].robot_time_s
    assert scan_s < MINIMAL_REFERENCE_S
    assert validate_model(write_model(model, tmp_path / "m")).has_depth is False


def test_a_tall_box_is_scanned_without_the_hand_touching_it(
    tmp_path: Path, scan_cache_dir: str
) -> None:
    # A box 22 cm tall, standing: the lowest registration view (camera 0.255 m up) would put
    # the fingertips ~15 cm over the table, into the box, which the arm then pushes aside.
    name = "box:80x60x220"
    robot = SimRobot(SimConfig(realism="ideal", cache_dir=scan_cache_dir, seed=2))
    placed: list[np.ndarray] = []

    def when_located(phase: str, done: int, total: int) -> None:
        if phase == "crops" and not placed:  # the operator has put it down by now
            placed.append(robot.workcell.object_pose(robot.operator.instance(name)).matrix())

    try:
        result = scan_object(
            robot,
            robot.operator,
            name,
            kind="minimal",
            seed=2,
            progress=when_located,
            calibration_cache_dir=tmp_path / "cal",
        )
        after = robot.workcell.object_pose(robot.operator.instance(name)).matrix()
    finally:
        robot.workcell.close()
    # Not moved or tipped between being put down and the end of the scan.
    assert float(np.linalg.norm(after[:3, 3] - placed[0][:3, 3])) < 1e-3
    assert float(np.abs(after[:3, :3] - placed[0][:3, :3]).max()) < 1e-2
    top = result.model.metadata.attributes["object_top_z_m"]
    assert isinstance(top, float) and abs(top - 0.22) < 0.01  # the IR cross, minimal scan too
    above = -float(robot.hand_T_camera.position_m[2])
    heights = sorted(c.height_m for c in result.model.registration)
    assert heights[0] - above >= top + 0.04 - 2e-3  # the servo's clearance is met
    assert len(heights) == 4 and heights[0] > 0.3  # one raised in place of the lowest
    assert all(b - a > 0.01 for a, b in itertools.pairwise(heights))


def test_crop_plan_covers_gears_and_stays_close() -> None:
    cfg = CropPlanConfig()
    views = plan_crop_views((0.0, 0.0), cfg, np.random.default_rng(0))
    assert len(views) == cfg.view_count == 144
    assert max(np.hypot(v.x_m, v.y_m) for v in views) <= 0.07
    by_position: dict[int, list[float]] = {}
    for v in views:
        by_position.setdefault(v.position_index, []).append(v.yaw_rad)
    assert len(by_position) == 18
    for yaws in by_position.values():
        # 8 gears, each within ±22.5° of its nominal 45° slot: all distinct, sorted spin.
        assert len(yaws) == 8
        assert yaws == sorted(yaws) or yaws == sorted(yaws, reverse=True)
    # Consecutive positions are visited without jumping across the pattern.
    order = [v.position_index for v in views[::8]]
    pts = {v.position_index: (v.x_m, v.y_m) for v in views}
    hops = [np.hypot(*np.subtract(pts[a], pts[b])) for a, b in itertools.pairwise(order)]
    assert max(hops) < 0.05
    other = plan_crop_views((0.0, 0.0), cfg, np.random.default_rng(1))
    assert [v.yaw_rad for v in other] != [v.yaw_rad for v in views]


def test_gears_stay_inside_the_wrists_reach() -> None:
    # A reach of ±175° about 84° (this arm's last joint at a crane pose): every spin fits.
    reach = (math.radians(84.0 - 175.0), math.radians(84.0 + 175.0))
    views = plan_crop_views((0.0, 0.0), CropPlanConfig(), np.random.default_rng(0), reach)
    yaws = np.array([v.yaw_rad for v in views])
    assert yaws.min() >= reach[0] + YAW_MARGIN_RAD - 1e-12
    assert yaws.max() <= reach[1] - YAW_MARGIN_RAD + 1e-12
    # Still a turn of gears about the reach's middle, one per 45° slot.
    spin = sorted(gear_yaws(8, 0.0, np.random.default_rng(0), reach))
    assert np.diff(spin) == pytest.approx([math.radians(45.0)] * 7)
    assert np.mean(spin) == pytest.approx(math.radians(84.0))
    with pytest.raises(ConfigError, match="spin_speed"):
        CropPlanConfig(spin_speed=0.0)


def test_raster_lines_cross_every_cell_row() -> None:
    lines = plan_raster_lines((0.1, 0.2), RasterConfig())
    assert len(lines) == 21
    ys = [start[1] for start, _ in lines]
    assert ys == pytest.approx(list(0.2 + np.arange(-0.10, 0.1001, 0.01)))
    # Back and forth: each line starts where the previous one ended (in x).
    for (a0, a1), (b0, _) in itertools.pairwise(lines):
        assert b0[0] == pytest.approx(a1[0])
        assert abs(a1[0] - a0[0]) > 0.2


class _StiffWrist(SimRobot):
    """A robot whose wrist cannot finish its second crop spin (a joint limit at the end)."""

    spins = 0

    def sweep_camera(self, waypoints: Sequence[Pose], *, speed: float = 1.0) -> list[Image]:
        self.spins += 1
        if self.spins == 2:
            raise UnreachableError("the spin's last yaw is past the wrist's limit")
        return super().sweep_camera(waypoints, speed=speed)


def test_a_spin_the_wrist_cannot_finish_is_taken_view_by_view(
    tmp_path: Path, scan_cache_dir: str
) -> None:
    # A lab robot scanning for the table setting stopped with UnreachableError: its wrist's
    # reach, planned over the object, ended 0.8 degrees short on one spin beside it.
    robot = _StiffWrist(SimConfig(realism="ideal", cache_dir=scan_cache_dir, seed=1))
    crops = CropPlanConfig(gears=2, rings=((0.0, 1), (0.035, 8)))
    try:
        result = scan_object(
            robot,
            robot.operator,
            MUG,
            kind="minimal",
            seed=1,
            config=ScanConfig(crops=crops),
            calibration_cache_dir=tmp_path / "cal",
        )
    finally:
        robot.workcell.close()
    views = plan_crop_views((0.0, 0.0), crops, np.random.default_rng(0))
    assert robot.spins > 2 and len(result.model.crops) == len(views)
