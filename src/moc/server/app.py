"""The server's FastAPI application, built from ServerSettings by create_app.

Routes live in moc.server.uploads, moc.server.reads and moc.server.web; in front of all of
them moc.server.middleware's guard refuses bad targets and oversized or stalled bodies and
adds security headers. Every refusal is a JSON {detail} naming what was wrong, with the
status the OpenAPI schema documents for the route.
"""

from __future__ import annotations

import logging
import os
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy import text

from moc.errors import ConfigError
from moc.server.api import API, errors
from moc.server.blobs import ChecksumMismatchError, StorageError, UploadTooLargeError
from moc.server.db import DatabaseError
from moc.server.ingest import RequestError
from moc.server.middleware import GuardMiddleware
from moc.server.reads import add_read_routes
from moc.server.services import Services, build_services
from moc.server.settings import DATABASE_SCHEMES, ServerSettings
from moc.server.uploads import add_upload_routes

__all__ = ["API", "DATABASE_SCHEMES", "SETTINGS_ENV", "ServerSettings", "create_app"]

SETTINGS_ENV = "MOC_SERVER_SETTINGS"  # JSON settings of worker processes
LOG = logging.getLogger("moc.server")


def _error(status: int, message: str, retry_after_s: int | None = None) -> JSONResponse:
    headers = {"WWW-Authenticate": "Bearer"} if status == 401 else {}
    if status in (408, 413):
        # The rest of the body may still be on its way (or never come): not worth reading.
        headers["Connection"] = "close"
    if retry_after_s is not None:
        headers["Retry-After"] = str(retry_after_s)
    return JSONResponse({"detail": message}, status_code=status, headers=headers)


def _validation_detail(exc: RequestValidationError) -> str:
    parts = []
    for problem in exc.errors()[:5]:
        loc = [str(p) for p in problem.get("loc", ())]
        where = f"{loc[0]} parameter {'.'.join(loc[1:])!r}" if len(loc) > 1 else ".".join(loc)
        parts.append(f"{where or 'request'}: {problem.get('msg', 'invalid')}")
    return "; ".join(parts) or "the request is invalid"


def _add_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(RequestError)
    async def _request_error(_request: Request, exc: RequestError) -> JSONResponse:
        return _error(exc.status, str(exc), exc.retry_after_s)

    @app.exception_handler(StorageError)
    async def _storage_error(_request: Request, exc: StorageError) -> JSONResponse:
        status = 413 if isinstance(exc, UploadTooLargeError) else 400
        if isinstance(exc, ChecksumMismatchError):
            status = 422
        return _error(status, str(exc))

    @app.exception_handler(DatabaseError)
    async def _database_error(_request: Request, exc: DatabaseError) -> JSONResponse:
        return _error(503, str(exc), 5)

    @app.exception_handler(RequestValidationError)
    async def _invalid(_request: Request, exc: RequestValidationError) -> JSONResponse:
        # One sentence naming the parameter, like every other refusal (not FastAPI's list).
        return _error(422, _validation_detail(exc))


def create_app(settings: ServerSettings) -> FastAPI:
    """The object database's web application for these settings."""
    services = build_services(settings)

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        if settings.collect_garbage:
            services.collector.start()
        try:
            yield
        finally:
            services.collector.stop()
            # Close the pooled connections now, not whenever the app's cycles are collected
            # (PostgreSQL counts them against max_connections until then).
            services.catalog.engine.dispose()

    app = FastAPI(
        title="moc object database",
        summary="Upload, search and download object models scanned by robots.",
        lifespan=lifespan,
        # No redirects to a slash-less URL: they would be built from the Host header.
        redirect_slashes=False,
    )
    app.state.settings = settings
    app.state.services = services
    app.state.blobs = services.blobs
    app.state.catalog = services.catalog
    app.state.photos = services.photos
    _add_error_handlers(app)
    from moc.server.web import error_page_html

    app.add_middleware(
        GuardMiddleware,  # type: ignore[arg-type]
        max_body_bytes=settings.limits.max_request_bytes,
        body_idle_timeout_s=settings.limits.body_idle_timeout_s,
        error_page=error_page_html,
        api_prefix=API + "/",
    )
    _add_health(app, services)
    add_upload_routes(app, services)
    add_read_routes(app, services)

    from moc.server.web import add_web_routes

    add_web_routes(app, services.catalog)
    return app


def _add_health(app: FastAPI, s: Services) -> None:
    @app.get(
        "/healthz",
        summary="Liveness: the server answers, its database and blob folder work",
        responses=errors(),
    )
    def healthz() -> dict[str, Any]:
        ok = (s.blobs.root / "sha256").is_dir()
        try:
            with s.catalog.engine.connect() as conn:
                conn.execute(text("SELECT 1"))
        except Exception:  # any database failure means "not healthy", reported, not raised
            ok = False
        return {"status": "ok" if ok else "degraded", "database": s.catalog.backend}


def app_from_environment() -> FastAPI:
    """The app for the settings in $MOC_SERVER_SETTINGS (a `moc serve --workers` process)."""
    settings_text = os.environ.get(SETTINGS_ENV)
    if not settings_text:
        raise ConfigError(f"{SETTINGS_ENV} is not set: start workers with moc serve --workers N")
    return create_app(ServerSettings.from_json(settings_text))
