"""The website's pages, over models uploaded through the real API (TestClient, no browser)."""

from __future__ import annotations

import dataclasses
import hashlib
import html
import io
import re
import tarfile
import uuid
from dataclasses import dataclass
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from moc.model import ObjectModel
from moc.server.app import ServerSettings, create_app
from moc.server.examples import example_model, model_files
from moc.server.web import (
    format_bytes,
    format_day,
    format_duration,
    format_metres,
    format_when,
    parse_list_query,
)

SCRIPT_NAME = "<script>alert(1)</script>"
UNKNOWN = "00000000-0000-4000-8000-000000000000"  # a well-formed model id nothing has


# ------------------------------------------------------------------ helpers (test_browser uses them)
def with_description(model: ObjectModel, description: str) -> ObjectModel:
    """model with its metadata's description replaced."""
    return dataclasses.replace(
        model, metadata=dataclasses.replace(model.metadata, description=description)
    )


def push_blobs(client: TestClient, token: str, model: ObjectModel) -> dict[str, Any]:
    """Upload model file by file (open, PUT each blob, commit); the committed record."""
    headers = {"Authorization": f"Bearer {token}"}
    files = model_files(model)
    manifest = [
        {"path": p, "sha256": hashlib.sha256(b).hexdigest(), "size_bytes": len(b)}
        for p, b in files.items()
    ]
    opened = client.post(
        "/api/v1/uploads", json={"model_id": model.metadata.id, "files": manifest}, headers=headers
    )
    assert opened.status_code == 201, opened.text
    upload_id = opened.json()["upload_id"]
    for entry in opened.json()["missing"]:
        put = client.put(
            f"/api/v1/uploads/{upload_id}/blobs/{entry['sha256']}",
            content=files[entry["path"]],
            headers=headers,
        )
        assert put.status_code == 201, put.text
    committed = client.post(f"/api/v1/uploads/{upload_id}/commit", headers=headers)
    assert committed.status_code == 201, committed.text
    record: dict[str, Any] = committed.json()
    return record


def push_archive(client: TestClient, token: str, model: ObjectModel) -> dict[str, Any]:
    """Upload model as one .tar.gz to POST /api/v1/models; the committed record."""
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
        for path, body in model_files(model).items():
            info = tarfile.TarInfo(f"{model.metadata.id}/{path}")
            info.size = len(body)
            tar.addfile(info, io.BytesIO(body))
    response = client.post(
        "/api/v1/models",
        content=buffer.getvalue(),
        headers={"Authorization": f"Bearer {token}"},
    )
    assert response.status_code == 201, response.text
    record: dict[str, Any] = response.json()
    return record


def card_ids(page: str) -> list[str]:
    """The object ids of the list page's cards, in order."""
    return re.findall(r'<li class="object-card" data-object-id="([^"]+)"', page)


def link_href(page: str, element_id: str) -> str | None:
    """The (unescaped) href of the element with this id, if the page has one."""
    match = re.search(rf'id="{element_id}"[^>]*href="([^"]*)"', page) or re.search(
        rf'href="([^"]*)"[^>]*id="{element_id}"', page
    )
    return None if match is None else html.unescape(match.group(1))


class _TextOf(HTMLParser):
    """Collects the text inside the element with one id (nested elements included)."""

    VOID = frozenset({"area", "br", "col", "hr", "img", "input", "link", "meta", "source", "wbr"})

    def __init__(self, element_id: str) -> None:
        super().__init__()
        self.element_id = element_id
        self.depth = 0  # > 0 while inside the element
        self.found = False
        self.parts: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag in self.VOID:
            return
        if self.depth:
            self.depth += 1
        elif ("id", self.element_id) in attrs and not self.found:
            self.found = True
            self.depth = 1

    def handle_endtag(self, tag: str) -> None:
        if self.depth and tag not in self.VOID:
            self.depth -= 1

    def handle_data(self, data: str) -> None:
        if self.depth:
            self.parts.append(data)


def text_of(page: str, element_id: str) -> str:
    """The text inside the element with this id (tags dropped, whitespace squeezed)."""
    parser = _TextOf(element_id)
    parser.feed(page)
    parser.close()
    assert parser.found, f"no element with id {element_id!r}"
    return " ".join(" ".join(parser.parts).split())


def section(page: str, element_id: str) -> str:
    """The HTML of the <section> with this id."""
    match = re.search(rf'<section id="{element_id}".*?</section>', page, re.DOTALL)
    assert match is not None, f"no section {element_id!r}"
    return match.group(0)


# ------------------------------------------------------------------ a shared, read-only site
@dataclass
class Site:
    """A server with a few objects in it, uploaded once for the module's read-only tests."""

    client: TestClient
    token: str
    mug_v1: dict[str, Any]
    mug: dict[str, Any]  # version 2 of the mug's object
    bowl: dict[str, Any]
    spoon: dict[str, Any]
    script: dict[str, Any]
    mug_model: ObjectModel

    @property
    def objects(self) -> list[dict[str, Any]]:
        """The latest version of every object, newest upload first (the list's order)."""
        return [self.script, self.spoon, self.bowl, self.mug]


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Site:
    """The shared site: a mug in two versions, a bowl, a spoon and a hostile name."""
    app = create_app(ServerSettings(data_dir=tmp_path_factory.mktemp("web")))
    token = app.state.catalog.create_token("lab-x")
    other = app.state.catalog.create_token("lab-y")
    client = TestClient(app)
    mug_v1 = push_blobs(
        client, token, example_model(1, name="red mug", tags=("kitchen", "mug"), attempts=3)
    )
    mug_model = with_description(
        example_model(
            11,
            name="red mug",
            tags=("kitchen", "mug", "ceramic"),
            views=6,
            attempts=9,
            supersedes=mug_v1["model_id"],
        ),
        "A red ceramic mug.\nHandle on the left.",
    )
    mug = push_blobs(client, token, mug_model)
    bowl = push_archive(
        client,
        token,
        example_model(
            2, name="blue bowl", tags=("kitchen",), robot="baxter-07", scan_kind="minimal"
        ),
    )
    spoon = push_archive(client, other, example_model(3, name="steel spoon", tags=("cutlery",)))
    script = push_blobs(
        client,
        other,
        with_description(example_model(4, name=SCRIPT_NAME, tags=("<b>x</b>",)), SCRIPT_NAME),
    )
    return Site(
        client=client,
        token=token,
        mug_v1=mug_v1,
        mug=mug,
        bowl=bowl,
        spoon=spoon,
        script=script,
        mug_model=mug_model,
    )


def get_page(client: TestClient, url: str, status: int = 200, **params: str) -> str:
    """The HTML page at url, checked to have this status."""
    response = client.get(url, params=params or None, headers={"Accept": "text/html"})
    assert response.status_code == status, response.text[:2000]
    assert response.headers["content-type"].startswith("text/html")
    return response.text


# ------------------------------------------------------------------ the list
def test_list_shows_every_objects_latest_version_with_thumbnail_and_stats(site: Site) -> None:
    page = get_page(site.client, "/")
    assert card_ids(page) == [o["object_id"] for o in site.objects]
    # An object's id is its first version's model id; its card shows the latest version.
    assert site.mug["object_id"] == site.mug_v1["model_id"]
    assert re.findall(r'data-model-id="([^"]+)"', page) == [o["model_id"] for o in site.objects]
    for record in site.objects:
        thumb = f"/api/v1/models/{record['model_id']}/files/{record['thumbnail_path']}"
        assert f'src="{thumb}"' in page
        image = site.client.get(thumb)
        assert image.status_code == 200 and image.headers["content-type"] == "image/png"
        assert f'href="/objects/{record["object_id"]}"' in page
    stats = site.client.get("/api/v1/stats").json()
    assert text_of(page, "stat-objects") == "4"
    assert text_of(page, "stat-versions") == "5"
    assert text_of(page, "stat-labs") == "2"
    assert text_of(page, "stat-robot-time") == format_duration(stats["robot_time_s"])
    assert 'id="search"' in page and 'name="q"' in page
    assert link_href(page, "next-page") is None
    assert "No objects" not in page


@pytest.mark.parametrize(
    ("params", "expected"),
    [
        ({"q": "mug"}, ["mug"]),
        ({"q": "KITCHEN"}, ["bowl", "mug"]),
        ({"q": "red mug"}, ["mug"]),
        ({"q": "ceramic"}, ["mug"]),  # a tag of version 2 only
        ({"lab": "lab-y"}, ["script", "spoon"]),
        ({"robot": "baxter-07"}, ["bowl"]),
        ({"scan_kind": "minimal"}, ["bowl"]),
        ({"scan_kind": "basic", "lab": "lab-x"}, ["mug"]),
        ({"has_experiences": "yes"}, ["mug"]),
        ({"has_experiences": "no", "q": "kitchen"}, ["bowl"]),
        ({"since": "2000-01-01"}, ["script", "spoon", "bowl", "mug"]),
        ({"since": "2999-01-01"}, []),
        ({"q": "kitchen", "lab": "", "robot": "", "scan_kind": "", "since": ""}, ["bowl", "mug"]),
    ],
)
def test_search_and_filters(site: Site, params: dict[str, str], expected: list[str]) -> None:
    page = get_page(site.client, "/", **params)
    assert card_ids(page) == [getattr(site, name)["object_id"] for name in expected]
    # The form shows what was asked, so the next search starts from it.
    if params.get("q"):
        assert f'id="search" name="q" value="{html.escape(params["q"])}"' in page
    if params.get("scan_kind"):
        assert f'<option value="{params["scan_kind"]}" selected>' in page
    if params.get("has_experiences"):
        assert f'<option value="{params["has_experiences"]}" selected>' in page
    if not expected:
        assert "No objects match these filters" in text_of(page, "no-results")
    assert 'id="clear-filters"' in page


def test_empty_search_says_so(site: Site) -> None:
    page = get_page(site.client, "/", q="teapot")
    assert card_ids(page) == []
    assert text_of(page, "no-results") == "No objects match “teapot”. Show all objects ."
    page = get_page(site.client, "/", q="teapot", lab="lab-x")
    assert text_of(page, "no-results").startswith("No objects match “teapot” with these filters.")


def test_an_empty_server_says_it_has_no_objects(tmp_path: Path) -> None:
    page = get_page(TestClient(create_app(ServerSettings(data_dir=tmp_path))), "/")
    assert card_ids(page) == []
    assert "No objects on this server yet" in text_of(page, "no-results")
    assert text_of(page, "stat-objects") == "0"


def test_next_page_links_walk_the_whole_list_keeping_the_filters(site: Site) -> None:
    seen: list[str] = []
    url: str | None = "/?q=kitchen&limit=1"
    pages = 0
    while url is not None:
        page = get_page(site.client, url)
        pages += 1
        seen += card_ids(page)
        assert len(card_ids(page)) == 1
        if pages > 1:
            assert link_href(page, "first-page") == "/?q=kitchen&limit=1"
        url = link_href(page, "next-page")
        if url is not None:
            assert "q=kitchen" in url and "limit=1" in url and "cursor=" in url
    assert pages == 2
    assert seen == [site.bowl["object_id"], site.mug["object_id"]]
    everything: list[str] = []
    url = "/?limit=3"
    while url is not None:
        page = get_page(site.client, url)
        everything += card_ids(page)
        url = link_href(page, "next-page")
    assert everything == [o["object_id"] for o in site.objects]


# ------------------------------------------------------------------ an object's page
def test_object_page_shows_the_latest_version(site: Site) -> None:
    record = site.client.get(f"/api/v1/models/{site.mug['model_id']}").json()
    summary = record["summary"]
    page = get_page(site.client, f"/objects/{site.mug['object_id']}")
    assert text_of(page, "object-name") == "red mug"
    assert text_of(page, "lab") == "lab-x"
    assert text_of(page, "robot") == "sim-baxter"
    assert text_of(page, "site") == "example-lab"
    assert text_of(page, "scan-kind") == "basic"
    assert text_of(page, "created") == "2026-01-01 00:00 UTC"
    assert text_of(page, "tags") == "kitchen mug ceramic"
    assert text_of(page, "description") == "A red ceramic mug. Handle on the left."
    assert text_of(page, "robot-time") == format_duration(record["robot_time_s"])
    assert text_of(page, "human-time") == format_duration(record["human_time_s"])
    assert text_of(page, "model-id") == site.mug["model_id"]
    assert text_of(page, "version-badge") == "version 2 of 2"
    assert 'id="superseded"' not in page

    crops = section(page, "crops")
    images = re.findall(r"<img [^>]*>", crops)
    assert len(images) == record["crop_count"] == 6
    assert all('loading="lazy"' in img for img in images)
    for i, img in enumerate(images):
        url = f"/api/v1/models/{site.mug['model_id']}/files/crops/{i:03d}.png"
        assert f'src="{url}"' in img
    assert site.client.get(url).content == model_files(site.mug_model)["crops/005.png"]

    registration = section(page, "registration")
    heights = re.findall(r'<span class="height">([^<]*)</span>', registration)
    assert heights == [format_metres(r["height_m"]) for r in summary["registration"]]
    assert heights == ["0.25 m", "0.45 m"]
    assert registration.count("<img ") == 2

    depth = section(page, "depth")
    assert f'src="/api/v1/models/{site.mug["model_id"]}/files/depth/heightmap.png"' in depth
    assert "7 × 7 cells" in depth

    grasps = summary["grasps"]
    assert text_of(page, "grasp-proposals") == str(grasps["proposals"]) == "4"
    assert text_of(page, "grasp-attempts") == str(grasps["attempts"]) == "9"
    assert text_of(page, "grasp-successes") == str(grasps["successes"])
    assert text_of(page, "grasp-rate") == f"{100 * grasps['successes'] / 9:.0f} %"
    rows = re.findall(r'<tr class="grasp-row[^"]*" data-grasp-index="(\d+)">', page)
    assert [int(r) for r in rows] == [t["grasp_index"] for t in grasps["tried"]]
    assert len(rows) >= 1
    cells = re.findall(
        r'<tr class="grasp-row[^"]*" data-grasp-index="\d+">\s*<td>[^<]*</td>\s*'
        r'<td class="num">(\d+)</td>\s*<td class="num">(\d+)</td>\s*<td class="num">(\d+)</td>'
        r'\s*<td class="num">[^<]*</td>\s*<td class="num">([^<]*)</td>',
        page,
    )
    assert [(int(n), int(ok), int(failed)) for n, ok, failed, _ in cells] == [
        (t["successes"] + t["failures"], t["successes"], t["failures"]) for t in grasps["tried"]
    ]
    learned = {e["grasp_index"]: f"{100 * e['mean']:.0f} %" for e in grasps["best_estimates"]}
    assert [c[3] for c in cells] == [learned[t["grasp_index"]] for t in grasps["tried"]]

    versions = section(page, "versions")
    rows = re.findall(r'<tr class="version-row([^"]*)" data-model-id="([^"]+)">', versions)
    assert rows == [(" current latest", site.mug["model_id"]), ("", site.mug_v1["model_id"])]
    assert f'href="/models/{site.mug_v1["model_id"]}"' in versions
    assert f'href="/models/{site.mug["model_id"]}"' in versions

    assert link_href(page, "download") == f"/api/v1/models/{site.mug['model_id']}/archive"
    listed = re.findall(
        r'<tr class="file-row" data-path="([^"]+)">.*?<code class="sha">([0-9a-f]{64})</code>',
        section(page, "files"),
        re.DOTALL,
    )
    assert dict(listed) == {
        path: hashlib.sha256(body).hexdigest() for path, body in model_files(site.mug_model).items()
    }
    assert f"{format_bytes(record['size_bytes'])}" in section(page, "files")


def test_model_page_of_an_earlier_version_points_to_the_latest(site: Site) -> None:
    page = get_page(site.client, f"/models/{site.mug_v1['model_id']}")
    assert text_of(page, "version-badge") == "version 1 of 2"
    assert text_of(page, "superseded").endswith("The latest is version 2 .")
    assert re.search(
        rf'id="superseded">[^<]*<a href="/models/{site.mug["model_id"]}">version 2</a>', page
    )
    rows = re.findall(r'<tr class="version-row([^"]*)" data-model-id="([^"]+)">', page)
    assert rows == [(" latest", site.mug["model_id"]), (" current", site.mug_v1["model_id"])]
    assert text_of(page, "grasp-attempts") == "3"
    assert len(re.findall(r"<img [^>]*>", section(page, "crops"))) == 4
    assert text_of(page, "tags") == "kitchen mug"


def test_minimal_scan_without_attempts_has_no_height_map_or_grasp_table(site: Site) -> None:
    page = get_page(site.client, f"/objects/{site.bowl['object_id']}")
    assert 'id="depth"' not in page and "heightmap.png" not in page
    assert 'id="grasp-table"' not in page
    assert text_of(page, "no-grasp-experience").startswith("No grasp attempts yet")
    assert text_of(page, "grasp-attempts") == "0"
    assert text_of(page, "grasp-rate") == "—"
    assert text_of(page, "description") == "No description."
    assert text_of(page, "version-badge") == "version 1 of 1"


# ------------------------------------------------------------------ errors and escaping
@pytest.mark.parametrize(
    ("url", "message"),
    [
        ("/objects/no-such-object", "no object 'no-such-object' on this server"),
        (f"/objects/{UNKNOWN}", f"no object '{UNKNOWN}' on this server"),
        (f"/models/{UNKNOWN}", f"no model '{UNKNOWN}' on this server"),
        ("/models/no-such-model", "no model 'no-such-model' on this server"),
        ("/models/" + "x" * 300, "no model '" + "x" * 64 + "' on this server"),
        ("/no/such/page", "There is no page at /no/such/page."),
        ("/objects/a%2Fb", "There is no page at /objects/a/b."),
    ],
)
def test_unknown_ids_are_404_pages(site: Site, url: str, message: str) -> None:
    page = get_page(site.client, url, status=404)
    assert text_of(page, "error-message") == message
    assert "<h1>Not found</h1>" in page


def test_a_nul_in_a_page_path_is_a_400_page(site: Site) -> None:
    page = get_page(site.client, "/models/%00", status=400)
    assert "must not contain control characters" in text_of(page, "error-message")
    assert "<h1>Bad request</h1>" in page


def test_the_api_keeps_its_json_404s(site: Site) -> None:
    unknown = str(uuid.uuid4())
    response = site.client.get(f"/api/v1/models/{unknown}", headers={"Accept": "text/html"})
    assert response.status_code == 404
    assert response.json() == {"detail": f"no model '{unknown}' on this server"}
    response = site.client.get("/api/v1/no-such-route", headers={"Accept": "text/html"})
    assert response.status_code == 404 and response.json() == {"detail": "Not Found"}
    assert site.client.get("/no-such-page").json() == {"detail": "Not Found"}


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"since": "yesterday"}, "since must be a date like 2026-01-31"),
        ({"since": "2026-02-30"}, "since must be a date like 2026-01-31"),
        ({"scan_kind": "full"}, "scan_kind must be one of basic, minimal, other, got 'full'"),
        ({"q": "x" * 501}, "q (the search) may be at most 500 characters, got 501"),
        ({"q": " ".join(f"w{i}" for i in range(17))}, "a query may have at most 16 words"),
        ({"lab": "l" * 65}, "lab may be at most 64 characters"),
        ({"robot": "r" * 201}, "robot may be at most 200 characters"),
        ({"has_experiences": "maybe"}, "has_experiences must be yes or no, got 'maybe'"),
        ({"limit": "0"}, "limit must be a whole number 1..200, got '0'"),
        ({"limit": "many"}, "limit must be a whole number 1..200"),
        ({"limit": "１"}, "limit must be a whole number 1..200"),  # a full-width digit
        ({"since": "9999-12-31T23:00:00-12:00"}, "since is outside the calendar once in UTC"),
        ({"since": "0001-01-01T00:00:00+14:00"}, "since is outside the calendar once in UTC"),
        ({"cursor": "bm9wZQ"}, "cursor 'bm9wZQ' is not one this server gave out"),
        ({"q": "mug\x00"}, "query parameters must not contain control characters"),
    ],
)
def test_bad_parameters_are_400_pages_naming_the_problem(
    site: Site, params: dict[str, str], message: str
) -> None:
    page = get_page(site.client, "/", status=400, **params)
    assert message in text_of(page, "error-message")
    assert "<h1>Bad request</h1>" in page


def test_since_takes_a_date_or_an_iso_time() -> None:
    for text, expected in (
        ("2026-03-04", "2026-03-04T00:00:00+00:00"),
        ("2026-03-04T05:06:07", "2026-03-04T05:06:07+00:00"),  # no zone: UTC
        ("2026-03-04T05:06:07+02:00", "2026-03-04T03:06:07+00:00"),
    ):
        since = parse_list_query({"since": text}).since
        assert since is not None and since.isoformat() == expected
    assert parse_list_query({}).since is None


def test_everything_shown_is_escaped(site: Site) -> None:
    escaped = html.escape(SCRIPT_NAME, quote=False)
    listing = get_page(site.client, "/")
    page = get_page(site.client, f"/objects/{site.script['object_id']}")
    for shown in (listing, page):
        assert SCRIPT_NAME not in shown and "<b>x</b>" not in shown
        assert "<script" not in shown  # the website has no script of its own either
    assert escaped in listing
    assert text_of(page, "object-name") == SCRIPT_NAME
    assert text_of(page, "description") == SCRIPT_NAME
    assert "&lt;b&gt;x&lt;/b&gt;" in section(page, "details")
    # What the visitor typed comes back escaped too (no reflected script).
    searched = get_page(site.client, "/", q='"><script>alert(2)</script>')
    assert "<script>alert(2)" not in searched
    assert 'value="&#34;&gt;&lt;script&gt;alert(2)&lt;/script&gt;"' in searched
    bad = get_page(site.client, "/", status=400, scan_kind="<script>alert(3)</script>")
    assert "<script>alert(3)" not in bad and "&lt;script&gt;alert(3)" in bad


def test_web_pages_are_not_in_the_api_schema(site: Site) -> None:
    paths = site.client.get("/openapi.json").json()["paths"]
    assert "/" not in paths and "/objects/{object_id}" not in paths


# ------------------------------------------------------------------ both metadata back ends
def test_pages_on_each_database_back_end(tmp_path: Path, backend_url: str) -> None:
    # backend_url (tests/server/conftest.py): the embedded SQLite, then PostgreSQL.
    app = create_app(ServerSettings(data_dir=tmp_path / "data", database_url=backend_url))
    token = app.state.catalog.create_token("lab-x")
    client = TestClient(app)
    first = push_blobs(client, token, example_model(1, name="red mug", attempts=2))
    second = push_archive(
        client, token, example_model(21, name="red mug", supersedes=first["model_id"])
    )
    bowl = push_archive(client, token, example_model(2, name="bowl", scan_kind="minimal"))
    assert card_ids(get_page(client, "/")) == [bowl["object_id"], first["object_id"]]
    assert card_ids(get_page(client, "/", q="red", since="2000-01-01", scan_kind="basic")) == [
        first["object_id"]
    ]
    # Version 2 has no attempts: the filter goes by the latest version.
    assert card_ids(get_page(client, "/", has_experiences="yes")) == []
    page = get_page(client, "/", limit="1")
    assert card_ids(get_page(client, link_href(page, "next-page") or "")) == [first["object_id"]]
    page = get_page(client, f"/objects/{first['object_id']}")
    assert text_of(page, "version-badge") == "version 2 of 2"
    assert text_of(page, "model-id") == second["model_id"]
    assert text_of(page, "grasp-attempts") == "0"
    # Odd input is refused before SQL sees it (PostgreSQL would fail on a NUL).
    for url, status in (("/models/%00", 400), (f"/objects/{UNKNOWN}", 404), ("/?lab=%00", 400)):
        get_page(client, url, status=status)
    assert card_ids(get_page(client, "/", since="9999-12-31")) == []


# ------------------------------------------------------------------ private servers
def test_private_server_answers_401_without_a_token(tmp_path: Path) -> None:
    app = create_app(ServerSettings(data_dir=tmp_path, public_reads=False))
    token = app.state.catalog.create_token("lab-x")
    client = TestClient(app)
    record = push_blobs(client, token, example_model(5, name="private cup"))
    for url in ("/", f"/objects/{record['object_id']}", f"/models/{record['model_id']}", "/?q=cup"):
        page = get_page(client, url, status=401)
        assert "needs a lab's API token" in text_of(page, "error-message")
        assert "private cup" not in page
        response = client.get(url, headers={"Authorization": "Bearer moc_not-a-token"})
        assert response.status_code == 401
    response = client.get("/", headers={"Accept": "text/html"})
    assert response.headers["www-authenticate"] == "Bearer"
    # Even an unknown id says nothing (no 404) until the reader is known.
    assert client.get("/objects/nope").status_code == 401
    authorized = {"Authorization": f"Bearer {token}"}
    page = client.get("/", headers=authorized)
    assert page.status_code == 200 and card_ids(page.text) == [record["object_id"]]
    assert client.get(f"/objects/{record['object_id']}", headers=authorized).status_code == 200


def test_formatting_helpers() -> None:
    assert format_duration(42.4) == "42 s"
    assert format_duration(301) == "5 min"
    assert format_duration(2 * 3600 + 5 * 60) == "2 h 05 min"
    assert format_duration(3 * 86400 + 4 * 3600) == "3 d 4 h"
    assert format_bytes(812) == "812 B"
    assert format_bytes(81_844) == "81.8 kB"
    assert format_when("2026-03-04T05:06:07.891011Z") == "2026-03-04 05:06 UTC"
    assert format_when("2026-03-04T07:06:07+02:00") == "2026-03-04 05:06 UTC"
    assert format_when("garbled") == "garbled"
    assert format_day("2026-03-04T05:06:07.891011Z") == "2026-03-04"
    assert format_metres(0.25) == "0.25 m"
    assert format_metres(0.01) == "10 mm"
    assert format_metres(0.000625) == "0.625 mm"
