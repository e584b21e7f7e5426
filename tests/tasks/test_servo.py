"""The visual-servo loop on the real simulator: it converges onto a moved object."""

from __future__ import annotations

import math

import pytest

from moc.errors import ConfigError
from moc.geometry import Pose
from moc.perception.registration import registered_frame
from moc.sim.baxter import hand_T_camera
from moc.sim.robot import SimRobot
from moc.sim.workcell import SimConfig
from moc.tasks.servo import capture_registration_crops, servo_to_object

SCAN_XY_M = (0.03, -0.03)


def _planar(pose: Pose) -> tuple[float, float, float]:
    x_axis = pose.rotation[:, 0]
    return float(pose.position_m[0]), float(pose.position_m[1]), math.atan2(x_axis[1], x_axis[0])


@pytest.mark.parametrize(
    ("name", "x_m", "y_m", "yaw_deg"),
    [("ycb:025_mug", 0.10, 0.15, 140.0), ("ycb:025_mug", -0.05, -0.25, -60.0)],
)
def test_servo_converges_on_moved_object(
    tmp_path_factory: pytest.TempPathFactory, name: str, x_m: float, y_m: float, yaw_deg: float
) -> None:
    robot = SimRobot(SimConfig(cache_dir=str(tmp_path_factory.mktemp("moc_cache"))))
    try:
        robot.operator.place_object(name, x_m=SCAN_XY_M[0], y_m=SCAN_XY_M[1], yaw_rad=0.0)
        crops = capture_registration_crops(
            robot,
            hand_T_camera,
            x_m=SCAN_XY_M[0],
            y_m=SCAN_XY_M[1],
            camera_heights_m=(0.255, 0.388, 0.522, 0.655),
            camera_x_yaw_rad=math.pi,
        )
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
    robot = SimRobot(SimConfig(cache_dir=str(tmp_path_factory.mktemp("moc_cache"))))
    try:
        with pytest.raises(ConfigError, match="max_iterations"):
            servo_to_object(
                robot, [], start_xy_m=(0.0, 0.0), yaw_rad=0.0, height_m=0.3, max_iterations=0
            )
        with pytest.raises(ConfigError, match="no registration templates"):
            servo_to_object(robot, [], start_xy_m=(0.0, 0.0), yaw_rad=0.0, height_m=0.3)
    finally:
        robot.workcell.close()
