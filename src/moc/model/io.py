"""Write (atomically), read (validating everything) and summarise object-model folders."""

from __future__ import annotations

import ctypes
import errno
import os
import shutil
import sys
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from moc.errors import ModelFormatError
from moc.fileio import fsync_dir
from moc.model import files as mf
from moc.model.fields import (
    Fields,
    Flow,
    dump_yaml,
    format_time,
    in_file,
    load_yaml,
    pose_dict,
    sorted_plain,
)
from moc.model.guard import (
    MODEL_YAML,
    ModelReader,
    check_file_count,
    read_indexed,
    read_model_yaml,
)
from moc.model.limits import DEFAULT_LIMITS, ModelLimits
from moc.model.schema import (
    CONTINUOUS_SYMMETRY,
    FORMAT_VERSION,
    GRASP_OUTCOMES,
    MAX_SYMMETRY_ORDER,
    NAME_RE,
    SCAN_KINDS,
    SUPPORTED_MAJOR,
    BoundingBox,
    Crop,
    DepthData,
    DetectorCache,
    GraspAttempt,
    GraspData,
    GraspEstimate,
    GraspProposal,
    ModelMetadata,
    ModelSummary,
    ObjectModel,
    PhaseTime,
    RegistrationCrop,
    check_model_id,
)
from moc.model.values import (
    MAX_COUNT,
    MAX_DISTANCE_M,
    MAX_FOCAL_PX,
    MAX_IMAGE_PX,
    check_angle_rad,
    check_count,
    check_distance_m,
    check_dtype,
    check_scale_m,
    check_score,
    check_time_s,
)
from moc.model.yaml_guard import NodeBudget
from moc.types import CameraIntrinsics

CROPS_YAML = "crops/crops.yaml"
REGISTRATION_YAML = "registration/registration.yaml"
GRASPS_YAML = "grasps.yaml"
DEPTH_YAML = "depth/depth.yaml"
HEIGHTMAP_NPY = "depth/heightmap.npy"
HEIGHTMAP_PNG = "depth/heightmap.png"
POINTCLOUD_PLY = "depth/pointcloud.ply"
DETECTOR_YAML = "detector/detector.yaml"

# ---------------------------------------------------------------------------------------------
# Encoding: ObjectModel -> {relative path: bytes}


def _numbered(folder: str, count: int) -> list[str]:
    width = max(3, len(str(max(count - 1, 0))))
    return [f"{folder}/{i:0{width}d}.png" for i in range(count)]


def _metadata_dict(meta: ModelMetadata) -> dict[str, Any]:
    return {
        "format_version": FORMAT_VERSION,
        "id": meta.id,
        "name": meta.name,
        "description": meta.description,
        "tags": list(meta.tags),
        "created": format_time(meta.created),
        "robot": meta.robot,
        "site": meta.site,
        "scan_kind": meta.scan_kind,
        "supersedes": meta.supersedes,
        "intrinsics": {
            "width_px": int(meta.intrinsics.width_px),
            "height_px": int(meta.intrinsics.height_px),
            "fx_px": float(meta.intrinsics.fx_px),
            "fy_px": float(meta.intrinsics.fy_px),
            "cx_px": float(meta.intrinsics.cx_px),
            "cy_px": float(meta.intrinsics.cy_px),
        },
        "phases": {
            p.phase: {"robot_time_s": p.robot_time_s, "human_time_s": p.human_time_s}
            for p in meta.phases
        },
        "attributes": sorted_plain(dict(meta.attributes)),
    }


def encode_model(model: ObjectModel) -> dict[str, bytes]:
    """Every file of the model folder by relative path, model.yaml (with the index) included."""
    out: dict[str, bytes] = {}

    crop_entries = []
    for rel, crop in zip(_numbered("crops", len(model.crops)), model.crops, strict=True):
        out[rel] = mf.encode_png(crop.rgb)
        box = crop.bbox_px
        crop_entries.append(
            {
                "file": rel,
                "width_px": int(crop.rgb.shape[1]),
                "height_px": int(crop.rgb.shape[0]),
                "bbox_px": {
                    "x_px": box.x_px,
                    "y_px": box.y_px,
                    "width_px": box.width_px,
                    "height_px": box.height_px,
                },
                "table_T_camera": pose_dict(crop.table_T_camera),
                "robot_time_s": crop.robot_time_s,
            }
        )
    out[CROPS_YAML] = dump_yaml({"crops": crop_entries})

    reg_entries = []
    names = _numbered("registration", len(model.registration))
    for rel, reg in zip(names, model.registration, strict=True):
        out[rel] = mf.encode_png(reg.rgb)
        reg_entries.append(
            {
                "file": rel,
                "height_m": reg.height_m,
                "width_px": int(reg.rgb.shape[1]),
                "height_px": int(reg.rgb.shape[0]),
                "m_per_px": reg.m_per_px,
                "table_T_camera": pose_dict(reg.table_T_camera),
                "rotational_symmetry": _symmetry_text(reg.rotational_symmetry),
            }
        )
    out[REGISTRATION_YAML] = dump_yaml({"registration": reg_entries})

    if model.depth is not None:
        depth = model.depth
        picture, low_m, high_m = mf.heightmap_picture(depth.heightmap_m)
        out[HEIGHTMAP_NPY] = mf.encode_npy(depth.heightmap_m)
        out[HEIGHTMAP_PNG] = mf.encode_png(picture)
        out[POINTCLOUD_PLY] = mf.encode_ply(depth.pointcloud_m)
        out[DEPTH_YAML] = dump_yaml(
            {
                "cell_m": depth.cell_m,
                "origin_xy_m": Flow(depth.origin_xy_m),
                "shape": Flow([int(n) for n in depth.heightmap_m.shape]),
                "point_count": int(depth.pointcloud_m.shape[0]),
                "picture_range_m": Flow([low_m, high_m]),
            }
        )

    grasps = model.grasps
    out[GRASPS_YAML] = dump_yaml(
        {
            "proposals": [
                {
                    "x_m": p.x_m,
                    "y_m": p.y_m,
                    "theta_rad": p.theta_rad,
                    "score": p.score,
                    "prior_successes": p.prior_successes,
                    "prior_failures": p.prior_failures,
                    **(
                        {}
                        if p.finger_gap_m is None
                        else {"finger_gap_m": Flow([p.finger_gap_m[0], p.finger_gap_m[1]])}
                    ),
                }
                for p in grasps.proposals
            ],
            "attempts": [
                {
                    "grasp_index": a.grasp_index,
                    "outcome": a.outcome,
                    "robot_time_s": a.robot_time_s,
                    "timestamp": format_time(a.timestamp),
                    "evidence": sorted_plain(dict(a.evidence)),
                }
                for a in grasps.attempts
            ],
            "estimates": [
                {
                    "grasp_index": e.grasp_index,
                    "successes": e.successes,
                    "failures": e.failures,
                    "mean": e.mean,
                }
                for e in grasps.estimates
            ],
            "chosen_index": grasps.chosen_index,
        }
    )

    if model.detector is not None:
        arrays = {}
        for name in sorted(model.detector.arrays):
            array = model.detector.arrays[name]
            rel = f"detector/{name}.npy"
            out[rel] = mf.encode_npy(array)
            arrays[name] = {
                "file": rel,
                "dtype": array.dtype.str,
                "shape": Flow([int(n) for n in array.shape]),
            }
        out[DETECTOR_YAML] = dump_yaml(
            {"arrays": arrays, "params": sorted_plain(dict(model.detector.params))}
        )

    top = _metadata_dict(model.metadata)
    top["files"] = {
        rel: {"sha256": mf.sha256_hex(out[rel]), "size_bytes": len(out[rel])} for rel in sorted(out)
    }
    out[MODEL_YAML] = dump_yaml(top)
    return out


# ---------------------------------------------------------------------------------------------
# Atomic writing


def _write_file(root: Path, rel: str, data: bytes) -> None:
    """Write data to root/rel and fsync it (the one place bytes reach the disk)."""
    path = root / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "xb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())


_RENAME_NOREPLACE = 1
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _renameat2(src: Path, dst: Path, flags: int) -> bool:
    """Linux renameat2(2); False when the kernel, libc or filesystem does not support it."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        func = libc.renameat2
    except (OSError, AttributeError):
        return False
    result = func(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), flags)
    if result == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(code, os.strerror(code), str(dst))


def _install(staged: Path, target: Path, *, overwrite: bool) -> Path | None:
    """Move the complete staged folder to target; returns the old folder's new place, if any."""
    if not (target.exists() or target.is_symlink()):
        try:
            if not _renameat2(staged, target, _RENAME_NOREPLACE):
                os.rename(staged, target)
        except FileExistsError:
            raise ModelFormatError(
                f"{target}: folder already exists (created while writing); "
                "pass overwrite=True to replace it"
            ) from None
        return None
    if not overwrite:
        raise ModelFormatError(
            f"{target}: folder already exists; pass overwrite=True to replace it"
        )
    # An atomic swap leaves the old model at the staged name; without renameat2 the old folder
    # is renamed aside first, so a crash in between leaves it complete under a hidden name.
    if _renameat2(staged, target, _RENAME_EXCHANGE):
        return staged
    aside = target.parent / f".{target.name}.old-{uuid.uuid4().hex[:12]}"
    os.rename(target, aside)
    os.rename(staged, target)
    return aside


def write_model(model: ObjectModel, folder: Path | str, *, overwrite: bool = False) -> Path:
    """Write model into the folder `folder` atomically and return its path.

    Files go to a hidden sibling folder (".<name>.tmp-<hex>") and are fsynced, model.yaml last;
    the folder is then renamed into place. An existing folder is an error unless overwrite=True,
    which swaps the new folder in and deletes the old one.
    """
    target = Path(folder).absolute()
    if not target.name or target.name.startswith("."):
        raise ModelFormatError(f"{target}: a model folder name must not be empty or start with '.'")
    if (target.exists() or target.is_symlink()) and not overwrite:
        raise ModelFormatError(
            f"{target}: folder already exists; pass overwrite=True to replace it"
        )
    contents = encode_model(model)
    parent = target.parent
    parent.mkdir(parents=True, exist_ok=True)
    staged = parent / f".{target.name}.tmp-{uuid.uuid4().hex[:12]}"
    staged.mkdir()
    installed = False
    old: Path | None = None
    try:
        for rel in sorted(contents):
            if rel != MODEL_YAML:
                _write_file(staged, rel, contents[rel])
        # model.yaml last: a folder without it is never mistaken for a model.
        _write_file(staged, MODEL_YAML, contents[MODEL_YAML])
        for dirpath, _, _ in os.walk(staged):
            fsync_dir(Path(dirpath))
        old = _install(staged, target, overwrite=overwrite)
        installed = True
        fsync_dir(parent)
    finally:
        if not installed:
            shutil.rmtree(staged, ignore_errors=True)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return target


# ---------------------------------------------------------------------------------------------
# Reading and validation


@dataclass(frozen=True, kw_only=True)
class _Loaded:
    model: ObjectModel
    format_version: str
    file_count: int
    total_bytes: int


def _parse_version(top: Fields) -> str:
    version = top.get("format_version")
    if not isinstance(version, str):
        raise top.error(
            "format_version",
            f"must be a string 'MAJOR.MINOR' (quote it, e.g. '{FORMAT_VERSION}'), got {version!r}",
        )
    parts = version.split(".")
    # At most 9 digits a part: int() of thousands of digits raises ValueError, not a refusal.
    if len(parts) != 2 or not all(p.isdigit() and p.isascii() and len(p) <= 9 for p in parts):
        raise top.error("format_version", f"must look like 'MAJOR.MINOR', got {version!r}")
    major = int(parts[0])
    if major != SUPPORTED_MAJOR:
        raise ModelFormatError(
            f"{MODEL_YAML}: format_version {version!r} is not supported: this reader supports "
            f"major version {SUPPORTED_MAJOR} ({SUPPORTED_MAJOR}.x)"
            + ("; a newer moc is needed to read it" if major > SUPPORTED_MAJOR else "")
        )
    return version


def _parse_index(top: Fields, limits: ModelLimits) -> dict[str, tuple[str, int]]:
    index_fields = top.mapping("files")
    check_file_count(len(index_fields.data) + 1, f"{MODEL_YAML}: field 'files'", limits)
    index: dict[str, tuple[str, int]] = {}
    for rel, _ in index_fields.entries():
        mf.check_relative_path(rel, f"{MODEL_YAML}: field 'files'")
        if rel == MODEL_YAML:
            raise index_fields.error(rel, "must not be listed: model.yaml does not index itself")
        entry = index_fields.mapping(rel)
        digest = entry.text("sha256")
        if len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest):
            raise entry.error("sha256", f"must be 64 lowercase hex digits, got {digest!r}")
        index[rel] = (digest, entry.integer("size_bytes", min_value=0))
    return index


def _parse_metadata(top: Fields) -> ModelMetadata:
    intr = top.mapping("intrinsics")
    side = {"min_value": 1, "max_value": MAX_IMAGE_PX}
    focal = {"min_value": 0.0, "max_value": MAX_FOCAL_PX}
    centre = {"min_value": -MAX_FOCAL_PX, "max_value": MAX_FOCAL_PX}
    intrinsics = CameraIntrinsics(
        width_px=intr.integer("width_px", **side),
        height_px=intr.integer("height_px", **side),
        fx_px=intr.number("fx_px", **focal),
        fy_px=intr.number("fy_px", **focal),
        cx_px=intr.number("cx_px", **centre),
        cy_px=intr.number("cy_px", **centre),
    )
    model_id = top.text("id")
    supersedes = top.optional_text("supersedes")
    for key, value in (("id", model_id), ("supersedes", supersedes)):
        if value is not None:
            check_model_id(value, f"{MODEL_YAML}: field '{key}'")
    phases_fields = top.mapping("phases", default={})
    phases = []
    for phase, _ in phases_fields.entries():
        if not NAME_RE.match(phase):
            raise phases_fields.error(phase, f"name must match {NAME_RE.pattern}")
        entry = phases_fields.mapping(phase)
        phases.append(
            PhaseTime(
                phase=phase,
                robot_time_s=entry.checked("robot_time_s", check_time_s),
                human_time_s=entry.checked("human_time_s", check_time_s),
            )
        )
    with in_file(MODEL_YAML):
        return ModelMetadata(
            id=model_id,
            name=top.text("name"),
            description=top.text("description", allow_empty=True, default=""),
            tags=tuple(top.texts("tags", default=[])),
            created=top.timestamp("created"),
            robot=top.text("robot"),
            site=top.text("site"),
            scan_kind=top.choice("scan_kind", SCAN_KINDS),
            supersedes=supersedes,
            intrinsics=intrinsics,
            phases=tuple(phases),
            attributes=top.plain("attributes", default={}),
        )


def _parse_crops(reader: ModelReader) -> tuple[Crop, ...]:
    reader.require(CROPS_YAML)
    corner = {"min_value": -MAX_IMAGE_PX, "max_value": MAX_IMAGE_PX}
    side = {"min_value": 1, "max_value": MAX_IMAGE_PX}
    crops = []
    for entry in reader.yaml(CROPS_YAML).items("crops"):
        rgb = reader.image(entry)
        box = entry.mapping("bbox_px")
        with in_file(CROPS_YAML):
            crops.append(
                Crop(
                    rgb=rgb,
                    table_T_camera=entry.pose("table_T_camera"),
                    bbox_px=BoundingBox(
                        x_px=box.integer("x_px", **corner),
                        y_px=box.integer("y_px", **corner),
                        width_px=box.integer("width_px", **side),
                        height_px=box.integer("height_px", **side),
                    ),
                    robot_time_s=entry.checked("robot_time_s", check_time_s),
                )
            )
    return tuple(crops)


SYMMETRY_CONTINUOUS_TEXT = "continuous"


def _symmetry_text(order: int) -> int | str:
    return SYMMETRY_CONTINUOUS_TEXT if order == CONTINUOUS_SYMMETRY else order


def _parse_symmetry(entry: Fields) -> int:
    # Absent in models written before format 1.1: those templates were taken as asymmetric.
    value = entry.get("rotational_symmetry", 1)
    if value == SYMMETRY_CONTINUOUS_TEXT:
        return CONTINUOUS_SYMMETRY
    if (
        isinstance(value, bool)
        or not isinstance(value, int)
        or not 1 <= value <= MAX_SYMMETRY_ORDER
    ):
        raise entry.error(
            "rotational_symmetry",
            f"must be 1 (no symmetry), an integer n in 2..{MAX_SYMMETRY_ORDER} (n-fold) or "
            f"'{SYMMETRY_CONTINUOUS_TEXT}', got {value!r}",
        )
    return value


def _parse_registration(reader: ModelReader) -> tuple[RegistrationCrop, ...]:
    reader.require(REGISTRATION_YAML)
    out = []
    for entry in reader.yaml(REGISTRATION_YAML).items("registration"):
        rgb = reader.image(entry)
        m_per_px = entry.checked("m_per_px", check_scale_m)
        with in_file(REGISTRATION_YAML):
            out.append(
                RegistrationCrop(
                    rgb=rgb,
                    height_m=entry.checked("height_m", check_distance_m),
                    table_T_camera=entry.pose("table_T_camera"),
                    m_per_px=m_per_px,
                    rotational_symmetry=_parse_symmetry(entry),
                )
            )
    return tuple(out)


def _section_files_without_yaml(reader: ModelReader, folder: str, yaml_rel: str) -> None:
    if yaml_rel in reader.contents:
        return
    strays = sorted(rel for rel in reader.contents if rel.startswith(f"{folder}/"))
    if strays:
        raise ModelFormatError(f"{strays[0]}: {folder} files are present but {yaml_rel} is missing")


def _parse_depth(reader: ModelReader) -> DepthData | None:
    _section_files_without_yaml(reader, "depth", DEPTH_YAML)
    if DEPTH_YAML not in reader.contents:
        return None
    spec = reader.yaml(DEPTH_YAML)
    shape = spec.integers("shape", 2, min_value=1, max_value=MAX_IMAGE_PX)
    cell_m = spec.checked("cell_m", check_scale_m)
    origin = spec.numbers("origin_xy_m", 2, min_value=-MAX_DISTANCE_M, max_value=MAX_DISTANCE_M)
    point_count = spec.integer("point_count", min_value=0, max_value=int(MAX_COUNT))
    for rel in (HEIGHTMAP_NPY, HEIGHTMAP_PNG, POINTCLOUD_PLY):
        reader.require(rel)
        reader.claimed.add(rel)
    heightmap = reader.npy(HEIGHTMAP_NPY, reader.contents[HEIGHTMAP_NPY], dtype="<f4", ndim=2)
    if list(heightmap.shape) != shape:
        raise ModelFormatError(
            f"{HEIGHTMAP_NPY}: shape is {list(heightmap.shape)} but {DEPTH_YAML} field 'shape' "
            f"says {shape}"
        )
    picture = reader.png(HEIGHTMAP_PNG, reader.contents[HEIGHTMAP_PNG], channels=1)
    if list(picture.shape) != shape:
        raise ModelFormatError(
            f"{HEIGHTMAP_PNG}: image is {picture.shape[1]}x{picture.shape[0]} px but "
            f"{DEPTH_YAML} field 'shape' says {shape[1]}x{shape[0]}"
        )
    cloud = reader.ply(POINTCLOUD_PLY)
    if cloud.shape[0] != point_count:
        raise ModelFormatError(
            f"{POINTCLOUD_PLY}: holds {cloud.shape[0]} points but {DEPTH_YAML} field "
            f"'point_count' says {point_count}"
        )
    with in_file(DEPTH_YAML):
        return DepthData(
            heightmap_m=heightmap.astype(np.float32, copy=False),
            cell_m=cell_m,
            origin_xy_m=(origin[0], origin[1]),
            pointcloud_m=cloud,
        )


def _finger_gap(entry: Fields) -> tuple[float, float] | None:
    """A proposal's optional finger_gap_m: [closed, open] metres, closed < open."""
    if entry.get("finger_gap_m", None) is None:
        return None
    closed, opened = entry.numbers("finger_gap_m", 2, min_value=0.0, max_value=MAX_DISTANCE_M)
    if not 0.0 <= closed < opened:
        raise entry.error(
            "finger_gap_m",
            f"must be [closed, open] with 0 <= closed < open, got {[closed, opened]}",
        )
    return (closed, opened)


def _parse_grasps(reader: ModelReader) -> GraspData:
    reader.require(GRASPS_YAML)
    spec = reader.yaml(GRASPS_YAML)
    proposals = tuple(
        GraspProposal(
            x_m=p.checked("x_m", check_distance_m),
            y_m=p.checked("y_m", check_distance_m),
            theta_rad=p.checked("theta_rad", check_angle_rad),
            score=p.checked("score", check_score),
            prior_successes=p.checked("prior_successes", check_count),
            prior_failures=p.checked("prior_failures", check_count),
            finger_gap_m=_finger_gap(p),
        )
        for p in spec.items("proposals")
    )
    count = len(proposals)

    def index_of(entry: Fields) -> int:
        value = entry.integer("grasp_index", min_value=0)
        if value >= count:
            raise entry.error("grasp_index", f"is {value} but there are only {count} proposals")
        return value

    attempts = tuple(
        GraspAttempt(
            grasp_index=index_of(a),
            outcome=a.choice("outcome", GRASP_OUTCOMES),
            robot_time_s=a.checked("robot_time_s", check_time_s),
            timestamp=a.timestamp("timestamp"),
            evidence=a.plain("evidence", default={}),
        )
        for a in spec.items("attempts")
    )
    estimates = []
    for e in spec.items("estimates"):
        mean = e.number("mean")
        if not 0.0 <= mean <= 1.0:
            raise e.error("mean", f"must be in [0, 1], got {mean!r}")
        estimates.append(
            GraspEstimate(
                grasp_index=index_of(e),
                successes=e.checked("successes", check_count),
                failures=e.checked("failures", check_count),
                mean=mean,
            )
        )
    chosen = spec.optional_integer("chosen_index", min_value=0)
    if chosen is not None and chosen >= count:
        raise spec.error("chosen_index", f"is {chosen} but there are only {count} proposals")
    with in_file(GRASPS_YAML):
        return GraspData(
            proposals=proposals,
            attempts=attempts,
            estimates=tuple(estimates),
            chosen_index=chosen,
        )


def _parse_detector(reader: ModelReader) -> DetectorCache | None:
    _section_files_without_yaml(reader, "detector", DETECTOR_YAML)
    if DETECTOR_YAML not in reader.contents:
        return None
    spec = reader.yaml(DETECTOR_YAML)
    arrays_fields = spec.mapping("arrays")
    arrays = {}
    for name, _ in arrays_fields.entries():
        if not NAME_RE.match(name):
            raise arrays_fields.error(name, f"name must match {NAME_RE.pattern}")
        entry = arrays_fields.mapping(name)
        rel, data = reader.file(entry, "file")
        dtype = entry.checked("dtype", check_dtype)
        shape_value = entry.get("shape")
        ndim = len(shape_value) if isinstance(shape_value, list) else -1
        shape = entry.integers("shape", max(ndim, 0), min_value=0)
        array = reader.npy(rel, data, dtype=dtype.str, ndim=len(shape))
        if list(array.shape) != shape:
            raise ModelFormatError(
                f"{rel}: shape is {list(array.shape)} but {DETECTOR_YAML} field "
                f"'{entry.prefix}.shape' says {shape}"
            )
        arrays[name] = array
    with in_file(DETECTOR_YAML):
        return DetectorCache(arrays=arrays, params=spec.plain("params", default={}))


def _names(paths: list[str]) -> str:
    shown = ", ".join(repr(p) for p in paths[:3])
    return shown + (f" and {len(paths) - 3} more" if len(paths) > 3 else "")


def _load(folder: Path | str, limits: ModelLimits) -> _Loaded:
    root = Path(folder)
    if not root.is_dir():
        raise ModelFormatError(f"{root}: not a model folder (no such directory)")
    listing = mf.list_folder(root, max_files=limits.max_files)
    return _load_files(dict(listing), where=str(root), limits=limits)


def _load_files(on_disk: dict[str, Path | bytes], *, where: str, limits: ModelLimits) -> _Loaded:
    """A model from its files (relative path -> file or its bytes), checked like a folder."""
    check_file_count(len(on_disk), where, limits)
    if MODEL_YAML not in on_disk:
        raise ModelFormatError(f"{MODEL_YAML}: required file is missing in {where}")
    top_bytes = read_model_yaml(on_disk.pop(MODEL_YAML), limits)
    yaml_nodes = NodeBudget(limits.max_model_yaml_nodes)
    top = load_yaml(MODEL_YAML, top_bytes, limits, yaml_nodes)
    version = _parse_version(top)
    index = _parse_index(top, limits)

    missing = sorted(set(index) - set(on_disk))
    if missing:
        raise ModelFormatError(
            f"{missing[0]}: listed in the {MODEL_YAML} file index but missing from the folder"
            + (f" (missing: {_names(missing)})" if len(missing) > 1 else "")
        )
    extra = sorted(set(on_disk) - set(index))
    if extra:
        raise ModelFormatError(
            f"{extra[0]}: file is not listed in the {MODEL_YAML} file index"
            + (f" (unlisted: {_names(extra)})" if len(extra) > 1 else "")
        )
    contents: dict[str, bytes] = {}
    for rel in sorted(index):
        digest, size = index[rel]
        data = read_indexed(on_disk[rel], rel, size)
        actual = mf.sha256_hex(data)
        if actual != digest:
            raise ModelFormatError(
                f"{rel}: sha256 mismatch: {MODEL_YAML} says {digest}, the file has {actual}"
            )
        contents[rel] = data

    metadata = _parse_metadata(top)
    reader = ModelReader(contents, limits, yaml_nodes)
    crops = _parse_crops(reader)
    registration = _parse_registration(reader)
    depth = _parse_depth(reader)
    grasps = _parse_grasps(reader)
    detector = _parse_detector(reader)
    with in_file(MODEL_YAML):
        model = ObjectModel(
            metadata=metadata,
            crops=crops,
            registration=registration,
            depth=depth,
            grasps=grasps,
            detector=detector,
        )
    # Indexed files nobody claimed are allowed: a newer minor version may add files.
    return _Loaded(
        model=model,
        format_version=version,
        file_count=len(contents) + 1,
        total_bytes=sum(len(d) for d in contents.values()) + len(top_bytes),
    )


def read_model(folder: Path | str, *, limits: ModelLimits | None = None) -> ObjectModel:
    """Read and fully validate a model folder; any problem is a ModelFormatError naming it.

    limits (default DEFAULT_LIMITS) bounds what its files may make the reader parse, decode
    or hold; a model beyond them is refused before the work.
    """
    return _load(folder, limits or DEFAULT_LIMITS).model


def read_model_files(
    files: Mapping[str, bytes], *, where: str = "the files", limits: ModelLimits | None = None
) -> ObjectModel:
    """Read and fully validate a model given as its files' bytes (relative path -> bytes).

    The same checks and limits as read_model, without a folder: a server validates an
    upload this way.
    """
    chosen = limits or DEFAULT_LIMITS
    check_file_count(len(files), where, chosen)
    for rel in files:
        mf.check_relative_path(rel, where)
    return _load_files(dict(files), where=where, limits=chosen).model


def validate_model(folder: Path | str, *, limits: ModelLimits | None = None) -> ModelSummary:
    """Validate a model folder like read_model (same limits) and summarise what it holds."""
    loaded = _load(folder, limits or DEFAULT_LIMITS)
    model = loaded.model
    meta = model.metadata
    depth = model.depth
    return ModelSummary(
        path=Path(folder),
        format_version=loaded.format_version,
        id=meta.id,
        name=meta.name,
        scan_kind=meta.scan_kind,
        robot=meta.robot,
        site=meta.site,
        created=meta.created,
        tags=meta.tags,
        crop_count=len(model.crops),
        registration_count=len(model.registration),
        has_depth=depth is not None,
        heightmap_shape=(
            (int(depth.heightmap_m.shape[0]), int(depth.heightmap_m.shape[1]))
            if depth is not None
            else None
        ),
        point_count=int(depth.pointcloud_m.shape[0]) if depth is not None else 0,
        proposal_count=len(model.grasps.proposals),
        attempt_count=len(model.grasps.attempts),
        has_detector=model.detector is not None,
        robot_time_s=meta.robot_time_s,
        human_time_s=meta.human_time_s,
        file_count=loaded.file_count,
        total_bytes=loaded.total_bytes,
    )


def _human_bytes(count: int) -> str:
    size = float(count)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if size < 1024 or unit == "GiB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1024
    return f"{count} B"


def format_summary(summary: ModelSummary) -> str:
    """A few aligned lines describing a valid model, for `moc model validate`."""
    if summary.has_depth and summary.heightmap_shape is not None:
        rows, cols = summary.heightmap_shape
        depth = f"{rows}x{cols} height map, {summary.point_count} points"
    else:
        depth = "none"
    rows_out = [
        ("id", summary.id),
        ("name", summary.name),
        ("format", summary.format_version),
        ("scan kind", summary.scan_kind),
        ("robot", f"{summary.robot} at {summary.site}"),
        ("created", summary.created.strftime("%Y-%m-%d %H:%M:%S UTC")),
        ("tags", ", ".join(summary.tags) or "none"),
        ("crops", str(summary.crop_count)),
        ("registration", str(summary.registration_count)),
        ("depth", depth),
        ("grasps", f"{summary.proposal_count} proposals, {summary.attempt_count} attempts"),
        ("detector", "cached descriptors" if summary.has_detector else "none"),
        ("time", f"robot {summary.robot_time_s:.1f} s, human {summary.human_time_s:.1f} s"),
        (
            "files",
            f"{summary.file_count} files, {_human_bytes(summary.total_bytes)} "
            f"({summary.total_bytes} bytes)",
        ),
    ]
    width = max(len(label) for label, _ in rows_out)
    lines = [f"valid object model: {summary.path}"]
    lines += [f"  {label.ljust(width)}  {value}" for label, value in rows_out]
    return "\n".join(lines)
