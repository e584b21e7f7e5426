"""The `moc sim snapshot` and `moc demo` commands on the real simulator."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from moc.cli import main


def test_snapshot_writes_the_wrist_image_over_the_object(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "shots" / "mug.png"
    code = main(["sim", "snapshot", "--object", "ycb:025_mug", "--out", str(out), "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    image = cv2.imread(str(out))
    assert image is not None and image.shape == (400, 640, 3)
    assert summary["image"] == str(out.resolve())
    assert summary["robot_time_s"] > 0 and summary["human_time_s"] > 0
    # The operator (the default lab one: within 2.5 cm of the spot) put the mug near
    # where it was asked to.
    truth = np.array(summary["object_xyz_m_truth"][:2])
    assert np.linalg.norm(truth - np.array([0.03, -0.03])) < 0.03
    assert not list(out.parent.glob(".*.tmp")), "no temporary files left behind"


def test_snapshot_rejects_bad_arguments(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(["sim", "snapshot", "--object", "ycb:025_mug", "--out", str(tmp_path / "a.jpg")]) == 2
    )
    assert ".png" in capsys.readouterr().err
    assert main(["sim", "snapshot", "--object", "teapot", "--out", str(tmp_path / "a.png")]) == 2
    err = capsys.readouterr().err
    assert "teapot" in err and "ycb:" in err and "proc:" in err
    code = main(
        [
            "sim",
            "snapshot",
            "--object",
            "box:40x40x60",
            "--out",
            str(tmp_path / "a.png"),
            "--height",
            "2",
        ]
    )
    assert code == 2
    assert "hand height" in capsys.readouterr().err
    assert not (tmp_path / "a.png").exists()


def test_robot_options_choose_the_lab_world(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--robot-option realism=lab robot_seed=N: the same view through a lab robot's camera."""
    images = {}
    for world in ("ideal", "lab"):
        out = tmp_path / f"{world}.png"
        options = ["--robot-option", f"realism={world}", "--robot-option", "robot_seed=3"]
        argv = ["sim", "snapshot", "--object", "ycb:025_mug", "--out", str(out), *options]
        assert main([*argv, "--json"]) == 0
        capsys.readouterr()
        images[world] = cv2.imread(str(out)).astype(float)
    # Another table, light, lens and noise: not the ideal world's image.
    assert np.abs(images["lab"] - images["ideal"]).mean() > 5.0
    base = ["sim", "snapshot", "--object", "ycb:025_mug", "--out", str(tmp_path / "x.png")]
    assert main([*base, "--robot-option", "colour=red"]) == 2
    err = capsys.readouterr().err
    assert "colour" in err and "realism" in err and "robot_seed" in err
    assert main([*base, "--robot-option", "realism=perfect"]) == 2
    assert "valid: lab, ideal" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*base, "--robot-option", "realism"])
    assert "KEY=VALUE" in capsys.readouterr().err
