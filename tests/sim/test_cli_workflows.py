"""`moc scan`, `moc detect`, `moc localize` and `moc demo` on the real simulator."""

from __future__ import annotations

import json
import urllib.request
from pathlib import Path

import pytest

from moc.cli import main
from moc.model import read_model
from moc.server.local import free_port, stop_local_server

# The ideal world for the scan, detect and localize checks: exact tolerances (the demo test
# below runs the default lab world).
IDEAL = ["--robot-option", "realism=ideal"]

SCAN_KEYS = {
    "model",
    "kind",
    "crops",
    "registration_crops",
    "has_depth",
    "robot_time_s",
    "human_time_s",
    "wall_time_s",
    "phases",
}


@pytest.fixture(scope="module")
def cache_env(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A private moc cache (textures, calibration) for this module."""
    return tmp_path_factory.mktemp("moc_cache")


@pytest.fixture(scope="module")
def mug_model(cache_env: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """A minimal scan of the YCB mug made through the CLI, and its JSON summary."""
    mp = pytest.MonkeyPatch()
    mp.setenv("MOC_CACHE_DIR", str(cache_env))
    out = tmp_path_factory.mktemp("models") / "mug"
    try:
        from contextlib import redirect_stdout
        from io import StringIO

        buffer = StringIO()
        with redirect_stdout(buffer):
            code = main(
                [
                    "scan",
                    "--object",
                    "ycb:025_mug",
                    "--kind",
                    "minimal",
                    "--out",
                    str(out),
                    "--json",
                    *IDEAL,
                ]
            )
    finally:
        mp.undo()
    assert code == 0
    return out, json.loads(buffer.getvalue())


@pytest.mark.slow
def test_scan_json_has_the_promised_fields_and_writes_a_valid_model(
    mug_model: tuple[Path, dict],
) -> None:
    out, summary = mug_model
    assert set(summary) >= SCAN_KEYS
    assert summary["kind"] == "minimal" and summary["has_depth"] is False
    assert summary["crops"] == 144 and summary["registration_crops"] == 4
    assert summary["robot_time_s"] == pytest.approx(sum(summary["phases"].values()), rel=1e-3)
    model = read_model(out)
    assert len(model.crops) == 144 and model.depth is None
    assert model.metadata.attributes["sim_truth"]["table_T_object"]["position_m"]


@pytest.mark.slow
def test_scan_refuses_to_overwrite_without_force(
    mug_model: tuple[Path, dict], capsys: pytest.CaptureFixture[str]
) -> None:
    out, _ = mug_model
    code = main(["scan", "--object", "ycb:025_mug", "--kind", "minimal", "--out", str(out)])
    assert code == 2
    assert "already exists" in capsys.readouterr().err


@pytest.mark.slow
def test_detect_finds_the_scanned_object(
    mug_model: tuple[Path, dict], capsys: pytest.CaptureFixture[str]
) -> None:
    out, _ = mug_model
    assert main(["detect", "--model", str(out), "--seed", "3", "--json", *IDEAL]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["detected"] == 1
    (found,) = result["detections"]
    assert found["label"] == "ycb:025_mug"
    assert found["truth_distance_m"] < 0.03


@pytest.mark.slow
def test_localize_recovers_the_pose(
    mug_model: tuple[Path, dict], capsys: pytest.CaptureFixture[str]
) -> None:
    out, _ = mug_model
    assert main(["localize", "--model", str(out), "--seed", "4", "--json", *IDEAL]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["truth_pos_err_mm"] < 3.0
    assert result["truth_yaw_err_deg"] < 3.0
    assert 1 <= result["servo_iterations"] <= 5


def test_localize_and_detect_reject_a_folder_that_is_no_model(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "junk").mkdir()
    assert main(["localize", "--model", str(tmp_path / "junk")]) == 2
    assert "model.yaml" in capsys.readouterr().err
    assert main(["detect", "--model", str(tmp_path / "nothing")]) == 2
    assert "nothing" in capsys.readouterr().err


@pytest.mark.slow
def test_demo_prints_the_image_and_the_model_summary(
    tmp_path: Path,
    cache_env: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setenv("MOC_CACHE_DIR", str(cache_env))
    port = free_port()
    try:
        assert main(["demo", "--out", str(tmp_path), "--port", str(port)]) == 0
        out = capsys.readouterr().out
        assert f"wrote the wrist image to {(tmp_path / 'wrist.png').resolve()}" in out
        assert "valid object model" in out
        assert "crops         144" in out
        model = read_model(tmp_path / "models" / "ycb_025_mug")
        assert model.depth is not None and model.grasps.proposals
        # The demo's server keeps running and shows the pushed model's page.
        page_url = f"http://127.0.0.1:{port}/models/{model.metadata.id}"
        assert f"pushed the scanned model; its page: {page_url}" in out
        with urllib.request.urlopen(page_url, timeout=30) as response:
            page = response.read().decode()
        assert "ycb:025_mug" in page and 'id="crops"' in page
        # A second demo reuses the running server.
        assert main(["demo", "--out", str(tmp_path), "--port", str(port), "--json"]) == 0
        shared = json.loads(capsys.readouterr().out)["shared"]
        assert shared["server_started"] is False
        assert shared["server_url"] == f"http://127.0.0.1:{port}/"
    finally:
        assert stop_local_server(tmp_path / "server")


@pytest.mark.slow
def test_scan_push_uploads_the_new_model(
    tmp_path: Path,
    cache_env: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    from tests.server.conftest import ServerProcess, server_token

    monkeypatch.setenv("MOC_CACHE_DIR", str(cache_env))
    monkeypatch.setenv("MOC_QUEUE_DIR", str(tmp_path / "queue"))
    out = tmp_path / "mug"
    base = ["scan", "--object", "ycb:025_mug", "--kind", "minimal", "--out", str(out)]
    assert main([*base, "--push"]) == 2  # no server given: refused before scanning
    assert "no server" in capsys.readouterr().err and not out.exists()
    server = ServerProcess(tmp_path / "data").start()
    try:
        token = server_token(server, "lab-scan")
        push = ["--push", "--server", server.url, "--token", token, "--json"]
        assert main([*base, *push]) == 0
        summary = json.loads(capsys.readouterr().out)
        model = read_model(out)
        assert summary["push"]["model_id"] == model.metadata.id
        with urllib.request.urlopen(f"{server.url}/api/v1/models/{model.metadata.id}") as r:
            assert json.load(r)["crop_count"] == 144
        # A re-scan of the same object is its next version, never an overwrite.
        again = [*base, "--force", "--supersedes", model.metadata.id, *push]
        assert main(again) == 0
        rescan = json.loads(capsys.readouterr().out)["push"]
        assert rescan["object_id"] == model.metadata.id and rescan["version"] == 2
    finally:
        server.stop()
