"""The lab profile: each imperfection is present in `lab` and absent in `ideal`."""

from __future__ import annotations

import math

import numpy as np
import pytest

from moc.errors import ConfigError
from moc.geometry import Pose, crane_pose
from moc.sim import baxter
from moc.sim.config import SimConfig
from moc.sim.realism import (
    ArmErrors,
    CameraErrors,
    Imperfections,
    RangeErrors,
    Realism,
    draw_imperfections,
)
from moc.sim.truth import SimTruth

LOOK = crane_pose(0.05, 0.0, 0.30, 0.2)


def _mm(a: Pose, b: Pose) -> float:
    return 1000.0 * float(np.linalg.norm(a.position_m - b.position_m))


def test_ideal_has_no_imperfections_and_unknown_profiles_are_refused() -> None:
    assert draw_imperfections("ideal", robot_seed=3, episode_seed=4) == Imperfections()
    with pytest.raises(ConfigError, match="valid: lab, ideal"):
        SimConfig(realism="perfect")


def test_each_lab_robot_draws_its_own_errors_and_keeps_them() -> None:
    a = draw_imperfections("lab", robot_seed=1, episode_seed=0)
    again = draw_imperfections("lab", robot_seed=1, episode_seed=0)
    b = draw_imperfections("lab", robot_seed=2, episode_seed=0)
    later = draw_imperfections("lab", robot_seed=1, episode_seed=5)
    assert a == again and a.realism is Realism.LAB
    assert a.arm != b.arm and a.camera != b.camera and a.range != b.range
    # Another episode of the same robot: same robot, another room light.
    assert (
        later.arm == a.arm and later.camera == a.camera and later.table_surface == a.table_surface
    )
    assert later.lighting != a.lighting
    surfaces = {
        draw_imperfections("lab", robot_seed=s, episode_seed=0).table_surface for s in range(12)
    }
    assert len(surfaces) >= 3


def test_the_lab_arm_believes_a_pose_its_joint_errors_move_it_from(make_robot) -> None:
    ideal, lab = make_robot(realism="ideal"), make_robot(realism="lab", robot_seed=3)
    for robot in (ideal, lab):
        robot.move_hand(LOOK)
    assert _mm(ideal.hand_pose(), ideal.workcell.hand_pose()) == 0.0
    assert _mm(ideal.hand_pose(), LOOK) < 0.5
    # The lab robot reports the pose it was sent to; the hand is elsewhere by millimetres,
    # where its joints' zero errors and rest errors put it.
    assert _mm(lab.hand_pose(), LOOK) < 0.5
    error_mm = _mm(lab.hand_pose(), lab.workcell.hand_pose())
    assert 0.5 < error_mm < 15.0
    flaws = lab.workcell.imperfections.arm
    q_true = lab.joint_positions() + np.asarray(flaws.joint_offset_rad) + lab._rest_error
    assert _mm(lab.ik.forward(q_true), lab.workcell.hand_pose()) < 1e-6


def test_the_truth_says_where_a_hand_sent_anywhere_really_goes(make_robot) -> None:
    ideal, lab = make_robot(realism="ideal"), make_robot(realism="lab", robot_seed=3)
    assert _mm(SimTruth(ideal).hand_pose_reached(LOOK), LOOK) < 0.01  # the IK's tolerance
    reached = SimTruth(lab).hand_pose_reached(LOOK)
    assert 0.5 < _mm(reached, LOOK) < 15.0
    # The same as a real move to it, but for the move's own rest error.
    lab.move_hand(LOOK)
    assert _mm(reached, lab.workcell.hand_pose()) < 1.0


def test_the_lab_arm_comes_to_rest_differently_on_every_move(make_robot) -> None:
    lab = make_robot(realism="lab", robot_seed=3)
    ideal = make_robot(realism="ideal")
    spots = []
    for robot in (lab, ideal):
        seen = []
        for _ in range(3):
            robot.move_hand(crane_pose(0.0, 0.1, 0.3, 0.0))
            robot.move_hand(LOOK)
            seen.append(robot.workcell.hand_pose().position_m.copy())
        spots.append(seen)
    lab_spread = max(1000 * np.linalg.norm(p - spots[0][0]) for p in spots[0])
    ideal_spread = max(1000 * np.linalg.norm(p - spots[1][0]) for p in spots[1])
    assert 0.05 < lab_spread < 5.0
    assert ideal_spread < 1e-6


def test_the_lab_camera_is_mounted_off_its_published_mount(make_robot) -> None:
    lab = make_robot(realism="lab", robot_seed=4)
    lab.move_hand(LOOK)
    image = lab.camera()
    believed = lab.hand_pose() @ baxter.hand_T_camera
    assert _mm(image.table_T_camera, believed) < 1e-6
    # The truth differs by the arm's error and the mount's error together.
    true_camera = lab.workcell.wrist_camera_pose()
    assert _mm(true_camera, lab.workcell.hand_pose() @ baxter.hand_T_camera) > 0.1
    angle = believed.distance_to(true_camera)[1]
    assert 0.0 < math.degrees(angle) < 5.0


def test_lab_images_are_noisy_distorted_and_show_the_fingers(make_robot) -> None:
    ideal = make_robot(realism="ideal")
    lab = make_robot(realism="lab", robot_seed=5)
    for robot in (ideal, lab):
        robot.move_hand(LOOK)
    a, b = ideal.camera().rgb, ideal.camera().rgb
    assert np.array_equal(a, b)  # the ideal camera: the same scene, the same image
    first, second = lab.camera().rgb.astype(float), lab.camera().rgb.astype(float)
    sigma = lab.workcell.imperfections.camera.noise_sigma
    diff = first - second
    assert 0.5 * sigma < diff.std() / math.sqrt(2) < 2.0 * sigma
    assert lab.wrist_truth.intrinsics != lab.intrinsics
    assert lab.workcell.imperfections.camera.distortion[0] > 0.0
    # The fingers: the view with the robot's geoms differs from the same view without.
    wc = lab.workcell
    with_robot = wc.render(wc.wrist_camera_pose(), show_robot=True).astype(float)
    without = wc.render(wc.wrist_camera_pose(), show_robot=False).astype(float)
    changed = np.abs(with_robot - without).max(axis=2) > 30
    assert changed.mean() > 0.01
    assert lab.workcell.imperfections.camera.show_fingers
    assert not ideal.workcell.imperfections.camera.show_fingers


def test_the_lab_ir_sensor_is_mounted_off_and_mixes_readings_at_an_edge(make_robot) -> None:
    lab = make_robot(realism="lab", robot_seed=6)
    assert np.linalg.norm(lab.workcell.imperfections.range.mount_xyz_m) > 0.0
    ideal = make_robot(realism="ideal")
    assert np.linalg.norm(ideal.workcell.imperfections.range.mount_xyz_m) == 0.0
    # A box's top edge under the beam: the cone reads between the top and the table.
    exact = Imperfections(
        range=RangeErrors(noise_sigma_m=0.0, cone_half_angle_rad=math.radians(2.5))
    )
    robot = make_robot(imperfections=exact)
    robot.operator.place_object("box:60x60x50", x_m=0.1, y_m=0.0, yaw_rad=0.0)
    wc = robot.workcell
    readings = []
    for x in np.linspace(0.0, 0.2, 81):
        robot.move_hand(crane_pose(float(x), 0.0, 0.20, 0.0))
        readings.append(robot.range_m())
    values = np.asarray([r for r in readings if r is not None])
    top = np.median(values[values < values.min() + 0.002])
    table = np.median(values[values > values.max() - 0.002])
    between = (values > top + 0.005) & (values < table - 0.005)
    assert 2 <= int(between.sum()) <= 20
    assert wc.objects()


def test_ir_drops_on_steep_and_specular_surfaces(make_robot) -> None:
    flaky = Imperfections(
        range=RangeErrors(
            noise_sigma_m=0.0,
            cone_half_angle_rad=math.radians(2.5),
            steep_dropout_deg=30.0,
            specular_dropout=1.0,
        )
    )
    robot = make_robot(imperfections=flaky)
    robot.move_hand(crane_pose(0.0, 0.0, 0.20, 0.0))
    assert robot.range_m() is not None  # flat, matte table: a reading
    # Tilt the hand 45 degrees: the beam meets the table steeply and gets nothing back.
    tilted = Pose.from_rotation(
        crane_pose(0.0, 0.0, 0.2, 0.0).rotation
        @ np.array(
            [[1, 0, 0], [0, math.cos(0.8), -math.sin(0.8)], [0, math.sin(0.8), math.cos(0.8)]]
        ),
        np.array([0.0, 0.0, 0.2]),
    )
    robot.move_hand(tilted)
    assert robot.range_m() is None


def test_lab_lighting_differs_between_episodes_of_one_robot(make_robot) -> None:
    a = make_robot(realism="lab", robot_seed=7, seed=0)
    b = make_robot(realism="lab", robot_seed=7, seed=1)
    a_light, b_light = a.workcell.model.light_diffuse.copy(), b.workcell.model.light_diffuse.copy()
    assert not np.allclose(a_light, b_light)
    ideal = make_robot(realism="ideal")
    assert np.allclose(ideal.workcell.model.light_diffuse[0], [0.55, 0.55, 0.55])


def test_the_lab_operator_puts_things_near_not_on_the_spot(make_robot) -> None:
    lab = make_robot(realism="lab", robot_seed=8)
    ideal = make_robot(realism="ideal")
    offsets = {}
    for label, robot in (("lab", lab), ("ideal", ideal)):
        robot.operator.place_object("box:40x30x40", x_m=0.1, y_m=0.05, yaw_rad=0.0)
        first = robot.workcell.object_pose(robot.operator.instance("box:40x30x40"))
        robot.operator.reset_object("box:40x30x40")
        second = robot.workcell.object_pose(robot.operator.instance("box:40x30x40"))
        offsets[label] = (
            1000 * math.hypot(first.position_m[0] - 0.1, first.position_m[1] - 0.05),
            _mm(first, second),
        )
    assert offsets["ideal"][0] < 1.0 and offsets["ideal"][1] < 1.0
    placed_mm, reset_mm = offsets["lab"]
    assert placed_mm < 40.0 and reset_mm > 1.0  # near, and not the same spot twice


def _up_tilt_deg(robot, name: str) -> float:
    """How far the object's own up axis is from the table's, degrees."""
    pose = robot.workcell.object_pose(robot.operator.instance(name))
    return math.degrees(math.acos(float(np.clip(pose.rotation[2, 2], -1.0, 1.0))))


def test_asked_to_put_a_box_anywhere_a_lab_operator_sometimes_lays_it_on_a_side(
    make_robot,
) -> None:
    box = "box:100x60x30"  # three different faces to rest on
    lab = make_robot(realism="lab", robot_seed=3)
    ideal = make_robot(realism="ideal")
    tilts: dict[str, list[float]] = {"lab": [], "ideal": []}
    for label, robot in (("lab", lab), ("ideal", ideal)):
        for k in range(12):
            robot.operator.place_anywhere(box, x_m=0.05 + 0.01 * (k % 3), y_m=0.0)
            tilts[label].append(_up_tilt_deg(robot, box))
            pose = robot.workcell.object_pose(robot.operator.instance(box))
            assert abs(pose.position_m[0] - 0.06) < 0.08  # near where asked
    assert max(tilts["ideal"]) < 2.0
    other = [t for t in tilts["lab"] if t > 45.0]
    assert 1 <= len(other) <= 9  # now and then, not always
    # Physics put it down flat on a face: its up axis is along or across the table's.
    assert all(min(abs(t - 90.0), abs(t - 180.0), t) < 5.0 for t in tilts["lab"])


def test_the_operator_leaves_distractors_the_robot_never_scanned(make_robot) -> None:
    robot = make_robot(realism="lab", robot_seed=9)
    names = robot.operator.leave_distractors(3, seed=1)
    assert len(names) == 3 and set(names) <= set(robot.workcell.objects())
    with pytest.raises(ConfigError, match="0 to 12"):
        robot.operator.leave_distractors(13)


def test_an_ablation_sets_one_imperfection_alone(make_robot) -> None:
    only_arm = Imperfections(arm=ArmErrors(joint_offset_rad=(0.0, 0.004, 0.0, 0.0, 0.0, 0.0, 0.0)))
    robot = make_robot(imperfections=only_arm)
    robot.move_hand(LOOK)
    assert _mm(robot.hand_pose(), robot.workcell.hand_pose()) > 1.0
    assert robot.workcell.imperfections.camera == CameraErrors()
