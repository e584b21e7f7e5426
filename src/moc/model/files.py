"""Files of a model folder: PNG/NPY/PLY codecs, checksums, path safety and folder listing."""

from __future__ import annotations

import hashlib
import io
import math
import os
import re
import stat
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.errors import ModelFormatError
from moc.model.limits import DEFAULT_LIMITS, ModelLimits
from moc.model.values import NUMERIC_KINDS

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_DRIVE_RE = re.compile(r"^[A-Za-z]:")
ESCAPES = "path escapes the model folder"
# What a shared model's paths may be (server uploads, archive members, pulls): plain names.
MAX_PATH_CHARS = 255
_COMPONENT = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9._-]*$")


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


def check_model_path(path: object, where: str) -> str:
    """path if it is a safe path for a shared model's file, else a ModelFormatError.

    check_relative_path's rules, and each component plain letters, digits, '.', '_' or
    '-' not starting with '.' or '-', at most MAX_PATH_CHARS in all: what the server takes
    in an upload or archive and what a client writes when it pulls, so neither writes a
    hidden, absolute or escaping file whatever the other side sends.
    """
    rel = check_relative_path(path, where)
    if len(rel) > MAX_PATH_CHARS:
        raise ModelFormatError(
            f"{where}: path longer than {MAX_PATH_CHARS} characters: {rel[:60]!r}…"
        )
    for part in rel.split("/"):
        if not _COMPONENT.match(part):
            raise ModelFormatError(
                f"{where}: {rel!r}: path component {part!r} must be letters, digits, '.', '_' "
                "or '-' and must not start with '.' or '-'"
            )
    return rel


def list_folder(root: Path, *, max_files: int | None = None) -> dict[str, Path]:
    """Every file under root by relative POSIX path, model.yaml included.

    Symlinks that leave root, symlinked folders and special files are rejected; a symlink to
    a file inside root is listed like the file itself. More than max_files files (or
    folders) is refused as soon as the walk finds one too many.
    """
    real_root = root.resolve()
    found: dict[str, Path] = {}
    walk = os.walk(root, followlinks=False)
    for folders, (dirpath, dirnames, filenames) in enumerate(walk, start=1):
        here = Path(dirpath)
        if max_files is not None and max(folders, len(found) + len(filenames)) > max_files:
            raise ModelFormatError(
                f"{root}: holds more than {max_files} files or folders, over the "
                f"{max_files}-file limit"
            )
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


_PNG_COLOUR_TYPES = {0: "greyscale", 2: "RGB", 3: "palette", 4: "grey + alpha", 6: "RGBA"}


def png_size(data: bytes, file: str, *, channels: int, limits: ModelLimits) -> tuple[int, int]:
    """(width, height) from an 8-bit RGB (channels 3) or grey (1) PNG's header, within limits.

    Everything is checked from the IHDR chunk before any pixel is decoded: a small file can
    declare gigapixels (a decompression bomb) or 16-bit RGBA.
    """
    if not data.startswith(PNG_SIGNATURE):
        raise ModelFormatError(f"{file}: not a PNG image (bad signature)")
    if len(data) < 33 or data[8:16] != b"\x00\x00\x00\x0dIHDR":
        raise ModelFormatError(f"{file}: PNG has no IHDR header")
    width, height, depth, colour = struct.unpack(">IIBB", data[16:26])
    if width < 1 or height < 1:
        raise ModelFormatError(f"{file}: PNG is {width}x{height} px; both sides must be >= 1")
    side = limits.max_image_side_px
    if max(width, height) > side:
        raise ModelFormatError(f"{file}: PNG is {width}x{height} px, over the {side} px side limit")
    if width * height > limits.max_image_pixels:
        raise ModelFormatError(
            f"{file}: PNG is {width}x{height} px ({width * height} pixels), over the "
            f"{limits.max_image_pixels}-pixel limit"
        )
    want = 2 if channels == 3 else 0
    if depth != 8 or colour != want:
        raise ModelFormatError(
            f"{file}: expected an 8-bit {_PNG_COLOUR_TYPES[want]} PNG (bit depth 8, colour "
            f"type {want}), got bit depth {depth}, colour type {colour} "
            f"({_PNG_COLOUR_TYPES.get(colour, 'unknown')})"
        )
    return width, height


def _png_chunk(kind: bytes, payload: bytes) -> bytes:
    crc = zlib.crc32(payload, zlib.crc32(kind))
    return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", crc)


def _bounded_png(data: bytes, file: str, width: int, height: int, channels: int) -> bytes:
    """The PNG with its pixel data inflated here, at most to what the header's size needs.

    libpng inflates every IDAT byte, past the last row too: 400 KB of zlib can declare a
    16x16 image and still cost seconds. So the data is inflated here, stopping at twice
    the rows' bytes (Adam7's extra filter bytes fit), and handed on as one stored
    (uncompressed) IDAT, which libpng only copies: the inflating is done once, bounded.
    """
    most = 2 * height * (1 + width * channels) + 1024
    inflater = zlib.decompressobj()
    view = memoryview(data)
    rows: list[bytes] = []
    produced = 0
    before: list[bytes] = []  # the other chunks, kept in place around the one new IDAT
    after: list[bytes] = []
    at = 8
    while at + 12 <= len(data):
        length, kind = struct.unpack(">I4s", view[at : at + 8])
        end = at + 12 + length
        if end > len(data):
            raise ModelFormatError(f"{file}: PNG chunk {kind!r} runs past the end of the file")
        if kind != b"IDAT":
            (after if rows else before).append(data[at:end])
        elif not inflater.eof:
            try:
                # Output capped one byte past the bound: reaching the cap is the refusal.
                rows.append(inflater.decompress(view[at + 8 : end - 4], most - produced + 1))
            except zlib.error as error:
                raise ModelFormatError(f"{file}: PNG pixel data is damaged ({error})") from None
            produced += len(rows[-1])
            if produced > most:
                raise ModelFormatError(
                    f"{file}: PNG pixel data inflates to more than the {most} bytes a "
                    f"{width}x{height} px image can take"
                )
        at = end
        if kind == b"IEND":
            break
    stored = _png_chunk(b"IDAT", zlib.compress(b"".join(rows), 0))
    return b"".join([PNG_SIGNATURE, *before, stored, *after])


def decode_png(
    data: bytes, file: str, *, channels: int, limits: ModelLimits = DEFAULT_LIMITS
) -> NDArray[np.uint8]:
    """Decode PNG bytes to uint8 RGB (H, W, 3) when channels == 3, grey (H, W) when 1."""
    width, height = png_size(data, file, channels=channels, limits=limits)
    bounded = _bounded_png(data, file, width, height, channels)
    try:
        image = cv2.imdecode(np.frombuffer(bounded, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        image = None
    if image is None:
        raise ModelFormatError(f"{file}: PNG could not be decoded as an image")
    want = "RGB" if channels == 3 else "greyscale"
    got_channels = 1 if image.ndim == 2 else image.shape[2]
    if image.dtype != np.uint8 or got_channels != channels:
        raise ModelFormatError(
            f"{file}: expected an 8-bit {want} PNG, got {image.dtype} with {got_channels} channel(s)"
        )
    if image.shape[:2] != (height, width):
        raise ModelFormatError(f"{file}: PNG decoded to a size its header does not declare")
    if channels == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return np.asarray(image, dtype=np.uint8)


def encode_npy(array: NDArray[Any]) -> bytes:
    """The .npy bytes of a numeric array."""
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()


@dataclass(frozen=True)
class NpyHeader:
    """What a .npy file's header declares: a plain numeric array's dtype, shape and layout."""

    dtype: np.dtype[Any]
    shape: tuple[int, ...]
    fortran_order: bool
    offset: int  # where the data starts

    @property
    def nbytes(self) -> int:
        """Bytes of data the header declares."""
        return math.prod(self.shape) * self.dtype.itemsize


def npy_header(data: bytes, file: str, *, limits: ModelLimits) -> NpyHeader:
    """The header of .npy bytes, refused unless numeric, within limits and matching the data."""
    stream = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(stream)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(stream)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(stream)
        else:
            raise ValueError(f"format version {version[0]}.{version[1]} is not supported")
    except Exception as error:  # numpy's parser raises many kinds on hostile headers
        raise ModelFormatError(f"{file}: not a loadable .npy array ({error})") from None
    if dtype.hasobject or dtype.fields is not None or dtype.subdtype is not None:
        raise ModelFormatError(
            f"{file}: not a loadable .npy array (dtype {dtype} is an object, structured or "
            "subarray type; only plain numeric arrays are read)"
        )
    if dtype.kind not in NUMERIC_KINDS:
        raise ModelFormatError(f"{file}: not a loadable .npy array (dtype {dtype} is not numeric)")
    if any(n < 0 for n in shape):
        raise ModelFormatError(f"{file}: not a loadable .npy array (negative shape {shape})")
    header = NpyHeader(dtype=dtype, shape=shape, fortran_order=fortran, offset=stream.tell())
    if header.nbytes > limits.max_array_bytes:
        raise ModelFormatError(
            f"{file}: .npy array of shape {list(shape)} and dtype {dtype} is {header.nbytes} "
            f"bytes, over the {limits.max_array_bytes}-byte limit"
        )
    present = len(data) - header.offset
    if present != header.nbytes:
        raise ModelFormatError(
            f"{file}: .npy header declares {header.nbytes} bytes of data (shape {list(shape)}, "
            f"dtype {dtype}) but {present} bytes follow it"
        )
    return header


def decode_npy(
    data: bytes,
    file: str,
    *,
    dtype: str | None = None,
    ndim: int | None = None,
    limits: ModelLimits = DEFAULT_LIMITS,
) -> NDArray[Any]:
    """A numeric array from .npy bytes (never pickle), checking the dtype (dtype.str) and ndim.

    The header is checked first, so a few bytes declaring 10^11 elements cost nothing.
    """
    header = npy_header(data, file, limits=limits)
    if dtype is not None and header.dtype.str != np.dtype(dtype).str:
        raise ModelFormatError(f"{file}: dtype must be {np.dtype(dtype)}, got {header.dtype}")
    if ndim is not None and len(header.shape) != ndim:
        raise ModelFormatError(f"{file}: must have {ndim} dimensions, got shape {header.shape}")
    flat = np.frombuffer(
        data, dtype=header.dtype, count=math.prod(header.shape), offset=header.offset
    )
    shaped: NDArray[Any] = flat.reshape(header.shape, order="F" if header.fortran_order else "C")
    # A copy: the caller owns a writable array, not a view of the file's bytes.
    return shaped.copy()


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


# An ASCII PLY number is at most this many characters with its separator ("-1.2345678e-05 "
# is 15; Python's repr of a double at most 24); a longer body is refused before parsing.
PLY_ASCII_CHARS_PER_NUMBER = 48
_PLY_ASCII_SLACK = 4096
# What an ASCII body may not hold: anything but numbers (nan/inf spelled out) and whitespace
# (a NUL, say, which a C parser may take for the end of the text).
_PLY_NOT_ASCII_NUMBERS = re.compile(rb"[^0-9+\-.eEnaNAifINFtyTY \t\r\n]")


def decode_ply(
    data: bytes, file: str, *, limits: ModelLimits = DEFAULT_LIMITS
) -> NDArray[np.float32]:
    """Points (N, 3) float32 from an ASCII or binary little-endian PLY with only x y z floats."""
    if len(data) > limits.max_ply_bytes:
        raise ModelFormatError(
            f"{file}: PLY file is {len(data)} bytes, over the {limits.max_ply_bytes}-byte limit"
        )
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
    if count > limits.max_points:
        raise ModelFormatError(
            f"{file}: PLY declares {count} points, over the {limits.max_points}-point limit"
        )
    if fmt == "binary_little_endian":
        if len(body) != count * 12:
            raise ModelFormatError(
                f"{file}: PLY body has {len(body)} bytes, expected {count * 12} for {count} points"
            )
        return np.frombuffer(body, dtype="<f4").reshape(count, 3).astype(np.float32)
    if fmt == "ascii":
        values = _ascii_floats(body, file, count)
        if values.size != count * 3:
            raise ModelFormatError(
                f"{file}: PLY body has {values.size} numbers, expected {count * 3}"
            )
        return values.reshape(count, 3)
    raise ModelFormatError(
        f"{file}: PLY format must be ascii or binary_little_endian, got {fmt or 'none'!r}"
    )


def _ascii_floats(body: bytes, file: str, count: int) -> NDArray[np.float32]:
    """The numbers of an ASCII PLY body, rows of equal length, parsed in C (no token list)."""
    longest = count * 3 * PLY_ASCII_CHARS_PER_NUMBER + _PLY_ASCII_SLACK
    if len(body) > longest:
        raise ModelFormatError(
            f"{file}: PLY ASCII body is {len(body)} bytes, more than the {longest} that "
            f"{count} points can take"
        )
    if _PLY_NOT_ASCII_NUMBERS.search(body):
        raise ModelFormatError(f"{file}: PLY ASCII body holds non-numbers")
    if not body or body.isspace():  # loadtxt would warn about an empty file
        return np.zeros(0, dtype=np.float32)
    try:
        # loadtxt raises on a bad token; np.fromstring only warns (and warning filters are
        # process-wide, so a server's threads cannot safely turn them into errors).
        values = np.loadtxt(io.BytesIO(body), dtype=np.float32, comments=None, ndmin=1)
    except ValueError as error:
        problem = str(error).split(";")[0]
        raise ModelFormatError(f"{file}: PLY ASCII body holds non-numbers ({problem})") from None
    return np.asarray(values, dtype=np.float32).reshape(-1)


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
