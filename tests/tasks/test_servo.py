"""The visual-servo loop on the real simulator: it converges onto a moved object."""

from __future__ import annotations

import math

import pytest

from moc.errors import ConfigError, DataError, LocalizationError
from moc.geometry import Pose
from moc.model import RegistrationCrop
from moc.perception.registration import (
    SERVO_MAX_CUT,
    Localizer,
    object_cut_fraction,
    registered_frame,
    servo_template,
)
from moc.sim.baxter import hand_T_camera
from moc.sim.config import SimConfig
from moc.sim.robot import SimRobot
from moc.tasks.servo import ServoResult, capture_registration_crops, servo_to_object

SCAN_XY_M = (0.03, -0.03)


def _planar(pose: Pose) -> tuple[float, float, float]:
    x_axis = pose.rotation[:, 0]
    return float(pose.position_m[0]), float(pose.position_m[1]), math.atan2(x_axis[1], x_axis[0])


def _registration_crops(robot: SimRobot, name: str) -> list[RegistrationCrop]:
    """The operator puts name on the scan spot; the robot takes its 4 registration crops."""
    robot.operator.place_object(name, x_m=SCAN_XY_M[0], y_m=SCAN_XY_M[1], yaw_rad=0.0)
    return capture_registration_crops(
        robot,
        hand_T_camera,
        x_m=SCAN_XY_M[0],
        y_m=SCAN_XY_M[1],
        camera_heights_m=(0.255, 0.388, 0.522, 0.655),
        camera_x_yaw_rad=math.pi,
    )


@pytest.mark.parametrize(
    ("name", "x_m", "y_m", "yaw_deg"),
    [("ycb:025_mug", 0.10, 0.15, 140.0), ("ycb:025_mug", -0.05, -0.25, -60.0)],
)
def test_servo_converges_on_moved_object(
    tmp_path_factory: pytest.TempPathFactory, name: str, x_m: float, y_m: float, yaw_deg: float
) -> None:
    robot = SimRobot(
        SimConfig(realism="ideal", cache_dir=str(tmp_path_factory.mktemp("moc_cache")))
    )
    try:
        crops = _registration_crops(robot, name)
        instance = robot.operator.instance(name)
        scan_pose = robot.workcell.object_pose(instance)
        robot.operator.place_object(name, x_m=x_m, y_m=y_m, yaw_rad=math.radians(yaw_deg))
        clock_before = robot.clock.now_s
        # Start 2.5 cm off the operator's mark, as an object proposal might be.
        result = servo_to_object(
            robot, crops, start_xy_m=(x_m + 0.02, y_m - 0.015), yaw_rad=0.0, height_m=0.26
        )
        # Ground truth only to score.
        now_pose = robot.workcell.object_pose(instance)
        truth = now_pose @ scan_pose.inverse() @ registered_frame(crops[0])
        tx, ty, tth = _planar(truth)
        ex, ey, eth = _planar(result.table_T_object)
        assert result.registration.template_index == 0
        assert result.converged
        assert 1 <= result.iterations <= 5
        assert len(result.residuals_m) == result.iterations == len(result.estimates)
        assert math.hypot(ex - tx, ey - ty) < 0.003
        assert abs(math.degrees(math.remainder(eth - tth, 2 * math.pi))) < 3.0
        assert result.robot_time_s == pytest.approx(robot.clock.now_s - clock_before)
        assert result.robot_time_s > 0
    finally:
        robot.workcell.close()


def test_servo_rejects_bad_arguments(tmp_path_factory: pytest.TempPathFactory) -> None:
    robot = SimRobot(
        SimConfig(realism="ideal", cache_dir=str(tmp_path_factory.mktemp("moc_cache")))
    )
    try:
        with pytest.raises(ConfigError, match="max_iterations"):
            servo_to_object(
                robot, [], start_xy_m=(0.0, 0.0), yaw_rad=0.0, height_m=0.3, max_iterations=0
            )
        with pytest.raises(DataError, match="no registration templates"):
            servo_to_object(robot, [], start_xy_m=(0.0, 0.0), yaw_rad=0.0, height_m=0.3)
    finally:
        robot.workcell.close()


@pytest.mark.parametrize("yaw_deg", [120.0, -75.0])
def test_servo_template_shows_a_mugs_handle_and_gets_its_yaw(
    tmp_path_factory: pytest.TempPathFactory, yaw_deg: float
) -> None:
    """A wide procedural mug: its lowest template is the rim alone (the handle is outside),
    which matches at any turn; the servo template shows the whole mug, handle included."""
    robot = SimRobot(
        SimConfig(realism="ideal", cache_dir=str(tmp_path_factory.mktemp("moc_cache")))
    )
    name = "proc:7"
    try:
        crops = _registration_crops(robot, name)
        assert object_cut_fraction(crops[0]) > 0.5
        k = servo_template(crops)
        assert k > 0 and object_cut_fraction(crops[k]) <= SERVO_MAX_CUT
        instance = robot.operator.instance(name)
        scan_pose = robot.workcell.object_pose(instance)
        robot.operator.place_object(name, x_m=0.06, y_m=0.1, yaw_rad=math.radians(yaw_deg))
        result = servo_to_object(
            robot, crops, start_xy_m=(0.07, 0.09), yaw_rad=0.0, height_m=crops[k].height_m
        )
        assert Localizer().choose_template(crops, crops[k].height_m) == k
        truth = (
            robot.workcell.object_pose(instance) @ scan_pose.inverse() @ registered_frame(crops[k])
        )
        tx, ty, tth = _planar(truth)
        ex, ey, eth = _planar(result.table_T_object)
        assert math.hypot(ex - tx, ey - ty) < 0.003
        assert abs(math.degrees(math.remainder(eth - tth, 2 * math.pi))) < 4.0
    finally:
        robot.workcell.close()


def test_servo_does_not_follow_a_match_far_from_the_start(
    tmp_path_factory: pytest.TempPathFactory,
) -> None:
    """The start point is where the object was detected: a match 10 cm away (here the real
    mug, as a false match on other things would be) is refused rather than flown to."""
    robot = SimRobot(
        SimConfig(realism="ideal", cache_dir=str(tmp_path_factory.mktemp("moc_cache")))
    )
    name = "ycb:025_mug"
    try:
        crops = _registration_crops(robot, name)
        robot.operator.place_object(name, x_m=0.08, y_m=0.15, yaw_rad=0.3)
        start = (0.08, 0.05)

        def servo(**kwargs: float) -> ServoResult:
            return servo_to_object(
                robot, crops, start_xy_m=start, yaw_rad=0.0, height_m=0.26, **kwargs
            )

        with pytest.raises(LocalizationError, match="near the start point"):
            servo()
        # Within max_start_offset_m of the start, the same object is found.
        xy = servo(max_start_offset_m=0.15).table_T_object.position_m[:2]
        assert math.hypot(xy[0] - 0.08, xy[1] - 0.15) < 0.03
        with pytest.raises(ConfigError, match="max_start_offset_m"):
            servo(max_start_offset_m=0.0)
    finally:
        robot.workcell.close()
