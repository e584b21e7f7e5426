"""What the robot measured about itself (Calibration), the settings it measures with, its file.

The measurements are in moc.scan.camera_self_calibration (the lens, the camera's mount and
the robot's own pixels, with a board the operator lays down), moc.scan.camera_calibration
(magnification) and moc.scan.range_calibration (the IR sensor); moc.scan.self_calibration
runs them.
beam_points_m lives here because it is the model of the IR beam whose parameters the
calibration holds (Calibration.range_points_m).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from moc.errors import ConfigError
from moc.fileio import atomic_write_bytes
from moc.robot.camera_model import CameraCalibration
from moc.scan.camera_self_calibration import CameraCalibrationConfig
from moc.types import RangeSample

# 2: the camera's lens, mount and own pixels (`camera`); 3: the arm's joint zero errors
# with them (`camera.joint_offsets_rad`), the mount in the corrected frame. A file of an
# older version is never read as this one: load_calibration refuses it, load_or_calibrate
# recalibrates.
CALIBRATION_VERSION = 3
# Registration camera heights of the reference: 4, evenly spaced over 0.255..0.655 m.
REGISTRATION_CAMERA_HEIGHTS_M = tuple(float(h) for h in np.linspace(0.255, 0.655, 4))


@dataclass(frozen=True, kw_only=True)
class CalibrationConfig:
    """Where and how the robot calibrates itself."""

    centre_xy_m: tuple[float, float] = (0.03, -0.03)  # a patch of bare, textured table
    camera_heights_m: tuple[float, ...] = REGISTRATION_CAMERA_HEIGHTS_M
    # Sideways camera move for the magnification measurement at the lowest height (scaled
    # with height so the image shift stays ~60 px): many pixels, most of the view overlapping.
    shift_m: float = 0.04
    # Hand height for the bare-table IR sweep: the beam stays well inside its 0.4 m range.
    range_hand_z_m: float = 0.12
    # Slow enough for ~300 readings: the 5 mm noise averages to ~0.3 mm.
    range_sweep_m: float = 0.10
    range_speed: float = 0.07
    # IR xy offset: the object the operator puts on the patch (a flat top that stands out
    # from the table, ~1 cm lower than the hand during the IR lines), None to skip.
    range_xy_target: str | None = "box:60x60x50"
    # Where the operator sets the target aside afterwards: a table corner far outside every
    # scan and detection view.
    range_xy_aside_xy_m: tuple[float, float] = (0.70, 0.75)
    range_xy_camera_height_m: float = 0.255  # camera above the table for the target's view
    # Where the camera views the target from (xy from the patch centre; the first also takes
    # the bare table): each view is its own arm move with its own ~1 mm rest error, and the
    # top's centre is their mean.
    range_xy_camera_offsets_m: tuple[tuple[float, float], ...] = (
        (0.0, 0.0),
        (0.012, 0.0),
        (-0.006, 0.0104),
        (-0.006, -0.0104),
    )
    range_xy_hand_z_m: float = 0.15  # fingertips above the table during the IR lines
    # IR lines across the target, centred where the camera sees it: long enough to reach
    # the table on both sides of a 6 cm top despite a 1 cm error of either sensor and a first
    # look 2 cm off (a box half in the arm's shadow); 10 cm lines fell short on dark wood.
    range_xy_line_m: float = 0.14
    # Lines per axis symmetric about the centre (a slightly turned box biases them in opposite
    # directions), four so that the arm's per-move rest error averages down.
    range_xy_line_offsets_m: tuple[float, ...] = (-0.015, -0.005, 0.005, 0.015)
    # ~0.8 mm between readings at 30 Hz: an edge falls between two readings, so the spacing
    # bounds the error of each line's centre (0.1-0.3 mm here, ~20 s of robot time).
    range_xy_speed: float = 0.1
    # The camera's lens and mount from a checkerboard the operator lays on the table (needs
    # an operator), None to keep the published camera.
    camera: CameraCalibrationConfig | None = field(default_factory=CameraCalibrationConfig)

    def __post_init__(self) -> None:
        if len(self.camera_heights_m) < 2:
            raise ConfigError("camera_heights_m needs at least 2 heights to fit a line")
        if not 0.005 <= self.shift_m <= 0.1:
            raise ConfigError(f"shift_m must be in [0.005, 0.1], got {self.shift_m}")
        if not 0.02 <= self.range_xy_line_m <= 0.3:
            raise ConfigError(f"range_xy_line_m must be in [0.02, 0.3], got {self.range_xy_line_m}")
        if not self.range_xy_camera_offsets_m or any(
            max(abs(d) for d in xy) > 0.05 for xy in self.range_xy_camera_offsets_m
        ):
            raise ConfigError(
                "range_xy_camera_offsets_m needs at least one (dx, dy) view, each within 0.05 m"
            )
        if not self.range_xy_line_offsets_m:
            raise ConfigError("range_xy_line_offsets_m needs at least one line offset")
        if not 0.0 < self.range_xy_speed <= 1.0:
            raise ConfigError(f"range_xy_speed must be in (0, 1], got {self.range_xy_speed}")


@dataclass(frozen=True, kw_only=True)
class Magnification:
    """Metres per pixel at the table plane measured with the camera at one height."""

    camera_z_m: float  # camera height in the table frame (the robot's kinematics)
    m_per_px: float
    shift_px: float  # the image shift that was measured


@dataclass(frozen=True, kw_only=True)
class Calibration:
    """What the robot measured about itself; heights are in the table frame (z up)."""

    robot: str
    table_z_m: float  # from the IR sensor, nominal sensor geometry
    table_z_camera_m: float  # where the camera's m/px line reaches zero
    range_offset_m: float  # IR bias along the beam: a reading minus the true distance
    range_noise_m: float  # standard deviation of the bare-table readings
    # Where the IR sensor really is relative to its published mount (hand_T_range), x and y
    # in the range frame; None when not measured.
    range_xy_offset_m: tuple[float, float] | None
    fx_px: float  # focal length from the m/px slope
    magnifications: tuple[Magnification, ...]
    robot_time_s: float  # robot time the calibration took (the camera's included)
    human_time_s: float = 0.0
    created: str = field(default_factory=lambda: datetime.now(UTC).isoformat())
    # The camera as measured (lens, mount, own pixels); None: the published camera is used.
    camera: CameraCalibration | None = field(default=None, compare=False)

    def m_per_px_at(self, camera_z_m: float, plane_z_m: float | None = None) -> float:
        """Metres per pixel on the plane at plane_z_m (default the table) seen from camera_z_m."""
        plane = self.table_z_camera_m if plane_z_m is None else plane_z_m
        depth = camera_z_m - plane
        if depth <= 0.0:
            raise ConfigError(f"camera at z={camera_z_m} m is not above the plane z={plane} m")
        return depth / self.fx_px

    def corrected_range_m(self, reading_m: float) -> float:
        """A raw IR reading corrected by the along-beam offset."""
        return reading_m - self.range_offset_m

    def range_points_m(self, samples: Sequence[RangeSample]) -> NDArray[np.float64]:
        """Table-frame points (N, 3) of the in-range readings, corrected along and across the beam."""
        return beam_points_m(samples, self.range_offset_m, xy_offset_m=self.range_xy_offset_m)

    def to_dict(self) -> dict[str, Any]:
        """Plain form for YAML."""
        return {
            "version": CALIBRATION_VERSION,
            "robot": self.robot,
            "created": self.created,
            "table_z_m": self.table_z_m,
            "table_z_camera_m": self.table_z_camera_m,
            "range_offset_m": self.range_offset_m,
            "range_noise_m": self.range_noise_m,
            "range_xy_offset_m": None
            if self.range_xy_offset_m is None
            else [float(v) for v in self.range_xy_offset_m],
            "fx_px": self.fx_px,
            "magnifications": [
                {"camera_z_m": m.camera_z_m, "m_per_px": m.m_per_px, "shift_px": m.shift_px}
                for m in self.magnifications
            ],
            "robot_time_s": self.robot_time_s,
            "human_time_s": self.human_time_s,
            "camera": None if self.camera is None else self.camera.to_dict(),
        }

    @staticmethod
    def from_dict(data: dict[str, Any]) -> Calibration:
        """Inverse of to_dict; raises ConfigError naming a missing or bad field."""
        if data.get("version") != CALIBRATION_VERSION:
            raise ConfigError(
                f"calibration version {data.get('version')!r} is not supported "
                f"(this moc reads version {CALIBRATION_VERSION}); recalibrate"
            )
        try:
            xy = xy_offset_of(data["range_xy_offset_m"])
            camera = data["camera"]
            return Calibration(
                robot=str(data["robot"]),
                created=str(data["created"]),
                table_z_m=float(data["table_z_m"]),
                table_z_camera_m=float(data["table_z_camera_m"]),
                range_offset_m=float(data["range_offset_m"]),
                range_noise_m=float(data["range_noise_m"]),
                range_xy_offset_m=xy,
                fx_px=float(data["fx_px"]),
                magnifications=tuple(
                    Magnification(
                        camera_z_m=float(m["camera_z_m"]),
                        m_per_px=float(m["m_per_px"]),
                        shift_px=float(m["shift_px"]),
                    )
                    for m in data["magnifications"]
                ),
                robot_time_s=float(data["robot_time_s"]),
                human_time_s=float(data.get("human_time_s", 0.0)),
                camera=None if camera is None else CameraCalibration.from_dict(camera),
            )
        except (KeyError, TypeError, ValueError, IndexError) as error:
            raise ConfigError(f"calibration file is missing or has a bad field: {error}") from error


# A measured IR xy offset beyond this is a failed measurement, not a sensor mount.
_MAX_RANGE_XY_OFFSET_M = 0.03


def xy_offset_of(value: Any) -> tuple[float, float] | None:
    """The range_xy_offset_m field of a calibration file, checked."""
    if value is None:
        return None
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise ConfigError(f"range_xy_offset_m must be null or [x, y] in metres, got {value!r}")
    xy = (float(value[0]), float(value[1]))
    if not all(math.isfinite(v) and abs(v) <= _MAX_RANGE_XY_OFFSET_M for v in xy):
        raise ConfigError(
            f"range_xy_offset_m {list(xy)} is not a plausible sensor offset "
            f"(each of x, y finite and at most {_MAX_RANGE_XY_OFFSET_M} m); recalibrate"
        )
    return xy


def save_calibration(calibration: Calibration, path: Path | str) -> Path:
    """Write the calibration as YAML through a temporary file and a rename."""
    path = Path(path)
    text = yaml.safe_dump(calibration.to_dict(), sort_keys=False)
    atomic_write_bytes(path, text.encode("utf-8"))
    return path


def load_calibration(path: Path | str) -> Calibration:
    """Read a calibration YAML written by save_calibration."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as error:
        raise ConfigError(f"cannot read calibration {path}: {error}") from error
    if not isinstance(data, dict):
        raise ConfigError(f"calibration {path} is not a YAML mapping")
    return Calibration.from_dict(data)


def calibration_version_of(path: Path | str) -> object:
    """The version field of a calibration file (None when unreadable or absent)."""
    try:
        data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError):
        return None
    return data.get("version") if isinstance(data, dict) else None


def calibration_path(cache_dir: Path | str, robot_id: str) -> Path:
    """Where the cached calibration of robot_id lives."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in robot_id)
    return Path(cache_dir) / f"calibration-{safe}.yaml"


def beam_points_m(
    samples: Sequence[RangeSample],
    offset_m: float = 0.0,
    *,
    xy_offset_m: tuple[float, float] | None = None,
) -> NDArray[np.float64]:
    """Table-frame points (N, 3) hit by the in-range readings.

    offset_m is the along-beam bias of a reading; xy_offset_m is where the beam really leaves
    relative to each sample's table_T_range, x and y in the range frame.
    """
    across = np.zeros(3) if xy_offset_m is None else np.array([*xy_offset_m, 0.0])
    points = [
        s.table_T_range.position_m
        + s.table_T_range.rotation @ (across + np.array([0.0, 0.0, s.range_m - offset_m]))
        for s in samples
        if s.range_m is not None
    ]
    return np.asarray(points, dtype=np.float64).reshape(-1, 3)


def with_range_xy_offset(calibration: Calibration, xy_m: tuple[float, float]) -> Calibration:
    """A copy of calibration with the IR xy offset filled in."""
    return replace(calibration, range_xy_offset_m=(float(xy_m[0]), float(xy_m[1])))
