"""A scan's settings and what it measured: ScanConfig, PhaseTimes, ScanData, ScanResult."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError
from moc.model import SCAN_KINDS as MODEL_SCAN_KINDS
from moc.model import Crop, ObjectModel, RegistrationCrop
from moc.scan.calibration import Calibration, CalibrationConfig
from moc.scan.plan import CropPlanConfig, RasterConfig
from moc.scan.reference_plan import ReferencePlanConfig
from moc.types import CameraIntrinsics, RangeSample

# The scan procedures moc runs: the model format's scan kinds (moc.model.SCAN_KINDS) but
# "other", which marks models made some other way.
SCAN_KINDS = tuple(k for k in MODEL_SCAN_KINDS if k != "other")
# The scan plans: moc's own, and the reference system's procedure (moc.scan.reference), run
# on the same robot under the same robot-time model for comparison.
SCAN_PLANS = ("moc", "reference")
ProgressCallback = Callable[[str, int, int], None]


@dataclass(frozen=True, kw_only=True)
class ScanConfig:
    """Settings of a scan; defaults follow REFERENCE.md "Scan"."""

    kind: str = "basic"
    plan: str = "moc"  # one of SCAN_PLANS
    # The robot's name in models and its calibration cache; None: the robot's identity.
    robot_id: str | None = None
    site: str = "sim"
    # The marked spot where the operator puts the object: the middle of the region where
    # the simulated arm reaches every crane yaw (moc.sim.baxter.WORKSPACE).
    scan_centre_xy_m: tuple[float, float] = (0.03, -0.03)
    # A person puts the object down within this distance of the mark, at any yaw, or, with
    # placement_yaw_rad, at that yaw within placement_yaw_error_rad (a standard orientation
    # that gives the model frame the object's own axes).
    placement_error_m: float = 0.02
    placement_yaw_rad: float | None = None
    placement_yaw_error_rad: float = 0.0
    locate_camera_height_m: float = 0.40
    locate_iterations: int = 2
    # Proposals this close (table metres) in the locate view are pieces of the one object the
    # operator put down (a plain object's outline breaks on a busy table); farther apart,
    # something else is on the scan spot and the scan stops.
    pieces_gap_m: float = 0.015
    crops: CropPlanConfig = field(default_factory=CropPlanConfig)
    raster: RasterConfig = field(default_factory=RasterConfig)
    reference: ReferencePlanConfig = field(default_factory=ReferencePlanConfig)  # plan "reference"
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    # The hand clears the object's top by this much at the registration views: more than
    # the pick's servo asks (moc.tasks.heights.SERVO_CLEARANCE_M, 0.04 m), so a template
    # raised for a tall object is one the servo can use.
    registration_clearance_m: float = 0.045
    registration_crop_px: int = 200
    registration_out_px: int = 100
    calibration_cache_dir: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in SCAN_KINDS:
            raise ConfigError(
                f"unknown scan kind {self.kind!r}; valid choices: {', '.join(SCAN_KINDS)}"
            )
        if self.plan not in SCAN_PLANS:
            raise ConfigError(
                f"unknown scan plan {self.plan!r}; valid choices: {', '.join(SCAN_PLANS)}"
            )
        if not 0.0 <= self.registration_clearance_m <= 0.2:
            raise ConfigError(
                f"registration_clearance_m must be in [0, 0.2], got {self.registration_clearance_m}"
            )
        if self.locate_iterations < 1:
            raise ConfigError("locate_iterations must be >= 1")
        if not 0.0 <= self.pieces_gap_m <= 0.05:
            raise ConfigError(f"pieces_gap_m must be in [0, 0.05], got {self.pieces_gap_m}")
        if not 0.0 <= self.placement_yaw_error_rad <= math.pi:
            raise ConfigError(
                f"placement_yaw_error_rad must be in [0, π], got {self.placement_yaw_error_rad}"
            )


@dataclass(frozen=True, kw_only=True)
class PhaseTimes:
    """Robot and human seconds spent in one phase of a scan."""

    robot_time_s: float = 0.0
    human_time_s: float = 0.0


@dataclass(frozen=True, kw_only=True, eq=False)
class ScanData:
    """Everything a scan measured, before the model is built from it."""

    object_name: str
    kind: str
    seed: int
    robot_id: str
    site: str
    intrinsics: CameraIntrinsics
    calibration: Calibration
    calibrated_now: bool
    object_xy_m: tuple[float, float]  # where the scan found the object (table frame)
    object_radius_m: float  # half the diagonal of its footprint seen from above
    crops: tuple[Crop, ...]
    crop_fallbacks: int  # crops whose box came from the projected footprint
    registration: tuple[RegistrationCrop, ...]
    raster_samples: tuple[RangeSample, ...] = ()
    raster_points_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    object_top_z_m: float | None = None  # from the coarse IR pass
    phases: dict[str, PhaseTimes] = field(default_factory=dict)
    plan: str = "moc"  # the scan plan that ran (SCAN_PLANS)

    @property
    def robot_time_s(self) -> float:
        """Robot seconds over all phases."""
        return sum(p.robot_time_s for p in self.phases.values())

    @property
    def human_time_s(self) -> float:
        """Human seconds over all phases."""
        return sum(p.human_time_s for p in self.phases.values())


@dataclass(frozen=True, kw_only=True, eq=False)
class ScanResult:
    """A finished scan: what was measured, the model built from it, and its costs."""

    data: ScanData
    model: ObjectModel
    wall_time_s: float  # whole scan including the build
    build_time_s: float

    def summary(self) -> dict[str, object]:
        """A JSON-ready summary (the fields `moc scan --json` prints)."""
        d = self.data
        return {
            "object": d.object_name,
            "kind": d.kind,
            "plan": d.plan,
            "crops": len(self.model.crops),
            "registration_crops": len(self.model.registration),
            "has_depth": self.model.depth is not None,
            "grasp_proposals": len(self.model.grasps.proposals),
            "robot_time_s": round(d.robot_time_s, 3),
            "human_time_s": round(d.human_time_s, 3),
            "wall_time_s": round(self.wall_time_s, 3),
            "build_time_s": round(self.build_time_s, 3),
            "phases": {name: round(p.robot_time_s, 3) for name, p in d.phases.items()},
            "human_phases": {
                name: round(p.human_time_s, 3) for name, p in d.phases.items() if p.human_time_s
            },
            "calibrated_now": d.calibrated_now,
            "crop_fallbacks": d.crop_fallbacks,
            "seed": d.seed,
        }
