"""The server's FastAPI application, built from ServerSettings by create_app."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Annotated, Any

from fastapi import Depends, FastAPI, Header, Query, Request
from fastapi.responses import FileResponse, JSONResponse, Response, StreamingResponse
from pydantic import BaseModel, Field
from sqlalchemy import text
from starlette.concurrency import run_in_threadpool

from moc.errors import ConfigError, ModelFormatError
from moc.model import SCAN_KINDS
from moc.model.schema import check_model_id
from moc.server.blobs import BlobStore, ChecksumMismatchError, StorageError, UploadTooLargeError
from moc.server.catalog import Catalog, Lab
from moc.server.db import DatabaseError, make_engine
from moc.server.ingest import (
    RequestError,
    build_archive,
    check_manifest,
    extract_archive,
    store_bundle,
    validate_upload,
)
from moc.server.photo import MAX_PHOTO_BYTES, PhotoIndex, decode_photo

SETTINGS_ENV = "MOC_SERVER_SETTINGS"  # JSON settings of worker processes
# Metadata back ends by URL scheme; the embedded default keeps it beside the blobs.
DATABASE_SCHEMES: tuple[str, ...] = ("sqlite", "postgresql")
API = "/api/v1"
STALE_UPLOAD_S = 7 * 24 * 3600.0


@dataclass(frozen=True, kw_only=True)
class ServerSettings:
    """Where the server keeps its data and who may read it."""

    data_dir: Path  # blobs (and the embedded SQLite database) live here
    database_url: str | None = None  # None: sqlite:///<data_dir>/moc.sqlite3
    public_reads: bool = True  # reads need no token
    max_blob_bytes: int = 512 * 1024 * 1024  # one file of a model
    max_model_bytes: int = 2 * 1024 * 1024 * 1024  # all files of a model together
    max_request_bytes: int = 64 * 1024 * 1024  # one request body; larger files go in chunks
    photo_views_per_object: int = 12

    def __post_init__(self) -> None:
        if self.database_url is not None:
            scheme = self.database_url.split(":", 1)[0].split("+", 1)[0]
            if "://" not in self.database_url or scheme not in DATABASE_SCHEMES:
                raise ConfigError(
                    f"database URL {self.database_url!r} is not supported; use one of: "
                    + ", ".join(f"{s}://..." for s in DATABASE_SCHEMES)
                )
        for name in (
            "max_blob_bytes",
            "max_model_bytes",
            "max_request_bytes",
            "photo_views_per_object",
        ):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")

    def to_json(self) -> str:
        """The settings as JSON (for worker processes; see app_from_environment)."""
        fields = {f: getattr(self, f) for f in self.__dataclass_fields__}
        fields["data_dir"] = str(Path(self.data_dir).resolve())
        return json.dumps(fields)

    @classmethod
    def from_json(cls, text: str) -> ServerSettings:
        """Settings from to_json's text."""
        fields = json.loads(text)
        fields["data_dir"] = Path(fields["data_dir"])
        return cls(**fields)

    @property
    def resolved_database_url(self) -> str:
        """The metadata database's URL (the embedded SQLite file when none was given)."""
        return self.database_url or f"sqlite:///{Path(self.data_dir) / 'moc.sqlite3'}"


class UploadRequest(BaseModel):
    """Open (or resume) the upload of one model folder: its id and every file in it."""

    model_id: str = Field(max_length=64)
    files: list[dict[str, Any]] = Field(max_length=20_000)


def _http_error(status: int, message: str, headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse({"detail": message}, status_code=status, headers=headers)


async def _read_body(request: Request, limit: int) -> bytes:
    """The request body, refused (413) as soon as it grows past limit bytes."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise RequestError(
            f"request body of {declared} bytes is over the {limit}-byte limit", status=413
        )
    parts: list[bytes] = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise RequestError(f"request body is over the {limit}-byte limit", status=413)
        parts.append(chunk)
    return b"".join(parts)


def _check_model_id(model_id: str) -> str:
    """model_id if it is a model id (a canonical UUID), else a 400 naming the problem."""
    if len(model_id) > 64:
        raise RequestError(f"model id must be a UUID, got {len(model_id)} characters")
    try:
        return check_model_id(model_id, "model id")
    except ModelFormatError as exc:
        raise RequestError(str(exc)) from None


def _lab(request: Request, authorization: str | None) -> Lab | None:
    if authorization is None:
        return None
    scheme, _, token = authorization.partition(" ")
    if scheme.lower() != "bearer" or not token:
        raise RequestError("Authorization must be 'Bearer <token>'", status=401)
    catalog: Catalog = request.app.state.catalog
    lab = catalog.lab_for_token(token.strip())
    if lab is None:
        raise RequestError("the API token is not valid (unknown or revoked)", status=401)
    return lab


def _writer(request: Request, authorization: Annotated[str | None, Header()] = None) -> Lab:
    """The lab whose token came with a write request (401 without one)."""
    lab = _lab(request, authorization)
    if lab is None:
        raise RequestError(
            "this request needs a lab's API token (Authorization: Bearer …)", status=401
        )
    return lab


def _reader(request: Request, authorization: Annotated[str | None, Header()] = None) -> Lab | None:
    """The reading lab, if any; a token is required unless reads are public."""
    lab = _lab(request, authorization)
    if lab is None and not request.app.state.settings.public_reads:
        raise RequestError("reads on this server need an API token", status=401)
    return lab


Writer = Annotated[Lab, Depends(_writer)]
Reader = Annotated[Lab | None, Depends(_reader)]


def create_app(settings: ServerSettings) -> FastAPI:
    """The object database's web application for these settings."""
    data_dir = Path(settings.data_dir)
    data_dir.mkdir(parents=True, exist_ok=True)
    blobs = BlobStore(data_dir / "blobs", max_blob_bytes=settings.max_blob_bytes)
    blobs.sweep_partials(older_than_s=STALE_UPLOAD_S)
    catalog = Catalog(make_engine(settings.resolved_database_url))
    catalog.migrate()
    catalog.analyze()  # fresh planner statistics: search plans depend on them
    photos = PhotoIndex(catalog, blobs, views_per_object=settings.photo_views_per_object)
    app = FastAPI(
        title="moc object database",
        summary="Upload, search and download object models scanned by robots.",
    )
    app.state.settings = settings
    app.state.blobs = blobs
    app.state.catalog = catalog
    app.state.photos = photos

    @app.exception_handler(RequestError)
    async def _request_error(_request: Request, exc: RequestError) -> JSONResponse:
        headers = {"WWW-Authenticate": "Bearer"} if exc.status == 401 else None
        return _http_error(exc.status, str(exc), headers)

    @app.exception_handler(StorageError)
    async def _storage_error(_request: Request, exc: StorageError) -> JSONResponse:
        status = 413 if isinstance(exc, UploadTooLargeError) else 400
        if isinstance(exc, ChecksumMismatchError):
            status = 422
        return _http_error(status, str(exc))

    @app.exception_handler(DatabaseError)
    async def _database_error(_request: Request, exc: DatabaseError) -> JSONResponse:
        return _http_error(503, str(exc))

    @app.get("/healthz", summary="Liveness: the server answers, its database and blob folder work")
    def healthz() -> dict[str, Any]:
        ok = (blobs.root / "sha256").is_dir()
        try:
            with catalog.engine.connect() as conn:
                conn.execute(text("SELECT 1"))
        except Exception:  # any database failure means "not healthy", reported, not raised
            ok = False
        return {"status": "ok" if ok else "degraded", "database": catalog.backend}

    # ------------------------------------------------------------------ uploads
    @app.post(f"{API}/uploads", status_code=201, summary="Open or resume a model upload")
    def open_upload(body: UploadRequest, lab: Writer) -> JSONResponse:
        """Announce a model folder's files; the answer says which ones the server still needs."""
        model_id = _check_model_id(body.model_id)
        manifest = check_manifest(
            body.files,
            max_blob_bytes=settings.max_blob_bytes,
            max_model_bytes=settings.max_model_bytes,
        )
        opened = catalog.open_upload(lab, model_id, manifest)
        if opened["state"] == "committed":
            record = catalog.get_version(model_id)
            return JSONResponse({**opened, "missing": [], "model": record}, status_code=200)
        missing = _missing(opened["upload_id"], manifest)
        return JSONResponse({**opened, "missing": missing}, status_code=201)

    def _partial_id(upload_id: str, digest: str) -> str:
        return f"{upload_id}-{digest[:16]}"

    def _missing(upload_id: str, manifest: tuple[Any, ...]) -> list[dict[str, Any]]:
        out = []
        for entry in manifest:
            if not blobs.exists(entry.sha256):
                received = blobs.upload_offset(_partial_id(upload_id, entry.sha256))
                out.append({**entry.to_dict(), "received_bytes": received})
        return out

    def _entry(upload: dict[str, Any], digest: str) -> Any:
        for entry in upload["manifest"]:
            if entry.sha256 == digest:
                return entry
        raise RequestError(
            f"blob {digest[:64]} is not a file of upload {upload['upload_id']}", status=404
        )

    @app.get(f"{API}/uploads/{{upload_id}}", summary="An open upload: the files still missing")
    def upload_status(upload_id: str, lab: Writer) -> dict[str, Any]:
        """Which files (and how many bytes of a chunked one) the server has not received."""
        upload = catalog.get_upload(upload_id, lab)
        return {
            "upload_id": upload_id,
            "model_id": upload["model_id"],
            "state": "open",
            "missing": _missing(upload_id, upload["manifest"]),
        }

    @app.put(
        f"{API}/uploads/{{upload_id}}/blobs/{{sha256}}",
        status_code=201,
        summary="Send one whole file of an upload (checked against its sha256)",
    )
    async def put_blob(
        upload_id: str, sha256: str, request: Request, lab: Writer
    ) -> dict[str, Any]:
        upload = await run_in_threadpool(catalog.get_upload, upload_id, lab)
        entry = _entry(upload, sha256)
        body = await _read_body(request, min(settings.max_request_bytes, entry.size_bytes))
        if len(body) != entry.size_bytes:
            raise RequestError(f"{entry.path}: announced {entry.size_bytes} bytes, got {len(body)}")
        await run_in_threadpool(blobs.put, body, sha256=sha256)
        return {"sha256": sha256, "size_bytes": len(body), "complete": True}

    @app.post(
        f"{API}/uploads/{{upload_id}}/bundle",
        status_code=201,
        summary="Send several whole files of an upload as one uncompressed tar "
        "(members named by their sha256)",
    )
    async def post_bundle(
        upload_id: str,
        request: Request,
        lab: Writer,
        commit: Annotated[
            bool,
            Query(description="also commit the upload after storing the bundle (its last one)"),
        ] = False,
    ) -> Response:
        upload = await run_in_threadpool(catalog.get_upload, upload_id, lab)
        body = await _read_body(request, settings.max_request_bytes)
        wanted = {e.sha256: e for e in upload["manifest"]}
        stored = await run_in_threadpool(store_bundle, body, blobs, wanted)
        if not commit:
            return JSONResponse({"stored": stored}, status_code=201)
        # A small model's files fit in one bundle: one request less per push.
        record = await run_in_threadpool(_commit, upload, lab)
        return JSONResponse({**record, "stored": stored}, status_code=201)

    def _commit(upload: dict[str, Any], lab: Lab) -> dict[str, Any]:
        info = validate_upload(blobs, upload["manifest"], model_id=upload["model_id"])
        return catalog.commit(lab, upload["upload_id"], info, upload["manifest"])

    @app.patch(
        f"{API}/uploads/{{upload_id}}/blobs/{{sha256}}",
        summary="Send a chunk of a large file at a byte offset (resumable)",
    )
    async def patch_blob(
        upload_id: str,
        sha256: str,
        request: Request,
        lab: Writer,
        upload_offset: Annotated[int, Header(ge=0)],
    ) -> dict[str, Any]:
        upload = await run_in_threadpool(catalog.get_upload, upload_id, lab)
        entry = _entry(upload, sha256)
        if blobs.exists(sha256):
            return {"sha256": sha256, "received_bytes": entry.size_bytes, "complete": True}
        body = await _read_body(request, settings.max_request_bytes)
        if upload_offset + len(body) > entry.size_bytes:
            raise RequestError(
                f"{entry.path}: a chunk ending at byte {upload_offset + len(body)} is past the "
                f"announced {entry.size_bytes} bytes"
            )
        partial = _partial_id(upload_id, sha256)
        received = await run_in_threadpool(blobs.append, partial, upload_offset, body)
        complete = received == entry.size_bytes
        if complete:
            await run_in_threadpool(blobs.finish, partial, sha256=sha256)
        return {"sha256": sha256, "received_bytes": received, "complete": complete}

    @app.post(
        f"{API}/uploads/{{upload_id}}/commit",
        status_code=201,
        summary="Check the complete upload as a model and publish it (atomic)",
    )
    def commit_upload(upload_id: str, lab: Writer) -> JSONResponse:
        # A plain JSON response: the record is JSON already, and an upload's hot path
        # should not pay for FastAPI's generic encoding of it.
        return JSONResponse(_commit(catalog.get_upload(upload_id, lab), lab), status_code=201)

    @app.post(
        f"{API}/models",
        status_code=201,
        summary="Upload a whole model folder as one .tar or .tar.gz archive",
    )
    async def upload_archive(request: Request, lab: Writer) -> dict[str, Any]:
        data = await _read_body(request, settings.max_request_bytes)

        def ingest() -> dict[str, Any]:
            manifest = extract_archive(data, blobs, max_model_bytes=settings.max_model_bytes)
            info = validate_upload(blobs, manifest)
            return catalog.commit(lab, None, info, manifest)

        return await run_in_threadpool(ingest)

    # ------------------------------------------------------------------ reading
    @app.get(f"{API}/models", summary="List and search objects (latest version of each)")
    def search_models(
        _lab: Reader,
        q: Annotated[str, Query(max_length=500, description="words of the name or tags")] = "",
        lab: Annotated[str | None, Query(max_length=64)] = None,
        robot: Annotated[str | None, Query(max_length=200)] = None,
        scan_kind: Annotated[str | None, Query(max_length=16)] = None,
        has_experiences: bool | None = None,
        since: datetime | None = None,
        until: datetime | None = None,
        limit: Annotated[int, Query(ge=1, le=200)] = 20,
        cursor: Annotated[str | None, Query(max_length=200)] = None,
    ) -> dict[str, Any]:
        if scan_kind is not None and scan_kind not in SCAN_KINDS:
            raise RequestError(
                f"scan_kind must be one of {', '.join(SCAN_KINDS)}, got {scan_kind!r}"
            )
        for name, when in (("since", since), ("until", until)):
            if when is not None and when.tzinfo is None:
                raise RequestError(f"{name} must carry a time zone, e.g. 2026-01-01T00:00:00Z")
        return catalog.search(
            query=q,
            lab=lab,
            robot=robot,
            scan_kind=scan_kind,
            has_experiences=has_experiences,
            since=since,
            until=until,
            limit=limit,
            cursor=cursor,
        )

    @app.get(f"{API}/models/{{model_id}}", summary="One model version: metadata, files, versions")
    def get_model(model_id: str, _lab: Reader) -> dict[str, Any]:
        return catalog.get_version(_check_model_id(model_id))

    @app.get(f"{API}/objects/{{object_id}}", summary="An object's latest version and its history")
    def get_object(object_id: str, _lab: Reader) -> dict[str, Any]:
        found = catalog.latest_of_object(_check_model_id(object_id))
        return catalog.get_version_by_seq(found)

    @app.get(
        f"{API}/models/{{model_id}}/files/{{path:path}}",
        summary="One file of a model (X-Checksum-Sha256 header)",
    )
    def get_file(model_id: str, path: str, _lab: Reader) -> FileResponse:
        entry = catalog.file_of(_check_model_id(model_id), path)
        digest = entry["sha256"]
        media = (
            "image/png"
            if path.endswith(".png")
            else ("application/yaml" if path.endswith(".yaml") else "application/octet-stream")
        )
        return FileResponse(
            blobs.path(digest),
            media_type=media,
            headers={
                "X-Checksum-Sha256": digest,
                "ETag": f'"{digest}"',
                "Cache-Control": "public, max-age=31536000, immutable",
            },
        )

    @app.get(
        f"{API}/models/{{model_id}}/archive",
        summary="The whole model folder as an uncompressed .tar",
    )
    def get_archive(model_id: str, _lab: Reader) -> StreamingResponse:
        record = catalog.get_version(_check_model_id(model_id))
        entries = [(f["path"], blobs.path(f["sha256"])) for f in record["files"]]
        return StreamingResponse(
            build_archive(entries, model_id),
            media_type="application/x-tar",
            headers={"Content-Disposition": f'attachment; filename="{model_id}.tar"'},
        )

    @app.delete(f"{API}/models/{{model_id}}", summary="Delete a model version of your own lab")
    def delete_model(model_id: str, lab: Writer) -> dict[str, Any]:
        return catalog.delete_version(lab, _check_model_id(model_id))

    @app.post(f"{API}/search/photo", summary="Objects ranked for a photo (PNG or JPEG body)")
    async def search_photo(
        request: Request, _lab: Reader, top: Annotated[int, Query(ge=1, le=50)] = 10
    ) -> dict[str, Any]:
        data = await _read_body(request, MAX_PHOTO_BYTES)

        def run() -> dict[str, Any]:
            rgb = decode_photo(data)
            ranked = photos.query(rgb, top=top)
            found = catalog.latest_of_objects([r["object_id"] for r in ranked])
            results = []
            for r in ranked:
                record = found.get(r["object_id"])
                if record is not None:  # deleted since it was indexed
                    results.append({**r, **record})
            return {"results": results, "indexed_objects": len(photos)}

        return await run_in_threadpool(run)

    @app.get(f"{API}/stats", summary="Objects, versions, labs and robot time contributed")
    def stats(_lab: Reader) -> dict[str, Any]:
        return catalog.stats()

    from moc.server.web import add_web_routes

    add_web_routes(app, catalog)
    return app


def app_from_environment() -> FastAPI:
    """The app for the settings in $MOC_SERVER_SETTINGS (a `moc serve --workers` process)."""
    text = os.environ.get(SETTINGS_ENV)
    if not text:
        raise ConfigError(f"{SETTINGS_ENV} is not set: start workers with moc serve --workers N")
    return create_app(ServerSettings.from_json(text))
