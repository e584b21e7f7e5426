"""Finding an object on a busy lab table: what appeared since the robot saw the table empty."""

from __future__ import annotations

import math

import numpy as np

from moc.perception.detector import Detector
from moc.perception.proposals import propose_objects
from moc.perception.registration import pixel_ray_table
from moc.sim import views
from moc.sim.config import SimConfig
from moc.sim.robot import SimRobot
from moc.tasks.scene import detect_objects, survey_bare_table

MUG = "ycb:025_mug"
# Development robot seed 207 draws a rosewood veneer: grain as strong as an object's edges.
ROSEWOOD_ROBOT = 207
VIEWS = [(0.03, -0.03), (0.23, -0.03)]


def test_a_mug_on_rosewood_is_found_where_edge_proposals_see_grain() -> None:
    config = SimConfig(realism="lab", robot_seed=ROSEWOOD_ROBOT, seed=1)
    with SimRobot(config) as robot:
        assert robot.workcell.imperfections.table_surface == "rosewood_veneer"
        cell = robot.workcell
        rng = np.random.default_rng(0)
        instance = cell.add_object(MUG, x_m=0.03, y_m=-0.03, yaw_rad=0.3)
        poses = views.scan_camera_poses((0.03, -0.03), rng, n_positions=1)
        detector = Detector()
        detector.add_object(
            MUG, [views.render_view(cell, instance, p, crop="truth").crop for p in poses]
        )
        cell.remove_object(instance)

        t0 = robot.clock.now_s
        bare = survey_bare_table(robot, VIEWS)
        assert len(bare.views) == 2 and robot.clock.now_s > t0  # the looks cost robot time
        # Where the first view's middle is on the table: the operator puts the mug there.
        first = bare.views[0]
        k = first.intrinsics
        middle = pixel_ray_table(first.table_T_camera, k, k.cx_px + 40, k.cy_px - 30, 0.0)
        robot.operator.place_object(MUG, x_m=float(middle[0]), y_m=float(middle[1]), yaw_rad=1.0)
        truth = cell.object_pose(robot.operator.instance(MUG)).position_m[:2]

        found = detect_objects(robot, detector, VIEWS, bare=bare)
        assert [d.label for d in found] == [MUG]
        # The box holds the mug's shadow too: near enough for the servo to start from.
        assert math.dist(found[0].xy_m, truth) < 0.035
        # Without the survey: at moc's default level edge proposals see the grain (boxes on
        # the bare table, each taken for the mug); at the level the grain needs, no mug.
        assert all(propose_objects(v.rgb, valid_mask=v.valid_mask) for v in bare.views)
        blind = detect_objects(robot, detector, VIEWS)
        assert len(blind) > 1 and min(math.dist(d.xy_m, truth) for d in blind) > 0.03
        level = bare.reference_level
        assert detect_objects(robot, detector, VIEWS, reference_level=level) == []
