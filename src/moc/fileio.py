"""Small file helpers shared across moc: the cache folder and atomic writes."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError


def moc_cache_dir() -> Path:
    """$MOC_CACHE_DIR, else $XDG_CACHE_HOME/moc, else ~/.cache/moc (not created here)."""
    explicit = os.environ.get("MOC_CACHE_DIR")
    if explicit:
        return Path(explicit).expanduser().resolve()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return (base / "moc").resolve()


def fsync_dir(path: Path) -> None:
    """Flush a path to disk: a folder's entries (so a rename into it survives a crash) or a
    file's bytes."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_bytes(path: Path | str, data: bytes) -> Path:
    """Write data to path via a temporary file in the same folder, fsync, then rename.

    A reader sees the old file or the whole new one, never half a file; a failure leaves
    no temporary file behind.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def encode_png(rgb: NDArray[np.uint8]) -> bytes:
    """PNG bytes of an RGB (H, W, 3) uint8 image."""
    ok, data = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ConfigError(f"could not encode a PNG of an image of shape {rgb.shape}")
    return bytes(data.tobytes())


def write_png_atomic(path: Path | str, rgb: NDArray[np.uint8]) -> Path:
    """Write an RGB (H, W, 3) uint8 image as PNG atomically (see atomic_write_bytes)."""
    return atomic_write_bytes(path, encode_png(rgb))
