"""Checking what a client uploads: file manifests, archives, and the model they make up.

Nothing here touches the database: a manifest is checked before any byte is stored, an
upload's files wait in its staging folder (moc.server.staging), and a complete upload is
read from there with the model format's own validating reader under the server's limits,
so the server accepts exactly what `moc model validate` accepts, and nothing it refuses
is kept.
"""

from __future__ import annotations

import hashlib
import io
import re
import tarfile
import unicodedata
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from moc.errors import MocError, ModelFormatError
from moc.model import ObjectModel, read_model_files
from moc.model.files import check_model_path
from moc.model.limits import ModelLimits
from moc.server.blobs import StorageError, check_digest

if TYPE_CHECKING:
    from moc.server.staging import Staging

MODEL_YAML = "model.yaml"
MAX_TERMS = 64
MAX_TERM_CHARS = 64
# What the catalog keeps of a model's texts; longer is refused, never cut silently.
TEXT_LIMITS = {"name": 200, "robot": 200, "site": 200, "description": 20_000}
MAX_TAGS = 64
MAX_TAG_CHARS = 64


class RequestError(MocError):
    """A request the server refuses; status is the HTTP status that says why."""

    def __init__(
        self, message: str, *, status: int = 400, retry_after_s: int | None = None
    ) -> None:
        super().__init__(message)
        self.status = status
        self.retry_after_s = retry_after_s  # sent as Retry-After (429, 503)


@dataclass(frozen=True, kw_only=True)
class UploadLimits:
    """What one model's files may add up to: counts and sizes checked before storing."""

    max_files: int
    max_blob_bytes: int
    max_model_bytes: int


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
        return check_model_path(path, where)
    except ModelFormatError as exc:
        raise RequestError(str(exc)) from None


def check_manifest(entries: object, limits: UploadLimits) -> tuple[FileEntry, ...]:
    """The files of an upload request, checked: safe paths, digests, sizes, model.yaml present."""
    max_blob_bytes, max_model_bytes = limits.max_blob_bytes, limits.max_model_bytes
    if not isinstance(entries, list) or not entries:
        raise RequestError("files must be a non-empty list of {path, sha256, size_bytes}")
    if len(entries) > limits.max_files:
        raise RequestError(
            f"a model may have at most {limits.max_files} files, this one lists {len(entries)}",
            status=413,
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
    staging: Staging,
    upload_id: str | None,
    manifest: tuple[FileEntry, ...],
    *,
    model_id: str | None = None,
    limits: ModelLimits | None = None,
) -> VersionInfo:
    """Read an upload's files as a model (every check of read_model, under limits); its record.

    The files come from the upload's staging folder, else from the store (files other
    models already stored, which the client was told not to send).
    """
    sources = {entry.path: staging.source(upload_id, entry.sha256) for entry in manifest}
    missing = [path for path, source in sources.items() if source is None]
    if missing:
        raise RequestError(
            f"{len(missing)} file(s) not uploaded yet: {', '.join(missing[:5])}"
            + ("…" if len(missing) > 5 else ""),
            status=409,
        )
    files: dict[str, bytes] = {}
    for entry in manifest:
        source = sources[entry.path]
        assert source is not None
        data = source.read_bytes()
        if len(data) != entry.size_bytes or hashlib.sha256(data).hexdigest() != entry.sha256:
            # A staged file torn by a crash: drop it, so the client sends it again.
            if upload_id is not None and source.parent == staging.folder(upload_id):
                source.unlink(missing_ok=True)
            raise RequestError(
                f"{entry.path}: the stored bytes do not match the announced sha256 and size; "
                "send the file again",
                status=409,
            )
        files[entry.path] = data
    try:
        model = read_model_files(files, where="the upload", limits=limits)
    except ModelFormatError as exc:
        raise RequestError(f"invalid model: {exc}", status=422) from None
    except (RecursionError, MemoryError, OverflowError, ValueError) as exc:
        # A reader bug on hostile input must still be a refusal, not a server error.
        raise RequestError(
            f"invalid model: the files could not be read ({type(exc).__name__})", status=422
        ) from None
    info = describe_model(model, _format_version(files[MODEL_YAML]), [e.path for e in manifest])
    if model_id is not None and info.model_id != model_id:
        raise RequestError(
            f"the upload was opened for model {model_id}, but its model.yaml has id {info.model_id}",
            status=422,
        )
    return info


_PNG_CHANNELS = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}


def validation_bytes(
    staging: Staging,
    upload_id: str | None,
    manifest: tuple[FileEntry, ...],
    limits: ModelLimits,
) -> int:
    """About the most memory validating this upload holds: its files (twice: bytes and what
    arrays and texts are parsed into) and its images decoded, sized from their headers (at
    most the reader's pixel budget, where it stops)."""
    decoded = 0
    for entry in manifest:
        if not entry.path.endswith(".png"):
            continue
        source = staging.source(upload_id, entry.sha256)
        if source is None:
            continue
        with source.open("rb") as handle:
            head = handle.read(26)
        if len(head) >= 26 and head[12:16] == b"IHDR":
            width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
            decoded += width * height * _PNG_CHANNELS.get(head[25], 4)
    decoded = min(decoded, 3 * limits.max_model_pixels)
    return 2 * sum(e.size_bytes for e in manifest) + decoded


def _format_version(model_yaml: bytes) -> str:
    match = re.search(rb"^format_version:\s*'?([0-9]+\.[0-9]+)'?", model_yaml, re.MULTILINE)
    return match.group(1).decode() if match else "?"


def extract_archive(
    data: bytes, staging: Staging, staging_id: str, limits: UploadLimits
) -> tuple[FileEntry, ...]:
    """Stage the files of a model archive (.tar, .tar.gz) under staging_id; their manifest.

    Two passes. The first reads only the members' headers and refuses, before a byte is
    stored: not a tar archive or truncated, members that are not plain files, unsafe or
    repeated names, more than max_files members, a member over max_blob_bytes or more
    than max_model_bytes in all (an archive bomb never unpacks), no model.yaml. The second
    stages the files. An archive whose members sit in one top folder (`<id>/model.yaml`)
    is read as that folder. The caller discards staging_id whatever happens.
    """
    planned = _plan_members(data, limits)
    prefix = _common_folder(planned)
    check_manifest(
        [{"path": n[len(prefix) :], "sha256": "0" * 64, "size_bytes": 0} for n in planned], limits
    )
    entries = []
    with _open_archive(data) as archive:
        try:
            for member in _members(archive):
                if member.isdir():
                    continue
                handle = archive.extractfile(member)
                if handle is None:
                    raise RequestError(f"archive member {member.name[:100]!r} cannot be read")
                digest = staging.put_stream(staging_id, handle, member.size)
                name = member.name.removeprefix("./")[len(prefix) :]
                entries.append({"path": name, "sha256": digest, "size_bytes": member.size})
        except (tarfile.TarError, EOFError, OSError, StorageError) as exc:
            raise RequestError(f"archive is damaged or truncated: {exc}") from None
    return check_manifest(entries, limits)


def _open_archive(data: bytes) -> tarfile.TarFile:
    try:
        return tarfile.open(fileobj=io.BytesIO(data), mode="r:*")
    except (tarfile.TarError, EOFError, OSError) as exc:
        raise RequestError(f"not a readable .tar or .tar.gz archive: {exc}") from None


def _plan_members(data: bytes, limits: UploadLimits) -> list[str]:
    """The checked names of an archive's files, from their headers alone (nothing stored)."""
    names: list[str] = []
    total = 0
    with _open_archive(data) as archive:
        try:
            for count, member in enumerate(_members(archive), start=1):
                if count > limits.max_files:
                    raise RequestError(
                        f"archive has more than {limits.max_files} files", status=413
                    )
                if member.isdir():
                    continue
                name = _member_name(member)
                if member.size > limits.max_blob_bytes:
                    raise RequestError(
                        f"archive member {name!r} is {member.size} bytes, over the "
                        f"{limits.max_blob_bytes}-byte file limit",
                        status=413,
                    )
                total += member.size
                if total > limits.max_model_bytes:
                    raise RequestError(
                        f"archive unpacks to more than the {limits.max_model_bytes}-byte model "
                        "limit",
                        status=413,
                    )
                names.append(name)
        except (tarfile.TarError, EOFError, OSError) as exc:
            raise RequestError(f"archive is damaged or truncated: {exc}") from None
    if not names:
        raise RequestError("archive holds no files")
    return names


def _member_name(member: tarfile.TarInfo) -> str:
    """A plain file member's checked name (links, devices and unsafe names are refused)."""
    if not member.isfile():
        raise RequestError(
            f"archive member {member.name[:100]!r} is not a plain file "
            "(links and devices are refused)"
        )
    return check_path(member.name.removeprefix("./"), "archive member")


def store_bundle(
    data: bytes, staging: Staging, upload_id: str, wanted: Mapping[str, FileEntry]
) -> list[str]:
    """Stage the files of an upload bundle (an uncompressed tar, members named by sha256).

    Every member must be a plain file of the upload (its name one of wanted's digests, its
    size the announced one) and hash to its name; the digests staged.
    """
    try:
        bundle = tarfile.open(fileobj=io.BytesIO(data), mode="r:")  # noqa: SIM115 (closed below)
    except (tarfile.TarError, EOFError, OSError) as exc:
        raise RequestError(f"bundle is not an uncompressed tar: {exc}") from None
    received: list[tuple[bytes, str]] = []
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
    return staging.put(upload_id, received)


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
