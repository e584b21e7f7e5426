"""Modified-Canny object proposals on simulated wrist images and small synthetic images."""

from __future__ import annotations

import math
from collections.abc import Iterator

import cv2
import mujoco
import numpy as np
import pytest
from numpy.typing import NDArray

from moc.errors import (
    ConfigError,
    MultipleObjectsError,
    NoObjectError,
    ObjectTouchesBorderError,
    ProposalError,
)
from moc.geometry import Pose
from moc.model import BoundingBox
from moc.perception.proposals import (
    DEFAULT_REFERENCE_LEVEL,
    ProposalConfig,
    border_sides,
    calibrate_reference_level,
    cell_energy,
    propose_objects,
    single_object,
)
from moc.sim.config import SimConfig
from moc.sim.objects import VISUAL_GROUP
from moc.sim.workcell import Workcell

W_PX, H_PX = 640, 400
# Camera height above the table: at the workspace centre the view stays on the table top.
CAMERA_Z_M = 0.33
CENTRE_XY_M = (0.03, -0.03)
# A box may exceed the object's footprint by this much per side (≈ 1 cm here): the blur and
# the 10 px cells add up to ~10 px, and a contact shadow beside a tall object adds more.
SLACK_PX = 24

Box = tuple[int, int, int, int]  # x0, y0, x1, y1 (exclusive)


def camera_down(x_m: float, y_m: float, z_m: float, yaw_rad: float = 0.0) -> Pose:
    """table_T_camera of a camera looking straight down (OpenCV: x right, y down, z forward)."""
    x_axis = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    z_axis = np.array([0.0, 0.0, -1.0])
    return Pose.from_rotation(
        np.stack([x_axis, np.cross(z_axis, x_axis), z_axis], axis=1), np.array([x_m, y_m, z_m])
    )


def footprint_box(wc: Workcell, instance: str, table_T_camera: Pose) -> Box:
    """Ground truth: the pixel box of the object's visual geoms, from a segmentation render."""
    wc.render(table_T_camera, width_px=W_PX, height_px=H_PX, show_robot=False)  # sets the camera
    model = wc.model
    renderer = mujoco.Renderer(model, height=H_PX, width=W_PX)
    try:
        renderer.enable_segmentation_rendering()
        option = mujoco.MjvOption()
        option.geomgroup[:] = 0
        option.geomgroup[VISUAL_GROUP] = 1
        renderer.update_scene(wc.data, camera=model.camera("view").id, scene_option=option)
        seg = renderer.render()
    finally:
        renderer.close()
    geoms = np.nonzero(model.body_rootid[model.geom_bodyid] == model.body(instance).id)[0]
    mask = np.isin(seg[..., 0], geoms) & (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))
    ys, xs = np.nonzero(mask)
    assert xs.size > 0, f"{instance} is not in view"
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


def as_box(box: BoundingBox) -> Box:
    return box.x_px, box.y_px, box.x_px + box.width_px, box.y_px + box.height_px


def iou(a: Box, b: Box) -> float:
    ix = max(0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    area = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / area


def assert_fits(box: BoundingBox, truth: Box, what: str) -> None:
    got = as_box(box)
    assert got[0] <= truth[0] and got[1] <= truth[1], f"{what}: {got} cuts into {truth}"
    assert got[2] >= truth[2] and got[3] >= truth[3], f"{what}: {got} cuts into {truth}"
    excess = max(truth[0] - got[0], truth[1] - got[1], got[2] - truth[2], got[3] - truth[3])
    assert excess <= SLACK_PX, f"{what}: {got} is {excess} px larger than {truth}"


@pytest.fixture(scope="module")
def workcell(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Workcell]:
    wc = Workcell(SimConfig(realism="ideal", cache_dir=str(tmp_path_factory.mktemp("moc_cache"))))
    yield wc
    wc.close()


@pytest.fixture(scope="module")
def table_reference(workcell: Workcell) -> float:
    """The robot's calibration: two views of the bare table at the working height."""
    views = [
        workcell.render(camera_down(x, y, CAMERA_Z_M, yaw), show_robot=False)
        for x, y, yaw in ((0.0, 0.1, 0.0), (0.1, -0.2, 0.5))
    ]
    return calibrate_reference_level(views)


@pytest.fixture()
def clean(workcell: Workcell) -> Iterator[Workcell]:
    """The shared workcell, emptied again after each test."""
    yield workcell
    for instance in workcell.objects():
        workcell.remove_object(instance)


@pytest.mark.parametrize(
    "name",
    [
        "ycb:025_mug",
        "ycb:024_bowl",
        "ycb:031_spoon",  # glossy utensil
        "ycb:032_knife",  # glossy utensil
        "proc:20",  # plain near-white ceramic mug
        "proc:116",  # glossy white bowl
        "proc:14",  # plain glossy metal utensil
        "proc:1",  # box
        "proc:2",  # irregular
    ],
)
def test_one_object_gives_one_box_around_its_footprint(
    clean: Workcell, table_reference: float, name: str
) -> None:
    instance = clean.add_object(name, x_m=CENTRE_XY_M[0], y_m=CENTRE_XY_M[1], yaw_rad=0.7)
    pose = camera_down(*CENTRE_XY_M, CAMERA_Z_M)
    rgb = clean.render(pose, show_robot=False)
    truth = footprint_box(clean, instance, pose)
    box = single_object(rgb, reference_level=table_reference)
    assert_fits(box, truth, name)
    if name != "proc:116":
        # The uncalibrated default is stricter but finds the same object. Not the 36 cm
        # glossy white bowl: its rim is a faint, luma-only edge that needs the calibration.
        assert_fits(single_object(rgb), truth, f"{name} (default reference)")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bare_table_has_no_object(tmp_path_factory: pytest.TempPathFactory, seed: int) -> None:
    wc = Workcell(
        SimConfig(
            realism="ideal", cache_dir=str(tmp_path_factory.mktemp("tex")), table_texture_seed=seed
        )
    )
    try:
        calibration = wc.render(camera_down(0.0, 0.0, CAMERA_Z_M, 0.0), show_robot=False)
        level = calibrate_reference_level(calibration)
        assert level < DEFAULT_REFERENCE_LEVEL
        for x, y, yaw in ((0.05, -0.15, 0.3), (0.1, 0.15, 2.0)):
            rgb = wc.render(camera_down(x, y, CAMERA_Z_M, yaw), show_robot=False)
            # The table is richly textured (for SIFT and correlation) ...
            grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
            assert float(np.std(grey)) > 8.0
            # ... yet neither the default nor a calibrated reference sees an object in it.
            for reference in (None, level):
                assert propose_objects(rgb, reference_level=reference) == []
                with pytest.raises(NoObjectError, match="no object found"):
                    single_object(rgb, reference_level=reference)
    finally:
        wc.close()


def test_object_at_the_image_border_is_reported(clean: Workcell, table_reference: float) -> None:
    instance = clean.add_object("ycb:025_mug", x_m=CENTRE_XY_M[0], y_m=CENTRE_XY_M[1], yaw_rad=0.0)
    # Camera x points along table +x: shifting the camera +x by ~half a view puts the mug at
    # the left edge of the image.
    half_width_m = CAMERA_Z_M * (W_PX / 2) / 381.0
    pose = camera_down(CENTRE_XY_M[0] + half_width_m, CENTRE_XY_M[1], CAMERA_Z_M)
    rgb = clean.render(pose, show_robot=False)
    truth = footprint_box(clean, instance, pose)
    assert truth[0] == 0  # really cut by the border
    with pytest.raises(ObjectTouchesBorderError, match="touches the left border") as caught:
        single_object(rgb, reference_level=table_reference)
    assert caught.value.sides == ("left",)
    assert isinstance(caught.value.box, BoundingBox) and caught.value.box.x_px == 0


def test_two_objects_apart_are_reported_with_both_boxes(
    clean: Workcell, table_reference: float
) -> None:
    x0, y0 = CENTRE_XY_M
    # Image x runs along table +x here, so the two sit side by side in the view.
    mug = clean.add_object("ycb:025_mug", x_m=x0 - 0.13, y_m=y0 - 0.02, yaw_rad=0.3)
    knife = clean.add_object("ycb:032_knife", x_m=x0 + 0.08, y_m=y0 + 0.03, yaw_rad=0.2)
    pose = camera_down(x0, y0, CAMERA_Z_M)
    rgb = clean.render(pose, show_robot=False)
    with pytest.raises(MultipleObjectsError, match="2 objects found") as caught:
        single_object(rgb, reference_level=table_reference)
    boxes = caught.value.boxes
    assert len(boxes) == 2 and all(isinstance(b, BoundingBox) for b in boxes)
    for instance in (mug, knife):
        truth = footprint_box(clean, instance, pose)
        best = max(boxes, key=lambda b: iou(as_box(b), truth))  # type: ignore[arg-type]
        assert isinstance(best, BoundingBox)
        assert_fits(best, truth, instance)


@pytest.mark.parametrize(
    ("left", "right"),
    [("ycb:031_spoon", "ycb:030_fork"), ("ycb:025_mug", "ycb:032_knife")],
)
def test_objects_a_few_centimetres_apart_keep_their_own_boxes(
    clean: Workcell, table_reference: float, left: str, right: str
) -> None:
    """Joining broken outlines (join_cells) must not merge neighbours 3 cm apart at 0.40 m."""
    x0, y0 = CENTRE_XY_M
    yaw = math.pi / 2  # each object's y extent lies along table x, i.e. image x
    a = clean.add_object(left, x_m=x0, y_m=y0, yaw_rad=yaw)
    b = clean.add_object(right, x_m=x0, y_m=y0, yaw_rad=yaw)
    gap_m = 0.03
    half_a, half_b = clean.object_spec(a).extents_m[1] / 2, clean.object_spec(b).extents_m[1] / 2
    clean.set_object_pose(a, clean.resting_pose(x0 - half_a - gap_m / 2, y0, yaw))
    clean.set_object_pose(b, clean.resting_pose(x0 + half_b + gap_m / 2, y0, yaw))
    pose = camera_down(x0, y0, 0.40)  # the detection height (moc.tasks.scene)
    rgb = clean.render(pose, show_robot=False)
    truth_a, truth_b = footprint_box(clean, a, pose), footprint_box(clean, b, pose)
    assert 25 <= truth_b[0] - truth_a[2] <= 45  # really ~3 cm apart in the image
    boxes = propose_objects(rgb, reference_level=table_reference)
    assert len(boxes) == 2, [as_box(box) for box in boxes]
    for instance, truth in ((a, truth_a), (b, truth_b)):
        best = max(boxes, key=lambda box: iou(as_box(box), truth))
        assert_fits(best, truth, instance)


# ---------------------------------------------------------------- synthetic images


def grey_table(seed: int = 0) -> NDArray[np.uint8]:
    """A mid-grey, finely speckled synthetic table (luma texture only)."""
    rng = np.random.default_rng(seed)
    grey = 120.0 + rng.normal(0.0, 12.0, (H_PX, W_PX, 1))
    return np.clip(np.repeat(grey, 3, axis=2), 0, 255).astype(np.uint8)


def draw_rect(
    rgb: NDArray[np.uint8], box: Box, colour: tuple[int, int, int], thickness: int = -1
) -> None:
    cv2.rectangle(rgb, box[:2], (box[2] - 1, box[3] - 1), colour, thickness)


def test_synthetic_coloured_square_is_found_and_textured_grey_ignored() -> None:
    rgb = grey_table()
    reference = calibrate_reference_level(rgb)
    assert propose_objects(rgb, reference_level=reference) == []
    draw_rect(rgb, (300, 150, 360, 210), (200, 40, 40))
    (box,) = propose_objects(rgb, reference_level=reference)
    assert_fits(box, (300, 150, 360, 210), "square")


def test_nested_boxes_are_dropped() -> None:
    rgb = grey_table()
    reference = calibrate_reference_level(rgb)
    draw_rect(rgb, (200, 80, 440, 320), (30, 160, 40), thickness=4)  # outline ...
    draw_rect(rgb, (290, 170, 350, 230), (40, 40, 200))  # ... and a square inside it
    kept = propose_objects(rgb, reference_level=reference)
    assert [as_box(b) for b in kept] == [as_box(single_object(rgb, reference_level=reference))]
    assert_fits(kept[0], (200, 80, 440, 320), "outline")
    everything = propose_objects(
        rgb, reference_level=reference, config=ProposalConfig(drop_nested=False)
    )
    assert len(everything) == 2
    assert as_box(everything[1])[0] > as_box(everything[0])[0]  # largest first


def test_a_broken_outline_is_one_box_and_separate_squares_stay_two() -> None:
    """join_cells: pieces of one outline a few px apart join; objects further apart do not."""
    rgb = grey_table()
    reference = calibrate_reference_level(rgb)
    # One object's outline, broken at two corners by 22 px gaps (a two-tone rim, a highlight).
    draw_rect(rgb, (200, 100, 300, 104), (200, 40, 40))  # top edge
    draw_rect(rgb, (200, 104, 204, 200), (200, 40, 40))  # left edge
    draw_rect(rgb, (226, 196, 312, 200), (200, 40, 40))  # bottom edge, after a gap
    draw_rect(rgb, (308, 126, 312, 196), (200, 40, 40))  # right edge, after a gap
    # Two solid squares 40 px apart: separate objects.
    draw_rect(rgb, (400, 150, 450, 200), (40, 40, 200))
    draw_rect(rgb, (490, 150, 540, 200), (40, 160, 40))
    joined = propose_objects(rgb, reference_level=reference)
    assert len(joined) == 3
    assert_fits(joined[0], (200, 100, 312, 200), "broken outline")
    original = propose_objects(rgb, reference_level=reference, config=ProposalConfig(join_cells=0))
    # The original 4-connected rule splits the outline in two L-shaped pieces.
    assert len(original) == 4
    with pytest.raises(ConfigError, match="join_cells"):
        ProposalConfig(join_cells=-1)


def test_thin_and_small_components_are_rejected() -> None:
    rgb = grey_table()
    reference = calibrate_reference_level(rgb)
    draw_rect(rgb, (100, 100, 102, 102), (220, 30, 30))  # a dot: a 3 × 3-cell box
    draw_rect(rgb, (400, 60, 403, 61), (30, 30, 220))  # a tiny dash
    assert propose_objects(rgb, reference_level=reference) == []
    # A lower bar on size lets the dot through, which shows the rule is what rejected it.
    assert (
        len(
            propose_objects(
                rgb,
                reference_level=reference,
                config=ProposalConfig(min_area_cells=1, min_side_cells=1),
            )
        )
        >= 1
    )


def test_border_sides_and_reference_choices() -> None:
    shape = (H_PX, W_PX)
    assert border_sides(BoundingBox(x_px=0, y_px=10, width_px=20, height_px=20), shape) == ("left",)
    full = BoundingBox(x_px=0, y_px=0, width_px=W_PX, height_px=H_PX)
    assert border_sides(full, shape) == ("left", "top", "right", "bottom")
    inner = BoundingBox(x_px=5, y_px=5, width_px=100, height_px=100)
    assert border_sides(inner, shape) == ()
    rgb = grey_table()
    draw_rect(rgb, (300, 150, 360, 210), (200, 40, 40))
    draw_rect(rgb, (100, 100, 130, 130), (150, 110, 110))  # a faint second object
    reference = calibrate_reference_level(grey_table())
    assert len(propose_objects(rgb, reference_level=reference)) == 2
    # "image_max": thresholds follow the strongest edge, so the faint one drops out.
    relative = ProposalConfig(reference="image_max")
    assert len(propose_objects(rgb, reference_level=reference, config=relative)) == 1
    with pytest.raises(ConfigError, match="valid choices: fixed, image_max"):
        ProposalConfig(reference="median")
    with pytest.raises(ConfigError, match="uint8"):
        propose_objects(rgb.astype(np.float32))
    assert issubclass(NoObjectError, ProposalError)


def test_cell_energy_is_chroma_weighted() -> None:
    """Energy = |∇Cr|² + |∇Cb|² + luma_weight · |∇Y|²: a luma step counts a quarter."""
    luma = np.full((60, 60, 3), 100, np.uint8)
    luma[:, 30:] = 160  # grey step: ΔY = 60, no chroma
    chroma = np.full((60, 60, 3), 100, np.uint8)
    chroma[:, 30:] = (160, 70, 100)  # ΔY ≈ 0.3, ΔCr ≈ 42.6, ΔCb ≈ -0.2
    cfg = ProposalConfig()
    e_luma = float(cell_energy(luma, config=cfg).energy.max())
    e_chroma = float(cell_energy(chroma, config=cfg).energy.max())
    d_y, d_cr, d_cb = (
        0.299 * 60 - 0.587 * 30,
        0.5 * 60 + 0.418688 * 30,
        -0.168736 * 60 + 0.331264 * 30,
    )
    expected = (d_cr**2 + d_cb**2 + cfg.luma_weight * d_y**2) / (cfg.luma_weight * 60.0**2)
    assert e_chroma / e_luma == pytest.approx(expected, rel=0.03)
    assert e_chroma > 1.8 * e_luma
    # Energy scale: a ramp of 1 grey level per pixel gives 1 per pixel, 100 per cell (× weight).
    ramp = np.repeat(np.repeat(np.arange(60, dtype=np.uint8)[None, :, None], 60, 0), 3, 2)
    inner = cell_energy(ramp, config=cfg).energy[3:-3, 3:-3]
    assert np.allclose(inner, 100.0 * cfg.luma_weight, rtol=0.02)


@pytest.mark.slow
def test_detection_quality_on_procedural_objects(clean: Workcell, table_reference: float) -> None:
    """12 procedural objects one at a time: exactly one box, containing the footprint.

    (The report's 40-object numbers come from the same procedure over proc:0..39.)
    """
    rng = np.random.default_rng(0)
    pose = camera_down(*CENTRE_XY_M, CAMERA_Z_M)
    found, contained, ious = 0, 0, []
    for seed in range(12):
        instance = clean.add_object(
            f"proc:{seed}", x_m=CENTRE_XY_M[0], y_m=CENTRE_XY_M[1], yaw_rad=rng.uniform(-3, 3)
        )
        rgb = clean.render(pose, show_robot=False)
        truth = footprint_box(clean, instance, pose)
        boxes = propose_objects(rgb, reference_level=table_reference)
        clean.remove_object(instance)
        if len(boxes) != 1:
            continue
        got = as_box(boxes[0])
        ious.append(iou(got, truth))
        found += ious[-1] >= 0.5
        contained += (
            got[0] <= truth[0]
            and got[1] <= truth[1]
            and got[2] >= truth[2]
            and (got[3] >= truth[3])
        )
    assert len(ious) == 12  # every one gives exactly one box
    assert contained == 12
    assert found >= 10


def test_pieces_side_by_side_are_one_box_and_far_apart_are_not() -> None:
    from moc.model import BoundingBox
    from moc.perception.proposals import merged_if_one_cluster

    top = BoundingBox(x_px=335, y_px=80, width_px=110, height_px=125)
    bottom = BoundingBox(x_px=245, y_px=215, width_px=95, height_px=165)  # 10 px below
    union = merged_if_one_cluster([top, bottom], gap_px=30.0)
    assert union == BoundingBox(x_px=245, y_px=80, width_px=200, height_px=300)
    # A chain: each piece near the next is enough.
    third = BoundingBox(x_px=460, y_px=90, width_px=40, height_px=40)  # 15 px right of top
    assert merged_if_one_cluster([bottom, third, top], gap_px=30.0) is not None
    # Something 5 cm away is not a piece of the object.
    far = BoundingBox(x_px=40, y_px=20, width_px=50, height_px=50)
    assert merged_if_one_cluster([top, bottom, far], gap_px=30.0) is None
    assert merged_if_one_cluster([top, bottom], gap_px=5.0) is None
    assert merged_if_one_cluster([], gap_px=30.0) is None
