"""Model files as bytes for the server's tests and benchmarks: manifests, archives, edits."""

from __future__ import annotations

import hashlib
import io
import tarfile
from typing import Any

import yaml


def manifest_of(files: dict[str, bytes]) -> list[dict[str, Any]]:
    """The upload manifest of a model's files."""
    return [
        {"path": p, "sha256": hashlib.sha256(b).hexdigest(), "size_bytes": len(b)}
        for p, b in sorted(files.items())
    ]


def tar_of(files: dict[str, bytes], *, gz: bool = True, folder: str = "") -> bytes:
    """A .tar(.gz) archive of files (under folder/ when given)."""
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz" if gz else "w") as tar:
        for path, data in sorted(files.items()):
            info = tarfile.TarInfo(f"{folder}/{path}" if folder else path)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return buffer.getvalue()


def reindexed(files: dict[str, bytes], **changes: bytes) -> dict[str, bytes]:
    """files with some replaced and model.yaml's file index made to match them."""
    out = {**files, **changes}
    top = yaml.safe_load(out["model.yaml"])
    for path, data in changes.items():
        if path != "model.yaml":
            top["files"][path] = {
                "sha256": hashlib.sha256(data).hexdigest(),
                "size_bytes": len(data),
            }
    if "model.yaml" not in changes:
        out["model.yaml"] = yaml.safe_dump(top, sort_keys=False).encode()
    return out
