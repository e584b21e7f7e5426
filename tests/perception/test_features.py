"""Dense SIFT, colour and chroma histograms and outline descriptors: shapes, values, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from moc.errors import ConfigError
from moc.perception.features import (
    RADIAL_BINS,
    RADIAL_MAX_M,
    SIFT_DIM,
    chroma_histogram,
    colour_histogram,
    dense_keypoints,
    dense_sift,
    masked_centres,
    object_mask,
    radial_histogram,
    width_profile,
)


def _image(seed: int, h: int = 60, w: int = 80) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def test_dense_grid_follows_size_and_stride() -> None:
    kps = dense_keypoints(60, 80)
    # Centres from 5 to W - 5 (H - 5) every 5 px: 15 columns × 11 rows.
    assert len(kps) == 15 * 11
    assert {k.size for k in kps} == {10.0}
    xs = sorted({k.pt[0] for k in kps})
    assert xs[0] == 5.0 and xs[-1] == 75.0 and np.allclose(np.diff(xs), 5.0)


def test_dense_sift_shape_dtype_and_determinism() -> None:
    rgb = _image(0)
    a, b = dense_sift(rgb), dense_sift(rgb.copy())
    assert a.shape == (15 * 11, SIFT_DIM) and a.dtype == np.float32
    assert np.array_equal(a, b)
    assert float(a.max()) > 0.0
    assert not np.array_equal(a, dense_sift(_image(1)))


def test_dense_sift_tiny_image_has_no_descriptors() -> None:
    assert dense_sift(_image(0, 8, 8)).shape == (0, SIFT_DIM)


def test_colour_histogram_sums_to_one_and_separates_colours() -> None:
    red = np.zeros((20, 20, 3), np.uint8)
    red[..., 0] = 220
    blue = np.zeros((20, 20, 3), np.uint8)
    blue[..., 2] = 220
    h_red, h_blue = colour_histogram(red), colour_histogram(blue)
    assert h_red.shape == (256,) and h_red.dtype == np.float32
    assert h_red.sum() == pytest.approx(1.0)
    assert np.count_nonzero(h_red) == 1 and int(np.argmax(h_red)) != int(np.argmax(h_blue))


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((10, 10), np.uint8),
        np.zeros((10, 10, 3), np.float32),
        np.zeros((0, 5, 3), np.uint8),
    ],
)
def test_bad_images_are_rejected(bad: np.ndarray) -> None:
    with pytest.raises(ConfigError):
        dense_sift(bad)
    with pytest.raises(ConfigError):
        colour_histogram(bad)


def _on_table(seed: int, size: int = 120) -> np.ndarray:
    """A grey, finely speckled (luma-only) table like moc's, as the proposals see it."""
    rng = np.random.default_rng(seed)
    grey = 120.0 + rng.normal(0.0, 12.0, (size, size, 1))
    return np.clip(np.repeat(grey, 3, axis=2), 0, 255).astype(np.uint8)


def test_object_mask_covers_the_object_and_leaves_out_the_table() -> None:
    rgb = _on_table(0)
    rgb[40:80, 30:90] = (200, 40, 40)  # a plain red face: no gradient inside its outline
    mask = object_mask(rgb)
    assert mask.shape == rgb.shape[:2] and mask.dtype == bool
    assert mask[40:80, 30:90].all()  # the interior is filled, not just the outline
    far = np.ones_like(mask)
    far[25:95, 15:105] = False  # more than 15 px from the object
    assert not mask[far].any()
    # A bare table (or a crop too small to judge) gives no usable mask: everything counts.
    assert object_mask(_on_table(1)).all()
    assert object_mask(rgb[:6, :6]).all()


def test_masked_sift_and_colour_count_only_the_object() -> None:
    rgb = _on_table(0)
    rgb[40:80, 30:90] = (200, 40, 40)
    mask = object_mask(rgb)
    everything = masked_centres(120, 120)
    inside = masked_centres(120, 120, mask=mask)
    assert 8 <= len(inside) < len(everything)
    assert all(mask[int(y), int(x)] for x, y in inside)
    assert dense_sift(rgb, mask=mask).shape == (len(inside), SIFT_DIM)
    # The masked histogram is mostly the object's red (the rest: the mask's few-px rim of
    # table); the whole crop's is mostly grey table.
    red = colour_histogram(np.ascontiguousarray(rgb[40:80, 30:90]))  # one-hot
    masked_red = float(colour_histogram(rgb, mask=mask) @ red)
    whole_red = float(colour_histogram(rgb) @ red)
    assert whole_red == pytest.approx(40 * 60 / 120**2, abs=0.01)
    assert masked_red > 2.4 * whole_red
    # A keypoint cap widens the grid of a large crop instead of describing every point.
    capped = masked_centres(400, 400, max_keypoints=300)
    assert 200 < len(capped) <= 300 < len(masked_centres(400, 400))
    assert dense_sift(_image(0, 400, 400), max_keypoints=300).shape == (len(capped), SIFT_DIM)
    with pytest.raises(ConfigError, match="mask must be"):
        dense_sift(rgb, mask=mask[:-1])


def test_rg_histogram_ignores_brightness_unlike_crcb() -> None:
    rgb = _image(3)
    rgb[:30] = (180, 90, 40)
    dim = (rgb.astype(np.float32) * 0.6).astype(np.uint8)  # the same scene, 40% less light
    for space, least in (("rg", 0.9), ("crcb", 0.0)):
        a = np.sqrt(colour_histogram(rgb, space=space))
        b = np.sqrt(colour_histogram(dim, space=space))
        assert float(a @ b) > least, space  # Hellinger similarity of the two histograms
    rg_same = float(np.sqrt(colour_histogram(rgb)) @ np.sqrt(colour_histogram(dim)))
    crcb_same = float(
        np.sqrt(colour_histogram(rgb, space="crcb")) @ np.sqrt(colour_histogram(dim, space="crcb"))
    )
    assert rg_same > crcb_same
    with pytest.raises(ConfigError, match="valid choices: rg, crcb"):
        colour_histogram(rgb, space="hsv")


def test_soft_colour_cells_share_a_colour_between_neighbours() -> None:
    # r = 0.44 lies 0.08 cells past a cell centre of a 24-cell axis over [0, 0.75).
    rgb = np.zeros((10, 10, 3), np.uint8)
    rgb[:] = (110, 70, 70)  # r = 111 / 253, g = 71 / 253 (+1 per channel)
    hard = colour_histogram(rgb, bins=24)
    soft = colour_histogram(rgb, bins=24, soft=True)
    assert hard.shape == soft.shape == (576,)
    assert soft.sum() == pytest.approx(1.0) and np.count_nonzero(hard) == 1
    # The soft histogram puts most weight in the hard cell and the rest in its neighbours.
    assert int(np.argmax(soft)) == int(np.argmax(hard))
    assert 1 < np.count_nonzero(soft) <= 4
    # A slightly different red moves the hard cell but barely the soft histogram.
    shifted = rgb.copy()
    shifted[:] = (113, 70, 70)
    assert float(np.sqrt(soft) @ np.sqrt(colour_histogram(shifted, bins=24, soft=True))) > 0.95
    with pytest.raises(ConfigError, match="bins must be in"):
        colour_histogram(rgb, bins=0)


def test_chroma_separates_white_from_cream_and_ignores_the_table() -> None:
    white = np.full((20, 20, 3), 235, np.uint8)
    cream = white.copy()
    cream[:] = (240, 225, 185)
    grey = np.full((20, 20, 3), 120, np.uint8)
    h_white, h_cream = chroma_histogram(white), chroma_histogram(cream)
    assert h_white.shape == (16,) and h_white.sum() == pytest.approx(1.0)
    assert int(np.argmax(h_white)) == 0 and int(np.argmax(h_cream)) >= 3
    # White and grey have the same (zero) chroma; the mask keeps only the object's pixels.
    assert float(h_white @ chroma_histogram(grey)) == pytest.approx(1.0)
    scene = grey.copy()
    scene[5:15, 5:15] = (240, 225, 185)
    mask = np.zeros((20, 20), bool)
    mask[5:15, 5:15] = True
    assert float(chroma_histogram(scene, mask=mask) @ h_cream) == pytest.approx(1.0)
    with pytest.raises(ConfigError, match="mask must be"):
        chroma_histogram(scene, mask=mask[:-1])


def _spoon_mask(turn_deg: float) -> np.ndarray:
    """A 10 px wide handle 100 px long with a 30 px wide oval head, turned by turn_deg."""
    import cv2

    mask = np.zeros((200, 200), np.uint8)
    cv2.rectangle(mask, (40, 95), (140, 104), 1, -1)
    cv2.ellipse(mask, (150, 100), (20, 15), 0, 0, 360, 1, -1)
    turn = cv2.getRotationMatrix2D((100, 100), turn_deg, 1.0)
    return cv2.warpAffine(mask, turn, (200, 200), flags=cv2.INTER_NEAREST) > 0


def test_width_profile_reads_an_outline_from_its_heavier_end_at_any_turn() -> None:
    profile = width_profile(_spoon_mask(0.0))
    assert profile.shape == (16,)
    # The head (~30 px wide) comes first, the 10 px handle after it, whichever way it lies.
    assert profile[1:4].mean() == pytest.approx(28.0, abs=4.0)
    assert profile[8:15] == pytest.approx(np.full(7, 10.0), abs=1.5)
    for turn in (37.0, 180.0, 250.0):
        np.testing.assert_allclose(width_profile(_spoon_mask(turn)), profile, atol=3.0)
    assert not width_profile(np.zeros((5, 5), bool)).any()
    with pytest.raises(ConfigError, match="bins must be >= 2"):
        width_profile(_spoon_mask(0.0), bins=1)


def test_radial_histogram_of_a_disc_grows_with_the_area_in_metres() -> None:
    import cv2

    disc = np.zeros((120, 120), np.uint8)
    cv2.circle(disc, (60, 60), 40, 1, -1)
    # 40 px at 1 mm a pixel: a disc of radius 40 mm. Bins are RADIAL_MAX_M / RADIAL_BINS wide.
    hist = radial_histogram(disc > 0, 0.001)
    assert hist.shape == (RADIAL_BINS,) and hist.sum() == pytest.approx(1.0)
    edge = int(0.040 / (RADIAL_MAX_M / RADIAL_BINS))  # the bin holding the rim
    assert not hist[edge + 1 :].any() and hist[: edge + 1].all()
    # A ring's share grows with its radius: area 2 pi r dr.
    assert hist[1] < hist[3] < hist[5]
    # The same disc seen at twice the metres per pixel is twice as large.
    assert int(np.nonzero(radial_histogram(disc > 0, 0.002))[0].max()) > edge + 3
    with pytest.raises(ConfigError, match="metres_per_px"):
        radial_histogram(disc > 0, -1.0)
