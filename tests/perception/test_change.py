"""What appeared on a busy table since it was seen bare, from a view slid across the table."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from moc.errors import NoObjectError, ObjectTouchesBorderError
from moc.perception.change import appeared_box, changed_mask

H, W = 400, 640


def _table(rng: np.random.Generator) -> np.ndarray:
    """A wood-like table larger than one view: streaks of grain and fine noise."""
    big_h, big_w = H + 80, W + 80
    grain = cv2.GaussianBlur(rng.normal(0.0, 40.0, (big_h, 1)), (1, 0), 1.0)
    grain = grain + cv2.GaussianBlur(rng.normal(0.0, 30.0, (big_h, big_w)), (0, 0), 1.5)
    rgb = np.stack([140 + grain, 90 + 0.7 * grain, 50 + 0.4 * grain], axis=2)
    return np.clip(rgb, 0, 255).astype(np.uint8)


def _view(table: np.ndarray, at_px: tuple[float, float]) -> np.ndarray:
    """The camera's view of the table with its corner at at_px (sub-pixel)."""
    matrix = np.array([[1.0, 0.0, -at_px[0]], [0.0, 1.0, -at_px[1]]])
    return np.asarray(cv2.warpAffine(table, matrix, (W, H), flags=cv2.INTER_LINEAR))


def test_an_object_as_busy_as_the_table_is_found_from_a_slid_view() -> None:
    rng = np.random.default_rng(3)
    table = _table(rng)
    bare = _view(table, (40.0, 40.0))
    # The robot moved the camera by (12, -7) px of table; its arm put it 1.6 px further.
    moved = table.copy()
    # An object on the table: a blue box printed with a grain as busy as the table's.
    grain = _table(np.random.default_rng(9))[:60, :90].astype(np.float64) - 100.0
    patch = np.clip(np.array([60.0, 90.0, 150.0]) + grain[..., :1], 0, 255)
    moved[250:310, 330:420] = patch.astype(np.uint8)
    seen = _view(moved, (40.0 + 12.0 + 1.6, 40.0 - 7.0 - 0.4))
    # The table slid by minus the camera's move in the image.
    change = changed_mask(bare, seen, shift_px=(-12.0, 7.0))
    box = appeared_box(change)
    expected = (330 - 40 - 13.6, 250 - 40 + 7.4)  # (x, y) of the block in the seen view
    assert abs(box.x_px - expected[0]) <= 3 and abs(box.y_px - expected[1]) <= 3
    assert abs(box.width_px - 90) <= 6 and abs(box.height_px - 60) <= 6
    # Nothing else changed: the table's texture left no crumbs behind.
    assert change.mask.sum() < 1.2 * 90 * 60


def test_nothing_appeared_and_a_cut_object_are_told_apart() -> None:
    rng = np.random.default_rng(4)
    table = _table(rng)
    bare = _view(table, (40.0, 40.0))
    same = _view(table, (40.0 + 5.0 + 0.8, 40.0))
    with pytest.raises(NoObjectError):
        appeared_box(changed_mask(bare, same, shift_px=(-5.0, 0.0)))
    moved = table.copy()
    moved[100:200, 40:120] = (30, 160, 60)  # green, at the view's left edge
    seen = _view(moved, (40.0, 40.0))
    with pytest.raises(ObjectTouchesBorderError) as caught:
        appeared_box(changed_mask(bare, seen))
    assert caught.value.sides == ("left",)
    # The robot's own fingers never count as changed, even where the images differ.
    fingers = np.ones((H, W), dtype=bool)
    fingers[:, :130] = False
    with pytest.raises(NoObjectError):
        appeared_box(changed_mask(bare, seen, valid_mask=fingers))
