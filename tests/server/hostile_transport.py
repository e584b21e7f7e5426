"""Sending hostile requests: to an app in this process (TestClient) or a real server (a socket).

A real server may answer before it has read a body (a 413 from Content-Length alone) and
close the connection while the client still sends: the socket target stops sending then
and reads the answer, as a real client's kernel would let it.
"""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any, Protocol
from urllib.parse import urlsplit

Body = bytes | Iterable[bytes] | None


@dataclass(frozen=True)
class Reply:
    """What the server answered: status, headers (lower-case names) and body."""

    status: int
    headers: dict[str, str] = field(default_factory=dict)
    body: bytes = b""
    seconds: float = 0.0

    def json(self) -> Any:
        """The body as JSON (None when it is not JSON)."""
        try:
            return json.loads(self.body)
        except ValueError:
            return None

    @property
    def detail(self) -> str:
        """The error's detail (the body's text when it is not a JSON {detail})."""
        parsed = self.json()
        if isinstance(parsed, dict) and "detail" in parsed:
            return str(parsed["detail"])
        return self.body[:300].decode("utf-8", "replace")


class Target(Protocol):
    """Somewhere to send requests."""

    def request(
        self, method: str, path: str, *, headers: dict[str, str] | None = None, body: Body = None
    ) -> Reply:
        """Send one request; the answer."""
        ...


class AppTarget:
    """An app in this process, through FastAPI's TestClient."""

    def __init__(self, client: Any) -> None:
        self.client = client

    def request(
        self, method: str, path: str, *, headers: dict[str, str] | None = None, body: Body = None
    ) -> Reply:
        started = time.monotonic()
        content = body if body is None or isinstance(body, bytes) else b"".join(body)
        response = self.client.request(method, path, headers=headers or {}, content=content)
        return Reply(
            response.status_code,
            {k.lower(): v for k, v in response.headers.items()},
            response.content,
            time.monotonic() - started,
        )


class SocketTarget:
    """A real server at url, one connection per request, the body streamed."""

    def __init__(self, url: str, *, timeout_s: float = 60.0) -> None:
        parts = urlsplit(url)
        self.host = parts.hostname or "127.0.0.1"
        self.port = parts.port or 80
        self.timeout_s = timeout_s

    def request(
        self, method: str, path: str, *, headers: dict[str, str] | None = None, body: Body = None
    ) -> Reply:
        started = time.monotonic()
        sent = {"host": f"{self.host}:{self.port}", "connection": "close"}
        sent.update({k.lower(): v for k, v in (headers or {}).items()})
        chunks: Iterator[bytes] = iter(())
        if isinstance(body, bytes):
            sent.setdefault("content-length", str(len(body)))
            chunks = iter((body,))
        elif body is not None:
            if "content-length" not in sent:
                sent["transfer-encoding"] = "chunked"
            chunks = iter(body)
        head = f"{method} {path} HTTP/1.1\r\n" + "".join(f"{k}: {v}\r\n" for k, v in sent.items())
        with socket.create_connection((self.host, self.port), timeout=self.timeout_s) as sock:
            sock.sendall(head.encode("latin-1") + b"\r\n")
            chunked = sent.get("transfer-encoding") == "chunked"
            try:
                for chunk in chunks:
                    if chunked:
                        sock.sendall(f"{len(chunk):x}\r\n".encode() + chunk + b"\r\n")
                    else:
                        sock.sendall(chunk)
                if chunked:
                    sock.sendall(b"0\r\n\r\n")
            except (BrokenPipeError, ConnectionResetError):
                pass  # the server answered early and closed: read what it said
            raw = _read_all(sock)
        return _parse(raw, time.monotonic() - started)


def _read_all(sock: socket.socket) -> bytes:
    parts = []
    try:
        while block := sock.recv(1 << 16):
            parts.append(block)
    except (ConnectionResetError, TimeoutError):
        pass
    return b"".join(parts)


def _parse(raw: bytes, seconds: float) -> Reply:
    head, _, body = raw.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    if not lines or not lines[0].startswith("HTTP/"):
        return Reply(0, {}, raw, seconds)  # the connection closed without an answer
    status = int(lines[0].split()[1])
    headers = {}
    for line in lines[1:]:
        name, _, value = line.partition(":")
        headers[name.strip().lower()] = value.strip()
    if headers.get("transfer-encoding") == "chunked":
        body = _unchunk(body)
    return Reply(status, headers, body, seconds)


def _unchunk(data: bytes) -> bytes:
    out = []
    while data:
        size_line, _, rest = data.partition(b"\r\n")
        size = int(size_line.split(b";")[0] or b"0", 16)
        if size == 0:
            break
        out.append(rest[:size])
        data = rest[size + 2 :]
    return b"".join(out)
