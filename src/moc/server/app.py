"""The server's FastAPI application, built from ServerSettings by create_app.

Routes live in the APIRouters of moc.server.uploads, moc.server.reads and moc.server.web
(and /healthz here), their answers' shapes in moc.server.answers; what they share reaches
them as dependencies (moc.server.deps, moc.server.auth). In front of all of them
moc.server.middleware's guard refuses bad targets and oversized or stalled bodies and adds
security headers. Every refusal is a JSON {detail} naming what was wrong, with the status
the OpenAPI schema documents for the route.
"""

from __future__ import annotations

import logging
import os
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager

from fastapi import APIRouter, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy import text
from starlette.exceptions import HTTPException as StarletteHTTPException

from moc.errors import ConfigError
from moc.server import reads, uploads, web
from moc.server.answers import Health
from moc.server.api import API, errors
from moc.server.blobs import ChecksumMismatchError, StorageError, UploadTooLargeError
from moc.server.db import DatabaseError
from moc.server.deps import ServicesDep
from moc.server.ingest import RequestError
from moc.server.middleware import GuardMiddleware
from moc.server.services import Services, build_services
from moc.server.settings import DATABASE_SCHEMES, ServerSettings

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


async def _request_error(_request: Request, exc: RequestError) -> JSONResponse:
    """A refusal a route or the catalog raised, with the status it names."""
    return _error(exc.status, str(exc), exc.retry_after_s)


async def _storage_error(_request: Request, exc: StorageError) -> JSONResponse:
    """A file the blob store refused: too large (413), not its sha256 (422), else 400."""
    status = 413 if isinstance(exc, UploadTooLargeError) else 400
    if isinstance(exc, ChecksumMismatchError):
        status = 422
    return _error(status, str(exc))


async def _database_error(_request: Request, exc: DatabaseError) -> JSONResponse:
    """The database is unavailable: a 503 to retry in a few seconds."""
    return _error(503, str(exc), 5)


async def _invalid(_request: Request, exc: RequestValidationError) -> JSONResponse:
    """A parameter FastAPI found invalid: a 422 naming it."""
    # One sentence naming the parameter, like every other refusal (not FastAPI's list).
    return _error(422, _validation_detail(exc))


_ERROR_HANDLERS: dict[type[Exception], Callable[..., Awaitable[JSONResponse]]] = {
    RequestError: _request_error,
    StorageError: _storage_error,
    DatabaseError: _database_error,
    RequestValidationError: _invalid,
}


@asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    """Run the app's garbage collector (if its settings want it) while the app runs."""
    services: Services = app.state.services
    if app.state.settings.collect_garbage:
        services.collector.start()
    try:
        yield
    finally:
        services.collector.stop()
        # Close the pooled connections now, not whenever the app's cycles are collected
        # (PostgreSQL counts them against max_connections until then).
        services.catalog.engine.dispose()


_health = APIRouter()


@_health.get(
    "/healthz",
    response_model=Health,
    summary="Liveness: the server answers, its database and blob folder work",
    responses=errors(),
)
def healthz(s: ServicesDep) -> Health:
    """Whether the blob folder is there and the database answers a query."""
    ok = (s.blobs.root / "sha256").is_dir()
    try:
        with s.catalog.engine.connect() as conn:
            conn.execute(text("SELECT 1"))
    except Exception:  # any database failure means "not healthy", reported, not raised
        ok = False
    return Health(status="ok" if ok else "degraded", database=s.catalog.backend)


def create_app(settings: ServerSettings) -> FastAPI:
    """The object database's web application for these settings."""
    services = build_services(settings)
    app = FastAPI(
        title="moc object database",
        summary="Upload, search and download object models scanned by robots.",
        lifespan=_lifespan,
        # No redirects to a slash-less URL: they would be built from the Host header.
        redirect_slashes=False,
    )
    # What the routes' dependencies (moc.server.deps) and the tests read.
    app.state.settings = settings
    app.state.services = services
    app.state.blobs = services.blobs
    app.state.catalog = services.catalog
    app.state.photos = services.photos
    for kind, handler in _ERROR_HANDLERS.items():
        app.add_exception_handler(kind, handler)
    app.add_middleware(
        GuardMiddleware,  # type: ignore[arg-type]
        max_body_bytes=settings.limits.max_request_bytes,
        body_idle_timeout_s=settings.limits.body_idle_timeout_s,
        error_page=web.error_page_html,
        api_prefix=API + "/",
    )
    # In this order, as paths are matched (and listed in the OpenAPI schema) in it.
    for router in (_health, uploads.router, reads.router, web.router):
        app.include_router(router)
    app.add_exception_handler(StarletteHTTPException, web.not_found)
    return app


def app_from_environment() -> FastAPI:
    """The app for the settings in $MOC_SERVER_SETTINGS (a `moc serve --workers` process)."""
    settings_text = os.environ.get(SETTINGS_ENV)
    if not settings_text:
        raise ConfigError(f"{SETTINGS_ENV} is not set: start workers with moc serve --workers N")
    return create_app(ServerSettings.from_json(settings_text))
