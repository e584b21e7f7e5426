"""`moc learn` and `moc pick` on the real simulator: learning writes attempts, pick uses them."""

from __future__ import annotations

import json
from contextlib import redirect_stdout
from io import StringIO
from pathlib import Path

import pytest

from moc.cli import main
from moc.model import read_model

PICK_KEYS = {"success", "attempts", "robot_time_s", "human_time_s", "grasp"}


# The ideal world: these check the commands' bookkeeping against an exact servo and operator.
IDEAL = ["--robot-option", "realism=ideal"]


def _json(argv: list[str]) -> tuple[int, dict]:
    buffer = StringIO()
    with redirect_stdout(buffer):
        code = main([*argv, *IDEAL])
    return code, json.loads(buffer.getvalue())


@pytest.fixture(scope="module")
def box_model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A basic scan of a textured 3 x 6 x 6.5 cm box made through the CLI."""
    mp = pytest.MonkeyPatch()
    mp.setenv("MOC_CACHE_DIR", str(tmp_path_factory.mktemp("moc_cache")))
    out = tmp_path_factory.mktemp("models") / "box"
    try:
        code, _ = _json(
            ["scan", "--object", "proc:box:6", "--kind", "basic", "--out", str(out), "--json"]
        )
    finally:
        mp.undo()
    assert code == 0
    return out


@pytest.mark.slow
def test_learn_then_pick_uses_the_learned_grasp(box_model: Path) -> None:
    argv = ["learn", "--model", str(box_model), "--seed", "1", "--budget", "12", "--json"]
    code, learned = _json([*argv, "--algorithm", "probably-good"])
    assert code == 0
    assert set(learned) >= PICK_KEYS | {"algorithm", "state"}
    assert learned["truth_self_label_accuracy"] == 1.0
    model = read_model(box_model)
    assert len(model.grasps.attempts) == learned["attempts_in_model"] == learned["attempts"]
    if learned["state"] == "accepted":
        assert model.grasps.chosen_index == learned["grasp"]["index"]
    code, picked = _json(["pick", "--model", str(box_model), "--seed", "2", "--json"])
    assert set(picked) >= PICK_KEYS and picked["attempts"] == 1
    assert picked["grasp"]["index"] == learned["grasp"]["index"]
    assert picked["truth_self_label_correct"] is True
    # The pick's servo found the box where it is (a few mm: the ideal robot's servo).
    assert picked["truth_localization"]["truth_pos_err_mm"] < 3.0
    assert code == (0 if picked["success"] else 1)
    # Resuming: one more attempt is added to the ones already in the model.
    code, more = _json(
        ["learn", "--model", str(box_model), "--seed", "3", "--budget", "1", "--json"]
    )
    assert (
        code == 0 and more["attempts_in_model"] == learned["attempts_in_model"] + more["attempts"]
    )


def test_learn_rejects_bad_arguments(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["learn", "--model", str(tmp_path), "--algorithm", "greedy"])
    assert "probably-good" in capsys.readouterr().err  # argparse lists the choices
    assert main(["learn", "--model", str(tmp_path), "--budget", "0"]) == 2
    assert "--budget must be >= 1" in capsys.readouterr().err
    assert main(["pick", "--model", str(tmp_path / "none")]) == 2
    assert "none" in capsys.readouterr().err
