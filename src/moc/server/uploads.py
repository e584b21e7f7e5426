"""The upload routes: open an upload, send its files (whole, bundled or in chunks), commit.

A lab's token is checked before any body is read, and every body is read under its own
size limit. Files wait in the upload's staging folder until the commit has read them as a
model; a model the commit refuses takes its files with it, so nothing refused is kept.
"""

from __future__ import annotations

import json
from typing import Annotated, Any

from fastapi import APIRouter, Header, Query, Request
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel, Field, ValidationError
from starlette.concurrency import run_in_threadpool

from moc.server.answers import (
    BlobReceived,
    BundleCommitted,
    BundleStored,
    ChunkReceived,
    MissingFile,
    ModelRecord,
    OpenUpload,
    StoredUpload,
    UploadAnswer,
)
from moc.server.api import API, binary_body, checked_model_id, errors, read_body
from moc.server.auth import Writer
from moc.server.catalog import Lab
from moc.server.deps import ServicesDep
from moc.server.ingest import (
    FileEntry,
    RequestError,
    check_manifest,
    extract_archive,
    store_bundle,
    validate_upload,
    validation_bytes,
)
from moc.server.services import Services
from moc.server.staging import staged_archive_id

router = APIRouter(prefix=API)


class UploadRequest(BaseModel):
    """Open (or resume) the upload of one model folder: its id and every file in it."""

    model_id: str = Field(max_length=64, description="the model's id (a UUID, from model.yaml)")
    files: list[dict[str, Any]] = Field(
        description="every file of the folder: {path, sha256, size_bytes}, model.yaml included"
    )


def _validation_message(exc: ValidationError) -> str:
    parts = []
    for problem in exc.errors()[:5]:
        where = ".".join(str(p) for p in problem.get("loc", ())) or "body"
        parts.append(f"{where}: {problem.get('msg', 'invalid')}")
    return "; ".join(parts)


def _missing(s: Services, upload_id: str, manifest: tuple[FileEntry, ...]) -> list[MissingFile]:
    """The files of an upload not received whole yet, with the bytes received of each."""
    absent = set(s.staging.missing(upload_id, [e.sha256 for e in manifest]))
    return [
        MissingFile(**e.to_dict(), received_bytes=s.staging.received(upload_id, e.sha256))
        for e in manifest
        if e.sha256 in absent
    ]


def _parse_upload_request(raw: bytes) -> UploadRequest:
    """The upload request in a body; a 400 (not JSON) or 422 (not the request's shape)."""
    try:
        return UploadRequest.model_validate(json.loads(raw))
    except RecursionError:
        raise RequestError("the body is nested too deeply to be an upload request") from None
    except (ValueError, UnicodeDecodeError) as exc:
        if isinstance(exc, ValidationError):
            raise RequestError(_validation_message(exc), status=422) from None
        raise RequestError(f"the body must be a JSON object: {exc}"[:300]) from None


def _open(s: Services, lab: Lab, body: UploadRequest) -> OpenUpload | StoredUpload:
    """Open (or resume) lab's upload of body's model; stored already if it is."""
    model_id = checked_model_id(body.model_id)
    manifest = check_manifest(body.files, s.upload_limits)
    opened = s.catalog.open_upload(lab, model_id, manifest)
    if opened["state"] == "committed":
        record = ModelRecord.model_validate(s.catalog.get_version(model_id))
        return StoredUpload(**opened, missing=[], model=record)
    return OpenUpload(**opened, missing=_missing(s, opened["upload_id"], manifest))


@router.post(
    "/uploads",
    status_code=201,
    response_model=UploadAnswer,
    summary="Open or resume a model upload",
    responses={
        200: {
            "model": StoredUpload,
            "description": "The model is stored already with these files (its record)",
        },
        **errors(400, 401, 409, 413, 503),
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {"application/json": {"schema": UploadRequest.model_json_schema()}},
        }
    },
)
async def open_upload(
    request: Request, response: Response, lab: Writer, s: ServicesDep
) -> OpenUpload | StoredUpload:
    """Announce a model folder's files; the answer says which ones the server still needs.

    The body is read only after the token is checked, and only up to the manifest limit.
    """
    raw = await read_body(request, s.settings.limits.max_manifest_bytes)
    body = _parse_upload_request(raw)
    opened = await run_in_threadpool(_open, s, lab, body)
    if isinstance(opened, StoredUpload):
        response.status_code = 200  # nothing was opened: the model is there already
    return opened


def _entry_of(upload: dict[str, Any], digest: str) -> FileEntry:
    """The file of an upload with this sha256 (404 if it has none)."""
    for entry in upload["manifest"]:
        if entry.sha256 == digest:
            return entry  # type: ignore[no-any-return]
    raise RequestError(
        f"blob {digest[:64]!r} is not a file of upload {upload['upload_id']}", status=404
    )


@router.get(
    "/uploads/{upload_id}",
    response_model=OpenUpload,
    summary="An open upload: the files still missing",
    responses=errors(401, 404),
)
def upload_status(upload_id: str, lab: Writer, s: ServicesDep) -> OpenUpload:
    """Which files (and how many bytes of a chunked one) the server has not received."""
    upload = s.catalog.get_upload(upload_id, lab)
    return OpenUpload(
        upload_id=upload_id,
        model_id=upload["model_id"],
        state="open",
        missing=_missing(s, upload_id, upload["manifest"]),
    )


@router.put(
    "/uploads/{upload_id}/blobs/{sha256}",
    status_code=201,
    response_model=BlobReceived,
    summary="Send one whole file of an upload (checked against its sha256)",
    responses=errors(400, 401, 404, 413, 422),
    openapi_extra=binary_body("application/octet-stream", description="the file's bytes"),
)
async def put_blob(
    upload_id: str, sha256: str, request: Request, lab: Writer, s: ServicesDep
) -> BlobReceived:
    """Store one whole file of an upload; its bytes must have the announced size and sha256."""
    upload = await run_in_threadpool(s.catalog.get_upload, upload_id, lab)
    entry = _entry_of(upload, sha256)
    body = await read_body(request, min(s.settings.limits.max_request_bytes, entry.size_bytes))
    if len(body) != entry.size_bytes:
        raise RequestError(f"{entry.path}: announced {entry.size_bytes} bytes, got {len(body)}")
    await run_in_threadpool(s.staging.put, upload_id, [(body, sha256)])
    return BlobReceived(sha256=sha256, size_bytes=len(body), complete=True)


@router.post(
    "/uploads/{upload_id}/bundle",
    status_code=201,
    response_model=BundleStored | BundleCommitted,
    summary="Send several whole files of an upload as one uncompressed tar "
    "(members named by their sha256)",
    responses=errors(400, 401, 403, 404, 409, 413, 503),
    openapi_extra=binary_body(
        "application/x-tar", "application/octet-stream", description="an uncompressed tar"
    ),
)
async def post_bundle(
    upload_id: str,
    request: Request,
    lab: Writer,
    s: ServicesDep,
    commit: Annotated[
        bool,
        Query(description="also commit the upload after storing the bundle (its last one)"),
    ] = False,
) -> Response:
    """Store the files of a tar bundle in an upload (and commit it, with ?commit=true)."""
    upload = await run_in_threadpool(s.catalog.get_upload, upload_id, lab)
    body = await read_body(request, s.settings.limits.max_request_bytes)
    wanted = {e.sha256: e for e in upload["manifest"]}
    stored = await run_in_threadpool(store_bundle, body, s.staging, upload_id, wanted)
    # Plain JSON responses, as for commit_upload: the record is JSON already.
    if not commit:
        return JSONResponse({"stored": stored}, status_code=201)
    # A small model's files fit in one bundle: one request less per push.
    record = await run_in_threadpool(commit_upload_files, s, upload, lab)
    return JSONResponse({**record, "stored": stored}, status_code=201)


def commit_upload_files(s: Services, upload: dict[str, Any], lab: Lab) -> dict[str, Any]:
    """Validate an upload as a model, move its files into the store, record it."""
    limits = s.settings.limits
    upload_id: str = upload["upload_id"]
    manifest: tuple[FileEntry, ...] = upload["manifest"]
    need = validation_bytes(s.staging, upload_id, manifest, limits.model)
    try:
        with s.validation.held(need):
            info = validate_upload(
                s.staging,
                upload_id,
                manifest,
                model_id=upload["model_id"],
                limits=limits.model,
            )
    except RequestError as exc:
        if exc.status == 422:  # refused as a model: the upload is over, keep nothing
            s.catalog.abandon_upload(upload_id)
            s.staging.discard(upload_id)
        raise
    s.staging.commit(upload_id, [e.sha256 for e in manifest])
    record = s.catalog.commit(lab, upload_id, info, manifest)
    s.staging.discard(upload_id)
    return record


@router.patch(
    "/uploads/{upload_id}/blobs/{sha256}",
    response_model=ChunkReceived,
    summary="Send a chunk of a large file at a byte offset (resumable)",
    responses=errors(400, 401, 404, 413, 422),
    openapi_extra=binary_body(
        "application/offset+octet-stream",
        "application/octet-stream",
        description="bytes from Upload-Offset on",
    ),
)
async def patch_blob(
    upload_id: str,
    sha256: str,
    request: Request,
    lab: Writer,
    s: ServicesDep,
    upload_offset: Annotated[int, Header(ge=0, le=2**62)],
) -> ChunkReceived:
    """Store the bytes of a file of an upload from Upload-Offset on; complete once all came."""
    upload = await run_in_threadpool(s.catalog.get_upload, upload_id, lab)
    entry = _entry_of(upload, sha256)
    if s.staging.source(upload_id, sha256) is not None:
        return ChunkReceived(sha256=sha256, received_bytes=entry.size_bytes, complete=True)
    body = await read_body(request, s.settings.limits.max_request_bytes)
    if upload_offset + len(body) > entry.size_bytes:
        raise RequestError(
            f"{entry.path}: a chunk ending at byte {upload_offset + len(body)} is past the "
            f"announced {entry.size_bytes} bytes"
        )
    received = await run_in_threadpool(s.staging.append, upload_id, sha256, upload_offset, body)
    complete = received == entry.size_bytes
    if complete:
        await run_in_threadpool(s.staging.finish, upload_id, sha256)
    return ChunkReceived(sha256=sha256, received_bytes=received, complete=complete)


@router.post(
    "/uploads/{upload_id}/commit",
    status_code=201,
    response_model=ModelRecord,
    summary="Check the complete upload as a model and publish it (atomic)",
    responses=errors(401, 403, 404, 409, 503),
)
def commit_upload(upload_id: str, lab: Writer, s: ServicesDep) -> JSONResponse:
    """Publish an upload whose files have all arrived; the new model's record."""
    # A plain JSON response: the record is JSON already, and an upload's hot path
    # should not pay for FastAPI's generic encoding of it.
    upload = s.catalog.get_upload(upload_id, lab)
    return JSONResponse(commit_upload_files(s, upload, lab), status_code=201)


def _ingest_archive(s: Services, data: bytes, lab: Lab) -> dict[str, Any]:
    """Stage an archive's files, validate them as a model and record it; its record."""
    limits = s.settings.limits
    staged = staged_archive_id()
    try:
        manifest = extract_archive(data, s.staging, staged, s.upload_limits)
        need = validation_bytes(s.staging, staged, manifest, limits.model)
        with s.validation.held(need):
            info = validate_upload(s.staging, staged, manifest, limits=limits.model)
        s.staging.commit(staged, [e.sha256 for e in manifest])
        return s.catalog.commit(lab, None, info, manifest)
    finally:
        s.staging.discard(staged)


@router.post(
    "/models",
    status_code=201,
    response_model=ModelRecord,
    summary="Upload a whole model folder as one .tar or .tar.gz archive",
    responses=errors(400, 401, 403, 409, 413, 503),
    openapi_extra=binary_body(
        "application/x-tar",
        "application/gzip",
        "application/octet-stream",
        description="the model folder as a .tar or .tar.gz",
    ),
)
async def upload_archive(request: Request, lab: Writer, s: ServicesDep) -> dict[str, Any]:
    """Store a whole model folder sent as one archive; the new model's record."""
    data = await read_body(request, s.settings.limits.max_request_bytes)
    return await run_in_threadpool(_ingest_archive, s, data, lab)
