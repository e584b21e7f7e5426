"""Checking what a client uploads: file manifests, archives, and the model they make up.

Nothing here touches the database: a manifest is checked before any byte is stored, and a
complete upload is assembled from the blob store into a staging folder (hard links) and
read with the model format's own validating reader, so the server accepts exactly what
`moc model validate` accepts.
"""

from __future__ import annotations

import io
import re
import tarfile
import unicodedata
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from moc.errors import MocError, ModelFormatError
from moc.model import ObjectModel, read_model_files
from moc.model.files import check_relative_path
from moc.server.blobs import BlobStore, StorageError, check_digest

MODEL_YAML = "model.yaml"
MAX_FILES = 20_000  # a basic scan has about 170
MAX_PATH_CHARS = 255
_COMPONENT = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9._-]*$")
MAX_TERMS = 64
MAX_TERM_CHARS = 64
# What the catalog keeps of a model's texts; longer is refused, never cut silently.
TEXT_LIMITS = {"name": 200, "robot": 200, "site": 200, "description": 20_000}
MAX_TAGS = 64
MAX_TAG_CHARS = 64


class RequestError(MocError):
    """A request the server refuses; status is the HTTP status that says why."""

    def __init__(self, message: str, *, status: int = 400) -> None:
        super().__init__(message)
        self.status = status


@dataclass(frozen=True, kw_only=True)
class FileEntry:
    """One file of a model: its path in the folder, sha256 and size."""

    path: str
    sha256: str
    size_bytes: int

    def to_dict(self) -> dict[str, Any]:
        """The JSON form used by the API."""
        return {"path": self.path, "sha256": self.sha256, "size_bytes": self.size_bytes}


def check_path(path: object, where: str = "file") -> str:
    """path if it is a safe model-folder path (relative, no '..', plain names), else RequestError."""
    try:
        rel = check_relative_path(path, where)
    except ModelFormatError as exc:
        raise RequestError(str(exc)) from None
    if len(rel) > MAX_PATH_CHARS:
        raise RequestError(f"{where}: path longer than {MAX_PATH_CHARS} characters: {rel[:60]!r}…")
    for part in rel.split("/"):
        if not _COMPONENT.match(part):
            raise RequestError(
                f"{where}: {rel!r}: path component {part!r} must be letters, digits, '.', '_' "
                "or '-' and must not start with '.' or '-'"
            )
    return rel


def check_manifest(
    entries: object, *, max_blob_bytes: int, max_model_bytes: int
) -> tuple[FileEntry, ...]:
    """The files of an upload request, checked: safe paths, digests, sizes, model.yaml present."""
    if not isinstance(entries, list) or not entries:
        raise RequestError("files must be a non-empty list of {path, sha256, size_bytes}")
    if len(entries) > MAX_FILES:
        raise RequestError(
            f"a model may have at most {MAX_FILES} files, this one lists {len(entries)}"
        )
    out: list[FileEntry] = []
    seen: set[str] = set()
    total = 0
    for i, entry in enumerate(entries):
        where = f"files[{i}]"
        if not isinstance(entry, Mapping):
            raise RequestError(f"{where} must be an object with path, sha256 and size_bytes")
        unknown = sorted(set(entry) - {"path", "sha256", "size_bytes"})
        if unknown:
            raise RequestError(f"{where}: unknown field(s) {', '.join(map(repr, unknown))[:200]}")
        path = check_path(entry.get("path"), where)
        if path in seen:
            raise RequestError(f"{where}: {path!r} is listed twice")
        seen.add(path)
        try:
            digest = check_digest(entry.get("sha256"))  # type: ignore[arg-type]
        except StorageError as exc:
            raise RequestError(f"{where} ({path}): {exc}") from None
        size = entry.get("size_bytes")
        if not isinstance(size, int) or isinstance(size, bool) or size < 0:
            raise RequestError(
                f"{where} ({path}): size_bytes must be an integer >= 0, got {size!r:.40}"
            )
        if size > max_blob_bytes:
            raise RequestError(
                f"{where} ({path}): {size} bytes is over the {max_blob_bytes}-byte file limit",
                status=413,
            )
        total += size
        out.append(FileEntry(path=path, sha256=digest, size_bytes=size))
    if MODEL_YAML not in seen:
        raise RequestError(f"files must include {MODEL_YAML}, the model's metadata and file index")
    if total > max_model_bytes:
        raise RequestError(
            f"the model's files add up to {total} bytes, over the {max_model_bytes}-byte model limit",
            status=413,
        )
    return tuple(sorted(out, key=lambda e: e.path))


def terms_of(*texts: str) -> list[str]:
    """The search words of texts: lower-case runs of letters and digits, at most 64 chars."""
    found: list[str] = []
    for t in texts:
        for word in re.findall(r"[^\W_]+", unicodedata.normalize("NFKC", t).casefold()):
            word = word[:MAX_TERM_CHARS]
            if word not in found:
                found.append(word)
    return found


@dataclass(frozen=True, kw_only=True)
class VersionInfo:
    """What the catalog records about one accepted model (from its validated files)."""

    model_id: str
    supersedes: str | None
    name: str
    robot: str
    site: str
    scan_kind: str
    tags: tuple[str, ...]
    description: str
    format_version: str
    created_at: datetime
    robot_time_s: float
    human_time_s: float
    crop_count: int
    grasp_attempts: int
    grasp_successes: int
    has_depth: bool
    thumbnail_path: str | None
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def terms(self) -> list[str]:
        """The words a text search finds this version by (name and tags)."""
        return terms_of(self.name, *self.tags)[:MAX_TERMS]


def describe_model(model: ObjectModel, format_version: str, paths: list[str]) -> VersionInfo:
    """The catalog record of a validated model (its files' paths), with its page's summary."""
    meta = model.metadata
    _check_texts(meta.name, meta.robot, meta.site, meta.description, meta.tags)
    grasps = model.grasps
    per_proposal: dict[int, list[int]] = {}
    for attempt in grasps.attempts:
        counts = per_proposal.setdefault(attempt.grasp_index, [0, 0])
        counts[0 if attempt.outcome == "success" else 1] += 1
    successes = sum(c[0] for c in per_proposal.values())
    estimates = sorted(grasps.estimates, key=lambda e: -e.mean)[:10]
    # The writer numbers images with equal widths, so sorted paths are in list order.
    crop_files = sorted(p for p in paths if p.startswith("crops/") and p.endswith(".png"))
    reg_files = sorted(p for p in paths if p.startswith("registration/") and p.endswith(".png"))
    summary: dict[str, Any] = {
        "registration": [
            {"file": f, "height_m": r.height_m, "m_per_px": r.m_per_px}
            for f, r in zip(reg_files, model.registration, strict=False)
        ],
        "depth": None
        if model.depth is None
        else {
            "picture": "depth/heightmap.png",
            "shape": list(model.depth.heightmap_m.shape),
            "cell_m": model.depth.cell_m,
            "points": len(model.depth.pointcloud_m),
        },
        "grasps": {
            "proposals": len(grasps.proposals),
            "attempts": len(grasps.attempts),
            "successes": successes,
            "chosen_index": grasps.chosen_index,
            "tried": [
                {"grasp_index": k, "successes": v[0], "failures": v[1]}
                for k, v in sorted(per_proposal.items(), key=lambda kv: (-kv[1][0], kv[0]))[:20]
            ],
            "best_estimates": [
                {
                    "grasp_index": e.grasp_index,
                    "mean": e.mean,
                    "successes": e.successes,
                    "failures": e.failures,
                }
                for e in estimates
            ],
        },
        "phases": {
            p.phase: {"robot_time_s": p.robot_time_s, "human_time_s": p.human_time_s}
            for p in meta.phases
        },
        "crops": len(crop_files),
        "detector": None
        if model.detector is None or "vectors" not in model.detector.arrays
        else {"vectors": "detector/vectors.npy", "params": dict(model.detector.params)},
    }
    return VersionInfo(
        model_id=meta.id,
        supersedes=meta.supersedes,
        name=meta.name,
        robot=meta.robot,
        site=meta.site,
        scan_kind=meta.scan_kind,
        tags=tuple(meta.tags),
        description=meta.description,
        format_version=format_version,
        created_at=meta.created,
        robot_time_s=float(meta.robot_time_s),
        human_time_s=float(meta.human_time_s),
        crop_count=len(model.crops),
        grasp_attempts=len(grasps.attempts),
        grasp_successes=successes,
        has_depth=model.depth is not None,
        thumbnail_path=crop_files[len(crop_files) // 2] if crop_files else None,
        summary=summary,
    )


def _check_texts(name: str, robot: str, site: str, description: str, tags: tuple[str, ...]) -> None:
    for field_name, value in zip(TEXT_LIMITS, (name, robot, site, description), strict=True):
        if len(value) > TEXT_LIMITS[field_name]:
            raise RequestError(
                f"model.yaml: {field_name} has {len(value)} characters, the limit is "
                f"{TEXT_LIMITS[field_name]}",
                status=422,
            )
    if len(tags) > MAX_TAGS:
        raise RequestError(f"model.yaml: {len(tags)} tags, the limit is {MAX_TAGS}", status=422)
    for tag in tags:
        if len(tag) > MAX_TAG_CHARS:
            raise RequestError(
                f"model.yaml: tag {tag[:40]!r}… has {len(tag)} characters, the limit is "
                f"{MAX_TAG_CHARS}",
                status=422,
            )


def validate_upload(
    blobs: BlobStore, manifest: tuple[FileEntry, ...], *, model_id: str | None = None
) -> VersionInfo:
    """Read the uploaded files as a model (every check of read_model); its catalog record."""
    missing = [e.path for e in manifest if not blobs.exists(e.sha256)]
    if missing:
        raise RequestError(
            f"{len(missing)} file(s) not uploaded yet: {', '.join(missing[:5])}"
            + ("…" if len(missing) > 5 else ""),
            status=409,
        )
    files = {entry.path: blobs.read(entry.sha256) for entry in manifest}
    for entry in manifest:
        size = len(files[entry.path])
        if size != entry.size_bytes:
            raise RequestError(f"{entry.path}: announced {entry.size_bytes} bytes, stored {size}")
    try:
        model = read_model_files(files, where="the upload")
    except ModelFormatError as exc:
        raise RequestError(f"invalid model: {exc}", status=422) from None
    top = files[MODEL_YAML]
    version = _format_version(top)
    info = describe_model(model, version, [e.path for e in manifest])
    if model_id is not None and info.model_id != model_id:
        raise RequestError(
            f"the upload was opened for model {model_id}, but its model.yaml has id {info.model_id}",
            status=422,
        )
    return info


def _format_version(model_yaml: bytes) -> str:
    match = re.search(rb"^format_version:\s*'?([0-9]+\.[0-9]+)'?", model_yaml, re.MULTILINE)
    return match.group(1).decode() if match else "?"


def extract_archive(
    data: bytes, blobs: BlobStore, *, max_model_bytes: int, max_files: int = MAX_FILES
) -> tuple[FileEntry, ...]:
    """Store the files of a model archive (.tar, .tar.gz) as blobs; their manifest.

    Refused with RequestError: not a tar archive or truncated, members that are not plain
    files, unsafe names, more than max_files members or more than max_model_bytes once
    unpacked (an archive bomb stops at the limit, it is never unpacked in full). An archive
    whose members sit in one top folder (`<id>/model.yaml`) is read as that folder.
    """
    try:
        archive = tarfile.open(fileobj=io.BytesIO(data), mode="r:*")  # noqa: SIM115 (closed below)
    except (tarfile.TarError, EOFError, OSError) as exc:
        raise RequestError(f"not a readable .tar or .tar.gz archive: {exc}") from None
    members: list[tuple[str, str, int]] = []
    total = 0
    try:
        with archive:
            for count, member in enumerate(_members(archive), start=1):
                if count > max_files:
                    raise RequestError(f"archive has more than {max_files} files", status=413)
                if member.isdir():
                    continue
                if not member.isfile():
                    raise RequestError(
                        f"archive member {member.name[:100]!r} is not a plain file "
                        "(links and devices are refused)"
                    )
                name = check_path(member.name.removeprefix("./"), "archive member")
                if member.size + total > max_model_bytes:
                    raise RequestError(
                        f"archive unpacks to more than the {max_model_bytes}-byte model limit",
                        status=413,
                    )
                handle = archive.extractfile(member)
                if handle is None:
                    raise RequestError(f"archive member {name!r} cannot be read")
                body = _read_capped(handle, member.size, max_model_bytes - total)
                total += len(body)
                members.append((name, blobs.put(body), len(body)))
    except (tarfile.TarError, EOFError, OSError, StorageError) as exc:
        raise RequestError(f"archive is damaged or truncated: {exc}") from None
    if not members:
        raise RequestError("archive holds no files")
    prefix = _common_folder([m[0] for m in members])
    entries = [
        {"path": name[len(prefix) :], "sha256": digest, "size_bytes": size}
        for name, digest, size in members
    ]
    return check_manifest(
        entries, max_blob_bytes=blobs.max_blob_bytes, max_model_bytes=max_model_bytes
    )


def store_bundle(data: bytes, blobs: BlobStore, wanted: Mapping[str, FileEntry]) -> list[str]:
    """Store the files of an upload bundle (an uncompressed tar, members named by sha256).

    Every member must be a plain file of the upload (its name one of wanted's digests, its
    size the announced one) and hash to its name; the digests stored.
    """
    try:
        bundle = tarfile.open(fileobj=io.BytesIO(data), mode="r:")  # noqa: SIM115 (closed below)
    except (tarfile.TarError, EOFError, OSError) as exc:
        raise RequestError(f"bundle is not an uncompressed tar: {exc}") from None
    received: list[tuple[bytes, str | None]] = []
    try:
        with bundle:
            for member in _members(bundle):
                entry = wanted.get(member.name)
                if entry is None:
                    raise RequestError(
                        f"bundle member {member.name[:80]!r} is not the sha256 of a file of "
                        "this upload",
                        status=404,
                    )
                if not member.isfile() or member.size != entry.size_bytes:
                    raise RequestError(
                        f"bundle member for {entry.path} must be a plain file of "
                        f"{entry.size_bytes} bytes"
                    )
                handle = bundle.extractfile(member)
                if handle is None:
                    raise RequestError(f"bundle member for {entry.path} cannot be read")
                received.append((_read_capped(handle, member.size, member.size), entry.sha256))
    except (tarfile.TarError, EOFError, OSError) as exc:
        raise RequestError(f"bundle is damaged or truncated: {exc}") from None
    return blobs.put_many(received)


def _members(archive: tarfile.TarFile) -> Iterator[tarfile.TarInfo]:
    while (member := archive.next()) is not None:
        yield member


def _read_capped(handle: io.BufferedReader | Any, declared: int, room: int) -> bytes:
    """A member's bytes, refusing more than room (gzip can claim less than it inflates to)."""
    body = handle.read(min(declared, room) + 1)
    if len(body) > room:
        raise RequestError("archive unpacks to more than the model size limit", status=413)
    if len(body) != declared:
        raise RequestError("archive is truncated: a member is shorter than its header says")
    return bytes(body)


def _common_folder(names: list[str]) -> str:
    """'<top>/' when every name lies in that one folder and no model.yaml is at the top."""
    if MODEL_YAML in names:
        return ""
    tops = {n.split("/", 1)[0] for n in names}
    if len(tops) == 1 and all("/" in n for n in names):
        return tops.pop() + "/"
    return ""


def build_archive(entries: list[tuple[str, Path]], folder_name: str) -> Iterator[bytes]:
    """An uncompressed tar of (path, file) pairs under folder_name/, in chunks."""
    buffer = _ChunkBuffer()
    with tarfile.open(fileobj=buffer, mode="w|", format=tarfile.PAX_FORMAT) as tar:  # type: ignore[call-overload]
        for rel, source in entries:
            info = tarfile.TarInfo(f"{folder_name}/{rel}")
            info.size = source.stat().st_size
            info.mode = 0o644
            with source.open("rb") as handle:
                tar.addfile(info, handle)
            yield from buffer.drain()
    yield from buffer.drain()


class _ChunkBuffer(io.RawIOBase):
    """A write-only stream whose written bytes are taken out in chunks (streams a tar)."""

    def __init__(self) -> None:
        self._parts: list[bytes] = []

    def writable(self) -> bool:
        return True

    def write(self, data: Any) -> int:
        self._parts.append(bytes(data))
        return len(data)

    def drain(self) -> Iterator[bytes]:
        parts, self._parts = self._parts, []
        if parts:
            yield b"".join(parts)
