"""What every API route shares: the prefix, the error body, documented error statuses, and
reading a request body under a size limit."""

from __future__ import annotations

from typing import Any

from fastapi import Request
from pydantic import BaseModel

from moc.errors import ModelFormatError
from moc.model.schema import check_model_id
from moc.server.ingest import RequestError

API = "/api/v1"

# Why each status is answered; a route documents the ones it can give.
ERROR_REASONS: dict[int, str] = {
    400: "Bad request: a parameter, header or body is malformed (the detail names it)",
    401: "A lab's API token is needed, or the one given is unknown or revoked",
    403: "The object belongs to another lab",
    404: "No such model, object, upload or file",
    408: "The request's body did not arrive in time",
    409: "Conflicts with what is stored (a model version is never overwritten)",
    413: "The request, a file or the model is over a size limit",
    415: "The body is not of a supported type",
    422: "The request or the uploaded model is invalid (the detail names the file and field)",
    429: "Too many requests from this client; retry after Retry-After seconds",
    503: "The server is busy or its database is unavailable; retry later",
}
# Any request can be refused by the guard in front of every route (moc.server.middleware).
GUARD_STATUSES = (400, 408, 413)


class ErrorBody(BaseModel):
    """Every error answer: what was wrong, in words that name the parameter, file or field."""

    detail: str


def errors(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """The OpenAPI `responses` of a route that can answer these error statuses."""
    wanted = sorted(set(statuses) | set(GUARD_STATUSES) | {422})
    return {s: {"model": ErrorBody, "description": ERROR_REASONS[s]} for s in wanted}


def binary_body(*media_types: str, description: str) -> dict[str, Any]:
    """An OpenAPI requestBody for a route that reads raw bytes (not JSON) itself.

    Such a route does not look at Content-Type: any of media_types (application/octet-stream
    among them, for generic clients and fuzzers) is the same to it.
    """
    schema = {"type": "string", "format": "binary"}
    return {
        "requestBody": {
            "required": True,
            "description": description,
            "content": {m: {"schema": schema} for m in media_types},
        }
    }


async def read_body(request: Request, limit: int) -> bytes:
    """The request body, refused (413) as soon as it is known to be over limit bytes."""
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


def checked_model_id(model_id: str, what: str = "model id") -> str:
    """model_id if it is a model id (a canonical UUID), else a 400 naming the problem."""
    if len(model_id) > 64:
        raise RequestError(f"{what} must be a UUID, got {len(model_id)} characters")
    try:
        return check_model_id(model_id, what)
    except ModelFormatError as exc:
        raise RequestError(str(exc)) from None
