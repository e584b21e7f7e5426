"""The website: server-rendered pages over the catalog (no JavaScript build step)."""

from __future__ import annotations

from fastapi import FastAPI

from moc.server.catalog import Catalog


def add_web_routes(app: FastAPI, catalog: Catalog) -> None:
    """Add the website's pages to app."""
