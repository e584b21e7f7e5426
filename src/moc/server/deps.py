"""The FastAPI dependencies routes share: the process's services, catalog and blob store.

create_app keeps the services on app.state; a route names what it needs as a parameter
(`s: ServicesDep`, `catalog: CatalogDep`, ...) and FastAPI hands it over. The lab behind a
request's token is moc.server.auth's Writer and Reader.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from moc.server.blobs import BlobStore
from moc.server.catalog import Catalog
from moc.server.services import Services


# Async, though nothing here waits: FastAPI runs a plain function dependency in a worker
# thread, a hop per request for reading an attribute.
async def get_services(request: Request) -> Services:
    """The services of the app that received request."""
    services: Services = request.app.state.services
    return services


ServicesDep = Annotated[Services, Depends(get_services)]


async def get_catalog(s: ServicesDep) -> Catalog:
    """The app's catalog."""
    return s.catalog


async def get_blobs(s: ServicesDep) -> BlobStore:
    """The app's blob store."""
    return s.blobs


CatalogDep = Annotated[Catalog, Depends(get_catalog)]
BlobsDep = Annotated[BlobStore, Depends(get_blobs)]
