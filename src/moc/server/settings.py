"""The server's settings: where it keeps its data, who may read, and its limits."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from moc.errors import ConfigError
from moc.server.policy import ServerLimits

# Metadata back ends by URL scheme; the embedded default keeps it beside the blobs.
DATABASE_SCHEMES: tuple[str, ...] = ("sqlite", "postgresql")


@dataclass(frozen=True, kw_only=True)
class ServerSettings:
    """Where the server keeps its data, who may read it, and what a request may cost."""

    data_dir: Path  # blobs (and the embedded SQLite database) live here
    database_url: str | None = None  # None: sqlite:///<data_dir>/moc.sqlite3
    public_reads: bool = True  # reads need no token
    photo_views_per_object: int = 12
    limits: ServerLimits = field(default_factory=ServerLimits)
    collect_garbage: bool = True  # run the periodic collector while the app runs

    def __post_init__(self) -> None:
        if self.database_url is not None:
            scheme = self.database_url.split(":", 1)[0].split("+", 1)[0]
            if "://" not in self.database_url or scheme not in DATABASE_SCHEMES:
                raise ConfigError(
                    f"database URL {self.database_url!r} is not supported; use one of: "
                    + ", ".join(f"{s}://..." for s in DATABASE_SCHEMES)
                )
        if self.photo_views_per_object < 1:
            raise ConfigError(
                f"photo_views_per_object must be >= 1, got {self.photo_views_per_object}"
            )
        if not isinstance(self.limits, ServerLimits):
            raise ConfigError(f"limits must be ServerLimits, got {type(self.limits).__name__}")

    def to_json(self) -> str:
        """The settings as JSON (for worker processes; see app_from_environment)."""
        fields: dict[str, Any] = {
            "data_dir": str(Path(self.data_dir).resolve()),
            "database_url": self.database_url,
            "public_reads": self.public_reads,
            "photo_views_per_object": self.photo_views_per_object,
            "limits": self.limits.to_dict(),
            "collect_garbage": self.collect_garbage,
        }
        return json.dumps(fields)

    @classmethod
    def from_json(cls, text: str) -> ServerSettings:
        """Settings from to_json's text."""
        fields = json.loads(text)
        fields["data_dir"] = Path(fields["data_dir"])
        fields["limits"] = ServerLimits.from_dict(fields.get("limits", {}))
        return cls(**fields)

    @property
    def resolved_database_url(self) -> str:
        """The metadata database's URL (the embedded SQLite file when none was given)."""
        return self.database_url or f"sqlite:///{Path(self.data_dir) / 'moc.sqlite3'}"
