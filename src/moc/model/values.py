"""The format's rules for single values: numeric ranges, text, times and free-form data.

These are format rules, not reader settings (those are moc.model.limits): every number a
model holds must be physically meaningful, so one lab cannot share a model whose
`robot_time_s: 1.0e308` is finite yet breaks every sum over it. The dataclasses
(moc.model.schema) and the YAML reader (moc.model.fields) check the same ranges, so a model
moc can build is one it reads back.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from datetime import UTC, datetime
from typing import Any, TypeAlias

import numpy as np

from moc.errors import ModelFormatError

JsonValue: TypeAlias = bool | int | float | str | list["JsonValue"] | dict[str, "JsonValue"] | None

NUMERIC_KINDS = "biufc"  # bool, int, uint, float, complex: what a model's arrays may hold
# Integers anywhere in a model fit a signed 64-bit column (the server's catalog, numpy).
INT_LIMIT = 2**63  # |integer| < INT_LIMIT
MAX_TIME_S = 365 * 24 * 3600.0  # one year: a phase's, an attempt's or a capture's time
MAX_DISTANCE_M = 100.0  # |position|, height, grid origin, grasp x/y, finger gap: a workcell
MAX_ANGLE_RAD = 1000.0  # |theta_rad|: any sane yaw, unnormalised ones included
MAX_COUNT = 1e9  # |score|, prior pseudo-counts, posterior counts, points
MAX_FOCAL_PX = 1e6  # |fx, fy, cx, cy| of camera intrinsics
MAX_IMAGE_PX = 100_000  # an image's or a grid's side, |bounding-box corner|
MAX_SCALE_M = 10.0  # cell_m, m_per_px (both > 0)
MAX_QUATERNION = 1e6  # |quaternion component| (Pose normalises; this keeps its norm finite)
EARLIEST = datetime(1970, 1, 1, tzinfo=UTC)
LATEST = datetime(2199, 12, 31, 23, 59, 59, 999999, tzinfo=UTC)

# C0 controls other than tab, newline and carriage return, and lone surrogates (which YAML's
# "\ud800" escape can make): PostgreSQL refuses NUL in text and UTF-8 has no surrogates.
_BAD_TEXT = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff]")
# Free-form strings (attributes, evidence, params) may hold any other character.
_BAD_PLAIN = re.compile("[\x00\ud800-\udfff]")


def show(value: object) -> str:
    """A short repr of value for an error message."""
    if isinstance(value, str) and len(value) > 80:
        value = value[:80]  # repr of a 16 MB string is built only to be cut
    try:
        text = repr(value)
    except ValueError:  # an int with more digits than Python converts to text
        return f"an integer of {value.bit_length() if isinstance(value, int) else '?'} bits"
    return text if len(text) <= 80 else text[:77] + "..."


def type_name(value: object) -> str:
    """What value is, for an error message ('a mapping', 'int 3', 'null')."""
    if value is None:
        return "null"
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    return f"{type(value).__name__} {show(value)}"


def check_number(
    value: object, where: str, *, min_value: float | None = None, max_value: float | None = None
) -> float:
    """value as a float if it is a finite number within [min_value, max_value]."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ModelFormatError(f"{where} must be a number, got {show(value)}")
    try:
        number = float(value)
    except OverflowError:  # an int beyond float range
        number = math.inf
    if not math.isfinite(number):
        raise ModelFormatError(f"{where} must be finite, got {show(value)}")
    if min_value is not None and number < min_value:
        raise ModelFormatError(f"{where} must be >= {min_value!r}, got {show(value)}")
    if max_value is not None and number > max_value:
        raise ModelFormatError(f"{where} must be <= {max_value!r}, got {show(value)}")
    return number


def check_integer(
    value: object, where: str, *, min_value: int | None = None, max_value: int | None = None
) -> int:
    """value as an int if it is an integer (not a bool) within bounds and 64 bits."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ModelFormatError(f"{where} must be an integer, got {show(value)}")
    number = int(value)
    low = -INT_LIMIT + 1 if min_value is None else min_value
    high = INT_LIMIT - 1 if max_value is None else max_value
    if number < low:
        raise ModelFormatError(f"{where} must be >= {low}, got {show(number)}")
    if number > high:
        raise ModelFormatError(f"{where} must be <= {high}, got {show(number)}")
    return number


def check_time_s(value: object, where: str) -> float:
    """A duration or robot-clock reading in seconds: within [0, MAX_TIME_S] (a year)."""
    return check_number(value, where, min_value=0.0, max_value=MAX_TIME_S)


def check_distance_m(value: object, where: str) -> float:
    """A position, height or offset in metres: finite and within ±MAX_DISTANCE_M."""
    return check_number(value, where, min_value=-MAX_DISTANCE_M, max_value=MAX_DISTANCE_M)


def check_scale_m(value: object, where: str) -> float:
    """A grid cell or metres per pixel: > 0 and at most MAX_SCALE_M."""
    scale = check_number(value, where, max_value=MAX_SCALE_M)
    if scale <= 0.0:
        raise ModelFormatError(f"{where} must be > 0, got {scale!r}")
    return scale


def check_angle_rad(value: object, where: str) -> float:
    """An angle in radians: within ±MAX_ANGLE_RAD (unnormalised yaws are fine)."""
    return check_number(value, where, min_value=-MAX_ANGLE_RAD, max_value=MAX_ANGLE_RAD)


def check_score(value: object, where: str) -> float:
    """A grasp score: within ±MAX_COUNT."""
    return check_number(value, where, min_value=-MAX_COUNT, max_value=MAX_COUNT)


def check_count(value: object, where: str) -> float:
    """A pseudo-count or posterior count: within [0, MAX_COUNT]."""
    return check_number(value, where, min_value=0.0, max_value=MAX_COUNT)


# A numeric dtype: a dtype.str such as '<f4', '|u1' or '<c16', or a numpy name. Anything else
# goes nowhere near np.dtype, which takes "(100000000000,)f4" (and raises ValueError) too.
_DTYPE_RE = re.compile(r"[<>|=]?[biufc][1-9][0-9]?")
DTYPE_NAMES = frozenset(
    ["bool"]
    + [f"{kind}{bits}" for kind in ("int", "uint") for bits in (8, 16, 32, 64)]
    + ["float16", "float32", "float64", "complex64", "complex128"]
)
_DTYPE_FORM = (
    "must be a numeric dtype: [<>|=] (optional), one of b i u f c and the item size in "
    f"bytes (e.g. '<f4', '|u1', '<i8') or one of {', '.join(sorted(DTYPE_NAMES))}"
)


def check_dtype(value: object, where: str) -> np.dtype[Any]:
    """The numpy dtype a plain numeric dtype string names (bool, int, uint, float, complex)."""
    text = check_text(value, where)
    dtype: np.dtype[Any] | None = None
    if _DTYPE_RE.fullmatch(text) or text in DTYPE_NAMES:
        try:
            dtype = np.dtype(text)
        except Exception:  # e.g. 'f3' or 'b2': the right form, but numpy has no such type
            dtype = None
    if dtype is None or dtype.kind not in NUMERIC_KINDS:
        raise ModelFormatError(f"{where} {_DTYPE_FORM}, got {show(text)}")
    return dtype


def _character(match: re.Match[str]) -> str:
    code = ord(match.group())
    kind = "an unpaired surrogate" if code >= 0xD800 else "control character"
    return f"{kind} U+{code:04X} at character {match.start()}"


def check_text(value: object, where: str, *, allow_empty: bool = False) -> str:
    """value if it is a string (non-empty unless allowed) without control characters."""
    if not isinstance(value, str):
        raise ModelFormatError(f"{where} must be a string, got {type_name(value)}")
    if not allow_empty and not value.strip():
        raise ModelFormatError(f"{where} must not be empty")
    bad = _BAD_TEXT.search(value)
    if bad is not None:
        raise ModelFormatError(
            f"{where} must not contain {_character(bad)} (text may hold tabs and "
            "newlines, no other control characters)"
        )
    return value


def as_utc(value: object, where: str) -> datetime:
    """A timezone-aware datetime in UTC, refused unless from 1970-01-01 to 2199-12-31 UTC."""
    if not isinstance(value, datetime) or value.tzinfo is None or value.utcoffset() is None:
        raise ModelFormatError(f"{where} must be a timezone-aware datetime (UTC), got {value!r}")
    try:
        utc: datetime | None = value.astimezone(UTC)
    except (OverflowError, ValueError):  # e.g. 9999-12-31T23:59:59-05:00 is past year 9999
        utc = None
    if utc is None or not EARLIEST <= utc <= LATEST:
        raise ModelFormatError(
            f"{where} must be a time from 1970-01-01 to 2199-12-31 UTC, got {value.isoformat()}"
        )
    return utc


def plain_value(value: object, where: str) -> JsonValue:
    """A JSON-like copy of value (null, bool, int, float, str, lists, string-keyed mappings).

    Floats must be finite, integers within 64 bits, strings free of NUL and lone surrogates;
    nothing else is bounded here (a YAML document's node limit bounds its size).
    """
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, bool):
        return value
    if isinstance(value, int):
        if not -INT_LIMIT < value < INT_LIMIT:
            raise ModelFormatError(f"{where}: integers must be within 64 bits, got {show(value)}")
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ModelFormatError(f"{where}: numbers must be finite, got {value!r}")
        return value
    if isinstance(value, str):
        return _plain_text(value, where)
    if isinstance(value, list | tuple):
        return [plain_value(item, f"{where}[{i}]") for i, item in enumerate(value)]
    if isinstance(value, Mapping):
        out: dict[str, JsonValue] = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise ModelFormatError(f"{where}: mapping keys must be strings, got {key!r}")
            out[_plain_text(key, f"{where} key")] = plain_value(item, f"{where}.{key}")
        return out
    raise ModelFormatError(
        f"{where}: a {type(value).__name__} cannot be stored; use null, bool, int, float, "
        "str, lists or mappings with string keys"
    )


def _plain_text(value: str, where: str) -> str:
    bad = _BAD_PLAIN.search(value)
    if bad is not None:
        raise ModelFormatError(f"{where}: strings must not contain {_character(bad)}")
    return value
