"""Calibration the robot does itself: table height, IR offset, camera magnification per height.

Nothing here reads simulator ground truth. The robot only knows its own kinematics (the
poses it reports for the hand, the camera and the range sensor) and what its sensors see:

- table height: IR readings over the bare table, taken while sweeping, averaged;
- camera magnification: at each registration height the camera moves sideways by a known
  distance and the image shift of the textured table (phase correlation) gives metres per
  pixel at the table plane; a line through m/px against camera height gives the focal
  length (slope) and the table height seen by the camera (where m/px reaches zero);
- IR along-beam offset: the range sensor's table height minus the camera's table height;
- IR xy offset (optional, needs a box placed by the operator): the IR edges of the box's
  top against the box's top as the camera sees it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from moc.errors import ConfigError
from moc.fileio import atomic_write_bytes
from moc.geometry import Pose, crane_pose
from moc.robot.interface import Robot
from moc.types import Image, RangeSample

CALIBRATION_VERSION = 1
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

    def __post_init__(self) -> None:
        if len(self.camera_heights_m) < 2:
            raise ConfigError("camera_heights_m needs at least 2 heights to fit a line")
        if not 0.005 <= self.shift_m <= 0.1:
            raise ConfigError(f"shift_m must be in [0.005, 0.1], got {self.shift_m}")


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
    range_xy_offset_m: tuple[float, float] | None  # correction of hand_T_range x, y (hand frame)
    fx_px: float  # focal length from the m/px slope
    magnifications: tuple[Magnification, ...]
    robot_time_s: float  # robot time the calibration took
    human_time_s: float = 0.0
    created: str = field(default_factory=lambda: datetime.now(UTC).isoformat())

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
            xy = data["range_xy_offset_m"]
            return Calibration(
                robot=str(data["robot"]),
                created=str(data["created"]),
                table_z_m=float(data["table_z_m"]),
                table_z_camera_m=float(data["table_z_camera_m"]),
                range_offset_m=float(data["range_offset_m"]),
                range_noise_m=float(data["range_noise_m"]),
                range_xy_offset_m=None if xy is None else (float(xy[0]), float(xy[1])),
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
            )
        except (KeyError, TypeError, ValueError, IndexError) as error:
            raise ConfigError(f"calibration file is missing or has a bad field: {error}") from error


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


def calibration_path(cache_dir: Path | str, robot_id: str) -> Path:
    """Where the cached calibration of robot_id lives."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in robot_id)
    return Path(cache_dir) / f"calibration-{safe}.yaml"


# ---------------------------------------------------------------------------- measurements


def beam_points_m(samples: Sequence[RangeSample], offset_m: float = 0.0) -> NDArray[np.float64]:
    """Table-frame points (N, 3) hit by the in-range readings, corrected by offset_m."""
    points = [
        s.table_T_range.position_m + (s.range_m - offset_m) * s.table_T_range.rotation[:, 2]
        for s in samples
        if s.range_m is not None
    ]
    return np.asarray(points, dtype=np.float64).reshape(-1, 3)


def _grey(image: Image) -> NDArray[np.float64]:
    return np.asarray(cv2.cvtColor(image.rgb, cv2.COLOR_RGB2GRAY), dtype=np.float64)


def image_shift_px(before: Image, after: Image) -> float:
    """Length of the translation (px) between two views of a plane, by phase correlation."""
    a, b = _grey(before), _grey(after)
    window = cv2.createHanningWindow((a.shape[1], a.shape[0]), cv2.CV_64F)
    (dx, dy), _ = cv2.phaseCorrelate(a, b, window)
    return float(math.hypot(dx, dy))


def camera_centred_hand_pose(
    robot: Robot, x_m: float, y_m: float, camera_z_m: float, yaw_rad: float, hand_T_camera: Pose
) -> Pose:
    """The crane hand pose that puts the camera at (x, y, camera_z_m) looking down."""
    guess = crane_pose(x_m, y_m, 0.0, yaw_rad)
    offset = guess.rotation @ hand_T_camera.position_m
    return crane_pose(x_m - offset[0], y_m - offset[1], camera_z_m - offset[2], yaw_rad)


def hand_T_camera_of(robot: Robot) -> Pose:
    """The camera's mounting on the hand from the robot's kinematics (one capture)."""
    image = robot.camera()
    return robot.hand_pose().inverse() @ image.table_T_camera


def measure_magnification(
    robot: Robot,
    *,
    x_m: float,
    y_m: float,
    camera_z_m: float,
    shift_m: float,
    hand_T_camera: Pose,
) -> Magnification:
    """m/px at the table from camera_z_m: image shift of the table for known x and y moves."""
    ratios: list[float] = []
    shifts: list[float] = []
    start = camera_centred_hand_pose(robot, x_m, y_m, camera_z_m, 0.0, hand_T_camera)
    robot.move_hand(start)
    first = robot.camera()
    for dx, dy in ((shift_m, 0.0), (0.0, shift_m), (-shift_m, 0.0), (0.0, -shift_m)):
        moved = camera_centred_hand_pose(robot, x_m + dx, y_m + dy, camera_z_m, 0.0, hand_T_camera)
        robot.move_hand(moved)
        second = robot.camera()
        # The distance moved comes from the reported camera poses, not from the request.
        moved_m = float(
            np.linalg.norm(
                second.table_T_camera.position_m[:2] - first.table_T_camera.position_m[:2]
            )
        )
        shift_px = image_shift_px(first, second)
        if shift_px < 1.0:
            raise ConfigError(
                f"camera calibration at z={camera_z_m:.3f} m saw no image shift; "
                "is the table textured and the view clear?"
            )
        ratios.append(moved_m / shift_px)
        shifts.append(shift_px)
    return Magnification(
        camera_z_m=float(first.table_T_camera.position_m[2]),
        m_per_px=float(np.mean(ratios)),
        shift_px=float(np.mean(shifts)),
    )


def fit_magnification(magnifications: Sequence[Magnification]) -> tuple[float, float]:
    """(fx_px, table_z_m) from m/px = (camera_z - table_z) / fx by least squares."""
    z = np.array([m.camera_z_m for m in magnifications])
    mpp = np.array([m.m_per_px for m in magnifications])
    slope, intercept = np.polyfit(z, mpp, 1)
    if slope <= 0:
        raise ConfigError(
            f"camera magnification does not grow with height (slope {slope:.3g}); "
            "recalibrate over bare, textured table"
        )
    return float(1.0 / slope), float(-intercept / slope)


def measure_table_z(
    robot: Robot, config: CalibrationConfig
) -> tuple[float, float, list[RangeSample]]:
    """(table z, reading noise, samples) from an IR sweep over bare table."""
    cx, cy = config.centre_xy_m
    half = config.range_sweep_m / 2.0
    robot.move_hand(crane_pose(cx - half, cy, config.range_hand_z_m, 0.0))
    samples = robot.sweep_range(
        crane_pose(cx + half, cy, config.range_hand_z_m, 0.0), speed=config.range_speed
    )
    points = beam_points_m(samples)
    if len(points) < 5:
        raise ConfigError(
            f"the IR sensor saw the table in only {len(points)} readings of {len(samples)}; "
            "is the scan area clear and the sensor working?"
        )
    z = points[:, 2]
    # Trim outliers (a stray object edge) before averaging.
    med = float(np.median(z))
    keep = z[np.abs(z - med) < 4.0 * max(1e-4, float(np.std(z)))]
    return float(np.mean(keep)), float(np.std(keep)), samples


def calibrate(
    robot: Robot,
    *,
    robot_id: str,
    config: CalibrationConfig | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> Calibration:
    """Run the self-calibration over bare table; robot time is charged to the current phase."""
    cfg = config or CalibrationConfig()
    t0 = robot.clock.now_s
    hand_T_camera = hand_T_camera_of(robot)
    steps = len(cfg.camera_heights_m) + 1
    table_z, noise, _ = measure_table_z(robot, cfg)
    if progress:
        progress("calibration", 1, steps)
    mags: list[Magnification] = []
    cx, cy = cfg.centre_xy_m
    # Lowest first: the table height measurement left the hand low.
    heights = sorted(cfg.camera_heights_m)
    for i, cam_z in enumerate(heights):
        mags.append(
            measure_magnification(
                robot,
                x_m=cx,
                y_m=cy,
                camera_z_m=table_z + cam_z,
                shift_m=cfg.shift_m * cam_z / heights[0],
                hand_T_camera=hand_T_camera,
            )
        )
        if progress:
            progress("calibration", i + 2, steps)
    fx_px, table_z_camera = fit_magnification(mags)
    return Calibration(
        robot=robot_id,
        table_z_m=table_z,
        table_z_camera_m=table_z_camera,
        # A reading too long by b puts the IR table b too low: b = camera z - IR z.
        range_offset_m=table_z_camera - table_z,
        range_noise_m=noise,
        range_xy_offset_m=None,
        fx_px=fx_px,
        magnifications=tuple(mags),
        robot_time_s=robot.clock.now_s - t0,
    )


def load_or_calibrate(
    robot: Robot,
    *,
    robot_id: str,
    cache_dir: Path | str | None,
    config: CalibrationConfig | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> tuple[Calibration, bool]:
    """The cached calibration of robot_id if there is one, else a fresh one (then cached).

    Returns (calibration, measured_now).
    """
    if cache_dir is not None:
        path = calibration_path(cache_dir, robot_id)
        if path.is_file():
            return load_calibration(path), False
    calibration = calibrate(robot, robot_id=robot_id, config=config, progress=progress)
    if cache_dir is not None:
        save_calibration(calibration, calibration_path(cache_dir, robot_id))
    return calibration, True


def with_range_xy_offset(calibration: Calibration, xy_m: tuple[float, float]) -> Calibration:
    """A copy of calibration with the IR xy offset filled in."""
    return replace(calibration, range_xy_offset_m=(float(xy_m[0]), float(xy_m[1])))
