"""The server's limits as one policy: what a request may cost before the work it protects.

Every bound a hostile or careless client could push against is here, with its default,
so an operator sets them in one place (`ServerSettings(limits=...)` or `moc serve --limit
NAME=VALUE`) and docs/server.md lists them. Each is enforced before the work it protects:
body sizes from Content-Length and while reading, before the token where possible; file
counts and sizes from the manifest before anything is stored; what validation decodes
(YAML, images, arrays, point clouds) from the files' own headers, by the model reader's
`ModelLimits`, the same policy `read_model` and `moc pull` apply.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, fields
from typing import Any

from moc.errors import ConfigError
from moc.model.limits import MIB, ModelLimits

GIB = 1024 * MIB


@dataclass(frozen=True, kw_only=True)
class ServerLimits:
    """Sizes, counts, rates, timeouts and collection periods the server enforces."""

    # Requests: refused with 413 before the body is read when Content-Length says so.
    max_request_bytes: int = 64 * MIB  # any request body; larger files go in chunks
    max_manifest_bytes: int = 4 * MIB  # an upload's file list (read after the token check)
    # A basic scan of the YCB mug: 164 files, 7.6 MB, its largest file 1.2 MB (the cached
    # detector vectors); several stable poses (issue 21) multiply that by a few.
    max_files: int = 4096  # files of one model
    max_blob_bytes: int = 64 * MIB  # one file of a model
    max_model_bytes: int = 128 * MIB  # all files of a model together
    # What validating a model may decode (the reader's own limits).
    model: ModelLimits = field(default_factory=ModelLimits)
    # Memory that models being validated at once may hold, per server process: a model
    # waits for room (one larger than the whole budget runs alone).
    validation_budget_bytes: int = 384 * MIB
    # Search by photo, open to anonymous readers.
    max_photo_bytes: int = 20 * MIB
    max_photo_pixels: int = 16 * MIB  # from the image header, before decoding
    photo_side_px: int = 640  # a photo is shrunk to this before it is described
    photo_slots: int = 2  # photos described at once per process; more wait
    photo_wait_s: float = 10.0  # how long a photo waits for a slot before a 503
    # Anonymous requests to expensive routes (photo search, archive download), per client
    # address and server process: a token bucket.
    anonymous_rate_per_s: float = 1.0
    anonymous_burst: int = 10
    # Connections (moc serve): a client must send its request headers within
    # header_timeout_s, and each part of a body within body_idle_timeout_s.
    header_timeout_s: float = 10.0
    body_idle_timeout_s: float = 30.0
    keep_alive_s: int = 30
    max_connections: int = 1000
    # Collection: refused and abandoned uploads, unreferenced blobs.
    gc_interval_s: float = 3600.0  # how often moc serve collects
    gc_grace_s: float = 3600.0  # a blob younger than this (or touched since) is never collected
    stale_upload_s: float = 24 * 3600.0  # an upload untouched this long is abandoned

    def __post_init__(self) -> None:
        for spec in fields(self):
            value = getattr(self, spec.name)
            if spec.name == "model":
                if not isinstance(value, ModelLimits):
                    raise ConfigError(f"ServerLimits.model must be ModelLimits, got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
                raise ConfigError(f"limit {spec.name} must be a number > 0, got {value!r}")
            if spec.type == "int" and not isinstance(value, int):
                raise ConfigError(f"limit {spec.name} must be a whole number, got {value!r}")
        if self.max_blob_bytes > self.max_model_bytes:
            raise ConfigError(
                f"limit max_blob_bytes ({self.max_blob_bytes}) must not exceed max_model_bytes "
                f"({self.max_model_bytes})"
            )

    def to_dict(self) -> dict[str, Any]:
        """The limits as plain JSON values (the model reader's as a nested mapping)."""
        out: dict[str, Any] = {}
        for spec in fields(self):
            value = getattr(self, spec.name)
            out[spec.name] = value.to_dict() if isinstance(value, ModelLimits) else value
        return out

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> ServerLimits:
        """Limits from to_dict's mapping; unknown names are a ConfigError listing the known."""
        known = limit_names()
        unknown = sorted(set(values) - set(known) - {"model"})
        if unknown:
            raise ConfigError(
                f"unknown server limit(s) {', '.join(unknown)}; known: {', '.join(known)}"
            )
        given = dict(values)
        if "model" in given and not isinstance(given["model"], ModelLimits):
            given["model"] = ModelLimits.from_dict(dict(given["model"]))
        return cls(**given)

    def with_settings(self, assignments: list[str]) -> ServerLimits:
        """These limits with NAME=VALUE assignments applied (`moc serve --limit`).

        A model reader limit is named model.NAME (e.g. model.max_image_pixels=1048576).
        """
        top: dict[str, Any] = {}
        model: dict[str, Any] = {}
        for text in assignments:
            name, sep, raw = text.partition("=")
            name = name.strip()
            if not sep or not raw.strip():
                raise ConfigError(f"--limit takes NAME=VALUE, got {text!r}")
            target, key = (model, name[6:]) if name.startswith("model.") else (top, name)
            valid = model_limit_names() if target is model else limit_names()
            if key not in valid:
                raise ConfigError(
                    f"unknown limit {name!r}; known: {', '.join(limit_names())}, "
                    + ", ".join(f"model.{n}" for n in model_limit_names())
                )
            target[key] = _number(name, raw.strip())
        limits = dataclasses.replace(self, **top) if top else self
        if model:
            limits = dataclasses.replace(limits, model=dataclasses.replace(limits.model, **model))
        return limits


def _number(name: str, raw: str) -> int | float:
    try:
        return int(raw)
    except ValueError:
        pass
    try:
        return float(raw)
    except ValueError:
        raise ConfigError(f"limit {name} must be a number, got {raw!r}") from None


def limit_names() -> list[str]:
    """The names of the server's own limits (the model reader's are model.NAME)."""
    return [spec.name for spec in fields(ServerLimits) if spec.name != "model"]


def model_limit_names() -> list[str]:
    """The names of the model reader's limits."""
    return [spec.name for spec in fields(ModelLimits)]
