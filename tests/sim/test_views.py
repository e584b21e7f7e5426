"""Object views rendered at a camera pose: poses, boxes, lighting, and a small detection run."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from moc.errors import ConfigError
from moc.perception.detector import Detector
from moc.sim import views
from moc.sim.baxter import hand_T_camera
from moc.sim.config import SimConfig
from moc.sim.workcell import Workcell


@pytest.fixture(scope="module")
def cell(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Workcell]:
    wc = Workcell(SimConfig(realism="ideal", cache_dir=str(tmp_path_factory.mktemp("views_cache"))))
    yield wc
    wc.close()


def test_scan_poses_mimic_the_basic_scan() -> None:
    poses = views.scan_camera_poses((0.02, -0.05), np.random.default_rng(0))
    assert len(poses) == 144
    for p in poses:
        assert p.position_m[2] == pytest.approx(0.40)
        assert math.hypot(p.position_m[0] - 0.02, p.position_m[1] + 0.05) <= 0.07 + 1e-9
        assert np.allclose(p.rotation[:, 2], [0.0, 0.0, -1.0])  # optical axis straight down
    held = views.heldout_camera_poses((0.0, 0.0), np.random.default_rng(1), n=20)
    assert all(0.35 <= p.position_m[2] <= 0.45 for p in held)


def test_camera_pose_is_the_wrist_camera_of_a_crane_pose() -> None:
    from moc.geometry import crane_pose

    pose = views.camera_pose(0.05, 0.01, 0.4, 0.7)
    wrist = crane_pose(0.0, 0.0, 0.3, 0.7) @ hand_T_camera
    assert np.allclose(pose.rotation, wrist.rotation)


def test_view_crops_the_object_and_lighting_is_restored(cell: Workcell) -> None:
    inst = cell.add_object("box:40x60x30", x_m=0.03, y_m=0.0, yaw_rad=0.4)
    try:
        saved = cell.model.light_diffuse.copy()
        pose = views.camera_pose(0.05, 0.02, 0.40, 0.3)
        view = views.render_view(cell, inst, pose, crop="truth", keep_image=True)
        assert view.box_source == "truth" and view.image is not None
        box = view.bbox_px
        assert view.crop.shape == (box.height_px, box.width_px, 3)
        # The red box fills much of its crop and little of the rest of the frame.
        rgb = view.image.astype(np.int32)
        red = (rgb[..., 0] - rgb[..., 1] > 80) & (rgb[..., 0] - rgb[..., 2] > 80)
        inside = red[box.y_px : box.y_px + box.height_px, box.x_px : box.x_px + box.width_px]
        assert inside.mean() > 0.3 and inside.sum() > 0.95 * red.sum()
        dark = views.Lighting(top_scale=0.3, side_scale=0.3, headlight_scale=0.3)
        dim = views.render_view(cell, inst, pose, light=dark, crop="truth")
        assert dim.crop.mean() < 0.8 * view.crop.mean()
        assert np.array_equal(cell.model.light_diffuse, saved)
        with pytest.raises(ConfigError, match="crop must be one of"):
            views.render_view(cell, inst, pose, crop="magic")  # type: ignore[arg-type]
    finally:
        cell.remove_object(inst)


@pytest.mark.slow  # ~5 s on a quiet machine, 30 s+ under load
def test_detector_on_rendered_procedural_objects(cell: Workcell) -> None:
    rng = np.random.default_rng(5)
    det = Detector()
    held: list[tuple[str, np.ndarray]] = []
    for seed in (11, 12, 13, 14, 15):  # 5 objects × 8 training views, 3 held out
        name = f"proc:{seed}"
        inst = cell.add_object(name, x_m=0.03, y_m=-0.02, yaw_rad=float(rng.uniform(-3, 3)))
        try:
            poses = views.scan_camera_poses((0.03, -0.02), rng, n_positions=1)
            det.add_object(
                name, [views.render_view(cell, inst, p, crop="truth").crop for p in poses]
            )
            cell.set_object_pose(inst, cell.resting_pose(0.06, 0.05, float(rng.uniform(-3, 3))))
            for p in views.heldout_camera_poses((0.06, 0.05), rng, n=3):
                light = views.random_lighting(rng)
                held.append(
                    (name, views.render_view(cell, inst, p, light=light, crop="truth").crop)
                )
        finally:
            cell.remove_object(inst)
    top1 = np.mean([det.predict(crop, top=1)[0].label == name for name, crop in held])
    assert top1 >= 0.9
