"""A local embedded server in the background (for `moc demo`): start once, reuse after.

The server runs as a detached `moc serve` process whose pid, port and log live in its data
folder, so a second demo finds it running and pushes to it instead of starting another.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from dataclasses import dataclass
from pathlib import Path

from moc.errors import MocError

STATE_FILE = "local-server.json"


class LocalServerError(MocError):
    """The background server could not be started (its log says why)."""


@dataclass(frozen=True, kw_only=True)
class LocalServer:
    """A running background server: its URL, process id and log file."""

    url: str
    pid: int
    log: Path
    started: bool  # False when an already running server was reused


def _healthy(url: str) -> bool:
    try:
        with urllib.request.urlopen(url + "/healthz", timeout=2) as response:
            return bool(response.status == 200)
    except OSError:
        return False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _port_free(port: int) -> bool:
    with socket.socket() as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def ensure_local_server(
    data_dir: Path, *, port: int = 8080, timeout_s: float = 60.0
) -> LocalServer:
    """The background server on data_dir: the running one if healthy, else a new one.

    It listens on 127.0.0.1:port, or on a free port when port is taken by something else.
    """
    data_dir = Path(data_dir).resolve()
    data_dir.mkdir(parents=True, exist_ok=True)
    state_path = data_dir / STATE_FILE
    log = data_dir / "server.log"
    if state_path.is_file():
        try:
            state = json.loads(state_path.read_text())
            url, pid = str(state["url"]), int(state["pid"])
        except (OSError, ValueError, KeyError, TypeError):
            url, pid = "", 0
        if pid and _alive(pid) and _healthy(url):
            return LocalServer(url=url, pid=pid, log=log, started=False)
    chosen = port if _port_free(port) else free_port()
    url = f"http://127.0.0.1:{chosen}"
    with log.open("ab") as out:
        process = subprocess.Popen(
            [sys.executable, "-m", "moc", "serve", "--data", str(data_dir), "--port", str(chosen)],
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,  # it outlives the demo that started it
        )
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise LocalServerError(f"moc serve exited with code {process.returncode}; see {log}")
        if _healthy(url):
            state_path.write_text(json.dumps({"url": url, "pid": process.pid}))
            return LocalServer(url=url, pid=process.pid, log=log, started=True)
        time.sleep(0.2)
    process.kill()
    raise LocalServerError(f"moc serve did not answer on {url} within {timeout_s:.0f} s; see {log}")


def stop_local_server(data_dir: Path) -> bool:
    """Stop the background server of data_dir if it runs; whether one was stopped."""
    state_path = Path(data_dir) / STATE_FILE
    try:
        pid = int(json.loads(state_path.read_text())["pid"])
    except (OSError, ValueError, KeyError, TypeError):
        return False
    state_path.unlink(missing_ok=True)
    if not _alive(pid):
        return False
    os.kill(pid, signal.SIGTERM)
    return True
