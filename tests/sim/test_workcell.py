"""The workcell: cached table texture, spawning objects, wrist images and the IR range sensor."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from moc.errors import ConfigError
from moc.geometry import Pose, crane_pose
from moc.sim import baxter
from moc.sim.baxter import WORKSPACE
from moc.sim.config import SimConfig
from moc.sim.robot import SimRobot
from moc.sim.table import table_texture_path
from moc.sim.workcell import Workcell


def test_table_texture_is_cached_seeded_and_textured(tmp_path: object) -> None:
    folder = str(tmp_path)
    first = table_texture_path(3, folder)
    assert first.is_file()
    mtime = first.stat().st_mtime_ns
    assert table_texture_path(3, folder) == first and first.stat().st_mtime_ns == mtime
    other = table_texture_path(4, folder)
    a, b = cv2.imread(str(first)), cv2.imread(str(other))
    assert a.shape == (2048, 2048, 3)
    assert float(np.mean(np.abs(a.astype(int) - b.astype(int)))) > 5.0
    # Rich texture: strong local gradients everywhere, not a flat colour.
    grad = np.abs(cv2.Laplacian(cv2.cvtColor(a, cv2.COLOR_BGR2GRAY), cv2.CV_32F))
    assert float(np.mean(grad)) > 3.0


def test_added_box_settles_on_the_table_and_keeps_other_state(sim_config: SimConfig) -> None:
    wc = Workcell(sim_config)
    q_arm = wc.arm_q()
    first = wc.add_object("box:40x40x60", x_m=0.02, y_m=-0.1, yaw_rad=0.4)
    pose = wc.object_pose(first)
    assert abs(pose.position_m[2]) < 0.002
    assert np.allclose(pose.position_m[:2], [0.02, -0.1], atol=2e-3)
    assert Pose.from_rotation(np.eye(3), np.zeros(3)).distance_to(pose)[1] == pytest.approx(
        0.4, abs=0.01
    )
    second = wc.add_object("box:30x50x20")  # random pose inside WORKSPACE
    assert second != first and set(wc.objects()) == {first, second}
    p2 = wc.object_pose(second).position_m
    assert WORKSPACE.contains(float(p2[0]), float(p2[1])) and abs(p2[2]) < 0.002
    # Recompiling for the second object kept the arm and the first object where they were.
    assert np.allclose(wc.arm_q(), q_arm, atol=1e-6)
    assert wc.object_pose(first).distance_to(pose)[0] < 1e-3
    wc.remove_object(first)
    assert wc.objects() == [second]
    assert wc.object_pose(second).distance_to(Pose(position_m=p2))[0] < 1e-3
    with pytest.raises(ConfigError, match="no object instance"):
        wc.object_pose(first)
    wc.set_object_pose(second, wc.resting_pose(-0.05, 0.1, 1.0))
    assert np.allclose(wc.object_pose(second).position_m[:2], [-0.05, 0.1], atol=2e-3)
    wc.close()


def _project(robot: SimRobot, table_T_camera: Pose, point: np.ndarray) -> tuple[float, float]:
    p_cam = table_T_camera.inverse().transform_point(point)
    uvw = robot.intrinsics.matrix() @ p_cam
    return float(uvw[0] / uvw[2]), float(uvw[1] / uvw[2])


def test_wrist_image_shows_the_box_where_it_projects(robot: SimRobot) -> None:
    robot.move_hand(crane_pose(0.0, 0.0, 0.35, 0.3))
    bare = robot.camera()
    assert bare.rgb.shape == (400, 640, 3) and bare.rgb.dtype == np.uint8
    assert bare.intrinsics == robot.intrinsics
    expected = robot.hand_pose() @ baxter.hand_T_camera
    assert bare.table_T_camera.distance_to(expected)[0] < 1e-9
    robot.workcell.add_object("box:50x50x50", x_m=0.0, y_m=0.0, yaw_rad=0.0)
    with_box = robot.camera()
    # The box top (z = 0.05) projects inside this pixel box; 8 px margin for edges.
    corners = [
        _project(robot, with_box.table_T_camera, np.array([sx * 0.025, sy * 0.025, 0.05]))
        for sx in (-1, 1)
        for sy in (-1, 1)
    ]
    us, vs = [c[0] for c in corners], [c[1] for c in corners]
    u0, u1 = math.ceil(min(us)) + 8, math.floor(max(us)) - 8
    v0, v1 = math.ceil(min(vs)) + 8, math.floor(max(vs)) - 8
    assert 0 <= u0 < u1 < 640 and 0 <= v0 < v1 < 400
    diff = np.abs(with_box.rgb.astype(int) - bare.rgb.astype(int)).sum(axis=2)
    inside = float(diff[v0:v1, u0:u1].mean())
    mask = np.ones(diff.shape, dtype=bool)
    mask[max(0, v0 - 60) : v1 + 60, max(0, u0 - 60) : u1 + 60] = False
    outside = float(diff[mask].mean())
    assert inside > 40.0, inside
    assert outside < 3.0, outside
    # The box is red (0.8, 0.2, 0.2): its pixels are red-dominant.
    patch = with_box.rgb[v0:v1, u0:u1].reshape(-1, 3).astype(int)
    assert float(np.mean(patch[:, 0] - patch[:, 1])) > 60.0


def _range_origin_xy(robot: SimRobot, table_T_hand: Pose) -> tuple[float, float]:
    origin = (table_T_hand @ baxter.hand_T_range).position_m
    return float(origin[0]), float(origin[1])


def test_range_over_table_and_box_matches_ground_truth(robot: SimRobot) -> None:
    sigma = robot.config.range_noise_sigma_m
    pose = crane_pose(0.0, 0.05, 0.15, 0.0)
    robot.move_hand(pose)
    offset_z = -baxter.hand_T_range.position_m[2]  # range origin above the fingertips
    truth_table = 0.15 + offset_z
    readings = [robot.range_m() for _ in range(20)]
    assert all(r is not None for r in readings)
    values = np.array(readings, dtype=float)
    assert np.all(np.abs(values - truth_table) < 3.5 * sigma)
    assert abs(float(values.mean()) - truth_table) < 3 * sigma / math.sqrt(20)
    assert float(values.std()) == pytest.approx(sigma, rel=0.5)
    # A 70 mm tall box right under the beam.
    x, y = _range_origin_xy(robot, pose)
    robot.workcell.add_object("box:30x30x70", x_m=x, y_m=y, yaw_rad=0.0)
    box = np.array([robot.range_m() for _ in range(20)], dtype=float)
    truth_box = truth_table - 0.07
    assert np.all(np.abs(box - truth_box) < 3.5 * sigma)
    assert abs(float(box.mean()) - truth_box) < 3 * sigma / math.sqrt(20)


def test_range_ignores_fingers_and_reports_none_out_of_range(sim_cache_dir: str) -> None:
    robot = SimRobot(SimConfig(realism="ideal", cache_dir=sim_cache_dir, range_noise_sigma_m=0.0))
    robot.move_hand(crane_pose(0.0, 0.0, 0.10, 0.0))
    expected = 0.10 - baxter.hand_T_range.position_m[2]
    open_reading = robot.range_m()
    assert open_reading == pytest.approx(expected, abs=1e-6)
    # Finger positions in between open and closed sweep across the beam's x offset.
    for width_m in (0.045, 0.04, 0.03, 0.02, 0.01):
        q = (width_m - robot.config.finger_closed_width_m) / 2
        robot.workcell.data.qpos[robot.workcell._finger_qadr] = q
        robot.workcell.set_arm_q(robot.workcell.arm_q())
        assert robot.range_m() == pytest.approx(expected, abs=1e-6)
    robot.close_gripper()
    assert robot.range_m() == pytest.approx(expected, abs=1e-6)
    robot.move_hand(crane_pose(0.0, 0.0, 0.50, 0.0))  # 0.59 m from the table: beyond 0.4 m
    assert robot.range_m() is None
    robot.workcell.close()
