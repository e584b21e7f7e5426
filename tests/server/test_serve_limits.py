"""`moc serve` under slow, huge and fuzzed requests: timeouts, early refusals, the schema.

These run a real server process (uvicorn with moc's HTTP protocol), because what they test
lives in the connection: a client that sends its headers a byte at a time, a body that
stalls, a 300 MiB body announced by nobody, and schemathesis fuzzing every route.
"""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from moc.client import Client
from moc.model import write_model
from moc.server.examples import example_model
from tests.server.conftest import ServerProcess, server_token
from tests.server.hostile_payloads import zeros
from tests.server.hostile_transport import SocketTarget

FAST = ["--limit", "header_timeout_s=1", "--limit", "body_idle_timeout_s=1"]


def _rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def _closed_within(sock: socket.socket, seconds: float) -> tuple[bool, bytes]:
    """Whether the server closed sock within seconds (and what it said before closing)."""
    sock.settimeout(seconds)
    said = b""
    try:
        while block := sock.recv(4096):
            said += block
    except TimeoutError:
        return False, said
    except ConnectionResetError:
        pass
    return True, said


@pytest.fixture(scope="module")
def fast_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """One `moc serve` with 1 s header and body timeouts for the connection tests."""
    process = ServerProcess(tmp_path_factory.mktemp("fast") / "served", extra_args=FAST).start()
    yield process
    process.stop()


def test_a_client_dribbling_its_headers_is_cut_off(fast_server: ServerProcess) -> None:
    with socket.create_connection(("127.0.0.1", fast_server.port)) as sock:
        sock.sendall(b"GET /api/v1/stats HTTP/1.1\r\nHost: x\r\n")
        started = time.monotonic()
        for _ in range(3):  # a byte at a time, slower than the deadline allows
            time.sleep(0.5)
            try:
                sock.sendall(b"X")
            except (BrokenPipeError, ConnectionResetError):
                break
        closed, said = _closed_within(sock, 5.0)
    assert closed and time.monotonic() - started < 4.0
    assert said.startswith(b"HTTP/1.1 408")


def test_a_silent_connection_is_closed(fast_server: ServerProcess) -> None:
    with socket.create_connection(("127.0.0.1", fast_server.port)) as sock:
        closed, said = _closed_within(sock, 5.0)
    assert closed and said.startswith(b"HTTP/1.1 408")


def test_a_stalled_body_is_answered_408(fast_server: ServerProcess) -> None:
    token = server_token(fast_server, "lab-a")
    with socket.create_connection(("127.0.0.1", fast_server.port)) as sock:
        sock.sendall(
            b"POST /api/v1/uploads HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            + f"Authorization: Bearer {token}\r\nContent-Length: 1000\r\n\r\n".encode()
            + b'{"model_id": '
        )
        closed, said = _closed_within(sock, 6.0)
    assert closed and said.startswith(b"HTTP/1.1 408"), said[:200]
    assert b"stalled" in said
    # The server serves on.
    assert Client(fast_server.url).stats()["versions"] >= 0


def test_a_300_mib_body_from_nobody_is_refused_before_it_is_read(
    fast_server: ServerProcess,
) -> None:
    pid = fast_server.process.pid
    before = _rss_kib(pid)
    size = 300 << 20
    reply = SocketTarget(fast_server.url).request(
        "POST",
        "/api/v1/uploads",
        headers={"Content-Length": str(size), "Content-Type": "application/json"},
        body=zeros(size),
    )
    assert reply.status == 413 and "over the server's" in reply.detail
    assert reply.seconds < 10.0
    assert _rss_kib(pid) - before < 64 * 1024  # far from the 860 MiB it cost before


@pytest.mark.slow
def test_schemathesis_finds_no_server_error_and_no_conformance_failure(tmp_path: Path) -> None:
    """Every route fuzzed for a bounded time: no 5xx, every answer as the schema documents.

    On the embedded default only: the routes, their checks and answers are the same above
    either back end (the API suites run on both), and the suite's time is bounded.
    """
    server = ServerProcess(tmp_path / "served").start()
    try:
        token = server_token(server, "fuzz-lab")
        folder = write_model(example_model(1), tmp_path / "model")
        Client(server.url, token=token).push(folder)
        binary = shutil.which("schemathesis", path=str(Path(sys.executable).parent))
        assert binary is not None, "schemathesis is installed by make test (dev extra)"
        report = tmp_path / "report.json"
        result = subprocess.run(
            [
                binary,
                "run",
                f"{server.url}/openapi.json",
                "--checks",
                "not_a_server_error,status_code_conformance,content_type_conformance,"
                "response_headers_conformance,response_schema_conformance",
                "--max-examples",
                "15",
                "--max-time",
                "40",
                "--seed",
                "15",
                "--header",
                f"Authorization: Bearer {token}",
                "--report",
                "json",
                "--report-json-path",
                str(report),
            ],
            capture_output=True,
            text=True,
            timeout=300,
            cwd=tmp_path,
        )
        assert result.returncode == 0, result.stdout[-6000:] + result.stderr[-2000:]
        ran = json.loads(report.read_text())
        assert ran, "schemathesis wrote an empty report"
    finally:
        server.stop()
