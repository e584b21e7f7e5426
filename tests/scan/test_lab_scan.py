"""A lab robot scans a mug on worn wood: found by what appeared on the spot, not by the grain."""

from __future__ import annotations

import math
import tempfile
import time

import numpy as np

from moc.robot import open_station
from moc.scan.basic import build_scan, run_scan

MUG = "ycb:025_mug"  # packaged: 8 cm tall, a handle


def test_a_lab_robot_scans_a_mug_on_worn_wood() -> None:
    # Development robot 3 has a worn wood table; the arm's shadow crosses the scan spot and
    # moves with the camera. Edge proposals found the grain 30 cm from a can put there.
    with open_station("sim", seed=2, realism="lab", robot_seed=3) as station:
        assert station.robot.workcell.imperfections.table_surface == "wood_table_worn"
        data = run_scan(
            station.robot,
            station.operator,
            MUG,
            kind="basic",
            seed=2,
            calibration_cache_dir=tempfile.mkdtemp(),
        )
        truth_xy = station.truth.object_pose(MUG).position_m[:2]
    # (2.8 cm here: the edge proposal misses the half of the mug in the arm's shadow and,
    # overlapping what appeared enough, is preferred to it; the grain's false find was 30 cm)
    assert math.dist(data.object_xy_m, truth_xy) < 0.03
    assert data.object_radius_m < 0.09  # the mug and its shadow, not half the table
    model = build_scan(data, wall_start_s=time.perf_counter()).model
    # The IR raster crossed the mug (8-9 cm tall), not bare wood.
    assert model.depth is not None and 0.075 < float(np.nanmax(model.depth.heightmap_m)) < 0.1
    assert model.grasps.proposals
    # The model's top is the rim's, though the quick IR cross may have missed the rim (it
    # drops out and mixes there): the servo and the pick's start gate plan with it.
    top = model.metadata.attributes["object_top_z_m"]
    assert isinstance(top, float) and 0.075 < top < 0.1
    # The bare look before the operator put the can down is the locate's robot time.
    assert data.phases["place"].robot_time_s == 0.0 and data.phases["place"].human_time_s > 0
