"""Who is asking: the lab behind a request's token, for routes that write or read."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Header, Request

from moc.server.catalog import Catalog, Lab
from moc.server.ingest import RequestError


def lab_of(request: Request, authorization: str | None) -> Lab | None:
    """The lab whose token is in the Authorization header (None without one; 401 if invalid)."""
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
    lab = lab_of(request, authorization)
    if lab is None:
        raise RequestError(
            "this request needs a lab's API token (Authorization: Bearer …)", status=401
        )
    return lab


def _reader(request: Request, authorization: Annotated[str | None, Header()] = None) -> Lab | None:
    """The reading lab, if any; a token is required unless reads are public."""
    lab = lab_of(request, authorization)
    if lab is None and not request.app.state.settings.public_reads:
        raise RequestError("reads on this server need an API token", status=401)
    return lab


def client_key(request: Request) -> str:
    """The address an anonymous request came from (what its rate limit is kept by)."""
    return request.client.host if request.client is not None else "unknown"


Writer = Annotated[Lab, Depends(_writer)]
Reader = Annotated[Lab | None, Depends(_reader)]
