"""Running the app under uvicorn with the connection limits of the server's policy.

uvicorn closes idle kept-alive connections and caps concurrent ones, but a client may open
a connection and send its request headers a byte at a time for ever (slowloris): the HTTP
protocol here gives every request header_timeout_s from its first byte (or from the
connection's opening) to its last header, then answers 408 and closes. Slow bodies are the
middleware's (moc.server.middleware: body_idle_timeout_s).
"""

from __future__ import annotations

import asyncio
import os
from typing import Any

import uvicorn
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from moc.server.settings import ServerSettings

PROTOCOL = "moc.server.serve:GuardedHttpProtocol"
HEADER_TIMEOUT_ENV = "MOC_HEADER_TIMEOUT_S"
_TIMEOUT_ANSWER = (
    b"HTTP/1.1 408 Request Timeout\r\ncontent-type: text/plain\r\ncontent-length: 30\r\n"
    b"connection: close\r\n\r\nrequest headers took too long\n"
)


class GuardedHttpProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol with a deadline on each request's headers."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        """As HttpToolsProtocol; the deadline comes from $MOC_HEADER_TIMEOUT_S (default 10 s)."""
        super().__init__(*args, **kwargs)
        self.header_timeout_s = float(os.environ.get(HEADER_TIMEOUT_ENV, "10"))
        self._header_timer: asyncio.TimerHandle | None = None

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        """A new connection: its first request's headers are due within the deadline."""
        super().connection_made(transport)
        self._arm()

    def connection_lost(self, exc: Exception | None) -> None:
        """The connection closed: no deadline to keep."""
        self._disarm()
        super().connection_lost(exc)

    def on_message_begin(self) -> None:
        """A request starts (a kept-alive connection's next one too): start its deadline."""
        super().on_message_begin()
        self._arm()

    def on_headers_complete(self) -> None:
        """The headers are in: the request goes to the app."""
        self._disarm()
        super().on_headers_complete()

    def _arm(self) -> None:
        if self._header_timer is None:
            self._header_timer = self.loop.call_later(self.header_timeout_s, self._too_slow)

    def _disarm(self) -> None:
        if self._header_timer is not None:
            self._header_timer.cancel()
            self._header_timer = None

    def _too_slow(self) -> None:
        self._header_timer = None
        if self.transport is not None and not self.transport.is_closing():
            self.transport.write(_TIMEOUT_ANSWER)
            self.transport.close()


def run(
    settings: ServerSettings, *, host: str, port: int, workers: int, app: Any, settings_env: str
) -> None:
    """Serve app (or, with several workers, the app each worker builds from the environment)."""
    limits = settings.limits
    os.environ[HEADER_TIMEOUT_ENV] = str(limits.header_timeout_s)
    common: dict[str, Any] = {
        "host": host,
        "port": port,
        "log_level": "warning",
        "http": PROTOCOL,
        "timeout_keep_alive": limits.keep_alive_s,
        "limit_concurrency": limits.max_connections,
        "backlog": min(2048, limits.max_connections),
        "server_header": False,
    }
    if workers == 1:
        uvicorn.run(app, **common)
        return
    # Worker processes build their own app from the same settings (passed in the environment).
    os.environ[settings_env] = settings.to_json()
    uvicorn.run("moc.server.app:app_from_environment", factory=True, workers=workers, **common)
