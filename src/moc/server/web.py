"""The website: server-rendered pages over the catalog (no JavaScript build step).

Pages are plain HTML from Jinja2 templates (autoescaped) in moc/server/templates; images
and downloads are links to the JSON API's file and archive routes, so the website adds no
second way of reading blobs. Query parameters are taken as raw strings and checked here,
so a bad one is a 400 page that says what is wrong, never FastAPI's 422 JSON or a 500.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from datetime import UTC, date, datetime, time
from pathlib import Path
from typing import Any
from urllib.parse import quote, urlencode

from fastapi import APIRouter, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.responses import HTMLResponse, Response
from jinja2 import Environment, FileSystemLoader
from starlette.exceptions import HTTPException as StarletteHTTPException

from moc.errors import ModelFormatError
from moc.model import SCAN_KINDS
from moc.model.schema import check_model_id
from moc.server.api import API
from moc.server.catalog import MAX_PAGE, Catalog
from moc.server.db import DatabaseError
from moc.server.deps import CatalogDep
from moc.server.ingest import RequestError

TEMPLATES = Path(__file__).with_name("templates")
PAGE_SIZE = 24
# The same limits as the JSON search route, so a page never asks what the API would refuse.
MAX_QUERY_CHARS = 500
MAX_FIELD_CHARS = {"lab": 64, "robot": 200, "cursor": 200}
_TRUE = ("yes", "true", "1", "on")
_FALSE = ("no", "false", "0", "off")
_CONTROL = re.compile(r"[\x00-\x1f\x7f]")
_DAY = re.compile(r"^\d{4}-\d{2}-\d{2}$")


class PageError(Exception):
    """A request the website answers with an error page (status, short title, message)."""

    def __init__(self, status: int, title: str, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.title = title
        self.message = message


def _shown(text: str) -> str:
    """text quoted for an error message, cut so a huge parameter does not make a huge page."""
    return repr(text[:80]) + ("…" if len(text) > 80 else "")


# ------------------------------------------------------------------ formatting
def format_duration(seconds: float) -> str:
    """A time span for people: '42 s', '5 min', '2 h 05 min', '3 d 4 h'."""
    s = max(0.0, float(seconds))
    if s < 60:
        return f"{s:.0f} s"
    minutes = round(s / 60)
    if minutes < 60:
        return f"{minutes} min"
    hours, minutes = divmod(minutes, 60)
    if hours < 48:
        return f"{hours} h {minutes:02d} min"
    days, hours = divmod(hours, 24)
    return f"{days} d {hours} h"


def format_bytes(size: float) -> str:
    """A size in bytes for people (decimal units): '812 B', '81.8 kB', '2.1 GB'."""
    value = float(size)
    if value < 1000:
        return f"{value:.0f} B"
    for unit in ("kB", "MB"):
        value /= 1000
        if value < 1000:
            return f"{value:.1f} {unit}"
    return f"{value / 1000:.1f} GB"


def format_when(stamp: str | None) -> str:
    """An ISO-8601 UTC time from a record as 'YYYY-MM-DD HH:MM UTC' (as given if unreadable)."""
    if not stamp:
        return "—"
    try:
        when = datetime.fromisoformat(stamp)
    except ValueError:
        return stamp
    if when.tzinfo is not None:
        when = when.astimezone(UTC)
    return when.strftime("%Y-%m-%d %H:%M UTC")


def format_day(stamp: str | None) -> str:
    """An ISO-8601 UTC time from a record as its day, 'YYYY-MM-DD'."""
    return format_when(stamp).removesuffix(" UTC").split(" ")[0]


def format_metres(value: float | None) -> str:
    """A length for people: '0.25 m' from 10 cm up, else millimetres ('10 mm', '0.625 mm')."""
    if value is None:
        return "—"
    v = float(value)
    if abs(v) >= 0.1 or v == 0:
        return f"{v:.3g} m"
    return f"{v * 1000:.3g} mm"


def format_rate(successes: float, attempts: float) -> str:
    """A success rate as a percentage ('—' without attempts)."""
    return "—" if attempts <= 0 else f"{100.0 * successes / attempts:.0f} %"


# ------------------------------------------------------------------ URLs
def file_url(model_id: str, path: str) -> str:
    """The API URL of one file of a model."""
    return f"{API}/models/{quote(model_id, safe='')}/files/{quote(path, safe='/')}"


def model_url(model_id: str) -> str:
    """The web page of one model version."""
    return f"/models/{quote(model_id, safe='')}"


def object_url(object_id: str) -> str:
    """The web page of an object (its latest version)."""
    return f"/objects/{quote(object_id, safe='')}"


def list_url(**params: str) -> str:
    """The object list with these (non-empty) query parameters."""
    kept = {k: v for k, v in params.items() if v}
    return "/?" + urlencode(kept) if kept else "/"


# ------------------------------------------------------------------ the list's query
@dataclass(frozen=True, kw_only=True)
class ListQuery:
    """The object list's search and filters, checked (form values kept for the form)."""

    q: str = ""
    lab: str = ""
    robot: str = ""
    scan_kind: str = ""
    has_experiences: bool | None = None
    since: datetime | None = None
    since_text: str = ""
    cursor: str = ""
    limit: int = PAGE_SIZE

    @property
    def narrowed(self) -> bool:
        """Whether a filter (other than the search words) narrows the list."""
        return bool(
            self.lab
            or self.robot
            or self.scan_kind
            or self.has_experiences is not None
            or self.since is not None
        )

    @property
    def filtered(self) -> bool:
        """Whether search words or a filter narrow the list."""
        return bool(self.q.strip()) or self.narrowed

    @property
    def experiences_text(self) -> str:
        """The has_experiences form value ('', 'yes' or 'no')."""
        return "" if self.has_experiences is None else ("yes" if self.has_experiences else "no")

    def params(self, *, cursor: str = "") -> dict[str, str]:
        """The query parameters that reproduce this list (at cursor)."""
        return {
            "q": self.q,
            "lab": self.lab,
            "robot": self.robot,
            "scan_kind": self.scan_kind,
            "has_experiences": self.experiences_text,
            "since": self.since_text,
            "limit": "" if self.limit == PAGE_SIZE else str(self.limit),
            "cursor": cursor,
        }


def known_id(kind: str, value: str) -> str:
    """value if it can be a stored id (a canonical UUID), else the 404 the catalog would give.

    Checked before the database sees it, so no odd bytes (NUL, which PostgreSQL refuses)
    or megabyte-long ids reach SQL.
    """
    try:
        return check_model_id(value, kind)
    except ModelFormatError:
        raise PageError(404, "Not found", f"no {kind} {value[:64]!r} on this server") from None


def _bad(message: str) -> PageError:
    return PageError(400, "Bad request", message)


def parse_list_query(params: Mapping[str, str]) -> ListQuery:
    """The list's query from URL parameters; PageError (400) naming the first bad one."""
    values: dict[str, str] = {}
    for name in ("q", "lab", "robot", "scan_kind", "has_experiences", "since", "cursor", "limit"):
        raw = params.get(name, "") or ""
        if _CONTROL.search(raw.replace("\t", " ")):
            raise _bad(f"{name} must not contain control characters")
        values[name] = raw if name == "q" else raw.strip()
    if len(values["q"]) > MAX_QUERY_CHARS:
        raise _bad(
            f"q (the search) may be at most {MAX_QUERY_CHARS} characters, got {len(values['q'])}"
        )
    for name, limit in MAX_FIELD_CHARS.items():
        if len(values[name]) > limit:
            raise _bad(f"{name} may be at most {limit} characters, got {len(values[name])}")
    scan_kind = values["scan_kind"]
    if scan_kind and scan_kind not in SCAN_KINDS:
        raise _bad(f"scan_kind must be one of {', '.join(SCAN_KINDS)}, got {_shown(scan_kind)}")
    has_exp: bool | None = None
    flag = values["has_experiences"].lower()
    if flag in _TRUE:
        has_exp = True
    elif flag in _FALSE:
        has_exp = False
    elif flag:
        raise _bad(f"has_experiences must be yes or no, got {_shown(values['has_experiences'])}")
    since = _parse_since(values["since"]) if values["since"] else None
    limit = PAGE_SIZE
    if values["limit"]:
        digits = values["limit"].isascii() and values["limit"].isdigit()
        if not digits or not 1 <= int(values["limit"]) <= MAX_PAGE:
            raise _bad(f"limit must be a whole number 1..{MAX_PAGE}, got {_shown(values['limit'])}")
        limit = int(values["limit"])
    return ListQuery(
        q=values["q"],
        lab=values["lab"],
        robot=values["robot"],
        scan_kind=scan_kind,
        has_experiences=has_exp,
        since=since,
        since_text=values["since"],
        cursor=values["cursor"],
        limit=limit,
    )


def _parse_since(text: str) -> datetime:
    """A date (midnight UTC) or ISO-8601 time (UTC when it names no zone)."""
    try:
        if _DAY.match(text):
            return datetime.combine(date.fromisoformat(text), time(), UTC)
        when = datetime.fromisoformat(text)
    except ValueError:
        raise _bad(
            f"since must be a date like 2026-01-31 (or an ISO-8601 time), got {_shown(text)}"
        ) from None
    try:
        # In UTC now: a zone offset at the calendar's very ends would overflow later, in SQL.
        return (when if when.tzinfo is not None else when.replace(tzinfo=UTC)).astimezone(UTC)
    except OverflowError:
        raise _bad(f"since is outside the calendar once in UTC, got {_shown(text)}") from None


# ------------------------------------------------------------------ view models
def card_view(record: Mapping[str, Any]) -> dict[str, Any]:
    """What an object's card in the list shows, from a search record."""
    thumb = record.get("thumbnail_path")
    return {
        **record,
        "url": object_url(record["object_id"]),
        "thumbnail_url": file_url(record["model_id"], thumb) if thumb else None,
        "lab_url": list_url(lab=record["lab"]),
        "robot_url": list_url(robot=record["robot"]),
    }


def _dict(value: object) -> dict[str, Any]:
    return dict(value) if isinstance(value, Mapping) else {}


def _list(value: object) -> list[Any]:
    return list(value) if isinstance(value, list) else []


def _registration_view(
    model_id: str, summary: Mapping[str, Any], paths: set[str]
) -> list[dict[str, Any]]:
    """The registration pictures a model's page shows, with their heights when known."""
    registration = []
    listed = _list(summary.get("registration"))
    if not listed:  # a summary without the list: the pictures, heights unknown
        listed = [{"file": p} for p in sorted(paths) if p.startswith("registration/")]
    for entry in listed:
        entry = _dict(entry)
        path = entry.get("file")
        if isinstance(path, str) and path in paths and path.endswith(".png"):
            registration.append(
                {
                    "name": Path(path).stem,
                    "url": file_url(model_id, path),
                    "height_m": entry.get("height_m"),
                    "m_per_px": entry.get("m_per_px"),
                }
            )
    return registration


def _grasps_view(record: Mapping[str, Any], summary: Mapping[str, Any]) -> dict[str, Any]:
    """A model's grasp experience for its page: counts, rates, the proposals tried."""
    grasps = _dict(summary.get("grasps"))
    attempts = int(grasps.get("attempts", record.get("grasp_attempts", 0)) or 0)
    successes = int(grasps.get("successes", record.get("grasp_successes", 0)) or 0)
    estimates = {
        e.get("grasp_index"): e.get("mean") for e in map(_dict, _list(grasps.get("best_estimates")))
    }
    tried = []
    for t in map(_dict, _list(grasps.get("tried"))):
        n = int(t.get("successes", 0)) + int(t.get("failures", 0))
        mean = estimates.get(t.get("grasp_index"))
        tried.append(
            {
                **t,
                "attempts": n,
                "rate": format_rate(t.get("successes", 0), n),
                "estimate": "—" if mean is None else f"{100.0 * float(mean):.0f} %",
            }
        )
    return {
        "proposals": int(grasps.get("proposals", 0) or 0),
        "attempts": attempts,
        "successes": successes,
        "rate": format_rate(successes, attempts),
        "chosen_index": grasps.get("chosen_index"),
        "tried": tried,
    }


def model_view(record: Mapping[str, Any]) -> dict[str, Any]:
    """What a model version's page shows, from Catalog.get_version's record."""
    model_id: str = record["model_id"]
    summary = _dict(record.get("summary"))
    files = sorted(_list(record.get("files")), key=lambda f: f["path"])
    paths = {f["path"] for f in files}
    crops = [
        {"name": Path(f["path"]).stem, "url": file_url(model_id, f["path"])}
        for f in files
        if f["path"].startswith("crops/") and f["path"].endswith(".png")
    ]
    depth = _dict(summary.get("depth")) or None
    if depth is not None:
        picture = depth.get("picture")
        depth["url"] = (
            file_url(model_id, picture) if isinstance(picture, str) and picture in paths else None
        )
    versions = [
        {
            **v,
            "url": model_url(v["model_id"]),
            "current": v["model_id"] == model_id,
        }
        for v in map(_dict, _list(record.get("versions")))
    ]
    latest = next((v for v in versions if v.get("is_latest")), None)
    phases = [
        {"name": name, **_dict(times)} for name, times in _dict(summary.get("phases")).items()
    ]
    return {
        **record,
        "url": model_url(model_id),
        "object_url": object_url(record["object_id"]),
        "archive_url": f"{API}/models/{quote(model_id, safe='')}/archive",
        "archive_name": f"{model_id}.tar",
        "lab_url": list_url(lab=record["lab"]),
        "robot_url": list_url(robot=record["robot"]),
        "kind_url": list_url(scan_kind=record["scan_kind"]),
        "tag_links": [{"tag": t, "url": list_url(q=t)} for t in record.get("tags") or []],
        "files": [{**f, "url": file_url(model_id, f["path"])} for f in files],
        "crops": crops,
        "registration": _registration_view(model_id, summary, paths),
        "depth": depth,
        "grasps": _grasps_view(record, summary),
        "versions": versions,
        "version_count": len(versions),
        "latest": latest,
        "phases": phases,
    }


# ------------------------------------------------------------------ the routes
def make_environment() -> Environment:
    """The Jinja2 environment of the website's templates (autoescaped, with its filters)."""
    env = Environment(
        loader=FileSystemLoader(TEMPLATES),
        autoescape=True,  # every template is HTML; names and tags come from uploaders
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters.update(
        duration=format_duration,
        bytes=format_bytes,
        when=format_when,
        day=format_day,
        metres=format_metres,
    )
    env.globals.update(api_docs="/docs", scan_kinds=SCAN_KINDS, page_size=PAGE_SIZE)
    return env


ERROR_TITLES = {400: "Bad request", 401: "Sign-in needed", 404: "Not found", 408: "Too slow"}


def error_page_html(status: int, message: str, env: Environment | None = None) -> str:
    """The website's error page for status, saying message (for the guard in front, too)."""
    title = ERROR_TITLES.get(status, "Request refused")
    template = (env or _ENV).get_template("error.html")
    return template.render(status=status, title=title, message=message)


def _wants_html(request: Request) -> bool:
    return "text/html" in request.headers.get("accept", "")


_ENV = make_environment()


router = APIRouter(include_in_schema=False)


def _render(name: str, context: dict[str, Any], status: int = 200) -> HTMLResponse:
    """The page template name renders with context, answered with status."""
    html = _ENV.get_template(name).render(**context)
    return HTMLResponse(html, status_code=status)


def _error_page(status: int, title: str, message: str) -> HTMLResponse:
    """The website's error page (with the WWW-Authenticate a 401 must carry)."""
    response = _render("error.html", {"status": status, "title": title, "message": message}, status)
    if status == 401:
        response.headers["WWW-Authenticate"] = "Bearer"
    return response


def _check_reader(request: Request, catalog: Catalog) -> None:
    """PageError 401 unless reads are public or the request has a valid lab token."""
    if request.app.state.settings.public_reads:
        return
    scheme, _, token = request.headers.get("authorization", "").partition(" ")
    if scheme.lower() == "bearer" and catalog.lab_for_token(token.strip()) is not None:
        return
    raise PageError(
        401,
        "Sign-in needed",
        "Reading this server needs a lab's API token (Authorization: Bearer …); "
        "the website has no sign-in page yet.",
    )


def _guarded(request: Request, catalog: Catalog, build: Callable[[], Response]) -> Response:
    """build()'s page, or the error page for what it (or the reader check) refused."""
    try:
        _check_reader(request, catalog)
        return build()
    except PageError as exc:
        return _error_page(exc.status, exc.title, exc.message)
    except RequestError as exc:
        title = {404: "Not found", 401: "Sign-in needed"}.get(exc.status, "Bad request")
        # The catalog's own words, as the API gives them: they name the id or parameter.
        return _error_page(exc.status, title, str(exc))
    except DatabaseError as exc:
        return _error_page(503, "Database unavailable", str(exc))


def _index_page(request: Request, catalog: Catalog) -> Response:
    """The object list for the request's search and filters: one page of cards."""
    query = parse_list_query(request.query_params)
    found = catalog.search(
        query=query.q,
        lab=query.lab or None,
        robot=query.robot or None,
        scan_kind=query.scan_kind or None,
        has_experiences=query.has_experiences,
        since=query.since,
        limit=query.limit,
        cursor=query.cursor or None,
    )
    next_cursor = found["next_cursor"]
    context = {
        "query": query,
        "stats": catalog.stats(),
        "items": [card_view(r) for r in found["items"]],
        "next_url": list_url(**query.params(cursor=next_cursor)) if next_cursor else None,
        "first_url": list_url(**query.params()) if query.cursor else None,
    }
    return _render("index.html", context)


def _object_page(catalog: Catalog, object_id: str) -> Response:
    """The page of an object's latest version."""
    seq = catalog.latest_of_object(known_id("object", object_id))
    return _render("model.html", {"m": model_view(catalog.get_version_by_seq(seq))})


def _model_page(catalog: Catalog, model_id: str) -> Response:
    """The page of one model version."""
    record = catalog.get_version(known_id("model", model_id))
    return _render("model.html", {"m": model_view(record)})


@router.get("/", response_class=HTMLResponse)
def index(request: Request, catalog: CatalogDep) -> Response:
    """The website's front page: the object list, searched and filtered."""
    return _guarded(request, catalog, lambda: _index_page(request, catalog))


@router.get("/objects/{object_id}", response_class=HTMLResponse)
def object_page(object_id: str, request: Request, catalog: CatalogDep) -> Response:
    """An object's page (its latest version's)."""
    return _guarded(request, catalog, lambda: _object_page(catalog, object_id))


@router.get("/models/{model_id}", response_class=HTMLResponse)
def model_page(model_id: str, request: Request, catalog: CatalogDep) -> Response:
    """A model version's page."""
    return _guarded(request, catalog, lambda: _model_page(catalog, model_id))


async def not_found(request: Request, exc: Exception) -> Response:
    """An HTML 404 page for a browser asking for a page that does not exist.

    The API (and any other status) keeps FastAPI's JSON answer. create_app installs this
    as the app's handler of HTTP exceptions (a router cannot have exception handlers).
    """
    assert isinstance(exc, StarletteHTTPException)
    path = request.url.path
    if exc.status_code == 404 and _wants_html(request) and not path.startswith(API + "/"):
        return _error_page(404, "Not found", f"There is no page at {path[:200]}.")
    return await http_exception_handler(request, exc)
