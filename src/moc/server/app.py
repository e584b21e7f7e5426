"""The server's FastAPI application, built from ServerSettings by create_app."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fastapi import FastAPI

from moc.errors import ConfigError
from moc.server.blobs import BlobStore

# Metadata back ends by URL scheme; the embedded default keeps it beside the blobs.
DATABASE_SCHEMES: tuple[str, ...] = ("sqlite", "postgresql")


@dataclass(frozen=True, kw_only=True)
class ServerSettings:
    """Where the server keeps its data and who may read it."""

    data_dir: Path  # blobs (and the embedded SQLite database) live here
    database_url: str | None = None  # None: sqlite:///<data_dir>/moc.sqlite3
    public_reads: bool = True  # reads need no token
    max_blob_bytes: int = 512 * 1024 * 1024

    def __post_init__(self) -> None:
        if self.database_url is not None:
            scheme = self.database_url.split(":", 1)[0].split("+", 1)[0]
            if "://" not in self.database_url or scheme not in DATABASE_SCHEMES:
                raise ConfigError(
                    f"database URL {self.database_url!r} is not supported; use one of: "
                    + ", ".join(f"{s}://..." for s in DATABASE_SCHEMES)
                )
        if self.max_blob_bytes < 1:
            raise ConfigError(f"max_blob_bytes must be >= 1, got {self.max_blob_bytes}")

    @property
    def resolved_database_url(self) -> str:
        """The metadata database's URL (the embedded SQLite file when none was given)."""
        return self.database_url or f"sqlite:///{Path(self.data_dir) / 'moc.sqlite3'}"


def create_app(settings: ServerSettings) -> FastAPI:
    """The object database's web application for these settings."""
    blobs = BlobStore(Path(settings.data_dir) / "blobs", max_blob_bytes=settings.max_blob_bytes)
    app = FastAPI(
        title="moc object database",
        summary="Upload, search and download object models scanned by robots.",
    )
    app.state.settings = settings
    app.state.blobs = blobs

    @app.get("/healthz", summary="Liveness: the server answers and its blob folder is there")
    def healthz() -> dict[str, Any]:
        ok = (blobs.root / "sha256").is_dir()
        return {
            "status": "ok" if ok else "degraded",
            "database": settings.resolved_database_url.split(":", 1)[0],
        }

    return app
