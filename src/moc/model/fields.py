"""Deterministic YAML writing and typed YAML reading whose errors name the file and field path."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from datetime import UTC, datetime
from typing import Any, TypeVar

import numpy as np
import yaml

from moc.errors import ModelFormatError
from moc.geometry import Pose
from moc.model.limits import DEFAULT_LIMITS, ModelLimits
from moc.model.values import (
    MAX_DISTANCE_M,
    MAX_QUATERNION,
    JsonValue,
    as_utc,
    check_integer,
    check_number,
    check_text,
    plain_value,
    show,
    type_name,
)
from moc.model.yaml_guard import NodeBudget, load_document


class Flow(list[Any]):
    """A list written in YAML flow style ([a, b, c]): poses, shapes, short vectors."""


# libyaml's emitter when PyYAML has it (same documents, ~10x faster); the pure-Python one
# otherwise. The loader is chosen the same way in moc.model.yaml_guard.
_SafeDumper: Any = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


class _Dumper(_SafeDumper):  # type: ignore[misc]
    """SafeDumper that writes Flow lists inline; everything it writes safe_load reads back."""

    def ignore_aliases(self, data: Any) -> bool:
        """Never write anchors/aliases: readers refuse documents with many (YAML bombs)."""
        return True


def _represent_flow(dumper: Any, data: Flow) -> yaml.Node:
    node: yaml.Node = dumper.represent_sequence(
        "tag:yaml.org,2002:seq", list(data), flow_style=True
    )
    return node


_Dumper.add_representer(Flow, _represent_flow)


def dump_yaml(data: Mapping[str, Any]) -> bytes:
    """YAML bytes of data in its given key order; floats are written with repr (exact)."""
    text = yaml.dump(
        dict(data),
        Dumper=_Dumper,
        sort_keys=False,
        default_flow_style=False,
        allow_unicode=True,
        width=100,
    )
    return text.encode("utf-8")


def sorted_plain(value: JsonValue) -> JsonValue:
    """A JSON-like value with every mapping's keys sorted, so free-form data dumps stably."""
    if isinstance(value, dict):
        return {key: sorted_plain(value[key]) for key in sorted(value)}
    if isinstance(value, list):
        return [sorted_plain(item) for item in value]
    return value


def format_time(value: datetime) -> str:
    """ISO-8601 UTC with microseconds and a Z suffix, e.g. 2025-01-02T03:04:05.000000Z."""
    return value.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def pose_dict(pose: Pose) -> dict[str, Flow]:
    """Pose.to_dict with its vectors written inline."""
    plain = pose.to_dict()
    return {key: Flow(plain[key]) for key in ("position_m", "quat_wxyz")}


def load_yaml(
    file: str, data: bytes, limits: ModelLimits = DEFAULT_LIMITS, budget: NodeBudget | None = None
) -> Fields:
    """Parse YAML bytes safely within limits (see yaml_guard); the top level must be a mapping."""
    top = load_document(file, data, limits, budget)
    if not isinstance(top, dict):
        got = "an empty document" if top is None else type_name(top)
        raise ModelFormatError(f"{file}: the top level must be a mapping, got {got}")
    return Fields(file, top)


_MISSING = object()
T = TypeVar("T")


class Fields:
    """A YAML mapping read field by field; every error says '<file>: field '<path>' ...'."""

    def __init__(self, file: str, data: Mapping[Any, Any], prefix: str = "") -> None:
        self.file = file
        self.data = data
        self.prefix = prefix

    def path(self, key: str) -> str:
        """The dotted field path of key."""
        return f"{self.prefix}.{key}" if self.prefix else key

    def error(self, key: str, message: str) -> ModelFormatError:
        """A ModelFormatError about field key."""
        return ModelFormatError(f"{self.where(key)} {message}")

    def has(self, key: str) -> bool:
        """Whether key is present (even if null)."""
        return key in self.data

    def get(self, key: str, default: object = _MISSING) -> Any:
        """The raw value of key; a missing key is an error unless a default is given."""
        if key in self.data:
            return self.data[key]
        if default is _MISSING:
            raise ModelFormatError(f"{self.file}: required field '{self.path(key)}' is missing")
        return default

    def where(self, key: str) -> str:
        """'<file>: field '<path>'', how an error about key starts."""
        return f"{self.file}: field '{self.path(key)}'"

    def text(self, key: str, *, allow_empty: bool = False, default: object = _MISSING) -> str:
        """A string field without control characters (tab and newline allowed)."""
        return check_text(self.get(key, default), self.where(key), allow_empty=allow_empty)

    def checked(self, key: str, check: Callable[[object, str], T]) -> T:
        """Field key passed through one of moc.model.values' checks (e.g. check_time_s)."""
        return check(self.get(key), self.where(key))

    def optional_text(self, key: str) -> str | None:
        """A string field that may be null or absent."""
        if self.get(key, None) is None:
            return None
        return self.text(key)

    def number(
        self,
        key: str,
        *,
        min_value: float | None = None,
        max_value: float | None = None,
        default: object = _MISSING,
    ) -> float:
        """A finite int-or-float field within [min_value, max_value]."""
        value = self.get(key, default)
        return check_number(value, self.where(key), min_value=min_value, max_value=max_value)

    def integer(
        self,
        key: str,
        *,
        min_value: int | None = None,
        max_value: int | None = None,
        default: object = _MISSING,
    ) -> int:
        """An integer field (bools are not) within bounds, and always within 64 bits."""
        value = self.get(key, default)
        return check_integer(value, self.where(key), min_value=min_value, max_value=max_value)

    def optional_integer(
        self, key: str, *, min_value: int | None = None, max_value: int | None = None
    ) -> int | None:
        """An integer field that may be null or absent."""
        if self.get(key, None) is None:
            return None
        return self.integer(key, min_value=min_value, max_value=max_value)

    def numbers(
        self,
        key: str,
        length: int,
        *,
        min_value: float | None = None,
        max_value: float | None = None,
    ) -> list[float]:
        """A list of exactly `length` finite numbers, each within [min_value, max_value]."""
        value = self.get(key)
        if not isinstance(value, list) or len(value) != length:
            raise self.error(key, f"must be a list of {length} numbers, got {show(value)}")
        return [
            check_number(item, self.where(f"{key}[{i}]"), min_value=min_value, max_value=max_value)
            for i, item in enumerate(value)
        ]

    def integers(
        self, key: str, length: int, *, min_value: int | None = None, max_value: int | None = None
    ) -> list[int]:
        """A list of exactly `length` integers, each within bounds and 64 bits."""
        value = self.get(key)
        if (
            not isinstance(value, list)
            or len(value) != length
            or any(isinstance(v, bool) or not isinstance(v, int) for v in value)
        ):
            raise self.error(key, f"must be a list of {length} integers, got {show(value)}")
        return [
            check_integer(v, self.where(f"{key}[{i}]"), min_value=min_value, max_value=max_value)
            for i, v in enumerate(value)
        ]

    def texts(self, key: str, *, default: object = _MISSING) -> list[str]:
        """A list of non-empty strings without control characters."""
        value = self.get(key, default)
        if not isinstance(value, list):
            raise self.error(key, f"must be a list of strings, got {type_name(value)}")
        return [check_text(item, self.where(f"{key}[{i}]")) for i, item in enumerate(value)]

    def mapping(self, key: str, *, default: object = _MISSING) -> Fields:
        """A nested mapping field."""
        value = self.get(key, default)
        if not isinstance(value, dict):
            raise self.error(key, f"must be a mapping, got {type_name(value)}")
        return Fields(self.file, value, self.path(key))

    def items(self, key: str) -> list[Fields]:
        """A list of mappings, each read with path key[i]."""
        value = self.get(key)
        if not isinstance(value, list):
            raise self.error(key, f"must be a list, got {type_name(value)}")
        out = []
        for i, item in enumerate(value):
            if not isinstance(item, dict):
                raise self.error(f"{key}[{i}]", f"must be a mapping, got {type_name(item)}")
            out.append(Fields(self.file, item, self.path(f"{key}[{i}]")))
        return out

    def entries(self) -> Iterator[tuple[str, Any]]:
        """(key, value) pairs; every key must be a string."""
        for key, value in self.data.items():
            if not isinstance(key, str):
                raise ModelFormatError(
                    f"{self.file}: field '{self.prefix or '<top>'}' has a non-string key "
                    f"{show(key)}"
                )
            yield key, value

    def plain(self, key: str, *, default: object = _MISSING) -> dict[str, JsonValue]:
        """A free-form mapping of JSON-like values."""
        value = self.get(key, default)
        if not isinstance(value, dict):
            raise self.error(key, f"must be a mapping, got {type_name(value)}")
        checked = plain_value(value, self.where(key))
        assert isinstance(checked, dict)
        return checked

    def timestamp(self, key: str) -> datetime:
        """An ISO-8601 time with a timezone (written as ...Z) from 1970 to 2199, in UTC."""
        value = self.get(key)
        if isinstance(value, str):
            try:
                parsed = datetime.fromisoformat(value)
            except ValueError:
                raise self.error(key, f"must be an ISO-8601 time, got {show(value)}") from None
        elif isinstance(value, datetime):
            parsed = value  # an unquoted YAML timestamp
        else:
            raise self.error(key, f"must be an ISO-8601 time string, got {show(value)}")
        if parsed.tzinfo is None or parsed.utcoffset() is None:
            raise self.error(key, f"must include a timezone (e.g. a Z suffix), got {show(value)}")
        return as_utc(parsed, self.where(key))

    def pose(self, key: str) -> Pose:
        """A Pose in to_dict form: position_m (3 numbers, metres), quat_wxyz (4, non-zero)."""
        sub = self.mapping(key)
        position = sub.numbers("position_m", 3, min_value=-MAX_DISTANCE_M, max_value=MAX_DISTANCE_M)
        quat = sub.numbers("quat_wxyz", 4, min_value=-MAX_QUATERNION, max_value=MAX_QUATERNION)
        if float(np.linalg.norm(quat)) < 1e-9:
            raise sub.error("quat_wxyz", "must not be the zero quaternion")
        return Pose(position_m=np.array(position), quat_wxyz=np.array(quat))

    def choice(self, key: str, choices: tuple[str, ...]) -> str:
        """A string field restricted to choices."""
        value = self.get(key)
        if value not in choices:
            raise self.error(key, f"must be one of {', '.join(choices)}, got {show(value)}")
        assert isinstance(value, str)
        return value


@contextmanager
def in_file(file: str) -> Iterator[None]:
    """Prefix ModelFormatErrors raised by dataclass checks with the file being read."""
    try:
        yield
    except ModelFormatError as error:
        message = str(error)
        if message.startswith(f"{file}:"):
            raise
        raise ModelFormatError(f"{file}: {message}") from None
