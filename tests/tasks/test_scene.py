"""Finding objects on the table: the second look at objects every planned view cut."""

from __future__ import annotations

import math
from collections.abc import Iterator
from types import SimpleNamespace
from typing import cast

import numpy as np
import pytest

from moc.geometry import crane_pose
from moc.model import BoundingBox, DetectorCache, ObjectModel
from moc.perception.detector import Detector, Match
from moc.perception.features import CHROMA_BINS, PROFILE_BINS, RADIAL_BINS
from moc.perception.metric_shape import table_metres_per_px
from moc.perception.registration import pixel_ray_table
from moc.sim import views
from moc.sim.config import SimConfig
from moc.sim.robot import SimRobot
from moc.tasks.scene import (
    DETECT_CAMERA_HEIGHT_M,
    Detection,
    add_model_to_detector,
    detect_objects,
    footprint_iou,
    recentre_point_m,
    same_object,
    second_look_points,
)
from moc.types import CameraIntrinsics

CUT = "ycb:025_mug"  # put where the planned view cuts it
WHOLE = "proc:12"  # in the middle of the planned view
VIEW_XY_M = (0.03, -0.03)  # the one planned view (hand position)


def _detection(xy_m: tuple[float, float], bounds: tuple[float, float, float, float]) -> Detection:
    return Detection(
        box=BoundingBox(x_px=10, y_px=10, width_px=50, height_px=50),
        label="a",
        score=1.0,
        xy_m=xy_m,
        footprint_xy_m=bounds,
        matches=(Match(label="a", score=1.0, votes=5, similarity=1.0),),
        view=0,
    )


def test_second_look_points_skip_covered_and_repeated_points() -> None:
    whole = [_detection((0.0, 0.0), (-0.05, -0.03, 0.05, 0.03))]
    points = [
        (0.04, 0.035),  # inside the whole sighting's footprint (with its 1 cm margin)
        (0.20, 0.10),  # nowhere near anything: look
        (0.22, 0.11),  # 2 cm from the previous point: the same object, one look
        (0.20, -0.15),  # another object: look
        (0.0, -0.075),  # beside the footprint (4.5 cm past its edge, 7.5 cm from its centre)
    ]
    assert second_look_points(points, whole) == [(0.20, 0.10), (0.20, -0.15), (0.0, -0.075)]
    assert second_look_points(points[:1], []) == points[:1]
    assert second_look_points([(0.0, 0.035)], whole) == []  # 3.5 cm from the centre


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[SimRobot, Detector]]:
    """A robot whose detector knows both objects, the mug cut by the planned view's border."""
    robot = SimRobot(
        SimConfig(realism="ideal", cache_dir=str(tmp_path_factory.mktemp("scene_cache")))
    )
    cell = robot.workcell
    rng = np.random.default_rng(0)
    detector = Detector()
    for name in (CUT, WHOLE):
        instance = cell.add_object(name, x_m=0.03, y_m=-0.03, yaw_rad=float(rng.uniform(-3, 3)))
        poses = views.scan_camera_poses((0.03, -0.03), rng, n_positions=1)
        crops = [views.render_view(cell, instance, p, crop="truth").crop for p in poses]
        detector.add_object(name, crops)
        cell.remove_object(instance)
    # Where the planned view's bottom border and its middle are on the table.
    robot.move_hand(crane_pose(*VIEW_XY_M, DETECT_CAMERA_HEIGHT_M - 0.105, 0.0))
    image = robot.camera()
    height, width = image.rgb.shape[:2]
    edge = pixel_ray_table(image.table_T_camera, image.intrinsics, width / 2 - 100, height, 0.0)
    middle = pixel_ray_table(image.table_T_camera, image.intrinsics, width / 2, height / 2, 0.0)
    robot.operator.place_object(CUT, x_m=float(edge[0]), y_m=float(edge[1]), yaw_rad=0.5)
    robot.operator.place_object(WHOLE, x_m=float(middle[0]), y_m=float(middle[1]), yaw_rad=0.5)
    yield robot, detector
    robot.workcell.close()


def test_sightings_merge_by_centre_or_footprint_overlap_but_neighbours_stay_apart() -> None:
    mug_a = _detection((0.00, 0.00), (-0.06, -0.045, 0.06, 0.045))
    # The same mug from another view: the box centre moved 4.5 cm, the footprint mostly overlaps.
    mug_b = _detection((0.045, 0.00), (-0.025, -0.045, 0.095, 0.045))
    assert footprint_iou(mug_a, mug_b) == pytest.approx(0.085 / 0.155)
    assert same_object(mug_a, mug_b)
    # A knife lying 2 cm beside the mug: centres 8 cm apart, footprints disjoint.
    knife = _detection((0.0, 0.08), (-0.09, 0.065, 0.09, 0.085))
    assert footprint_iou(mug_a, knife) == 0.0
    assert not same_object(mug_a, knife)
    # A plate under a bowl-sized neighbour: overlapping, but far from half the union.
    plate = _detection((0.0, 0.0), (-0.13, -0.13, 0.13, 0.13))
    bowl = _detection((0.16, 0.0), (0.08, -0.08, 0.24, 0.08))
    assert 0.0 < footprint_iou(plate, bowl) < 0.5
    assert not same_object(plate, bowl)
    # Close centres are one object whatever the boxes say.
    assert same_object(
        _detection((0.0, 0.0), (0, 0, 0.01, 0.01)), _detection((0.03, 0.0), (1, 1, 2, 2))
    )


def test_an_object_cut_by_the_border_gets_a_second_look(
    scene: tuple[SimRobot, Detector],
) -> None:
    robot, detector = scene
    truth = {
        name: robot.workcell.object_pose(robot.operator.instance(name)).position_m[:2]
        for name in (CUT, WHOLE)
    }
    t0 = robot.clock.now_s
    once = detect_objects(robot, detector, [VIEW_XY_M], second_look=False)
    once_s = robot.clock.now_s - t0
    assert [d.label for d in once] == [WHOLE]  # the cut mug is skipped

    t1 = robot.clock.now_s
    found = detect_objects(robot, detector, [VIEW_XY_M])
    twice_s = robot.clock.now_s - t1
    by_label = {d.label: d for d in found}
    assert set(by_label) == {CUT, WHOLE} and len(found) == 2  # merged: one each
    assert by_label[WHOLE].view == 0
    assert by_label[CUT].view == 1  # the second look, after the one planned view
    assert math.dist(by_label[CUT].xy_m, truth[CUT]) < 0.02
    assert math.dist(by_label[WHOLE].xy_m, truth[WHOLE]) < 0.02
    # The second look's move and capture are charged to the robot.
    assert twice_s > once_s + 0.5


def test_recentre_point_is_the_box_centre_on_the_table(scene: tuple[SimRobot, Detector]) -> None:
    robot, _ = scene
    robot.move_hand(crane_pose(*VIEW_XY_M, DETECT_CAMERA_HEIGHT_M - 0.105, 0.0))
    image = robot.camera()
    height, width = image.rgb.shape[:2]
    box = BoundingBox(x_px=width - 41, y_px=height // 2 - 20, width_px=41, height_px=41)
    x_m, y_m = recentre_point_m(image, box)
    # Pixel centres sit on whole numbers: the box's centre pixel is (width - 21, height / 2).
    expected = pixel_ray_table(image.table_T_camera, image.intrinsics, width - 21, height // 2, 0.0)
    assert (x_m, y_m) == pytest.approx((float(expected[0]), float(expected[1])), abs=1e-9)
    # It lies between the view's centre and the cut border, on the table.
    centre = pixel_ray_table(image.table_T_camera, image.intrinsics, width / 2, height / 2, 0.0)
    assert 0.2 < math.dist((x_m, y_m), centre[:2]) < 0.4


def test_model_cache_is_reused_only_when_every_part_setting_matches() -> None:
    rng = np.random.default_rng(5)
    crops = [rng.integers(0, 255, size=(60, 70, 3), dtype=np.uint8) for _ in range(2)]
    detector = Detector()
    # Cached parts that describe() would never produce, so reuse is visible in the vectors.
    words = np.zeros((2, detector.vocabulary.size), dtype=np.float32)
    words[:, 7] = 3.0
    colours = np.ones((2, detector.config.colour_bins**2), dtype=np.float32)
    lengths = np.full((2, 2), 0.05, dtype=np.float32)
    cfg = SimConfig(realism="ideal")
    intrinsics = CameraIntrinsics.from_fovy(
        cfg.image_width_px, cfg.image_height_px, cfg.camera_fovy_deg
    )
    camera = views.camera_pose(0.0, 0.0, 0.4, 0.0)
    box = BoundingBox(x_px=300, y_px=170, width_px=70, height_px=60)

    def model(params: dict[str, object], arrays: dict[str, np.ndarray]) -> ObjectModel:
        cache = DetectorCache(arrays=arrays, params=params)
        crop_objects = [SimpleNamespace(rgb=c, table_T_camera=camera, bbox_px=box) for c in crops]
        metadata = SimpleNamespace(intrinsics=intrinsics, id="m")
        return cast(
            ObjectModel, SimpleNamespace(detector=cache, crops=crop_objects, metadata=metadata)
        )

    parts = {
        "word_counts": words,
        "colour": colours,
        "chroma": np.ones((2, CHROMA_BINS), dtype=np.float32),
        "lengths_m": lengths,
        "width_m": np.full((2, PROFILE_BINS), 0.02, dtype=np.float32),
        "radial": np.ones((2, RADIAL_BINS), dtype=np.float32),
    }
    fresh = dict(detector.parts_params())
    assert add_model_to_detector(detector, model(fresh, parts), label="cached") == 2
    np.testing.assert_allclose(detector.vectors("cached"), detector.combine(parts))
    # Re-described from the crops, each at its camera's scale on the table.
    scale = table_metres_per_px(camera, intrinsics, box)
    assert scale == pytest.approx(0.4 / intrinsics.fx_px)
    described = np.stack([detector.describe(c, metres_per_px=scale) for c in crops])
    stale = {**fresh, "colour_space": "crcb"}  # an older model's colour histograms
    add_model_to_detector(detector, model(stale, parts), label="stale")
    np.testing.assert_allclose(detector.vectors("stale"), described, atol=1e-6)
    # A model built before sizes were measured: its parts are not mixed in but re-described.
    old = {k: v for k, v in fresh.items() if k != "size_features"}
    no_size = {"word_counts": words, "colour": colours}
    add_model_to_detector(detector, model(old, no_size), label="old")
    np.testing.assert_allclose(detector.vectors("old"), described, atol=1e-6)
    # One measured only sizes, not the outline (an older size_features): re-described too.
    sizes_only = {**fresh, "size_features": "mask_axes_m_v1"}
    add_model_to_detector(
        detector, model(sizes_only, {**no_size, "lengths_m": lengths}), label="sizes"
    )
    np.testing.assert_allclose(detector.vectors("sizes"), described, atol=1e-6)
