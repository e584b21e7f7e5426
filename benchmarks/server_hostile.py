"""The hostile part of benchmarks/server.py: bad input against a real `moc serve`, measured.

The catalogue of tests/server/hostile_cases.py (the kinds the tests run at small limits)
is sent over real sockets, at the server's default limits and the review's sizes (a 300
MiB body from nobody, a 2-million-entry manifest, 8192² crops, a 95 MiB ASCII cloud, a
1 GiB archive member, a 4096² noise JPEG), to `moc serve` exactly as a lab runs it, plus
three connection attacks (a silent connection, headers a byte at a time, a stalled
body). Meanwhile the server's resident memory is sampled every 20 ms; its CPU is read
around each kind. Afterwards the collector (its period and grace shortened for the run,
stated in the JSON) has removed what refused and abandoned uploads left, and the blob
folder is compared with what live models reference.
"""

from __future__ import annotations

import socket
import sys
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

from common import table_header, table_row

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # the catalogue lives with the tests

RSS_BOUND_MIB = 512.0
GC_LIMITS = {"gc_interval_s": 2, "gc_grace_s": 2, "stale_upload_s": 20}


def rss_mib(pid: int) -> float:
    """Resident memory of a process in MiB (0 once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


class RssSampler:
    """Samples a process's resident memory in a thread; the peak since start()."""

    def __init__(self, pid: int, every_s: float = 0.02) -> None:
        self.pid = pid
        self.every_s = every_s
        self.peak = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> RssSampler:
        self.peak = rss_mib(self.pid)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            self.peak = max(self.peak, rss_mib(self.pid))

    def stop(self) -> float:
        self._stop.set()
        self._thread.join()
        return self.peak


def _connection_attacks(url: str, token: str) -> list[dict[str, Any]]:
    """A silent connection, headers a byte a second, a body that stalls: each must be cut off."""
    host, port = url.rsplit(":", 1)[0].removeprefix("http://"), int(url.rsplit(":", 1)[1])
    out = []
    for kind, opening, drip in (
        ("connection-silent", b"", b""),
        ("headers-one-byte-a-second", b"GET /api/v1/stats HTTP/1.1\r\nHost: x\r\n", b"X"),
        (
            "body-stalls",
            b"POST /api/v1/search/photo HTTP/1.1\r\nHost: x\r\nContent-Length: 100000\r\n"
            + f"Authorization: Bearer {token}\r\n\r\n".encode()
            + b"\xff\xd8\xff",
            b"",
        ),
    ):
        started = time.monotonic()
        said = b""
        with socket.create_connection((host, port), timeout=120) as sock:
            sock.sendall(opening)
            sock.settimeout(1.0)
            while time.monotonic() - started < 90:
                try:
                    block = sock.recv(4096)
                except TimeoutError:
                    if drip:
                        try:
                            sock.sendall(drip)
                        except OSError:
                            break
                    continue
                except OSError:
                    break
                if not block:
                    break
                said += block
        status = int(said.split()[1]) if said.startswith(b"HTTP/") else 0
        out.append(
            {
                "kind": kind,
                "item": 11,
                "status": status,
                "handled": status == 408,
                "seconds": round(time.monotonic() - started, 2),
                "detail": said.split(b"\r\n\r\n", 1)[-1][:120].decode("utf-8", "replace"),
            }
        )
    return out


def _left_by_refused(data_dir: Path, database_url: str | None) -> dict[str, int]:
    """Bytes on disk that no live model references: stored blobs, staged and chunked files."""
    from moc.server.blobs import BlobStore
    from moc.server.catalog import Catalog
    from moc.server.db import make_engine
    from moc.server.gc import live_references
    from moc.server.staging import Staging

    url = database_url or f"sqlite:///{data_dir / 'moc.sqlite3'}"
    catalog = Catalog(make_engine(url))
    store = BlobStore(data_dir / "blobs")
    stored = {d: size for d, _mtime, size in store.stored()}
    live = live_references(catalog, sorted(stored))
    catalog.engine.dispose()
    return {
        "unreferenced_blob_bytes": sum(s for d, s in stored.items() if d not in live),
        "staged_bytes": Staging(store).bytes_held(),
        "live_blob_bytes": sum(s for d, s in stored.items() if d in live),
    }


def run_hostile(
    backend: str, work: Path, database_url: str | None, *, log: Any, process_cpu_s: Any
) -> dict[str, Any]:
    """Run the catalogue against `moc serve` on backend; the measurements."""
    from tests.server.conftest import ServerProcess, server_token
    from tests.server.hostile_cases import ATTACKS, Ctx, run_attack, setup
    from tests.server.hostile_transport import SocketTarget

    from moc.server.local import free_port
    from moc.server.policy import ServerLimits

    data_dir = work / f"hostile-{backend}"
    extra = [arg for name, value in GC_LIMITS.items() for arg in ("--limit", f"{name}={value}")]
    server = ServerProcess(data_dir, database_url, port=free_port(), extra_args=extra).start()
    try:
        limits = ServerLimits().with_settings([f"{k}={v}" for k, v in GC_LIMITS.items()])
        target = SocketTarget(server.url, timeout_s=300)
        ctx = Ctx(
            target,
            server_token(server, "lab-hostile"),
            server_token(server, "lab-other"),
            limits,
        )
        setup(ctx)
        pid = server.process.pid
        time.sleep(1.0)
        idle = rss_mib(pid)
        sampler = RssSampler(pid).start()
        outcomes = []
        for attack in ATTACKS:
            cpu0 = process_cpu_s(pid)
            outcome = run_attack(ctx, attack)
            row = {**outcome.__dict__, "server_cpu_s": round(process_cpu_s(pid) - cpu0, 3)}
            outcomes.append(row)
            if not outcome.handled:
                log(f"hostile {backend}: {attack.kind}: {outcome.status} {outcome.detail[:120]}")
        outcomes += _connection_attacks(server.url, ctx.token)
        peak = sampler.stop()
        with urllib.request.urlopen(f"{server.url}/healthz", timeout=10) as answer:
            alive = answer.status == 200
        wait_s = GC_LIMITS["stale_upload_s"] + 3 * GC_LIMITS["gc_interval_s"] + 2
        log(f"hostile {backend}: waiting {wait_s} s for the collector")
        time.sleep(wait_s)
        left = _left_by_refused(data_dir, database_url)
    finally:
        server.stop()
    statuses = [o["status"] for o in outcomes]
    return {
        "backend": backend,
        "server": "moc serve, 1 worker, default limits but "
        + ", ".join(f"{k}={v}" for k, v in GC_LIMITS.items()),
        "kinds": len(outcomes),
        "handled": sum(o["handled"] for o in outcomes),
        "unhandled": [o for o in outcomes if not o["handled"]],
        "refused_4xx": sum(400 <= s < 500 for s in statuses),
        "accepted_2xx": sum(200 <= s < 300 for s in statuses),
        "server_errors_5xx": sum(s >= 500 for s in statuses),
        "idle_rss_mib": round(idle, 1),
        "peak_rss_mib": round(peak, 1),
        "peak_rss_mib_over_idle": round(peak - idle, 1),
        "alive_after": alive,
        "left_after_collection": left,
        "slowest": sorted(outcomes, key=lambda o: -o["seconds"])[:8],
        "most_server_cpu": sorted(
            (o for o in outcomes if "server_cpu_s" in o), key=lambda o: -o["server_cpu_s"]
        )[:8],
        "outcomes": outcomes,
    }


def hostile_summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The hostile part's headline numbers, per back end (PostgreSQL's with _postgres)."""
    summary: dict[str, Any] = {}
    for run in runs:
        suffix = "" if run["backend"] == "sqlite" else "_postgres"
        left = run["left_after_collection"]
        summary[f"bad_input_kinds{suffix}"] = run["kinds"]
        summary[f"refused_4xx{suffix}"] = run["refused_4xx"]
        summary[f"accepted_2xx{suffix}"] = run["accepted_2xx"]
        summary[f"server_errors_5xx{suffix}"] = run["server_errors_5xx"]
        summary[f"unhandled_kinds{suffix}"] = [o["kind"] for o in run["unhandled"]]
        summary[f"peak_rss_mib_during_hostile{suffix}"] = run["peak_rss_mib_over_idle"]
        summary[f"blob_bytes_left_by_refused{suffix}"] = (
            left["unreferenced_blob_bytes"] + left["staged_bytes"]
        )
    summary["peak_rss_bound_mib_over_idle"] = RSS_BOUND_MIB
    return summary


def print_hostile(runs: list[dict[str, Any]]) -> None:
    """The hostile part's table."""
    columns = (
        ("hostile", ">10"),
        ("kinds", ">6"),
        ("handled", ">8"),
        ("4xx", ">5"),
        ("2xx", ">5"),
        ("5xx", ">5"),
        ("idle MiB", ">9.1f"),
        ("peak +MiB", ">10.1f"),
        ("left B", ">8"),
    )
    print("\n" + table_header(columns))
    for run in runs:
        left = run["left_after_collection"]
        cells = (
            run["backend"],
            run["kinds"],
            run["handled"],
            run["refused_4xx"],
            run["accepted_2xx"],
            run["server_errors_5xx"],
            run["idle_rss_mib"],
            run["peak_rss_mib_over_idle"],
            left["unreferenced_blob_bytes"] + left["staged_bytes"],
        )
        print(table_row(columns, cells))
        for o in run["unhandled"]:
            print(f"    unhandled: {o['kind']}: {o['status']} {o['detail'][:100]}")
