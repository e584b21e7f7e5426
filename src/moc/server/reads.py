"""The reading routes: models, objects, files, archives, search, photo search, statistics."""

from __future__ import annotations

from datetime import datetime
from pathlib import PurePosixPath
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.responses import FileResponse, StreamingResponse
from starlette.concurrency import run_in_threadpool

from moc.model import SCAN_KINDS
from moc.server.answers import Deleted, ModelRecord, PhotoResults, SearchPage, Stats
from moc.server.api import API, binary_body, checked_model_id, errors, read_body
from moc.server.auth import Reader, Writer, client_key
from moc.server.catalog import Lab
from moc.server.deps import BlobsDep, CatalogDep, ServicesDep
from moc.server.ingest import RequestError, build_archive
from moc.server.photo import decode_photo
from moc.server.services import Services

router = APIRouter(prefix=API)

_MEDIA = {".png": "image/png", ".yaml": "application/yaml"}


def _file_headers(digest: str, path: str, *, public: bool) -> dict[str, str]:
    """Caching and download headers of one file of a model."""
    name = PurePosixPath(path).name  # plain ASCII names only (the upload path rule)
    inline = path.endswith(".png")  # pictures open in the browser; data files download
    return {
        "X-Checksum-Sha256": digest,
        "ETag": f'"{digest}"',
        # A file never changes (it is named by its content); on a private server it must
        # not land in a shared cache, and the answer depends on who asks.
        "Cache-Control": (
            "public, max-age=31536000, immutable" if public else "private, max-age=3600"
        ),
        **({} if public else {"Vary": "Authorization"}),
        "Content-Disposition": f'{"inline" if inline else "attachment"}; filename="{name}"',
    }


def _limit_anonymous(s: Services, request: Request, lab: Lab | None, what: str) -> None:
    """A 429 for an anonymous client over its rate of expensive requests (labs are not)."""
    if lab is None:
        s.anonymous.check(client_key(request), what)


@router.get(
    "/models",
    response_model=SearchPage,
    summary="List and search objects (latest version of each)",
    responses=errors(400, 401, 503),
)
def search_models(
    _lab: Reader,
    catalog: CatalogDep,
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
    """The latest version of each object matching every word and filter, newest first."""
    if scan_kind is not None and scan_kind not in SCAN_KINDS:
        raise RequestError(f"scan_kind must be one of {', '.join(SCAN_KINDS)}, got {scan_kind!r}")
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


@router.get(
    "/models/{model_id}",
    response_model=ModelRecord,
    summary="One model version: metadata, files, versions",
    responses=errors(400, 401, 404, 503),
)
def get_model(model_id: str, _lab: Reader, catalog: CatalogDep) -> dict[str, Any]:
    """A stored model version's record."""
    return catalog.get_version(checked_model_id(model_id))


@router.get(
    "/objects/{object_id}",
    response_model=ModelRecord,
    summary="An object's latest version and its history",
    responses=errors(400, 401, 404, 503),
)
def get_object(object_id: str, _lab: Reader, catalog: CatalogDep) -> dict[str, Any]:
    """The record of an object's latest version."""
    found = catalog.latest_of_object(checked_model_id(object_id, "object id"))
    return catalog.get_version_by_seq(found)


@router.get(
    "/models/{model_id}/files/{path:path}",
    summary="One file of a model (X-Checksum-Sha256 header)",
    response_class=FileResponse,
    responses={
        200: {"content": {"application/octet-stream": {}}, "description": "the file"},
        **errors(400, 401, 404, 503),
    },
)
def get_file(
    model_id: str, path: str, _lab: Reader, s: ServicesDep, blobs: BlobsDep
) -> FileResponse:
    """One file of a stored model, by its path in the model folder."""
    if len(path) > 255:
        raise RequestError(f"file path longer than 255 characters: {path[:60]!r}…", status=404)
    entry = s.catalog.file_of(checked_model_id(model_id), path)
    digest = entry["sha256"]
    return FileResponse(
        blobs.path(digest),
        media_type=_MEDIA.get(PurePosixPath(path).suffix, "application/octet-stream"),
        headers=_file_headers(digest, path, public=s.settings.public_reads),
    )


@router.get(
    "/models/{model_id}/archive",
    summary="The whole model folder as an uncompressed .tar",
    response_class=StreamingResponse,
    responses={
        200: {"content": {"application/x-tar": {}}, "description": "the model folder"},
        **errors(400, 401, 404, 429, 503),
    },
)
def get_archive(
    model_id: str, request: Request, lab: Reader, s: ServicesDep, blobs: BlobsDep
) -> StreamingResponse:
    """A stored model's folder as a tar, streamed from the blob store."""
    _limit_anonymous(s, request, lab, "archive download")
    record = s.catalog.get_version(checked_model_id(model_id))
    entries = [(f["path"], blobs.path(f["sha256"])) for f in record["files"]]
    headers = {"Content-Disposition": f'attachment; filename="{model_id}.tar"'}
    if not s.settings.public_reads:
        headers.update({"Cache-Control": "private, no-store", "Vary": "Authorization"})
    return StreamingResponse(
        build_archive(entries, model_id), media_type="application/x-tar", headers=headers
    )


@router.delete(
    "/models/{model_id}",
    response_model=Deleted,
    summary="Delete a model version of your own lab",
    responses=errors(400, 401, 403, 404, 503),
)
def delete_model(model_id: str, lab: Writer, catalog: CatalogDep) -> dict[str, Any]:
    """Hide a model version of the lab's; its object's previous version is latest again."""
    return catalog.delete_version(lab, checked_model_id(model_id))


def _rank_photo(s: Services, data: bytes, top: int) -> dict[str, Any]:
    """The top objects for a photo's bytes, each with its latest version's record."""
    rgb = decode_photo(data, s.photo_limits)
    with s.photo_slots.held():
        ranked = s.photos.query(rgb, top=top)
    found = s.catalog.latest_of_objects([r["object_id"] for r in ranked])
    results = []
    for r in ranked:
        record = found.get(r["object_id"])
        if record is not None:  # deleted since it was indexed
            results.append({**r, **record})
    return {"results": results, "indexed_objects": len(s.photos)}


@router.post(
    "/search/photo",
    response_model=PhotoResults,
    summary="Objects ranked for a photo (PNG or JPEG body)",
    responses=errors(400, 401, 413, 415, 429, 503),
    openapi_extra=binary_body(
        "image/png", "image/jpeg", "application/octet-stream", description="a PNG or JPEG"
    ),
)
async def search_photo(
    request: Request,
    lab: Reader,
    s: ServicesDep,
    top: Annotated[int, Query(ge=1, le=50)] = 10,
) -> dict[str, Any]:
    """The objects that look most like the photo, best first."""
    _limit_anonymous(s, request, lab, "photo search")
    data = await read_body(request, s.settings.limits.max_photo_bytes)
    return await run_in_threadpool(_rank_photo, s, data, top)


@router.get(
    "/stats",
    response_model=Stats,
    summary="Objects, versions, labs and robot time contributed",
    responses=errors(401, 503),
)
def stats(_lab: Reader, catalog: CatalogDep) -> dict[str, Any]:
    """What the server holds: objects, versions, labs, robot and human time, bytes."""
    return catalog.stats()
