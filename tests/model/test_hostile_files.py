"""Hostile model files: each attack is built in code and refused, cheaply, with a ModelFormatError.

Every attack here is small on disk and would cost the reader seconds, gigabytes or a non-moc
exception without its limit. Time is compared only loosely; the tests check behaviour (the
decoder never runs, memory stays small) instead.
"""

from __future__ import annotations

import io
import math
import random
import struct
import time
import tracemalloc
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from datetime import datetime
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import yaml

from moc.errors import ConfigError, ModelFormatError
from moc.model import (
    DetectorCache,
    GraspProposal,
    ObjectModel,
    PhaseTime,
    read_model,
    read_model_files,
    validate_model,
    write_model,
)
from moc.model import files as mf
from moc.model.fields import dump_yaml, load_yaml
from moc.model.limits import DEFAULT_LIMITS, ModelLimits
from moc.server.examples import example_model, model_files

MIB = 1024 * 1024


# --- building models and attacks ---------------------------------------------------------------


def _model() -> ObjectModel:
    """A small valid model with every section: 4 crops, depth with points, a detector cache."""
    base = example_model(1, attempts=2, model_id="0b7e3a52-54c4-4c58-9f5e-2f4d6a1c9e01")
    rng = np.random.default_rng(7)
    assert base.depth is not None
    depth = replace(base.depth, pointcloud_m=rng.normal(0, 0.05, (100, 3)).astype(np.float32))
    detector = DetectorCache(
        arrays={
            "bow": rng.random((4, 16)).astype(np.float32),
            "counts": rng.integers(0, 9, (4, 8)).astype(np.int64),
        },
        params={"vocabulary": 16},
    )
    metadata = replace(base.metadata, attributes={"colour": "red", "sizes": [1, 2.5]})
    return replace(base, metadata=metadata, depth=depth, detector=detector)


@pytest.fixture(scope="module")
def files() -> dict[str, bytes]:
    return model_files(_model())


def _with(files: dict[str, bytes], changed: dict[str, bytes]) -> dict[str, bytes]:
    """files with some replaced (relative path -> new bytes) and the index updated to match.

    A changed model.yaml is taken as it is (it does not index itself).
    """
    out = {**files, **changed}
    if "model.yaml" in changed:
        return out
    top = yaml.load(out["model.yaml"], Loader=yaml.CSafeLoader)
    for rel, data in changed.items():
        top["files"][rel] = {"sha256": mf.sha256_hex(data), "size_bytes": len(data)}
    out["model.yaml"] = _dump(top)
    return out


def _edit(files: dict[str, bytes], rel: str, edit: Callable[[Any], None]) -> dict[str, bytes]:
    """files with the YAML file rel edited (and the index updated unless it is model.yaml)."""
    data = yaml.load(files[rel], Loader=yaml.CSafeLoader)
    edit(data)
    return _with(files, {rel: _dump(data)})


def _dump(data: Any) -> bytes:
    return yaml.dump(data, Dumper=yaml.CSafeDumper, sort_keys=False).encode()


def _refused(files: dict[str, bytes], limits: ModelLimits | None = None) -> str:
    with pytest.raises(ModelFormatError) as info:
        read_model_files(files, limits=limits)
    return str(info.value)


@contextmanager
def _bounded(max_mib: float, max_s: float = 2.0) -> Iterator[None]:
    """Assert the block allocates at most max_mib (Python and numpy) and is quick."""
    tracemalloc.start()
    start = time.perf_counter()
    try:
        yield
    finally:
        elapsed = time.perf_counter() - start
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert peak < max_mib * MIB, f"peak {peak / MIB:.1f} MiB"
    assert elapsed < max_s, f"took {elapsed:.2f} s"


def _chunk(kind: bytes, payload: bytes) -> bytes:
    return (
        struct.pack(">I", len(payload))
        + kind
        + payload
        + struct.pack(">I", zlib.crc32(kind + payload))
    )


def _png(width: int, height: int, depth: int = 8, colour: int = 2, idat: bytes = b"") -> bytes:
    """A PNG of the given header whose pixel data is idat (none: a header-only bomb)."""
    header = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0)
    body = _chunk(b"IDAT", idat) if idat else b""
    return mf.PNG_SIGNATURE + _chunk(b"IHDR", header) + body + _chunk(b"IEND", b"")


def _npy_header(descr: str, shape: str, fortran: bool = False) -> bytes:
    text = f"{{'descr': {descr}, 'fortran_order': {fortran}, 'shape': {shape}, }}"
    text = text.ljust(118) + "\n"
    return b"\x93NUMPY\x01\x00" + len(text).to_bytes(2, "little") + text.encode()


def _ply(count: int, body: bytes, fmt: str = "ascii") -> bytes:
    header = (
        f"ply\nformat {fmt} 1.0\nelement vertex {count}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    return header.encode() + body


# --- the defaults accept real models; limits can be set ----------------------------------------


def test_default_limits_accept_a_real_model(files: dict[str, bytes], tmp_path: Path) -> None:
    model = _model()
    assert read_model_files(files) == model
    folder = write_model(model, tmp_path / "m")
    assert read_model(folder, limits=DEFAULT_LIMITS) == model
    assert validate_model(folder).file_count == len(files)


def test_default_limits_accept_a_basic_scan_sized_model() -> None:
    """144 crops, as a basic scan takes, are far inside every default bound."""
    model = example_model(2, views=144)
    assert read_model_files(model_files(model)) == model


def test_the_writer_never_emits_aliases() -> None:
    shared = {"a": [1, 2]}
    text = dump_yaml({"x": shared, "y": shared, "z": [shared, shared]})
    events = list(yaml.parse(text))
    assert not any(isinstance(e, yaml.AliasEvent) for e in events)
    assert not any(getattr(e, "anchor", None) for e in events)
    assert load_yaml("x.yaml", text).data == {"x": shared, "y": shared, "z": [shared, shared]}


def test_limits_can_be_lowered_and_raised(files: dict[str, bytes]) -> None:
    # The crops are 48x48 = 2304 pixels.
    low = ModelLimits(max_image_pixels=2303)
    assert _refused(files, low) == (
        "crops/000.png: PNG is 48x48 px (2304 pixels), over the 2303-pixel limit"
    )
    assert read_model_files(files, limits=ModelLimits(max_image_pixels=2304)) == _model()
    assert "over the 3-file limit" in _refused(files, ModelLimits(max_files=3))
    # A bound raised past the default lets through what the default refuses.
    big = _edit(files, "model.yaml", lambda top: top["attributes"].update(n=list(range(2000))))
    tight = ModelLimits(max_yaml_nodes=1000)
    assert "over the 1000-node limit" in _refused(big, tight)
    assert read_model_files(big, limits=replace(tight, max_yaml_nodes=4000)) is not None


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "10"])
def test_limits_must_be_positive_integers(bad: Any) -> None:
    with pytest.raises(ConfigError, match="max_points must be an integer >= 1"):
        ModelLimits(max_points=bad)


# --- file count --------------------------------------------------------------------------------


def test_too_many_files_are_refused_before_any_is_read(
    files: dict[str, bytes], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = write_model(_model(), tmp_path / "m")

    def no_reading(self: Path) -> bytes:
        raise AssertionError(f"{self} was read")

    monkeypatch.setattr(Path, "read_bytes", no_reading)
    limits = ModelLimits(max_files=5)
    with pytest.raises(ModelFormatError, match="more than 5 files or folders, over the 5-file"):
        read_model(folder, limits=limits)
    with pytest.raises(ModelFormatError, match="over the 5-file limit"):
        validate_model(folder, limits=limits)
    message = _refused(files, limits)
    assert message == f"the files: {len(files)} files, over the 5-file limit of a model"


def test_an_index_listing_too_many_files_is_refused(files: dict[str, bytes]) -> None:
    def edit(top: Any) -> None:
        top["files"].update({f"x/{i}": {"sha256": "0" * 64, "size_bytes": 1} for i in range(5000)})

    big = _edit(files, "model.yaml", edit)
    count = len(files) + 5000  # the listed files, the 5000 more and model.yaml
    assert _refused(big) == (
        f"model.yaml: field 'files': {count} files, over the 4096-file limit of a model"
    )


NODES = DEFAULT_LIMITS.max_yaml_nodes


# --- YAML --------------------------------------------------------------------------------------


def _laughs(levels: int = 7, width: int = 10) -> bytes:
    """The billion laughs: each level a list of `width` aliases of the level below."""
    lines = ["a0: &a0 [" + ", ".join(["lol"] * width) + "]"]
    for i in range(1, levels + 1):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    return ("\n".join(lines) + "\n").encode()


def test_the_billion_laughs_is_refused_in_milliseconds() -> None:
    bomb = _laughs()
    assert len(bomb) < 500  # 10^7 nodes once expanded
    with _bounded(max_mib=2, max_s=0.5), pytest.raises(ModelFormatError) as info:
        load_yaml("crops/crops.yaml", bomb)
    assert str(info.value).startswith(
        f"crops/crops.yaml: YAML document has more than {NODES} nodes (aliases expanded) at line"
    )
    assert str(info.value).endswith(f"over the {NODES}-node limit")


def test_the_billion_laughs_in_a_model_is_refused(files: dict[str, bytes]) -> None:
    bomb = (
        files["crops/crops.yaml"]
        + b"laughs:\n"
        + b"".join(b"  " + line + b"\n" for line in _laughs().splitlines())
    )
    with _bounded(max_mib=8):
        message = _refused(_with(files, {"crops/crops.yaml": bomb}))
    assert message.startswith(f"crops/crops.yaml: YAML document has more than {NODES} nodes")


def test_nodes_are_counted_with_aliases_expanded() -> None:
    # 17 nodes as written; 1 + (1 + 10) + (1 + 1 + 3 * 10) = 44 once expanded.
    text = b"a: &x [1, 2, 3, 4, 5, 6, 7, 8, 9]\nb: [*x, *x, *x]\n"
    assert load_yaml("x.yaml", text, ModelLimits(max_yaml_nodes=44)).data["b"][2][8] == 9
    with pytest.raises(ModelFormatError, match=r"more than 43 nodes .* over the 43-node limit"):
        load_yaml("x.yaml", text, ModelLimits(max_yaml_nodes=43))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (b"a: " + b"[" * 500 + b"]" * 500, "YAML nesting is deeper than 64 levels at line 1"),
        (b"a: " + b"[" * 5000 + b"]" * 5000, "exceeded maximum nesting depth"),  # libyaml's own
        (
            b"a:\n" + b"".join(b"  " * i + b"- \n" for i in range(1, 80)),
            "YAML nesting is deeper than 64 levels at line 65",
        ),
        (b"a: &x [1, *x]\n", "YAML alias *x at line 1, column 11 refers to an anchor that is not"),
        (b"a: &x {b: [*x]}\n", "(a self-referencing alias)"),
        (b"a: *nowhere\n", "YAML alias *nowhere at line 1, column 4 refers to an anchor"),
        (b"a: &x 1\nb: [" + b", ".join([b"*x"] * 101) + b"]\n", "over the 100-alias limit"),
        (b"a: 1\n---\nb: 2\n", "YAML holds more than one document at line 2"),
        (b"a: 2025-13-45\n", "invalid YAML: a value cannot be read (month must be in 1..12)"),
        (b"a: 2025-01-01 00:00:00 +99:00\n", "invalid YAML: a value cannot be read (offset"),
        (b"a: " + b"7" * 5000 + b"\n", "invalid YAML: a value cannot be read (Exceeds the limit"),
        (b"a: [unclosed\n", "invalid YAML at line 2, column 1"),
        (b"\xff\xfe", "not UTF-8 text"),
    ],
    ids=[
        "deep-flow",
        "deep-flow-5000",
        "deep-block",
        "self-alias",
        "self-alias-map",
        "undefined-alias",
        "many-aliases",
        "two-documents",
        "month-13",
        "offset-99h",
        "5000-digit-int",
        "syntax",
        "not-utf8",
    ],
)
def test_hostile_yaml_is_refused(text: bytes, message: str) -> None:
    with _bounded(max_mib=4), pytest.raises(ModelFormatError) as info:
        load_yaml("grasps.yaml", text)
    assert str(info.value).startswith("grasps.yaml: ")
    assert message in str(info.value)


def test_a_yaml_file_over_the_byte_limit_is_refused_unparsed(files: dict[str, bytes]) -> None:
    limits = ModelLimits(max_yaml_bytes=len(files["model.yaml"]) - 1)
    assert _refused(files, limits) == (
        f"model.yaml: YAML file is {len(files['model.yaml'])} bytes, over the "
        f"{limits.max_yaml_bytes}-byte limit"
    )


def test_a_few_small_aliases_are_still_read() -> None:
    assert load_yaml("x.yaml", b"a: &x [1, 2]\nb: *x\n").data == {"a": [1, 2], "b": [1, 2]}


# --- PNG ---------------------------------------------------------------------------------------


@pytest.fixture
def no_png_decoding(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_: object) -> None:
        raise AssertionError("the PNG was decoded")

    monkeypatch.setattr(mf.cv2, "imdecode", refuse)


@pytest.mark.usefixtures("no_png_decoding")
@pytest.mark.parametrize(
    ("png", "message"),
    [
        (
            _png(8192, 8192),
            "crops/000.png: PNG is 8192x8192 px (67108864 pixels), over the 4194304-pixel limit",
        ),
        (_png(100_000, 16), "crops/000.png: PNG is 100000x16 px, over the 8192 px side limit"),
        (_png(0, 16), "crops/000.png: PNG is 0x16 px; both sides must be >= 1"),
        (
            _png(2048, 2048, depth=16, colour=6),
            "crops/000.png: expected an 8-bit RGB PNG (bit depth 8, colour type 2), got bit "
            "depth 16, colour type 6 (RGBA)",
        ),
        (
            _png(48, 48, colour=3),
            "crops/000.png: expected an 8-bit RGB PNG (bit depth 8, colour type 2), got bit "
            "depth 8, colour type 3 (palette)",
        ),
        (mf.PNG_SIGNATURE + bytes(40), "crops/000.png: PNG has no IHDR header"),
    ],
    ids=["8192-squared", "wide", "zero", "16-bit-rgba", "palette", "no-ihdr"],
)
def test_png_headers_are_checked_before_decoding(
    files: dict[str, bytes], png: bytes, message: str
) -> None:
    # crops/000.png is the first image the reader decodes.
    assert _refused(_with(files, {"crops/000.png": png})) == message


def test_a_real_16_bit_rgba_png_is_refused(files: dict[str, bytes]) -> None:
    ok, buf = cv2.imencode(".png", np.zeros((48, 48, 4), dtype=np.uint16))
    assert ok
    message = _refused(_with(files, {"crops/003.png": buf.tobytes()}))
    assert message.endswith("got bit depth 16, colour type 6 (RGBA)")


def test_a_greyscale_heightmap_picture_must_be_greyscale(files: dict[str, bytes]) -> None:
    rgb = mf.encode_png(np.zeros((7, 7, 3), dtype=np.uint8))
    message = _refused(_with(files, {"depth/heightmap.png": rgb}))
    assert message.startswith("depth/heightmap.png: expected an 8-bit greyscale PNG")


def test_compressed_data_past_the_image_is_not_inflated(files: dict[str, bytes]) -> None:
    """libpng inflates every IDAT byte: 48x48 px followed by 64 MiB of zeros in ~64 KB."""
    rows = (b"\x00" + bytes(48 * 3)) * 48
    squeeze = zlib.compressobj(9)
    idat = squeeze.compress(rows + bytes(64 * MIB)) + squeeze.flush()
    assert len(idat) < 100_000
    bomb = _png(48, 48, idat=idat)
    with _bounded(max_mib=16, max_s=1.0):
        message = _refused(_with(files, {"crops/003.png": bomb}))
    assert message == (
        "crops/003.png: PNG pixel data inflates to more than the 14944 bytes a 48x48 px "
        "image can take"
    )


def test_the_model_pixel_budget_is_charged_before_decoding(files: dict[str, bytes]) -> None:
    # Crops are 48x48 (2304 px), decoded first: the fourth takes the model past 3 crops.
    limits = ModelLimits(max_model_pixels=3 * 2304 + 1)
    assert _refused(files, limits) == (
        "crops/003.png: its 2304 pixels take the model's images to 9216 pixels, over the "
        "6913-pixel limit of a model"
    )
    assert read_model_files(files, limits=ModelLimits(max_model_pixels=4 * 2304 + 2 * 1024 + 49))


def test_four_8192_squared_crops_are_refused_cheaply(files: dict[str, bytes]) -> None:
    """Real 8192x8192 PNGs of ~200 KB each: refused from their headers, never decoded."""
    ok, buf = cv2.imencode(".png", np.zeros((8192, 8192, 3), dtype=np.uint8))
    assert ok and len(buf) < 1 * MIB
    png = buf.tobytes()
    bombs = {f"crops/00{i}.png": png for i in range(4)}
    with _bounded(max_mib=8):
        message = _refused(_with(files, bombs))
    assert message == (
        "crops/000.png: PNG is 8192x8192 px (67108864 pixels), over the 4194304-pixel limit"
    )


# --- NPY ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("npy", "message"),
    [
        (
            _npy_header("'<f4'", "(100000000000,)"),
            "detector/bow.npy: .npy array of shape [100000000000] and dtype float32 is "
            f"400000000000 bytes, over the {DEFAULT_LIMITS.max_array_bytes}-byte limit",
        ),
        (
            _npy_header("'<f4'", "(4, 16)") + bytes(10),
            "detector/bow.npy: .npy header declares 256 bytes of data (shape [4, 16], dtype "
            "float32) but 10 bytes follow it",
        ),
        (
            _npy_header("'|O'", "(2,)") + bytes(16),
            "detector/bow.npy: not a loadable .npy array (dtype object is an object",
        ),
        (
            _npy_header("[('a', '<f4')]", "(4,)") + bytes(16),
            "not a loadable .npy array (dtype [('a', '<f4')] is an object, structured or subarray",
        ),
        (
            _npy_header("('<f4', (100000000000,))", "(1,)"),
            "detector/bow.npy: not a loadable .npy array (",
        ),
        (_npy_header("'<M8[s]'", "(4,)") + bytes(32), "(dtype datetime64[s] is not numeric)"),
        (_npy_header("'<f4'", "(-4,)"), "not a loadable .npy array (negative shape (-4,))"),
        (b"\x93NUMPY\x03\x00" + bytes(60), "not a loadable .npy array ("),
        (b"\x93NUMPY\x01\x00\xff\xff{'descr'", "not a loadable .npy array ("),
        (b"not an npy", "not a loadable .npy array ("),
    ],
    ids=[
        "1e11-elements",
        "truncated",
        "object",
        "structured",
        "subarray",
        "datetime",
        "negative",
        "version-3",
        "short-header",
        "garbage",
    ],
)
def test_npy_headers_are_checked_before_reading(
    files: dict[str, bytes], npy: bytes, message: str
) -> None:
    with _bounded(max_mib=4):
        refused = _refused(_with(files, {"detector/bow.npy": npy}))
    assert refused.startswith(message) or message in refused


def test_a_fortran_order_array_is_read_in_its_order() -> None:
    array = np.arange(12, dtype="<f4").reshape(3, 4)
    buf = io.BytesIO()
    np.save(buf, np.asfortranarray(array))
    back = mf.decode_npy(buf.getvalue(), "x.npy", dtype="<f4", ndim=2)
    assert np.array_equal(back, array) and back.flags.writeable and back.flags.owndata


def test_the_model_array_budget(files: dict[str, bytes]) -> None:
    # Arrays are read in order: heightmap 7x7 f4 (196 B), bow 4x16 f4 (256 B), counts 4x8 i8.
    limits = ModelLimits(max_model_array_bytes=196 + 256 + 255)
    assert _refused(files, limits) == (
        "detector/counts.npy: its 256 bytes take the model's arrays to 708 bytes, over the "
        "707-byte limit of a model"
    )
    one = ModelLimits(max_array_bytes=255)
    assert _refused(files, one).startswith("detector/bow.npy: .npy array of shape [4, 16]")


@pytest.mark.parametrize(
    "dtype",
    ["(100000000000,)f4", "f3", "i3", "b2", "<U4", "O", "S10", "V8", "M8", "float32 ", "f4,f4"],
)
def test_detector_dtypes_must_be_plain_numeric(files: dict[str, bytes], dtype: str) -> None:
    def edit(spec: Any) -> None:
        spec["arrays"]["bow"]["dtype"] = dtype

    message = _refused(_edit(files, "detector/detector.yaml", edit))
    assert message.startswith(
        "detector/detector.yaml: field 'arrays.bow.dtype' must be a numeric dtype: [<>|=]"
    )
    assert "'<f4'" in message and "float32" in message


@pytest.mark.parametrize("dtype", ["float32", "<f4", "=f4", "f4"])
def test_detector_dtype_spellings_that_are_accepted(files: dict[str, bytes], dtype: str) -> None:
    def edit(spec: Any) -> None:
        spec["arrays"]["bow"]["dtype"] = dtype

    model = read_model_files(_edit(files, "detector/detector.yaml", edit))
    assert model.detector is not None and model.detector.arrays["bow"].dtype == np.float32


# --- PLY ---------------------------------------------------------------------------------------


def test_ply_limits(files: dict[str, bytes]) -> None:
    ply = files["depth/pointcloud.ply"]
    assert _refused(files, ModelLimits(max_ply_bytes=len(ply) - 1)) == (
        f"depth/pointcloud.ply: PLY file is {len(ply)} bytes, over the {len(ply) - 1}-byte limit"
    )
    assert _refused(files, ModelLimits(max_points=99)) == (
        "depth/pointcloud.ply: PLY declares 100 points, over the 99-point limit"
    )
    huge = _ply(10**12, b"1 2 3\n", fmt="binary_little_endian")
    assert _refused(_with(files, {"depth/pointcloud.ply": huge})) == (
        "depth/pointcloud.ply: PLY declares 1000000000000 points, over the 4000000-point limit"
    )


def test_an_ascii_body_longer_than_its_points_allow_is_refused_unparsed() -> None:
    padded = _ply(1, b" " * 100_000 + b"1 2 3\n")
    with pytest.raises(ModelFormatError, match="ASCII body is 100006 bytes, more than the 4240"):
        mf.decode_ply(padded, "depth/pointcloud.ply")


def test_an_ascii_cloud_is_parsed_without_a_list_of_tokens() -> None:
    rng = np.random.default_rng(3)
    points = rng.normal(0, 0.1, (50_000, 3)).astype(np.float32)
    body = "\n".join(f"{x!r} {y!r} {z!r}" for x, y, z in points.tolist()).encode()
    ply = _ply(len(points), body)
    assert len(ply) > 2.5 * MIB
    # A copy of the 3 MiB body and the 0.6 MiB result; a list of the 150 000 tokens would be
    # ~9 MiB more. (tracemalloc slows loadtxt's line reading a lot, hence the loose time.)
    with _bounded(max_mib=6, max_s=20):
        back = mf.decode_ply(ply, "depth/pointcloud.ply")
    assert np.array_equal(back, points)


@pytest.mark.parametrize(
    ("body", "count", "message"),
    [
        (b"1 2 x\n", 1, "PLY ASCII body holds non-numbers"),
        (b"1 2 3\x00 4 5 6\n", 2, "PLY ASCII body holds non-numbers"),
        (b"1 2 3 4\n", 1, "PLY body has 4 numbers, expected 3"),
        (b"1.0.0 2 3\n", 1, "PLY ASCII body holds non-numbers"),
    ],
)
def test_bad_ascii_bodies(body: bytes, count: int, message: str) -> None:
    with pytest.raises(ModelFormatError, match=message):
        mf.decode_ply(_ply(count, body), "depth/pointcloud.ply")


@pytest.mark.parametrize("body", [b"", b"\n", b" \r\n"])
def test_an_empty_ascii_cloud_is_read(body: bytes) -> None:
    assert mf.decode_ply(_ply(0, body), "depth/pointcloud.ply").shape == (0, 3)


# --- numeric ranges, timestamps, text ----------------------------------------------------------


def _set(path: str, value: object) -> Callable[[Any], None]:
    """An edit setting the dotted/indexed path (e.g. 'proposals.0.x_m') to value."""

    def edit(data: Any) -> None:
        *parents, last = path.split(".")
        for part in parents:
            data = data[int(part)] if part.isdigit() else data[part]
        data[int(last) if last.isdigit() else last] = value

    return edit


def _set_index_entry(rel: str, key: str, value: object) -> Callable[[Any], None]:
    def edit(top: Any) -> None:
        top["files"][rel][key] = value

    return edit


RANGES = [
    (
        "model.yaml",
        "phases.scan.robot_time_s",
        1.0e308,
        "'phases.scan.robot_time_s' must be <= 31536000.0",
    ),
    ("model.yaml", "phases.scan.human_time_s", -1.0, "'phases.scan.human_time_s' must be >= 0.0"),
    (
        "model.yaml",
        "phases.scan.robot_time_s",
        10**400,
        "'phases.scan.robot_time_s' must be finite",
    ),
    ("model.yaml", "intrinsics.fx_px", 1e7, "'intrinsics.fx_px' must be <= 1000000.0"),
    ("model.yaml", "intrinsics.cy_px", -1e7, "'intrinsics.cy_px' must be >= -1000000.0"),
    ("model.yaml", "intrinsics.width_px", 10**6, "'intrinsics.width_px' must be <= 100000"),
    ("model.yaml", "files.grasps.yaml.size_bytes", 2**63, "must be <= 9223372036854775807"),
    ("crops/crops.yaml", "crops.0.robot_time_s", 4e7, "'crops[0].robot_time_s' must be <="),
    ("crops/crops.yaml", "crops.0.bbox_px.x_px", 10**9, "'crops[0].bbox_px.x_px' must be <="),
    (
        "crops/crops.yaml",
        "crops.1.table_T_camera.position_m.2",
        1e3,
        "position_m[2]' must be <= 100.0",
    ),
    ("crops/crops.yaml", "crops.1.table_T_camera.quat_wxyz.0", 1e300, "quat_wxyz[0]' must be <="),
    (
        "registration/registration.yaml",
        "registration.0.m_per_px",
        11.0,
        "'registration[0].m_per_px' must be <= 10.0",
    ),
    (
        "registration/registration.yaml",
        "registration.0.m_per_px",
        0.0,
        "'registration[0].m_per_px' must be > 0",
    ),
    (
        "registration/registration.yaml",
        "registration.0.height_m",
        -1e6,
        "'registration[0].height_m' must be >= -100.0",
    ),
    ("depth/depth.yaml", "cell_m", 1e9, "field 'cell_m' must be <= 10.0"),
    ("depth/depth.yaml", "origin_xy_m.0", 1e5, "field 'origin_xy_m[0]' must be <= 100.0"),
    ("depth/depth.yaml", "point_count", 10**12, "field 'point_count' must be <= 1000000000"),
    ("depth/depth.yaml", "shape.0", 10**6, "field 'shape[0]' must be <= 100000"),
    ("grasps.yaml", "proposals.0.x_m", 1e6, "'proposals[0].x_m' must be <= 100.0"),
    ("grasps.yaml", "proposals.1.theta_rad", -1e4, "'proposals[1].theta_rad' must be >= -1000.0"),
    ("grasps.yaml", "proposals.2.score", 1e10, "'proposals[2].score' must be <= 1000000000.0"),
    ("grasps.yaml", "proposals.3.prior_failures", 1e10, "'proposals[3].prior_failures' must be <="),
    ("grasps.yaml", "attempts.1.robot_time_s", 1e12, "'attempts[1].robot_time_s' must be <="),
    ("grasps.yaml", "estimates.0.successes", 1e10, "'estimates[0].successes' must be <="),
    ("detector/detector.yaml", "arrays.bow.shape.0", 2**64, "'arrays.bow.shape[0]' must be <="),
]


@pytest.mark.parametrize(("rel", "path", "value", "message"), RANGES)
def test_numbers_must_be_physically_meaningful(
    files: dict[str, bytes], rel: str, path: str, value: object, message: str
) -> None:
    if path.startswith("files."):  # the index key itself holds a dot
        edit = _set_index_entry("grasps.yaml", path.rsplit(".", 1)[1], value)
    else:
        edit = _set(path, value)
    refused = _refused(_edit(files, rel, edit))
    assert refused.startswith(f"{rel}: field ")
    assert message in refused


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (math.nan, "field 'attributes'.x: numbers must be finite, got nan"),
        (math.inf, "field 'attributes'.x: numbers must be finite, got inf"),
        (2**63, "field 'attributes'.x: integers must be within 64 bits, got 9223372036854775808"),
        (-(2**63), "field 'attributes'.x: integers must be within 64 bits, got -9223"),
        ("a\x00b", "field 'attributes'.x: strings must not contain control character U+0000 at"),
        ({"k\x00": 1}, "field 'attributes'.x key: strings must not contain control character"),
    ],
)
def test_free_form_values_are_finite_64_bit_and_nul_free(
    files: dict[str, bytes], value: object, message: str
) -> None:
    refused = _refused(_edit(files, "model.yaml", _set("attributes.x", value)))
    assert refused.startswith(f"model.yaml: {message}")


def test_free_form_values_keep_everything_else(files: dict[str, bytes]) -> None:
    odd = {"big": 2**63 - 1, "text": "tab\there\nbell\x07 ok", "deep": [[[1.5e300]]]}
    model = read_model_files(_edit(files, "model.yaml", _set("attributes.x", odd)))
    assert model.metadata.attributes["x"] == odd


@pytest.mark.parametrize(
    ("created", "accepted"),
    [
        ("9999-12-31T23:59:59-05:00", False),  # past year 9999 once in UTC: OverflowError
        ("0001-01-01T00:00:00+05:00", False),
        ("1969-12-31T23:59:59Z", False),
        ("2200-01-01T00:00:00Z", False),
        ("1970-01-01T00:00:00Z", True),
        ("2199-12-31T23:59:59+00:00", True),
    ],
)
def test_times_must_be_from_1970_to_2199(
    files: dict[str, bytes], created: str, accepted: bool
) -> None:
    edited = _edit(files, "model.yaml", _set("created", created))
    if accepted:
        assert read_model_files(edited).metadata.created.year in (1970, 2199)
        return
    assert _refused(edited) == (
        "model.yaml: field 'created' must be a time from 1970-01-01 to 2199-12-31 UTC, got "
        f"{datetime.fromisoformat(created).isoformat()}"
    )


def test_an_unquoted_overflowing_time_is_refused(files: dict[str, bytes]) -> None:
    text = files["grasps.yaml"].replace(
        b"'2026-01-01T00:01:01.000000Z'", b"0001-01-01 00:00:00 +05:00"
    )
    assert _refused(_with(files, {"grasps.yaml": text})).startswith(
        "grasps.yaml: field 'attempts[0].timestamp' must be a time from 1970-01-01 to 2199-12-31"
    )


@pytest.mark.parametrize(
    ("path", "value", "where"),
    [
        ("name", "mug\x00", "field 'name'"),
        ("robot", "\x1b[31mbaxter", "field 'robot'"),
        ("site", "lab\x7f\x08", "field 'site'"),
        ("description", "line\x0bfeed", "field 'description'"),
        ("tags.0", "ok\x01", "field 'tags[0]'"),
    ],
)
def test_text_fields_refuse_control_characters(
    files: dict[str, bytes], path: str, value: str, where: str
) -> None:
    refused = _refused(_edit(files, "model.yaml", _set(path, value)))
    assert refused.startswith(f"model.yaml: {where} must not contain control character U+00")
    assert "(text may hold tabs and newlines, no other control characters)" in refused


def test_text_may_hold_tabs_and_newlines(files: dict[str, bytes]) -> None:
    text = "a red mug\n\twith a chip\r\n"
    model = read_model_files(_edit(files, "model.yaml", _set("description", text)))
    assert model.metadata.description == text


def test_the_dataclasses_refuse_what_the_reader_refuses() -> None:
    model = _model()
    with pytest.raises(ModelFormatError, match=r"robot_time_s must be <= 31536000\.0"):
        PhaseTime(phase="scan", robot_time_s=1e308)
    with pytest.raises(ModelFormatError, match=r"GraspProposal\.x_m must be <= 100\.0"):
        GraspProposal(x_m=1e6, y_m=0.0, theta_rad=0.0, score=1.0)
    with pytest.raises(ModelFormatError, match=r"name must not contain control character U\+0000"):
        replace(model.metadata, name="a\x00b")
    with pytest.raises(ModelFormatError, match=r"attributes\.x: numbers must be finite"):
        replace(model.metadata, attributes={"x": math.nan})
    with pytest.raises(ModelFormatError, match="created must be a time from 1970-01-01"):
        replace(model.metadata, created=model.metadata.created.replace(year=1900))


# --- fuzzing: any bytes give a model or a ModelFormatError -------------------------------------


def _mutate(data: bytes, rng: random.Random) -> bytes:
    buf = bytearray(data)
    kind = rng.randrange(5)
    if kind == 0 and buf:  # flip a few bytes
        for _ in range(rng.randint(1, 8)):
            buf[rng.randrange(len(buf))] = rng.randrange(256)
    elif kind == 1:  # truncate
        del buf[rng.randrange(len(buf) + 1) :]
    elif kind == 2:  # insert random bytes
        at = rng.randrange(len(buf) + 1)
        buf[at:at] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
    elif kind == 3 and buf:  # repeat a slice
        a = rng.randrange(len(buf))
        b = min(len(buf), a + rng.randint(1, 64))
        buf[a:a] = buf[a:b] * rng.randint(2, 50)
    else:  # swap in YAML-ish or number-ish text
        at = rng.randrange(len(buf) + 1)
        buf[at:at] = rng.choice(
            [
                b"&a ",
                b"*a",
                b"[",
                b"{",
                b"---\n",
                b"\x00",
                b"1e999",
                b"-",
                b": ",
                b"!!binary ",
                b"9" * 40,
            ]
        )
    return bytes(buf)


FUZZED = [
    "model.yaml",
    "crops/crops.yaml",
    "registration/registration.yaml",
    "grasps.yaml",
    "depth/depth.yaml",
    "detector/detector.yaml",
    "crops/001.png",
    "depth/heightmap.png",
    "depth/heightmap.npy",
    "detector/counts.npy",
    "depth/pointcloud.ply",
]


# numpy parses a .npy header with ast.literal_eval, which warns about odd escapes ("\d") in a
# mangled one; the header is refused all the same.
@pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::SyntaxWarning")
@pytest.mark.parametrize("rel", FUZZED)
def test_mutated_files_give_only_model_format_errors(files: dict[str, bytes], rel: str) -> None:
    rng = random.Random(f"moc-fuzz-{rel}")
    ascii_ply = _ply(
        100, b"\n".join(b"%r %r %r" % tuple(p) for p in _model().depth.pointcloud_m.tolist())
    )  # type: ignore[union-attr]
    sources = [files[rel]] + ([ascii_ply] if rel.endswith(".ply") else [])
    refused = 0
    slowest = 0.0
    for i in range(60):
        data = _mutate(sources[i % len(sources)], rng)
        mutated = _with(files, {rel: data})
        start = time.perf_counter()
        try:
            read_model_files(mutated)
        except ModelFormatError as error:
            refused += 1
            assert str(error)
        slowest = max(slowest, time.perf_counter() - start)
    assert refused > 0
    assert slowest < 2.0


def test_a_models_yaml_nodes_are_budgeted_together() -> None:
    """Each document under its own limit, together over the model's: refused before building."""
    from moc.model.yaml_guard import check_events
    from moc.server.examples import example_model, model_files

    files = model_files(example_model(3))
    total = sum(
        check_events(rel, data.decode(), DEFAULT_LIMITS)
        for rel, data in files.items()
        if rel.endswith(".yaml")
    )
    read_model_files(files, limits=ModelLimits(max_model_yaml_nodes=total))
    with pytest.raises(ModelFormatError, match=rf"over the {total - 1}-node limit of a model"):
        read_model_files(files, limits=ModelLimits(max_model_yaml_nodes=total - 1))
