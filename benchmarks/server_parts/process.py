"""The object database server the parts measure: a subprocess on a free localhost port."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .shared import ENTRY, SRC, free_port


def serve(data_dir: str, database_url: str, port: int, photo_vectors: str) -> None:
    """Run the object database server (the benchmark's subprocess) until terminated."""
    from moc.server.app import ServerSettings, create_app

    settings = ServerSettings(data_dir=Path(data_dir), database_url=database_url or None)
    app = create_app(settings)
    if photo_vectors:
        loaded = np.load(photo_vectors, allow_pickle=False)
        photos = app.state.photos
        for object_id, seq, vectors in zip(
            loaded["ids"].tolist(), loaded["seqs"].tolist(), loaded["vectors"], strict=True
        ):
            photos.add_vectors(str(object_id), int(seq), vectors)
    # As `moc serve` runs it (its HTTP protocol, timeouts and connection limit).
    from moc.server.app import SETTINGS_ENV
    from moc.server.serve import run

    run(settings, host="127.0.0.1", port=port, workers=1, app=app, settings_env=SETTINGS_ENV)


@dataclass(frozen=True, kw_only=True)
class Server:
    """A running server subprocess."""

    url: str
    process: subprocess.Popen[bytes]
    log_path: Path


@contextlib.contextmanager
def served(
    data_dir: Path,
    database_url: str | None,
    *,
    photo_vectors: Path | None = None,
    workers: int | None = None,
) -> Iterator[Server]:
    """A uvicorn server subprocess on a free localhost port, stopped on exit.

    With workers, it is `moc serve --workers N` itself (as a lab would deploy it).
    """
    import httpx2

    port = free_port()
    log_path = data_dir.parent / f"server-{port}.log"
    cmd = [
        sys.executable,
        str(ENTRY),
        "--serve",
        str(data_dir),
        "--serve-port",
        str(port),
        "--serve-database-url",
        database_url or "",
        "--serve-photo-vectors",
        str(photo_vectors or ""),
    ]
    if workers is not None:
        cmd = [sys.executable, "-m", "moc", "serve", "--data", str(data_dir)]
        cmd += ["--port", str(port), "--workers", str(workers)]
        cmd += ["--database", database_url] if database_url else []
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]),
    }
    with log_path.open("wb") as log_file:
        process = subprocess.Popen(cmd, stdout=log_file, stderr=subprocess.STDOUT, env=env)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 300.0
        while True:
            if process.poll() is not None:
                raise RuntimeError(f"server exited early: {log_path.read_text()[-2000:]}")
            try:
                if httpx2.get(f"{url}/healthz", timeout=2.0).status_code == 200:
                    break
            except httpx2.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"server did not start: {log_path.read_text()[-2000:]}")
            time.sleep(0.2)
        yield Server(url=url, process=process, log_path=log_path)
    finally:
        process.terminate()
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
