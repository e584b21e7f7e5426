"""Dense SIFT and colour-histogram features: shapes, determinism, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from moc.errors import ConfigError
from moc.perception.features import (
    SIFT_DIM,
    colour_histogram,
    dense_keypoints,
    dense_sift,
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
