"""`moc calibrate`: a lab robot measures itself once, caches it under its identity, reuses it."""

from __future__ import annotations

import json
from contextlib import redirect_stdout
from io import StringIO
from pathlib import Path

import numpy as np
import pytest

from moc.cli import main
from moc.jobs.common import calibrated_station
from moc.robot.calibrated import CalibratedRobot
from moc.scan.calibration import load_calibration
from moc.sim.config import SimConfig
from moc.sim.robot import SimRobot
from moc.sim.scoring import gripper_vs_camera_mm
from moc.sim.station import open_sim_station

LAB_3 = ["--robot-option", "realism=lab", "--robot-option", "robot_seed=3"]


def _json(argv: list[str]) -> tuple[int, dict]:
    buffer = StringIO()
    with redirect_stdout(buffer):
        code = main(argv)
    return code, json.loads(buffer.getvalue())


def test_a_lab_robot_calibrates_once_and_its_jobs_use_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("MOC_CACHE_DIR", str(tmp_path))
    code, first = _json(["calibrate", *LAB_3, "--json"])
    assert code == 0 and first["measured_now"] is True
    assert first["robot_identity"] == "sim-baxter-lab-3"
    assert Path(first["cache_file"]).is_file()
    assert 60.0 < first["robot_time_s"] < 600.0 and first["human_time_s"] > 0.0
    assert first["camera"]["views_used"] >= 15 and first["camera"]["own_pixels_fraction"] > 0.01
    # What it measured serves the gripper: sent where the calibrated camera sees a table
    # point, it lands within a few millimetres of it (scored against the truth).
    with SimRobot(SimConfig(realism="lab", robot_seed=3)) as truth:
        camera = load_calibration(Path(first["cache_file"])).camera
        assert camera is not None
        assert np.median(gripper_vs_camera_mm(truth, camera)) < 3.0
    # Again: the cached calibration serves; nothing is measured, the numbers are the same.
    code, again = _json(["calibrate", *LAB_3, "--json"])
    assert code == 0 and again["measured_now"] is False
    assert {k: v for k, v in again.items() if k != "measured_now"} == {
        k: v for k, v in first.items() if k != "measured_now"
    }
    # A job on this robot looks through the camera it measured; another robot's does not.
    with open_sim_station(config=SimConfig(realism="lab", robot_seed=3)) as station:
        assert isinstance(
            calibrated_station(station, tmp_path / "calibration").robot, CalibratedRobot
        )
    with open_sim_station(config=SimConfig(realism="lab", robot_seed=4)) as other:
        assert calibrated_station(other, tmp_path / "calibration").robot is other.robot


def test_calibrate_names_a_bad_robot_option(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["calibrate", "--robot-option", "realism=space", "--json"])
    assert code != 0
    assert "realism" in capsys.readouterr().err
