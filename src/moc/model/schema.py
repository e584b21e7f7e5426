"""Object-model format v1: the in-memory dataclasses and the invariants they enforce."""

from __future__ import annotations

import re
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, is_dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from moc.errors import ModelFormatError
from moc.geometry import Pose
from moc.model.values import (
    MAX_DISTANCE_M,
    MAX_FOCAL_PX,
    MAX_IMAGE_PX,
    JsonValue,
    as_utc,
    check_angle_rad,
    check_count,
    check_distance_m,
    check_integer,
    check_number,
    check_scale_m,
    check_score,
    check_text,
    check_time_s,
    plain_value,
)
from moc.types import CameraIntrinsics

FORMAT_VERSION = "1.2"
SUPPORTED_MAJOR = 1
SCAN_KINDS = ("basic", "minimal", "other")
GRASP_OUTCOMES = ("success", "failure")
# RegistrationCrop.rotational_symmetry: 1 = none, n >= 2 = the top view repeats every 360/n
# degrees, CONTINUOUS_SYMMETRY = the same at every rotation (yaw is undefined).
CONTINUOUS_SYMMETRY = 0
MAX_SYMMETRY_ORDER = 360

# Names become file names (detector arrays) or YAML keys (phases), so keep them portable.
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")

# Poses go through text and Pose re-normalizes its quaternion, so allow a few ulps.
POSE_TOLERANCE = 1e-12


def new_model_id() -> str:
    """A fresh model id: a random UUID (version 4) in canonical lowercase form."""
    return str(uuid.uuid4())


def check_model_id(value: str, where: str) -> str:
    """The id unchanged if it is a canonical UUID string, else a ModelFormatError."""
    try:
        canonical = str(uuid.UUID(value))
    except (ValueError, AttributeError, TypeError):
        canonical = ""
    if canonical != value:
        raise ModelFormatError(
            f"{where} must be a UUID in canonical lowercase form "
            f"(e.g. {new_model_id()!r} from new_model_id()), got {value!r}"
        )
    return value


def plain_mapping(value: Mapping[str, object], where: str) -> dict[str, JsonValue]:
    """A JSON-like dict copy of a string-keyed mapping."""
    if not isinstance(value, Mapping):
        raise ModelFormatError(f"{where} must be a mapping, got {value!r}")
    out = plain_value(value, where)
    assert isinstance(out, dict)
    return out


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)


def values_equal(a: object, b: object) -> bool:
    """Deep equality for model values: arrays by dtype/shape/content, poses to float precision."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)):
            return False
        if a.dtype != b.dtype or a.shape != b.shape:
            return False
        return bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))
    if isinstance(a, Pose) or isinstance(b, Pose):
        if not (isinstance(a, Pose) and isinstance(b, Pose)):
            return False
        return bool(
            np.allclose(a.position_m, b.position_m, rtol=0.0, atol=POSE_TOLERANCE)
            and np.allclose(a.quat_wxyz, b.quat_wxyz, rtol=0.0, atol=POSE_TOLERANCE)
        )
    if is_dataclass(a) and not isinstance(a, type):
        if type(a) is not type(b):
            return False
        return all(values_equal(getattr(a, f.name), getattr(b, f.name)) for f in fields(a))
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return a.keys() == b.keys() and all(values_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(values_equal(x, y) for x, y in zip(a, b, strict=True))
    return bool(a == b)


class _DeepEq:
    """Mixin: == compares fields with values_equal (dataclass == cannot compare arrays)."""

    def __eq__(self, other: object) -> bool:
        if type(self) is not type(other):
            return NotImplemented
        return values_equal(self, other)


def _check_rgb(rgb: object, where: str) -> NDArray[np.uint8]:
    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3:
        raise ModelFormatError(f"{where} must be a uint8 array (H, W, 3), got {_describe(rgb)}")
    if rgb.shape[2] != 3 or rgb.shape[0] < 1 or rgb.shape[1] < 1:
        raise ModelFormatError(f"{where} must have shape (H, W, 3), got {rgb.shape}")
    return rgb


def _check_pose(pose: object, where: str) -> Pose:
    if not isinstance(pose, Pose):
        raise ModelFormatError(f"{where} must be a moc.geometry.Pose, got {_describe(pose)}")
    if not bool(np.all(np.abs(pose.position_m) <= MAX_DISTANCE_M)):
        raise ModelFormatError(
            f"{where} must have its position within ±{MAX_DISTANCE_M} m, got {pose.position_m}"
        )
    return pose


def _describe(value: object) -> str:
    if isinstance(value, np.ndarray):
        return f"array of dtype {value.dtype} and shape {value.shape}"
    return f"{type(value).__name__} {value!r}"[:120]


@dataclass(frozen=True, kw_only=True)
class PhaseTime:
    """Robot and human time one phase of making the model took (e.g. 'scan', 'annotate')."""

    phase: str
    robot_time_s: float = 0.0
    human_time_s: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.phase, str) or not NAME_RE.match(self.phase):
            raise ModelFormatError(
                f"phase name must match {NAME_RE.pattern} (letters, digits, _ and -), "
                f"got {self.phase!r}"
            )
        for name in ("robot_time_s", "human_time_s"):
            _set(self, name, check_time_s(getattr(self, name), name))


@dataclass(frozen=True, kw_only=True)
class ModelMetadata:
    """Who made the model, when, how, with which camera, and how long it took."""

    name: str
    robot: str
    site: str
    scan_kind: str
    intrinsics: CameraIntrinsics
    id: str = field(default_factory=new_model_id)
    created: datetime = field(default_factory=lambda: datetime.now(UTC))
    tags: tuple[str, ...] = ()
    phases: tuple[PhaseTime, ...] = ()
    description: str = ""
    attributes: Mapping[str, JsonValue] = field(default_factory=dict)
    supersedes: str | None = None  # id of the previous version of the same object

    def __post_init__(self) -> None:
        check_model_id(self.id, "id")
        if self.supersedes is not None:
            check_model_id(self.supersedes, "supersedes")
        check_text(self.name, "name")
        check_text(self.robot, "robot")
        check_text(self.site, "site")
        check_text(self.description, "description", allow_empty=True)
        if self.scan_kind not in SCAN_KINDS:
            raise ModelFormatError(
                f"scan_kind must be one of {', '.join(SCAN_KINDS)}, got {self.scan_kind!r}"
            )
        if not isinstance(self.intrinsics, CameraIntrinsics):
            raise ModelFormatError(
                f"intrinsics must be a CameraIntrinsics, got {_describe(self.intrinsics)}"
            )
        check_intrinsics(self.intrinsics)
        _set(self, "created", as_utc(self.created, "created"))
        tags = tuple(self.tags)
        for i, tag in enumerate(tags):
            check_text(tag, f"tags[{i}]")
        _set(self, "tags", tags)
        phases = tuple(self.phases)
        names = [p.phase for p in phases]
        if len(set(names)) != len(names):
            raise ModelFormatError(f"phases must have distinct names, got {names}")
        _set(self, "phases", phases)
        _set(self, "attributes", plain_mapping(self.attributes, "attributes"))

    @property
    def robot_time_s(self) -> float:
        """Total robot time over all phases."""
        return sum(p.robot_time_s for p in self.phases)

    @property
    def human_time_s(self) -> float:
        """Total human time over all phases."""
        return sum(p.human_time_s for p in self.phases)


def check_intrinsics(intrinsics: CameraIntrinsics) -> None:
    """Raise ModelFormatError unless the intrinsics are positive and finite."""
    for name in ("width_px", "height_px"):
        check_integer(
            getattr(intrinsics, name), f"intrinsics.{name}", min_value=1, max_value=MAX_IMAGE_PX
        )
    for name in ("fx_px", "fy_px", "cx_px", "cy_px"):
        value = check_number(
            getattr(intrinsics, name),
            f"intrinsics.{name}",
            min_value=-MAX_FOCAL_PX,
            max_value=MAX_FOCAL_PX,
        )
        if name in ("fx_px", "fy_px") and value <= 0.0:
            raise ModelFormatError(f"intrinsics.{name} must be > 0")


@dataclass(frozen=True, kw_only=True)
class BoundingBox:
    """An axis-aligned box in a source image: top-left corner (x right, y down) and size, px."""

    x_px: int
    y_px: int
    width_px: int
    height_px: int

    def __post_init__(self) -> None:
        for name in ("x_px", "y_px", "width_px", "height_px"):
            low = -MAX_IMAGE_PX if name in ("x_px", "y_px") else 1
            value = getattr(self, name)
            _set(
                self,
                name,
                check_integer(value, f"bbox_px.{name}", min_value=low, max_value=MAX_IMAGE_PX),
            )


@dataclass(frozen=True, kw_only=True, eq=False)
class Crop(_DeepEq):
    """A detection crop: rgb (H, W, 3) uint8, the camera pose, its box in the source image."""

    rgb: NDArray[np.uint8]
    table_T_camera: Pose
    bbox_px: BoundingBox
    robot_time_s: float  # robot clock at capture

    def __post_init__(self) -> None:
        _check_rgb(self.rgb, "Crop.rgb")
        _check_pose(self.table_T_camera, "Crop.table_T_camera")
        if not isinstance(self.bbox_px, BoundingBox):
            raise ModelFormatError(f"Crop.bbox_px must be a BoundingBox, got {self.bbox_px!r}")
        _set(self, "robot_time_s", check_time_s(self.robot_time_s, "Crop.robot_time_s"))


@dataclass(frozen=True, kw_only=True, eq=False)
class RegistrationCrop(_DeepEq):
    """A constant-size registration template taken from one height above the table."""

    rgb: NDArray[np.uint8]  # (H, W, 3), the same (H, W) for every template of a model
    height_m: float
    table_T_camera: Pose
    m_per_px: float  # metres per pixel at the table surface
    # Rotational symmetry of the template about its centre, detected at scan time:
    # 1 = none (the default, and what models written before format 1.1 mean), n >= 2 =
    # n-fold (yaw is known modulo 360/n degrees), CONTINUOUS_SYMMETRY (0) = yaw undefined.
    rotational_symmetry: int = 1

    def __post_init__(self) -> None:
        _check_rgb(self.rgb, "RegistrationCrop.rgb")
        _check_pose(self.table_T_camera, "RegistrationCrop.table_T_camera")
        _set(self, "height_m", check_distance_m(self.height_m, "RegistrationCrop.height_m"))
        _set(self, "m_per_px", check_scale_m(self.m_per_px, "RegistrationCrop.m_per_px"))
        check_symmetry(self.rotational_symmetry, "RegistrationCrop.rotational_symmetry")


def check_symmetry(value: object, where: str) -> int:
    """value if it is a valid rotational symmetry order, else a ModelFormatError."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int | np.integer)
        or not (value == CONTINUOUS_SYMMETRY or 1 <= value <= MAX_SYMMETRY_ORDER)
    ):
        raise ModelFormatError(
            f"{where} must be 1 (no symmetry), an integer n in 2..{MAX_SYMMETRY_ORDER} "
            f"(n-fold) or {CONTINUOUS_SYMMETRY} (CONTINUOUS_SYMMETRY), got {value!r}"
        )
    return int(value)


def _empty_cloud() -> NDArray[np.float32]:
    return np.zeros((0, 3), dtype=np.float32)


@dataclass(frozen=True, kw_only=True, eq=False)
class DepthData(_DeepEq):
    """A height map over a table-frame grid plus an optional point cloud, both in metres.

    Cell (row i, column j) has its centre at table (x, y) = origin_xy_m + (j, i) * cell_m.
    """

    heightmap_m: NDArray[np.float32]  # (H, W) height above the table; NaN = no reading
    cell_m: float
    origin_xy_m: tuple[float, float]  # centre of cell (0, 0) in the table frame
    pointcloud_m: NDArray[np.float32] = field(default_factory=_empty_cloud)  # (N, 3), table

    def __post_init__(self) -> None:
        hmap = self.heightmap_m
        if not isinstance(hmap, np.ndarray) or hmap.dtype != np.float32 or hmap.ndim != 2:
            raise ModelFormatError(
                f"DepthData.heightmap_m must be a float32 array (H, W), got {_describe(hmap)}"
            )
        if hmap.shape[0] < 1 or hmap.shape[1] < 1:
            raise ModelFormatError(f"DepthData.heightmap_m must not be empty, got {hmap.shape}")
        cloud = self.pointcloud_m
        if (
            not isinstance(cloud, np.ndarray)
            or cloud.dtype != np.float32
            or cloud.ndim != 2
            or cloud.shape[1] != 3
        ):
            raise ModelFormatError(
                f"DepthData.pointcloud_m must be a float32 array (N, 3), got {_describe(cloud)}"
            )
        _set(self, "cell_m", check_scale_m(self.cell_m, "DepthData.cell_m"))
        origin = tuple(self.origin_xy_m)
        if len(origin) != 2:
            raise ModelFormatError(f"DepthData.origin_xy_m must be (x, y), got {origin!r}")
        _set(
            self,
            "origin_xy_m",
            (
                check_distance_m(origin[0], "DepthData.origin_xy_m[0]"),
                check_distance_m(origin[1], "DepthData.origin_xy_m[1]"),
            ),
        )


@dataclass(frozen=True, kw_only=True)
class GraspProposal:
    """A crane grasp (x, y, θ) in the model frame with its score and prior pseudo-counts."""

    x_m: float
    y_m: float
    theta_rad: float
    score: float
    prior_successes: float = 0.0
    prior_failures: float = 0.0
    # (closed, open) gap between the fingers this grasp is for, metres; None: not recorded
    # (the default fingers, and what models written before format 1.2 mean).
    finger_gap_m: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("x_m", "y_m"):
            _set(self, name, check_distance_m(getattr(self, name), f"GraspProposal.{name}"))
        _set(self, "theta_rad", check_angle_rad(self.theta_rad, "GraspProposal.theta_rad"))
        _set(self, "score", check_score(self.score, "GraspProposal.score"))
        for name in ("prior_successes", "prior_failures"):
            _set(self, name, check_count(getattr(self, name), f"GraspProposal.{name}"))
        if self.finger_gap_m is not None:
            gap = tuple(self.finger_gap_m)
            if len(gap) != 2:
                raise ModelFormatError(f"GraspProposal.finger_gap_m must be 2 numbers, got {gap}")
            closed, opened = (
                check_number(
                    gap[i],
                    f"GraspProposal.finger_gap_m[{i}]",
                    min_value=0,
                    max_value=MAX_DISTANCE_M,
                )
                for i in (0, 1)
            )
            if not closed < opened:
                raise ModelFormatError(
                    "GraspProposal.finger_gap_m must be (closed, open) with closed < open, "
                    f"got {gap}"
                )
            _set(self, "finger_gap_m", (closed, opened))


@dataclass(frozen=True, kw_only=True)
class GraspAttempt:
    """One real try of a proposal: outcome, robot time it took, when, and what was observed."""

    grasp_index: int
    outcome: str  # one of GRASP_OUTCOMES
    robot_time_s: float
    timestamp: datetime
    evidence: Mapping[str, JsonValue] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _set(self, "grasp_index", check_integer(self.grasp_index, "grasp_index", min_value=0))
        if self.outcome not in GRASP_OUTCOMES:
            raise ModelFormatError(
                f"outcome must be one of {', '.join(GRASP_OUTCOMES)}, got {self.outcome!r}"
            )
        _set(self, "robot_time_s", check_time_s(self.robot_time_s, "robot_time_s"))
        _set(self, "timestamp", as_utc(self.timestamp, "timestamp"))
        _set(self, "evidence", plain_mapping(self.evidence, "evidence"))


@dataclass(frozen=True, kw_only=True)
class GraspEstimate:
    """The learner's posterior for one proposal: success/failure counts and mean success rate."""

    grasp_index: int
    successes: float
    failures: float
    mean: float

    def __post_init__(self) -> None:
        _set(self, "grasp_index", check_integer(self.grasp_index, "grasp_index", min_value=0))
        _set(self, "successes", check_count(self.successes, "successes"))
        _set(self, "failures", check_count(self.failures, "failures"))
        mean = check_number(self.mean, "mean")
        if not 0.0 <= mean <= 1.0:
            raise ModelFormatError(f"mean must be in [0, 1], got {mean!r}")
        _set(self, "mean", mean)


@dataclass(frozen=True, kw_only=True)
class GraspData:
    """Grasp proposals, the attempts made on them, and per-proposal posterior estimates."""

    proposals: tuple[GraspProposal, ...] = ()
    attempts: tuple[GraspAttempt, ...] = ()
    estimates: tuple[GraspEstimate, ...] = ()
    chosen_index: int | None = None  # the proposal learning accepted, if any

    def __post_init__(self) -> None:
        proposals = tuple(self.proposals)
        attempts = tuple(self.attempts)
        estimates = tuple(self.estimates)
        count = len(proposals)
        indexed: list[tuple[str, tuple[GraspAttempt | GraspEstimate, ...]]] = [
            ("attempts", attempts),
            ("estimates", estimates),
        ]
        for kind, items in indexed:
            for i, item in enumerate(items):
                if item.grasp_index >= count:
                    raise ModelFormatError(
                        f"{kind}[{i}].grasp_index is {item.grasp_index} but there are only "
                        f"{count} proposals"
                    )
        indices = [e.grasp_index for e in estimates]
        if len(set(indices)) != len(indices):
            raise ModelFormatError("estimates must have one entry per grasp_index at most")
        if self.chosen_index is not None:
            chosen = check_integer(self.chosen_index, "chosen_index", min_value=0)
            if chosen >= count:
                raise ModelFormatError(
                    f"chosen_index is {chosen} but there are only {count} proposals"
                )
            _set(self, "chosen_index", chosen)
        _set(self, "proposals", proposals)
        _set(self, "attempts", attempts)
        _set(self, "estimates", estimates)


@dataclass(frozen=True, kw_only=True, eq=False)
class DetectorCache(_DeepEq):
    """Cached detector descriptors (name -> numeric array) and the parameters that made them."""

    arrays: Mapping[str, NDArray[Any]] = field(default_factory=dict)
    params: Mapping[str, JsonValue] = field(default_factory=dict)

    def __post_init__(self) -> None:
        arrays = dict(self.arrays)
        for name, arr in arrays.items():
            if not isinstance(name, str) or not NAME_RE.match(name):
                raise ModelFormatError(
                    f"detector array name must match {NAME_RE.pattern}, got {name!r}"
                )
            if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "biufc":
                raise ModelFormatError(
                    f"detector array {name!r} must be a numeric numpy array, got {_describe(arr)}"
                )
        _set(self, "arrays", arrays)
        _set(self, "params", plain_mapping(self.params, "params"))


@dataclass(frozen=True, kw_only=True, eq=False)
class ObjectModel(_DeepEq):
    """Everything a robot needs to detect, localize and grasp one object (one version)."""

    metadata: ModelMetadata
    crops: tuple[Crop, ...] = ()
    registration: tuple[RegistrationCrop, ...] = ()
    depth: DepthData | None = None
    grasps: GraspData = field(default_factory=GraspData)
    detector: DetectorCache | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.metadata, ModelMetadata):
            raise ModelFormatError(
                f"metadata must be ModelMetadata, got {_describe(self.metadata)}"
            )
        crops = tuple(self.crops)
        registration = tuple(self.registration)
        _check_types(crops, Crop, "crops")
        _check_types(registration, RegistrationCrop, "registration")
        sizes = {r.rgb.shape for r in registration}
        if len(sizes) > 1:
            raise ModelFormatError(
                f"registration crops must all have the same size, got shapes {sorted(sizes)}"
            )
        if self.depth is not None and not isinstance(self.depth, DepthData):
            raise ModelFormatError(f"depth must be DepthData or None, got {_describe(self.depth)}")
        if not isinstance(self.grasps, GraspData):
            raise ModelFormatError(f"grasps must be GraspData, got {_describe(self.grasps)}")
        if self.detector is not None and not isinstance(self.detector, DetectorCache):
            raise ModelFormatError(
                f"detector must be DetectorCache or None, got {_describe(self.detector)}"
            )
        _set(self, "crops", crops)
        _set(self, "registration", registration)


def _check_types(items: Sequence[object], kind: type, where: str) -> None:
    for i, item in enumerate(items):
        if not isinstance(item, kind):
            raise ModelFormatError(f"{where}[{i}] must be a {kind.__name__}, got {_describe(item)}")


@dataclass(frozen=True, kw_only=True)
class ModelSummary:
    """What `validate_model` found in a valid model folder."""

    path: Path
    format_version: str
    id: str
    name: str
    scan_kind: str
    robot: str
    site: str
    created: datetime
    tags: tuple[str, ...]
    crop_count: int
    registration_count: int
    has_depth: bool
    heightmap_shape: tuple[int, int] | None
    point_count: int
    proposal_count: int
    attempt_count: int
    has_detector: bool
    robot_time_s: float
    human_time_s: float
    file_count: int  # including model.yaml
    total_bytes: int  # including model.yaml

    def to_dict(self) -> dict[str, JsonValue]:
        """Plain JSON-ready form."""
        return {
            "path": str(self.path),
            "format_version": self.format_version,
            "id": self.id,
            "name": self.name,
            "scan_kind": self.scan_kind,
            "robot": self.robot,
            "site": self.site,
            "created": self.created.isoformat(),
            "tags": list(self.tags),
            "crop_count": self.crop_count,
            "registration_count": self.registration_count,
            "has_depth": self.has_depth,
            "heightmap_shape": list(self.heightmap_shape) if self.heightmap_shape else None,
            "point_count": self.point_count,
            "proposal_count": self.proposal_count,
            "attempt_count": self.attempt_count,
            "has_detector": self.has_detector,
            "robot_time_s": self.robot_time_s,
            "human_time_s": self.human_time_s,
            "file_count": self.file_count,
            "total_bytes": self.total_bytes,
        }
