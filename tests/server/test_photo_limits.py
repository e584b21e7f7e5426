"""Search by photo under load: photos are bounded from their headers and shrunk, described
outside the index's lock, and anonymous callers are rate limited; the limiters themselves."""

from __future__ import annotations

import threading

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from moc.server.examples import example_model, model_files, object_view
from moc.server.photo import PhotoLimits, decode_photo, jpeg_size
from moc.server.ratelimit import BusyError, MemoryBudget, RateLimiter, Slots
from tests.server.conftest import auth, token_for, upload_files
from tests.server.hostile_payloads import jpeg_header


def _jpeg(rgb: np.ndarray) -> bytes:
    ok, data = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert ok
    return bytes(data.tobytes())


def test_a_large_photo_is_decoded_small() -> None:
    big = np.random.default_rng(0).integers(0, 256, (3000, 2000, 3), dtype=np.uint8)
    data = _jpeg(big)
    assert jpeg_size(data) == (2000, 3000)
    rgb = decode_photo(data, PhotoLimits(side_px=640))
    assert max(rgb.shape[:2]) == 640 and rgb.shape[2] == 3
    assert decode_photo(_jpeg(object_view(1, 0.0, size_px=200))).shape == (200, 200, 3)


def test_a_photo_is_refused_from_its_header() -> None:
    with pytest.raises(Exception, match="over the 1048576-pixel limit"):
        decode_photo(jpeg_header(2000, 2000), PhotoLimits(max_pixels=1 << 20))
    with pytest.raises(Exception, match="no frame header"):
        decode_photo(b"\xff\xd8\xff\xe0\x00\x10" + b"\x00" * 14)


def test_photos_are_described_outside_the_index_lock(api: TestClient) -> None:
    token = token_for(api, "lab-a")
    upload_files(api, token, model_files(example_model(1)))
    photos = api.app.state.photos  # type: ignore[attr-defined]
    photos.refresh()
    described = threading.Event()
    real = photos.detector.describe

    def describe(rgb: np.ndarray, **kwargs: object) -> np.ndarray:
        described.set()
        return real(rgb)

    photos.detector.describe = describe
    with photos._lock:  # an index update in progress
        worker = threading.Thread(target=photos.query, args=(object_view(1, 30.0, size_px=64),))
        worker.start()
        assert described.wait(30), "the photo was not described while the index was locked"
    worker.join(30)


def test_anonymous_photo_searches_are_rate_limited_and_tokens_are_not(api: TestClient) -> None:
    token = token_for(api, "lab-a")
    photo = _jpeg(object_view(2, 0.0, size_px=64))
    statuses = [api.post("/api/v1/search/photo", content=photo).status_code for _ in range(12)]
    assert statuses[:10] == [200] * 10 and statuses[10] == 429
    limited = api.post("/api/v1/search/photo", content=photo)
    assert limited.status_code == 429 and int(limited.headers["retry-after"]) >= 1
    assert "without a token" in limited.json()["detail"]
    for _ in range(12):
        assert (
            api.post("/api/v1/search/photo", content=photo, headers=auth(token)).status_code == 200
        )


def test_the_limiters() -> None:
    bucket = RateLimiter(rate_per_s=2.0, burst=2)
    assert [bucket.wait_s("a", now=0.0) for _ in range(3)] == [0.0, 0.0, 0.5]
    assert bucket.wait_s("b", now=0.0) == 0.0  # another client has its own bucket
    assert bucket.wait_s("a", now=1.0) == 0.0  # refilled
    slots = Slots(1, wait_s=0.05, what="photo searches")
    with (
        slots.held(),
        pytest.raises(BusyError, match="busy with other photo searches"),
        slots.held(),
    ):
        pass
    budget = MemoryBudget(100)
    with budget.held(1000):  # larger than all of it: runs alone
        assert budget._free == 0
    assert budget._free == 100
