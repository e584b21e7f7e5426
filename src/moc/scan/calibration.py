"""Calibration the robot does itself: table height, IR offset, camera magnification per height.

Nothing here reads simulator ground truth. The robot only knows its own kinematics (the
poses it reports for the hand, the camera and the range sensor) and what its sensors see:

- table height: IR readings over the bare table, taken while sweeping, averaged;
- camera magnification: at each registration height the camera moves sideways by a known
  distance and the image shift of the textured table (phase correlation) gives metres per
  pixel at the table plane; a line through m/px against camera height gives the focal
  length (slope) and the table height seen by the camera (where m/px reaches zero);
- IR along-beam offset: the range sensor's table height minus the camera's table height;
- IR xy offset (needs the operator, who puts a box on the calibration patch and afterwards
  sets it aside): IR lines across the box find its edges where the sensor's published mount
  says the beam was; the camera (calibrated above) sees the box's top directly. The centre
  the camera sees minus the centre the IR edges give is where the beam really is relative
  to its published mount.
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
from moc.perception.registration import pixel_ray_table
from moc.robot.interface import Operator, Robot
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
    # IR xy offset: the object the operator puts on the patch (a flat top that stands out
    # from the table, ~1 cm lower than the hand during the IR lines), None to skip.
    range_xy_target: str | None = "box:60x60x50"
    # Where the operator sets the target aside afterwards: a table corner far outside every
    # scan and detection view.
    range_xy_aside_xy_m: tuple[float, float] = (0.70, 0.75)
    range_xy_camera_height_m: float = 0.255  # camera above the table for the target's view
    range_xy_hand_z_m: float = 0.15  # fingertips above the table during the IR lines
    # IR lines across the target, centred where the camera sees it: long enough to reach
    # the table on both sides of a 6 cm top despite a 1 cm error of either sensor.
    range_xy_line_m: float = 0.10
    # Two lines per axis, symmetric about the centre: a slightly turned box biases them in
    # opposite directions.
    range_xy_line_offsets_m: tuple[float, ...] = (-0.01, 0.01)
    # ~0.8 mm between readings at 30 Hz: an edge falls between two readings, so the spacing
    # bounds the error of each line's centre (0.1-0.3 mm here, ~20 s of robot time).
    range_xy_speed: float = 0.1

    def __post_init__(self) -> None:
        if len(self.camera_heights_m) < 2:
            raise ConfigError("camera_heights_m needs at least 2 heights to fit a line")
        if not 0.005 <= self.shift_m <= 0.1:
            raise ConfigError(f"shift_m must be in [0.005, 0.1], got {self.shift_m}")
        if not 0.02 <= self.range_xy_line_m <= 0.3:
            raise ConfigError(f"range_xy_line_m must be in [0.02, 0.3], got {self.range_xy_line_m}")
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
            xy = _xy_offset_of(data["range_xy_offset_m"])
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
            )
        except (KeyError, TypeError, ValueError, IndexError) as error:
            raise ConfigError(f"calibration file is missing or has a bad field: {error}") from error


# A measured IR xy offset beyond this is a failed measurement, not a sensor mount.
_MAX_RANGE_XY_OFFSET_M = 0.03


def _xy_offset_of(value: Any) -> tuple[float, float] | None:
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


def calibration_path(cache_dir: Path | str, robot_id: str) -> Path:
    """Where the cached calibration of robot_id lives."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in robot_id)
    return Path(cache_dir) / f"calibration-{safe}.yaml"


# ---------------------------------------------------------------------------- measurements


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


# Lines across a box set down square agree to a reading spacing; beyond this the box is
# turned, tipped or not a box.
_MAX_LINE_SPREAD_M = 0.004


@dataclass(frozen=True, kw_only=True)
class RangeXYMeasurement:
    """The IR xy offset measurement: what the camera and the IR lines saw of the target."""

    offset_xy_m: tuple[float, float]  # true beam minus published, range frame
    camera_centre_xy_m: tuple[float, float]  # target top's centre seen by the camera (table)
    range_centre_xy_m: tuple[float, float]  # the same from the IR edges (published mount)
    top_z_m: float  # the target's top from the IR (camera's table frame)
    spread_m: float  # largest difference between the lines' centres along one axis
    samples: tuple[RangeSample, ...]


def target_centre_px(bare: Image, seen: Image) -> tuple[float, float]:
    """Pixel (u, v) of the centroid of what appeared between two images from the same pose.

    The largest region that changed (Otsu threshold of the per-pixel colour difference);
    raises ConfigError when nothing appeared or it is cut by the image border.
    """
    diff = np.abs(seen.rgb.astype(np.int16) - bare.rgb.astype(np.int16)).max(axis=2)
    diff_u8 = np.clip(diff, 0, 255).astype(np.uint8)
    if int(diff_u8.max()) < 30:
        raise ConfigError("the calibration target did not show up in the camera; was it placed?")
    _, mask = cv2.threshold(diff_u8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    count, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if count < 2:
        raise ConfigError("the calibration target did not show up in the camera; was it placed?")
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x, y, w, h = (int(v) for v in stats[largest, :4])
    height, width = mask.shape
    if x == 0 or y == 0 or x + w == width or y + h == height:
        raise ConfigError(
            "the calibration target touches the image border; put it on the calibration patch"
        )
    u, v = centroids[largest]
    return float(u), float(v)


def line_centre_m(
    samples: Sequence[RangeSample], *, axis: int, table_z_m: float, offset_m: float
) -> tuple[float, float, NDArray[np.float64]]:
    """(centre, width, top z values) of the raised run an IR line crossed along table axis.

    Edges lie halfway between the last reading on one level and the first on the other, at
    the positions the published mount gives; a reading counts as raised above half the
    height of the run's top over the table.
    """
    points = beam_points_m(samples, offset_m)
    if len(points) < 10:
        raise ConfigError(f"an IR line over the calibration target got {len(points)} readings")
    order = np.argsort(points[:, axis])
    s_m, z_m = points[order, axis], points[order, 2]
    top = float(np.percentile(z_m, 90))
    if top - table_z_m < 0.01:
        raise ConfigError(
            "an IR line over the calibration target saw only the table; "
            "is the target on the calibration patch?"
        )
    raised = z_m > table_z_m + 0.5 * (top - table_z_m)
    # The longest run of raised readings: a stray noisy reading cannot stretch it.
    changes = np.flatnonzero(np.diff(np.concatenate([[0], raised.astype(np.int8), [0]])))
    starts, ends = changes[0::2], changes[1::2]  # runs [start, end)
    longest = int(np.argmax(ends - starts))
    first, last = int(starts[longest]), int(ends[longest]) - 1
    if first == 0 or last == len(s_m) - 1:
        raise ConfigError(
            "an IR line did not reach the table on both sides of the calibration target; "
            "make range_xy_line_m longer"
        )
    rise = 0.5 * (s_m[first - 1] + s_m[first])
    fall = 0.5 * (s_m[last] + s_m[last + 1])
    return 0.5 * (rise + fall), fall - rise, z_m[first : last + 1]


def measure_range_xy_offset(
    robot: Robot,
    operator: Operator,
    *,
    config: CalibrationConfig,
    table_z_camera_m: float,
    range_offset_m: float,
    fx_px: float,
    hand_T_camera: Pose,
) -> RangeXYMeasurement:
    """IR xy offset from a target the operator places on the patch (and then sets aside)."""
    if config.range_xy_target is None:
        raise ConfigError("range_xy_target is None: no target to measure the IR xy offset on")
    cx, cy = config.centre_xy_m
    camera_z = table_z_camera_m + config.range_xy_camera_height_m
    robot.move_hand(camera_centred_hand_pose(robot, cx, cy, camera_z, 0.0, hand_T_camera))
    bare = robot.camera()
    operator.place_object(config.range_xy_target, x_m=cx, y_m=cy, yaw_rad=0.0)
    try:
        seen = robot.camera()
        u, v = target_centre_px(bare, seen)
        # The calibrated focal length, not the nominal one, scales pixels to metres.
        k = replace(seen.intrinsics, fx_px=fx_px, fy_px=fx_px)
        rough = pixel_ray_table(seen.table_T_camera, k, u, v, table_z_camera_m)

        here = robot.hand_pose()
        hand_T_range = here.inverse() @ robot.sweep_range(here)[0].table_T_range
        beam = crane_pose(0.0, 0.0, 0.0, 0.0).rotation @ hand_T_range.position_m
        hand_z = table_z_camera_m + config.range_xy_hand_z_m

        def hand_at(x_m: float, y_m: float) -> Pose:
            """The crane hand pose (yaw 0) that puts the published beam through (x, y)."""
            return crane_pose(x_m - beam[0], y_m - beam[1], hand_z, 0.0)

        half = config.range_xy_line_m / 2.0
        centres: list[list[float]] = [[], []]
        tops: list[NDArray[np.float64]] = []
        samples: list[RangeSample] = []
        for axis in (0, 1):
            for i, offset in enumerate(config.range_xy_line_offsets_m):
                # Alternate directions: a reading lagging its pose shifts both edges along
                # the motion, and opposite lines cancel it.
                sign = 1.0 if i % 2 == 0 else -1.0
                start, end = rough[:2].copy(), rough[:2].copy()
                start[axis] -= sign * half
                end[axis] += sign * half
                start[1 - axis] += offset
                end[1 - axis] += offset
                robot.move_hand(hand_at(*start))
                line = robot.sweep_range(hand_at(*end), speed=config.range_xy_speed)
                centre, _, top = line_centre_m(
                    line, axis=axis, table_z_m=table_z_camera_m, offset_m=range_offset_m
                )
                centres[axis].append(centre)
                tops.append(top)
                samples += line
        top_z = float(np.median(np.concatenate(tops)))
        seen_xy = pixel_ray_table(seen.table_T_camera, k, u, v, top_z)[:2]
    finally:
        ax, ay = config.range_xy_aside_xy_m
        operator.place_object(config.range_xy_target, x_m=ax, y_m=ay, yaw_rad=0.0)
    range_xy = np.array([float(np.mean(centres[0])), float(np.mean(centres[1]))])
    # The IR finds an edge when its real beam reaches it, i.e. with the published position
    # short of the edge by the error: error = seen by the camera - found by the IR.
    error_table = np.array([*(seen_xy - range_xy), 0.0])
    rotation = samples[0].table_T_range.rotation
    error_range = rotation.T @ error_table
    spread = max(float(np.ptp(c)) for c in centres)
    if spread > _MAX_LINE_SPREAD_M:
        raise ConfigError(
            f"IR lines across the calibration target disagree by {spread * 1000:.1f} mm "
            f"(at most {_MAX_LINE_SPREAD_M * 1000:.0f} mm): put it down square to the table axes"
        )
    return RangeXYMeasurement(
        offset_xy_m=(float(error_range[0]), float(error_range[1])),
        camera_centre_xy_m=(float(seen_xy[0]), float(seen_xy[1])),
        range_centre_xy_m=(float(range_xy[0]), float(range_xy[1])),
        top_z_m=top_z,
        spread_m=spread,
        samples=tuple(samples),
    )


def calibrate(
    robot: Robot,
    *,
    robot_id: str,
    config: CalibrationConfig | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    operator: Operator | None = None,
) -> Calibration:
    """Run the self-calibration; robot and human time are charged to the current phase.

    Without an operator (or with config.range_xy_target None) the IR xy offset is not
    measured (range_xy_offset_m None): everything else needs only bare table.
    """
    cfg = config or CalibrationConfig()
    t0 = robot.clock.now_s
    human_t0 = operator.clock.now_s if operator is not None else 0.0
    hand_T_camera = hand_T_camera_of(robot)
    with_xy = operator is not None and cfg.range_xy_target is not None
    steps = len(cfg.camera_heights_m) + 1 + int(with_xy)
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
    # A reading too long by b puts the IR table b too low: b = camera z - IR z.
    range_offset = table_z_camera - table_z
    xy: tuple[float, float] | None = None
    if with_xy:
        assert operator is not None
        xy = measure_range_xy_offset(
            robot,
            operator,
            config=cfg,
            table_z_camera_m=table_z_camera,
            range_offset_m=range_offset,
            fx_px=fx_px,
            hand_T_camera=hand_T_camera,
        ).offset_xy_m
        if progress:
            progress("calibration", steps, steps)
    return Calibration(
        robot=robot_id,
        table_z_m=table_z,
        table_z_camera_m=table_z_camera,
        range_offset_m=range_offset,
        range_noise_m=noise,
        range_xy_offset_m=None if xy is None else _xy_offset_of(xy),
        fx_px=fx_px,
        magnifications=tuple(mags),
        robot_time_s=robot.clock.now_s - t0,
        human_time_s=(operator.clock.now_s - human_t0) if operator is not None else 0.0,
    )


def add_range_xy_offset(
    robot: Robot, operator: Operator, calibration: Calibration, config: CalibrationConfig
) -> Calibration:
    """calibration with the IR xy offset measured now (its robot and human time added)."""
    t0, human_t0 = robot.clock.now_s, operator.clock.now_s
    measured = measure_range_xy_offset(
        robot,
        operator,
        config=config,
        table_z_camera_m=calibration.table_z_camera_m,
        range_offset_m=calibration.range_offset_m,
        fx_px=calibration.fx_px,
        hand_T_camera=hand_T_camera_of(robot),
    )
    return replace(
        calibration,
        range_xy_offset_m=_xy_offset_of(measured.offset_xy_m),
        robot_time_s=calibration.robot_time_s + robot.clock.now_s - t0,
        human_time_s=calibration.human_time_s + operator.clock.now_s - human_t0,
    )


def load_or_calibrate(
    robot: Robot,
    *,
    robot_id: str,
    cache_dir: Path | str | None,
    config: CalibrationConfig | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    operator: Operator | None = None,
) -> tuple[Calibration, bool]:
    """The cached calibration of robot_id if there is one, else a fresh one (then cached).

    With an operator, a cached calibration without the IR xy offset gets it measured (and
    cached) now. Returns (calibration, measured_now).
    """
    cfg = config or CalibrationConfig()
    if cache_dir is not None:
        path = calibration_path(cache_dir, robot_id)
        if path.is_file():
            cached = load_calibration(path)
            if (
                cached.range_xy_offset_m is not None
                or operator is None
                or cfg.range_xy_target is None
            ):
                return cached, False
            completed = add_range_xy_offset(robot, operator, cached, cfg)
            save_calibration(completed, path)
            return completed, True
    calibration = calibrate(
        robot, robot_id=robot_id, config=cfg, progress=progress, operator=operator
    )
    if cache_dir is not None:
        save_calibration(calibration, calibration_path(cache_dir, robot_id))
    return calibration, True


def with_range_xy_offset(calibration: Calibration, xy_m: tuple[float, float]) -> Calibration:
    """A copy of calibration with the IR xy offset filled in."""
    return replace(calibration, range_xy_offset_m=(float(xy_m[0]), float(xy_m[1])))
