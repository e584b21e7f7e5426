"""Files of a model folder: PNG/NPY/PLY codecs, checksums, path safety and folder listing."""

from __future__ import annotations

import hashlib
import io
import os
import re
import stat
import struct
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.errors import ModelFormatError

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MAX_IMAGE_SIDE_PX = 8192  # a model image larger than this on a side is refused
_DRIVE_RE = re.compile(r"^[A-Za-z]:")
ESCAPES = "path escapes the model folder"


def sha256_hex(data: bytes) -> str:
    """Lowercase hex SHA-256 of data."""
    return hashlib.sha256(data).hexdigest()


def check_relative_path(path: object, where: str) -> str:
    """path unchanged if it is a clean relative POSIX path inside the folder, else an error.

    Rejected: non-strings, empty paths, absolute paths, drive letters, backslashes,
    '..' / '.' / empty components.
    """
    if not isinstance(path, str) or not path:
        raise ModelFormatError(f"{where}: file path must be a non-empty string, got {path!r}")
    if path.startswith("/") or _DRIVE_RE.match(path):
        raise ModelFormatError(f"{where}: {path!r}: {ESCAPES} (absolute path)")
    if "\\" in path:
        raise ModelFormatError(f"{where}: {path!r}: {ESCAPES} (backslash; use '/')")
    parts = path.split("/")
    if ".." in parts:
        raise ModelFormatError(f"{where}: {path!r}: {ESCAPES} ('..' component)")
    if any(part in ("", ".") for part in parts):
        raise ModelFormatError(f"{where}: {path!r}: empty or '.' path component")
    if any(ord(ch) < 32 for ch in path):
        raise ModelFormatError(f"{where}: {path!r}: control character in path")
    return path


def list_folder(root: Path) -> dict[str, Path]:
    """Every file under root by relative POSIX path, model.yaml included.

    Symlinks that leave root, symlinked folders and special files are rejected; a symlink to
    a file inside root is listed like the file itself.
    """
    real_root = root.resolve()
    found: dict[str, Path] = {}
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        here = Path(dirpath)
        for name in sorted(dirnames):
            path = here / name
            rel = path.relative_to(root).as_posix()
            if path.is_symlink():
                _check_link(path, rel, real_root)
                raise ModelFormatError(f"{rel}: symlinked folders are not allowed in a model")
        for name in sorted(filenames):
            path = here / name
            rel = path.relative_to(root).as_posix()
            if path.is_symlink():
                _check_link(path, rel, real_root)
            mode = path.stat().st_mode if path.exists() else 0
            if not stat.S_ISREG(mode):
                raise ModelFormatError(f"{rel}: not a regular file")
            found[rel] = path
    return found


def _check_link(path: Path, rel: str, real_root: Path) -> None:
    target = os.readlink(path)
    resolved = path.resolve()
    if not resolved.is_relative_to(real_root):
        raise ModelFormatError(f"{rel}: symlink to {target!r}: {ESCAPES}")


def encode_png(image: NDArray[np.uint8]) -> bytes:
    """Lossless PNG of an RGB (H, W, 3) or grey (H, W) uint8 image."""
    pixels: NDArray[Any] = np.ascontiguousarray(image)
    if pixels.ndim == 3:
        pixels = cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", pixels, [cv2.IMWRITE_PNG_COMPRESSION, 6])
    if not ok:
        raise ModelFormatError(f"could not encode a PNG of shape {image.shape}")
    return bytes(buf.tobytes())


def decode_png(data: bytes, file: str, *, channels: int) -> NDArray[np.uint8]:
    """Decode PNG bytes to uint8 RGB (H, W, 3) when channels == 3, grey (H, W) when 1."""
    if not data.startswith(PNG_SIGNATURE):
        raise ModelFormatError(f"{file}: not a PNG image (bad signature)")
    if len(data) < 24 or data[12:16] != b"IHDR":
        raise ModelFormatError(f"{file}: PNG has no IHDR header")
    width, height = struct.unpack(">II", data[16:24])
    if max(width, height) > MAX_IMAGE_SIDE_PX:
        # Checked before decoding: a small file can declare gigapixels (a decompression bomb).
        raise ModelFormatError(
            f"{file}: PNG is {width}x{height} px, over the {MAX_IMAGE_SIDE_PX} px side limit"
        )
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ModelFormatError(f"{file}: PNG could not be decoded as an image")
    want = "RGB" if channels == 3 else "greyscale"
    got_channels = 1 if image.ndim == 2 else image.shape[2]
    if image.dtype != np.uint8 or got_channels != channels:
        raise ModelFormatError(
            f"{file}: expected an 8-bit {want} PNG, got {image.dtype} with {got_channels} channel(s)"
        )
    if channels == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return np.asarray(image, dtype=np.uint8)


def encode_npy(array: NDArray[Any]) -> bytes:
    """The .npy bytes of a numeric array."""
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()


def decode_npy(
    data: bytes, file: str, *, dtype: str | None = None, ndim: int | None = None
) -> NDArray[Any]:
    """Load .npy bytes without pickle, checking the dtype (numpy dtype.str) and ndim."""
    try:
        array = np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, OSError, EOFError) as error:
        raise ModelFormatError(f"{file}: not a loadable .npy array ({error})") from None
    if not isinstance(array, np.ndarray):
        raise ModelFormatError(f"{file}: not a single .npy array")
    if dtype is not None and array.dtype.str != np.dtype(dtype).str:
        raise ModelFormatError(f"{file}: dtype must be {np.dtype(dtype)}, got {array.dtype}")
    if ndim is not None and array.ndim != ndim:
        raise ModelFormatError(f"{file}: must have {ndim} dimensions, got shape {array.shape}")
    return array


def encode_ply(points_m: NDArray[np.float32]) -> bytes:
    """Binary little-endian PLY of float32 points (N, 3)."""
    header = (
        "ply\n"
        "format binary_little_endian 1.0\n"
        "comment moc object model point cloud, table frame, metres\n"
        f"element vertex {points_m.shape[0]}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "end_header\n"
    )
    body = np.ascontiguousarray(points_m, dtype="<f4").tobytes()
    return header.encode("ascii") + body


_FLOAT_TYPES = ("float", "float32")


def decode_ply(data: bytes, file: str) -> NDArray[np.float32]:
    """Points (N, 3) float32 from an ASCII or binary little-endian PLY with only x y z floats."""
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise ModelFormatError(f"{file}: not a PLY file (no 'ply' ... 'end_header' header)")
    newline = data.find(b"\n", end)
    if newline < 0:
        raise ModelFormatError(f"{file}: PLY header is not terminated by a newline")
    try:
        header = data[:end].decode("ascii").replace("\r", "").split("\n")
    except UnicodeDecodeError:
        raise ModelFormatError(f"{file}: PLY header is not ASCII") from None
    body = data[newline + 1 :]
    fmt = ""
    count = -1
    props: list[tuple[str, str]] = []
    for line in header[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) == 3:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            if words[1] != "vertex" or count >= 0:
                raise ModelFormatError(f"{file}: PLY must hold only one 'vertex' element")
            try:
                count = int(words[2])
            except ValueError:
                raise ModelFormatError(f"{file}: bad PLY vertex count {words[2]!r}") from None
        elif words[0] == "property" and len(words) == 3:
            props.append((words[1], words[2]))
        else:
            raise ModelFormatError(f"{file}: unsupported PLY header line {line!r}")
    want = ["x", "y", "z"]
    if (
        count < 0
        or [name for _, name in props] != want
        or any(kind not in _FLOAT_TYPES for kind, _ in props)
    ):
        raise ModelFormatError(f"{file}: PLY vertices must be exactly 'float x, float y, float z'")
    if fmt == "binary_little_endian":
        if len(body) != count * 12:
            raise ModelFormatError(
                f"{file}: PLY body has {len(body)} bytes, expected {count * 12} for {count} points"
            )
        return np.frombuffer(body, dtype="<f4").reshape(count, 3).astype(np.float32)
    if fmt == "ascii":
        try:
            values = np.array(body.decode("ascii").split(), dtype=np.float32)
        except (UnicodeDecodeError, ValueError):
            raise ModelFormatError(f"{file}: PLY ASCII body holds non-numbers") from None
        if values.size != count * 3:
            raise ModelFormatError(
                f"{file}: PLY body has {values.size} numbers, expected {count * 3}"
            )
        return values.reshape(count, 3)
    raise ModelFormatError(
        f"{file}: PLY format must be ascii or binary_little_endian, got {fmt or 'none'!r}"
    )


def heightmap_picture(heightmap_m: NDArray[np.float32]) -> tuple[NDArray[np.uint8], float, float]:
    """An 8-bit picture of a height map: lowest reading -> 1, highest -> 255, no reading -> 0."""
    finite = np.isfinite(heightmap_m)
    picture = np.zeros(heightmap_m.shape, dtype=np.uint8)
    if not finite.any():
        return picture, 0.0, 0.0
    low = float(heightmap_m[finite].min())
    high = float(heightmap_m[finite].max())
    span = high - low if high > low else 1.0
    scaled = 1.0 + 254.0 * (heightmap_m[finite].astype(np.float64) - low) / span
    picture[finite] = np.clip(np.rint(scaled), 1, 255).astype(np.uint8)
    return picture, low, high
