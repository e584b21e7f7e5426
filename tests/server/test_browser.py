"""The website in a real headless Chromium (Playwright) against a real uvicorn server.

The browser is Debian's /usr/bin/chromium (scripts/setup.sh installs it); Playwright never
downloads one. Screenshots of every page go to $MOC_SCREENSHOT_DIR, else the test's
tmp_path, so a person can look at the layout.
"""

from __future__ import annotations

import hashlib
import os
import socket
import tarfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import pytest
import uvicorn
from fastapi.testclient import TestClient

from moc.model import ObjectModel
from moc.server.app import ServerSettings, create_app
from moc.server.examples import example_model, model_files
from tests.server.test_web import SCRIPT_NAME, push_archive, push_blobs, with_description

# Together about 10 s (a browser, a server, nine uploads): slow, though still in `make test`.
pytestmark = pytest.mark.slow

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-quic",
    "--no-first-run",
    "--disable-component-update",
    "--disable-sync",
]


@pytest.fixture(scope="module")
def chromium() -> Path:
    """Debian's Chromium; missing, the tests skip (fail under CI=true, where they must run)."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        _missing("the browser tests need the playwright package: run `bash scripts/setup.sh`")
    if not (CHROMIUM.is_file() and os.access(CHROMIUM, os.X_OK)):
        _missing(
            f"the browser tests need Debian's Chromium at {CHROMIUM}: run `bash scripts/setup.sh` "
            "as root (or `sudo apt-get install chromium`)"
        )
    return CHROMIUM


def _missing(message: str) -> NoReturn:
    """Skip the test for want of a tool, but fail under CI=true, where the tests must run."""
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(message + " — under CI=true the browser tests must run", pytrace=False)
    pytest.skip(message)


@pytest.fixture
def screenshots(tmp_path: Path) -> Path:
    """The folder screenshots go to ($MOC_SCREENSHOT_DIR when set)."""
    folder = Path(os.environ.get("MOC_SCREENSHOT_DIR") or tmp_path / "screenshots")
    folder.mkdir(parents=True, exist_ok=True)
    return folder


@dataclass
class Served:
    """A uvicorn server of a fresh app with some objects in it."""

    url: str
    mug: dict[str, Any]
    mug_v1: dict[str, Any]
    mug_model: ObjectModel


@contextmanager
def _serve(app: Any) -> Iterator[str]:
    """Run app under uvicorn on a free 127.0.0.1 port in a thread; its base URL."""
    # The socket is bound here and handed over, so no other process can take the port
    # between choosing it and uvicorn listening on it.
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="off"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout=30)
        sock.close()


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    """A real server with a two-version mug, seven other objects and a hostile name.

    Shared by the module's tests, which only read from it.
    """
    app = create_app(ServerSettings(data_dir=tmp_path_factory.mktemp("served")))
    token = app.state.catalog.create_token("lab-x")
    client = TestClient(app)
    mug_v1 = push_blobs(client, token, example_model(1, name="red mug", tags=("kitchen", "mug")))
    mug_model = with_description(
        example_model(
            11,
            name="red mug",
            tags=("kitchen", "mug", "ceramic"),
            views=12,
            attempts=9,
            supersedes=mug_v1["model_id"],
        ),
        "A red ceramic mug, scanned twice.",
    )
    mug = push_blobs(client, token, mug_model)
    for seed in range(2, 8):
        push_archive(
            client,
            token,
            example_model(
                seed,
                name=f"object {seed}",
                tags=("kitchen",),
                scan_kind="minimal" if seed % 2 else "basic",
                attempts=seed % 3,
            ),
        )
    push_archive(client, token, example_model(9, name=SCRIPT_NAME, tags=("odd",)))
    with _serve(app) as url:
        yield Served(url=url, mug=mug, mug_v1=mug_v1, mug_model=mug_model)


@pytest.fixture(scope="module")
def browser(chromium: Path) -> Iterator[Any]:
    """Headless Chromium under Playwright, shared by the module's tests."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(executable_path=str(chromium), args=CHROMIUM_ARGS)
        try:
            yield launched
        finally:
            launched.close()


@pytest.fixture
def page(browser: Any) -> Iterator[Any]:
    """A page in a fresh browser context (no cookies or cache from other tests), downloads on."""
    context = browser.new_context(accept_downloads=True, viewport={"width": 1280, "height": 860})
    try:
        yield context.new_page()
    finally:
        context.close()


def _all_loaded(page: Any, selector: str) -> int:
    """Wait until every image under selector has loaded with pixels; how many there are."""
    page.locator(selector).last.scroll_into_view_if_needed()
    page.wait_for_function(
        """sel => {
            const images = [...document.querySelectorAll(sel)];
            return images.length > 0 && images.every(i => i.complete && i.naturalWidth > 0);
        }""",
        arg=selector,
        timeout=15_000,
    )
    count: int = page.locator(selector).count()
    return count


def test_search_open_an_object_and_download_it(
    page: Any, served: Served, screenshots: Path, tmp_path: Path
) -> None:
    dialogs: list[str] = []
    page.on("dialog", lambda dialog: (dialogs.append(dialog.message), dialog.dismiss()))
    page.goto(served.url + "/")
    assert page.locator(".object-card").count() == 8
    assert "8" in page.locator("#stat-objects").inner_text()
    _all_loaded(page, ".object-card img")
    # The hostile name is shown as text, and no script of its ran.
    assert page.get_by_text(SCRIPT_NAME, exact=True).count() == 1
    assert dialogs == []
    page.screenshot(path=screenshots / "list.png", full_page=True)

    page.fill("#search", "mug")
    page.press("#search", "Enter")
    page.wait_for_url("**/?q=mug*")
    cards = page.locator(".object-card")
    assert cards.count() == 1
    assert cards.first.get_attribute("data-object-id") == served.mug["object_id"]
    page.screenshot(path=screenshots / "search.png", full_page=True)

    cards.first.locator(".card-title a").click()
    page.wait_for_url(f"**/objects/{served.mug['object_id']}")
    assert page.locator("#object-name").inner_text() == "red mug"
    assert page.locator("#version-badge").inner_text() == "version 2 of 2"
    assert page.locator("#grasp-attempts").inner_text() == "9"
    assert _all_loaded(page, "#crops img") == 12
    lazy = page.locator("#crops img").evaluate_all("imgs => imgs.map(i => i.loading)")
    assert lazy == ["lazy"] * 12
    assert _all_loaded(page, "#registration img") == 2
    assert _all_loaded(page, "#heightmap") == 1
    page.evaluate("window.scrollTo(0, 0)")
    page.screenshot(path=screenshots / "object.png", full_page=True)

    listed = {
        row.get_attribute("data-path"): row.locator(".sha").inner_text()
        for row in page.locator("#files .file-row").all()
    }
    with page.expect_download() as info:
        page.click("#download")
    download = info.value
    assert download.suggested_filename == f"{served.mug['model_id']}.tar"
    saved = tmp_path / download.suggested_filename
    download.save_as(saved)
    with tarfile.open(saved) as tar:
        got = {}
        for member in tar.getmembers():
            handle = tar.extractfile(member)
            assert handle is not None
            folder, _, path = member.name.partition("/")
            assert folder == served.mug["model_id"]
            got[path] = hashlib.sha256(handle.read()).hexdigest()
    expected = {p: hashlib.sha256(b).hexdigest() for p, b in model_files(served.mug_model).items()}
    assert got == expected == listed


def test_version_history_pages_and_errors(page: Any, served: Served, screenshots: Path) -> None:
    page.goto(f"{served.url}/objects/{served.mug['object_id']}")
    page.locator(f'#versions tr[data-model-id="{served.mug_v1["model_id"]}"] a').click()
    page.wait_for_url(f"**/models/{served.mug_v1['model_id']}")
    assert page.locator("#version-badge").inner_text() == "version 1 of 2"
    assert page.locator("#superseded").is_visible()
    assert _all_loaded(page, "#crops img") == 4
    page.evaluate("window.scrollTo(0, 0)")
    page.screenshot(path=screenshots / "old-version.png", full_page=True)
    page.locator("#superseded a").click()
    page.wait_for_url(f"**/models/{served.mug['model_id']}")
    assert (
        page.locator("#versions tr.current").get_attribute("data-model-id")
        == (served.mug["model_id"])
    )

    page.goto(served.url + "/?scan_kind=minimal&limit=2")
    assert page.locator(".object-card").count() == 2
    page.click("#next-page")
    assert page.locator(".object-card").count() == 1
    assert page.locator("#filter-scan-kind").input_value() == "minimal"
    page.screenshot(path=screenshots / "page-2.png", full_page=True)

    page.fill("#search", "teapot")
    page.click("#search-button")
    assert page.locator("#no-results").is_visible()
    page.screenshot(path=screenshots / "no-results.png", full_page=True)

    response = page.goto(served.url + "/objects/no-such-object")
    assert response is not None and response.status == 404
    assert "no object 'no-such-object'" in page.locator("#error-message").inner_text()
    page.screenshot(path=screenshots / "not-found.png", full_page=True)

    response = page.goto(served.url + "/?since=yesterday")
    assert response is not None and response.status == 400
    assert "since must be a date" in page.locator("#error-message").inner_text()
    page.screenshot(path=screenshots / "bad-request.png", full_page=True)
