"""A lab robot scans a can on worn wood: found by what appeared on the spot, not by the grain."""

from __future__ import annotations

import math
import tempfile
import time

import numpy as np

from moc.robot import open_station
from moc.scan.basic import build_scan, run_scan

CAN = "ycb:005_tomato_soup_can"  # 6.6 cm across, 10.1 cm tall, metal (specular to the IR)


def test_a_lab_robot_scans_a_can_on_worn_wood() -> None:
    # Development robot 3 has a worn wood table; the arm's shadow crosses the scan spot and
    # moves with the camera. Edge proposals found the grain 30 cm from the can.
    with open_station("sim", seed=2, realism="lab", robot_seed=3) as station:
        assert station.robot.workcell.imperfections.table_surface == "wood_table_worn"
        data = run_scan(
            station.robot,
            station.operator,
            CAN,
            kind="basic",
            seed=2,
            calibration_cache_dir=tempfile.mkdtemp(),
        )
        truth_xy = station.truth.object_pose(CAN).position_m[:2]
    assert math.dist(data.object_xy_m, truth_xy) < 0.02
    assert data.object_radius_m < 0.08  # the can and its shadow, not half the table
    assert data.object_top_z_m is not None and abs(data.object_top_z_m - 0.101) < 0.01
    model = build_scan(data, wall_start_s=time.perf_counter()).model
    assert model.depth is not None and float(np.nanmax(model.depth.heightmap_m)) > 0.09
    assert model.grasps.proposals
    # The bare look before the operator put the can down is the locate's robot time.
    assert data.phases["place"].robot_time_s == 0.0 and data.phases["place"].human_time_s > 0
