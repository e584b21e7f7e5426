"""IR sensor calibration: the table height from a bare-table sweep, the xy offset from a target."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import map_coordinates

from moc.errors import ConfigError
from moc.geometry import Pose, crane_pose
from moc.perception.registration import pixel_ray_table
from moc.robot.interface import Operator, Robot
from moc.robot.targets import box_size_of
from moc.scan.calibration import CalibrationConfig, beam_points_m
from moc.scan.camera_calibration import camera_centred_hand_pose
from moc.types import CameraIntrinsics, Image, RangeSample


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
    """Pixel (u, v) of the centroid of what appeared between two images from the same pose."""
    u, v, _ = target_footprint_px(bare, seen)
    return u, v


def target_footprint_px(bare: Image, seen: Image) -> tuple[float, float, float]:
    """(u, v, angle) of what appeared between two images from the same pose: the centroid
    and the direction (radians, image axes) of the long side of its smallest enclosing
    rectangle.

    The largest region that changed (Otsu threshold of the per-pixel colour difference);
    raises ConfigError when nothing appeared or it is cut by the image border.
    """
    diff = np.abs(seen.rgb.astype(np.int16) - bare.rgb.astype(np.int16)).max(axis=2)
    diff_u8 = np.clip(diff, 0, 255).astype(np.uint8)
    if int(diff_u8.max()) < 30:
        raise ConfigError("the calibration target did not show up in the camera; was it placed?")
    _, mask = cv2.threshold(diff_u8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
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
    points = np.column_stack(np.nonzero(labels == largest)[::-1]).astype(np.float32)
    (_, _), (side_a, side_b), angle_deg = cv2.minAreaRect(points)
    angle = float(np.radians(angle_deg)) + (0.0 if side_a >= side_b else np.pi / 2.0)
    return float(u), float(v), angle


# The top's outline is searched this far (px) and turned this much (rad) around the rough
# footprint (whose centroid the target's shadow and side faces pull by up to ~15 px); then
# the best is refined to a fifth of the steps.
_SQUARE_SEARCH_PX = 24.0
_SQUARE_STEP_PX = 1.5
_SQUARE_TURN_RAD = float(np.radians(8.0))
_SQUARE_TURN_STEP_RAD = float(np.radians(1.0))


def _edge_strength(rgb: NDArray[np.uint8]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-pixel colour gradient (gx, gy) (H, W) each: the channel with the larger change."""
    image = rgb.astype(np.float64)
    gx = np.stack([cv2.Sobel(image[..., c], cv2.CV_64F, 1, 0, ksize=3) for c in range(3)])
    gy = np.stack([cv2.Sobel(image[..., c], cv2.CV_64F, 0, 1, ksize=3) for c in range(3)])
    pick = np.argmax(gx**2 + gy**2, axis=0)[None]
    return np.take_along_axis(gx, pick, 0)[0], np.take_along_axis(gy, pick, 0)[0]


def _outline_score(
    gradient: tuple[NDArray[np.float64], NDArray[np.float64]],
    centres_px: NDArray[np.float64],
    angle_rad: float,
    half_px: tuple[float, float],
) -> NDArray[np.float64]:
    """Mean gradient across a rectangle's outline (half sides half_px, turned angle_rad) for
    each centre (N, 2): high where all four sides lie on edges."""
    gx, gy = gradient
    c, s = float(np.cos(angle_rad)), float(np.sin(angle_rad))
    ex, ey = np.array([c, s]), np.array([-s, c])
    t = np.linspace(-0.9, 0.9, 25)
    points, normals = [], []
    for axis, sign in ((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)):
        normal = (ex if axis == 0 else ey) * sign
        along = ey if axis == 0 else ex
        reach = half_px[1 - axis]
        points.append(normal * half_px[axis] + np.outer(t * reach, along))
        normals.append(np.repeat(normal[None], len(t), axis=0))
    offsets, directions = np.concatenate(points), np.concatenate(normals)  # (M, 2)
    where = centres_px[:, None, :] + offsets[None]  # (N, M, 2)
    # Bilinear: the search steps are a fraction of a pixel.
    coords = [where[..., 1].ravel(), where[..., 0].ravel()]
    at_gx = map_coordinates(gx, coords, order=1, mode="nearest").reshape(where.shape[:2])
    at_gy = map_coordinates(gy, coords, order=1, mode="nearest").reshape(where.shape[:2])
    across = at_gx * directions[None, :, 0] + at_gy * directions[None, :, 1]
    return np.asarray(np.abs(across).mean(axis=1))


def fit_top_outline_px(
    seen: Image, rough_px: tuple[float, float], angle_rad: float, side_px: tuple[float, float]
) -> tuple[float, float, float]:
    """(u, v, angle) of the box top whose outline (sides side_px) lies best on the image's
    edges near rough_px: the top's own edges, whatever shadows and side faces surround it."""
    gradient = _edge_strength(seen.rgb)
    half = (side_px[0] / 2.0, side_px[1] / 2.0)
    best = (-1.0, rough_px[0], rough_px[1], angle_rad)
    for step_px, reach_px, turn_step, turn in (
        (_SQUARE_STEP_PX, _SQUARE_SEARCH_PX, _SQUARE_TURN_STEP_RAD, _SQUARE_TURN_RAD),
        (
            _SQUARE_STEP_PX / 5.0,
            _SQUARE_STEP_PX,
            _SQUARE_TURN_STEP_RAD / 5.0,
            _SQUARE_TURN_STEP_RAD,
        ),
    ):
        _, cu, cv, ca = best
        grid = np.arange(-reach_px, reach_px + 1e-9, step_px)
        du, dv = np.meshgrid(grid, grid)
        centres = np.stack([cu + du.ravel(), cv + dv.ravel()], axis=1)
        for a in np.arange(ca - turn, ca + turn + 1e-9, turn_step):
            scores = _outline_score(gradient, centres, float(a), half)
            i = int(np.argmax(scores))
            if scores[i] > best[0]:
                best = (float(scores[i]), float(centres[i, 0]), float(centres[i, 1]), float(a))
    return best[1], best[2], best[3]


def line_centre_m(
    samples: Sequence[RangeSample],
    *,
    axis: int,
    table_z_m: float,
    offset_m: float,
    direction_xy: tuple[float, float] | None = None,
) -> tuple[float, float, NDArray[np.float64]]:
    """(centre, width, top z values) of the raised run an IR line crossed along table axis
    (or along the unit table direction direction_xy, centre measured along it).

    Edges lie halfway between the last reading on one level and the first on the other, at
    the positions the published mount gives; a reading counts as raised above half the
    height of the run's top over the table.
    """
    points = beam_points_m(samples, offset_m)
    if len(points) < 10:
        raise ConfigError(f"an IR line over the calibration target got {len(points)} readings")
    along = points[:, axis] if direction_xy is None else points[:, :2] @ np.asarray(direction_xy)
    order = np.argsort(along)
    s_m, z_m = along[order], points[order, 2]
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


def _lines_across(
    robot: Robot,
    config: CalibrationConfig,
    rough: NDArray[np.float64],
    *,
    table_z_camera_m: float,
    range_offset_m: float,
    yaw_rad: float = 0.0,
) -> tuple[list[list[float]], list[NDArray[np.float64]], list[RangeSample]]:
    """IR lines across the target around rough's (x, y), along its own sides (the target
    turned by yaw_rad): centres along each side's direction, top z values, samples.

    A person never puts the target down square: lines along the table axes would cross a
    turned box's sides at different points and disagree (several mm at 15 degrees).
    """
    here = robot.hand_pose()
    hand_T_range = here.inverse() @ robot.sweep_range(here)[0].table_T_range
    beam = crane_pose(0.0, 0.0, 0.0, 0.0).rotation @ hand_T_range.position_m
    hand_z = table_z_camera_m + config.range_xy_hand_z_m

    def hand_at(x_m: float, y_m: float) -> Pose:
        """The crane hand pose (yaw 0) that puts the published beam through (x, y)."""
        return crane_pose(x_m - beam[0], y_m - beam[1], hand_z, 0.0)

    half = config.range_xy_line_m / 2.0
    c, s = float(np.cos(yaw_rad)), float(np.sin(yaw_rad))
    sides = (np.array([c, s]), np.array([-s, c]))
    centres: list[list[float]] = [[], []]
    tops: list[NDArray[np.float64]] = []
    samples: list[RangeSample] = []
    for axis in (0, 1):
        along, across = sides[axis], sides[1 - axis]
        for i, offset in enumerate(config.range_xy_line_offsets_m):
            # Alternate directions: a reading lagging its pose shifts both edges along
            # the motion, and opposite lines cancel it.
            sign = 1.0 if i % 2 == 0 else -1.0
            middle = rough[:2] + offset * across
            start, end = middle - sign * half * along, middle + sign * half * along
            robot.move_hand(hand_at(*start))
            line = robot.sweep_range(hand_at(*end), speed=config.range_xy_speed)
            centre, _, top = line_centre_m(
                line,
                axis=axis,
                table_z_m=table_z_camera_m,
                offset_m=range_offset_m,
                direction_xy=(float(along[0]), float(along[1])),
            )
            centres[axis].append(centre)
            tops.append(top)
            samples += line
    return centres, tops, samples


# The long IR lines that find the target when the camera's guess misses it.
_SEARCH_LINE_M = 0.24


def _found_by_ir(
    robot: Robot,
    config: CalibrationConfig,
    rough: NDArray[np.float64],
    yaw_rad: float,
    lines: dict[str, float],
) -> NDArray[np.float64]:
    """The target's centre (x, y, rough z) from one long IR line along each of its sides."""
    search = replace(config, range_xy_line_m=_SEARCH_LINE_M, range_xy_line_offsets_m=(0.0,))
    centres, _, _ = _lines_across(robot, search, rough, yaw_rad=yaw_rad, **lines)
    c, s = float(np.cos(yaw_rad)), float(np.sin(yaw_rad))
    xy = centres[0][0] * np.array([c, s]) + centres[1][0] * np.array([-s, c])
    return np.array([xy[0], xy[1], rough[2]])


def _table_point_px(
    image: Image, k: CameraIntrinsics, point_m: NDArray[np.float64]
) -> tuple[float, float]:
    """Pixel (u, v) where the camera of image (intrinsics k) sees the table point point_m."""
    p = image.table_T_camera.inverse().transform_point(point_m)
    return float(k.fx_px * p[0] / p[2] + k.cx_px), float(k.fy_px * p[1] / p[2] + k.cy_px)


def _more_views(
    robot: Robot, config: CalibrationConfig, camera_z_m: float, hand_T_camera: Pose
) -> list[Image]:
    """The target seen from every camera offset after the first (each its own arm move)."""
    cx, cy = config.centre_xy_m
    views = []
    for dx, dy in config.range_xy_camera_offsets_m[1:]:
        robot.move_hand(
            camera_centred_hand_pose(robot, cx + dx, cy + dy, camera_z_m, 0.0, hand_T_camera)
        )
        views.append(robot.camera())
    return views


def _seen_centre_xy(
    views: Sequence[Image],
    first_px: tuple[float, float, float],
    *,
    fx_px: float,
    top_z_m: float,
    size: tuple[float, float, float] | None,
) -> NDArray[np.float64]:
    """The target top's centre on the table: the mean over views of its outline's centre.

    Each view has the arm's own rest error (~1 mm at the hand): one view would put it all
    into the offset. Without a known size only the first view's footprint centroid is used.
    """
    u, v, angle = first_px
    k = replace(views[0].intrinsics, fx_px=fx_px, fy_px=fx_px)
    if size is None:
        return pixel_ray_table(views[0].table_T_camera, k, u, v, top_z_m)[:2]

    def centre_xy(view: Image, rough_px: tuple[float, float]) -> NDArray[np.float64]:
        """The top's outline centre in one view, searched near rough_px."""
        depth = float(view.table_T_camera.position_m[2]) - top_z_m
        side_px = (size[0] * fx_px / depth, size[1] * fx_px / depth)
        fu, fv, _ = fit_top_outline_px(view, rough_px, angle, side_px)
        return pixel_ray_table(view.table_T_camera, k, fu, fv, top_z_m)[:2]

    # The first view's find, seen through each other view, starts that view's search.
    first = centre_xy(views[0], (u, v))
    at_top = np.array([first[0], first[1], top_z_m])
    others = [centre_xy(view, _table_point_px(view, k, at_top)) for view in views[1:]]
    return np.asarray(np.mean([first, *others], axis=0))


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
    dx, dy = config.range_xy_camera_offsets_m[0]
    camera_z = table_z_camera_m + config.range_xy_camera_height_m
    robot.move_hand(camera_centred_hand_pose(robot, cx + dx, cy + dy, camera_z, 0.0, hand_T_camera))
    bare = robot.camera()
    operator.place_object(config.range_xy_target, x_m=cx, y_m=cy, yaw_rad=0.0)
    try:
        seen = robot.camera()
        u, v, angle = target_footprint_px(bare, seen)
        # The calibrated focal length, not the nominal one, scales pixels to metres.
        k = replace(seen.intrinsics, fx_px=fx_px, fy_px=fx_px)
        size = box_size_of(config.range_xy_target)
        # The footprint's centre is mostly the top's: a box's top is size[2] above the table.
        rough_z = table_z_camera_m + (size[2] if size is not None else 0.0)
        rough = pixel_ray_table(seen.table_T_camera, k, u, v, rough_z)
        # The side's direction on the table: two points along it, seen through the camera.
        ahead = pixel_ray_table(
            seen.table_T_camera,
            k,
            u + 20.0 * np.cos(angle),
            v + 20.0 * np.sin(angle),
            rough_z,
        )
        yaw = float(np.arctan2(ahead[1] - rough[1], ahead[0] - rough[0]))
        lines = {"table_z_camera_m": table_z_camera_m, "range_offset_m": range_offset_m}
        try:
            centres, tops, samples = _lines_across(robot, config, rough, yaw_rad=yaw, **lines)
        except ConfigError:
            # The camera's guess was too far off for the short lines (a lab arm whose joint
            # errors part camera and IR by a centimetre at this pose): the IR finds the box
            # itself with one long line along each side through the guess, then the lines
            # run again around what it found.
            rough = _found_by_ir(robot, config, rough, yaw, lines)
            centres, tops, samples = _lines_across(robot, config, rough, yaw_rad=yaw, **lines)
        top_z = float(np.median(np.concatenate(tops)))
        views = [seen] + (_more_views(robot, config, camera_z, hand_T_camera) if size else [])
        seen_xy = _seen_centre_xy(views, (u, v, angle), fx_px=fx_px, top_z_m=top_z, size=size)
    finally:
        ax, ay = config.range_xy_aside_xy_m
        operator.place_object(config.range_xy_target, x_m=ax, y_m=ay, yaw_rad=0.0)
    return _offset_from(seen_xy, centres, yaw, samples, top_z)


def _offset_from(
    seen_xy: NDArray[np.float64],
    centres: list[list[float]],
    yaw_rad: float,
    samples: list[RangeSample],
    top_z_m: float,
) -> RangeXYMeasurement:
    """The measurement from the camera's centre and the IR lines' (along the target's
    sides, turned yaw_rad); raises ConfigError when the lines disagree."""
    # The centre along each side's direction, back in table axes.
    c, s = float(np.cos(yaw_rad)), float(np.sin(yaw_rad))
    range_xy = float(np.mean(centres[0])) * np.array([c, s]) + float(
        np.mean(centres[1])
    ) * np.array([-s, c])
    # The IR finds an edge when its real beam reaches it, i.e. with the published position
    # short of the edge by the error: error = seen by the camera - found by the IR.
    error_table = np.array([*(seen_xy - range_xy), 0.0])
    rotation = samples[0].table_T_range.rotation
    error_range = rotation.T @ error_table
    spread = max(float(np.ptp(c)) for c in centres)
    if spread > _MAX_LINE_SPREAD_M:
        raise ConfigError(
            f"IR lines across the calibration target disagree by {spread * 1000:.1f} mm "
            f"(at most {_MAX_LINE_SPREAD_M * 1000:.0f} mm): is it a box lying flat?"
        )
    return RangeXYMeasurement(
        offset_xy_m=(float(error_range[0]), float(error_range[1])),
        camera_centre_xy_m=(float(seen_xy[0]), float(seen_xy[1])),
        range_centre_xy_m=(float(range_xy[0]), float(range_xy[1])),
        top_z_m=top_z_m,
        spread_m=spread,
        samples=tuple(samples),
    )
