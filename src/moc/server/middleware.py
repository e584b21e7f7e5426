"""The guard in front of every route: request targets, body size and pace, security headers.

A plain ASGI middleware, so it runs before FastAPI parses anything and before a token is
looked up: a body announced over the limit is refused from its Content-Length alone, a
body sent without one is cut off as soon as it grows past the limit, a client that stops
sending in the middle of a body is answered 408, and a path or query with control
characters (NUL, which PostgreSQL refuses in text) never reaches a route. Every answer,
the routes' included, gets headers that keep a browser from sniffing types, framing pages
or running anything an uploader sent.
"""

from __future__ import annotations

import asyncio
import json
import re
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any
from urllib.parse import unquote_to_bytes

from moc.server.ingest import RequestError

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

_CONTROL_TEXT = re.compile(r"[\x00-\x1f\x7f]")
_CONTROL_BYTES = re.compile(rb"[\x00-\x08\x0a-\x1f\x7f]")  # a tab in a query is allowed
# The website has no scripts and one inline style sheet; models' files are data, never pages.
SITE_CSP = (
    "default-src 'none'; img-src 'self' data:; style-src 'unsafe-inline'; "
    "form-action 'self'; frame-ancestors 'none'; base-uri 'none'"
)
FILE_CSP = "default-src 'none'; sandbox"
# FastAPI's interactive docs load Swagger UI / ReDoc from their CDN with an inline script.
DOCS_CSP = (
    "default-src 'none'; script-src 'unsafe-inline' https://cdn.jsdelivr.net; "
    "style-src 'unsafe-inline' https://cdn.jsdelivr.net https://fonts.googleapis.com; "
    "font-src https://fonts.gstatic.com; img-src 'self' data: https://fastapi.tiangolo.com "
    "https://cdn.redoc.ly; connect-src 'self'; worker-src blob:; frame-ancestors 'none'; "
    "base-uri 'none'"
)
DOCS_PATHS = ("/docs", "/redoc", "/docs/oauth2-redirect")
SECURITY_HEADERS = (
    (b"x-content-type-options", b"nosniff"),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"no-referrer"),
    (b"cross-origin-opener-policy", b"same-origin"),
)


def _csp_for(path: str) -> bytes:
    if path in DOCS_PATHS:
        return DOCS_CSP.encode()
    if "/files/" in path or path.endswith("/archive"):
        return FILE_CSP.encode()
    return SITE_CSP.encode()


def target_problem(scope: Scope) -> str | None:
    """Why a request's path or query is refused before routing (None when it is fine)."""
    path = scope.get("path", "")
    if _CONTROL_TEXT.search(path):
        return "the request path must not contain control characters (such as NUL)"
    query: bytes = scope.get("query_string", b"")
    if query and _CONTROL_BYTES.search(unquote_to_bytes(query.replace(b"+", b" "))):
        return "query parameters must not contain control characters (such as NUL)"
    return None


ErrorPage = Callable[[int, str], str]


async def answer(send: Send, status: int, detail: str, *, page: ErrorPage | None = None) -> None:
    """Send an error answer with status, closing the connection after it: JSON {detail},
    or the website's error page when page renders one (a browser asked for a page)."""
    if page is not None:
        body, kind = page(status, detail).encode(), b"text/html; charset=utf-8"
    else:
        body, kind = json.dumps({"detail": detail}).encode(), b"application/json"
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", kind),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class GuardMiddleware:
    """Refuses bad targets, oversized or stalled bodies; adds security headers to answers."""

    def __init__(
        self,
        app: ASGIApp,
        *,
        max_body_bytes: int,
        body_idle_timeout_s: float,
        error_page: ErrorPage | None = None,
        api_prefix: str = "/api/",
    ) -> None:
        """Guard app: bodies over max_body_bytes are 413, a body stalled idle_timeout is 408.

        Browsers asking for a page outside api_prefix get error_page's HTML when given.
        """
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.body_idle_timeout_s = body_idle_timeout_s
        self.error_page = error_page
        self.api_prefix = api_prefix

    def _page_for(self, scope: Scope) -> ErrorPage | None:
        if self.error_page is None or scope.get("path", "").startswith(self.api_prefix):
            return None
        accept = next((v for k, v in scope.get("headers", []) if k == b"accept"), b"")
        return self.error_page if b"text/html" in bytes(accept) else None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Guard one request (other ASGI scopes pass through)."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False
        csp = _csp_for(scope.get("path", ""))

        async def send_with_headers(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
                headers = list(message.get("headers", []))
                present = {bytes(k).lower() for k, _ in headers}
                headers += [(k, v) for k, v in SECURITY_HEADERS if k not in present]
                if b"content-security-policy" not in present:
                    headers.append((b"content-security-policy", csp))
                message = {**message, "headers": headers}
            await send(message)

        bad_target = target_problem(scope)
        problem = (400, bad_target) if bad_target else self._length_problem(scope)
        if problem is not None:
            await answer(send_with_headers, *problem, page=self._page_for(scope))
            return
        try:
            await self.app(scope, self._guarded(receive), send_with_headers)
        except RequestError as exc:
            # Raised while reading the body outside a route's own error handling.
            if not started:
                await answer(send_with_headers, exc.status, str(exc), page=self._page_for(scope))

    def _length_problem(self, scope: Scope) -> tuple[int, str] | None:
        for name, value in scope.get("headers", []):
            if name != b"content-length":
                continue
            text = bytes(value).decode("latin-1").strip()
            if not text.isdigit():
                return 400, f"Content-Length must be a whole number of bytes, got {text[:40]!r}"
            if int(text) > self.max_body_bytes:
                return (
                    413,
                    f"request body of {int(text)} bytes is over the server's "
                    f"{self.max_body_bytes}-byte limit; send large files in chunks",
                )
        return None

    def _guarded(self, receive: Receive) -> Receive:
        """receive, cut off past the size limit and timed out while a body is still coming."""
        size = 0
        body_done = False

        async def guarded() -> Message:
            nonlocal size, body_done
            if body_done:  # afterwards receive only waits for a disconnect: no timeout
                return await receive()
            try:
                # asyncio.timeout, not wait_for: no task per chunk on the event loop.
                async with asyncio.timeout(self.body_idle_timeout_s):
                    message = await receive()
            except TimeoutError:
                raise RequestError(
                    f"the request body stalled: nothing arrived for {self.body_idle_timeout_s:g} s",
                    status=408,
                ) from None
            if message["type"] == "http.request":
                size += len(message.get("body", b""))
                if size > self.max_body_bytes:
                    raise RequestError(
                        f"request body is over the server's {self.max_body_bytes}-byte limit",
                        status=413,
                    )
                body_done = not message.get("more_body", False)
            else:
                body_done = True
            return message

        return guarded
