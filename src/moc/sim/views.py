"""Object views as the wrist camera sees them, rendered without simulating arm motion.

For training and benchmarking the detector at scale: the same camera model (SimConfig
intrinsics, the wrist camera's orientation in a crane pose) placed directly at a
table_T_camera, with optional lighting changes, and the crop box either from the caller's
proposal function (for example moc.perception.proposals.single_object: the simulator does
not decide, so it does not import perception) or from the object's projected ground-truth
bounding box.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError
from moc.geometry import Pose, crane_pose
from moc.model import BoundingBox
from moc.sim.baxter import hand_T_camera
from moc.sim.workcell import Workcell
from moc.types import CameraIntrinsics

CropSource = Literal["proposal", "truth"]
CROP_SOURCES: tuple[str, ...] = ("proposal", "truth")

# The basic scan (REFERENCE.md): one height, 8 yaw gears each perturbed by up to ±22.5°,
# view centres within 7 cm of the object; 144 = 8 gears × 18 positions.
SCAN_HEIGHT_M = 0.40
SCAN_GEARS = 8
SCAN_GEAR_JITTER_DEG = 22.5
SCAN_RADIUS_M = 0.07
SCAN_VIEWS = 144


@dataclass(frozen=True, kw_only=True)
class Lighting:
    """Changes to the workcell's lights: scales of the MJCF `top`, `side` and headlight, tilt."""

    top_scale: float = 1.0
    side_scale: float = 1.0
    headlight_scale: float = 1.0
    top_tilt_deg: float = 0.0  # tilt of the top (shadow-casting) light away from straight down
    top_azimuth_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("top_scale", "side_scale", "headlight_scale"):
            value = getattr(self, name)
            if not 0.0 <= value <= 3.0:
                raise ConfigError(f"Lighting.{name} must be in [0, 3], got {value}")
        if not 0.0 <= self.top_tilt_deg < 80.0:
            raise ConfigError(f"Lighting.top_tilt_deg must be in [0, 80), got {self.top_tilt_deg}")


DEFAULT_LIGHTING = Lighting()


def random_lighting(rng: np.random.Generator) -> Lighting:
    """A changed lighting: brightness ×0.6–1.4 per light, top light tilted 10–35°."""
    return Lighting(
        top_scale=float(rng.uniform(0.6, 1.4)),
        side_scale=float(rng.uniform(0.3, 2.5)),
        headlight_scale=float(rng.uniform(0.6, 1.4)),
        top_tilt_deg=float(rng.uniform(10.0, 35.0)),
        top_azimuth_deg=float(rng.uniform(0.0, 360.0)),
    )


@contextmanager
def lighting(workcell: Workcell, light: Lighting) -> Iterator[None]:
    """Apply a Lighting to the workcell's compiled model for the duration of a with-block.

    Only model fields are changed (light_diffuse, light_dir, the headlight) and restored on
    exit, so Workcell itself needs no lighting hook; recompiling (add_object) resets them too.
    """
    m = workcell.model
    top, side = m.light("top").id, m.light("side").id
    saved = (
        m.light_diffuse.copy(),
        m.light_dir.copy(),
        m.vis.headlight.diffuse.copy(),
        m.vis.headlight.ambient.copy(),
    )
    try:
        m.light_diffuse[top] = saved[0][top] * light.top_scale
        m.light_diffuse[side] = saved[0][side] * light.side_scale
        tilt, azimuth = math.radians(light.top_tilt_deg), math.radians(light.top_azimuth_deg)
        m.light_dir[top] = [
            math.sin(tilt) * math.cos(azimuth),
            math.sin(tilt) * math.sin(azimuth),
            -math.cos(tilt),
        ]
        m.vis.headlight.diffuse[:] = saved[2] * light.headlight_scale
        m.vis.headlight.ambient[:] = saved[3] * light.headlight_scale
        yield
    finally:
        m.light_diffuse[:] = saved[0]
        m.light_dir[:] = saved[1]
        m.vis.headlight.diffuse[:] = saved[2]
        m.vis.headlight.ambient[:] = saved[3]


def camera_pose(x_m: float, y_m: float, height_m: float, yaw_rad: float) -> Pose:
    """table_T_camera of the wrist camera in a crane pose of hand yaw yaw_rad, centred on (x, y).

    The optical centre is at (x, y, height_m) above the table, looking straight down.
    """
    if height_m <= 0.0:
        raise ConfigError(f"camera height must be > 0 m, got {height_m}")
    rot = crane_pose(0.0, 0.0, 0.0, yaw_rad).rotation @ hand_T_camera.rotation
    return Pose.from_rotation(rot, np.array([x_m, y_m, height_m]))


def scan_camera_poses(
    object_xy_m: tuple[float, float],
    rng: np.random.Generator,
    *,
    n_positions: int = SCAN_VIEWS // SCAN_GEARS,
    height_m: float = SCAN_HEIGHT_M,
    radius_m: float = SCAN_RADIUS_M,
) -> list[Pose]:
    """Camera poses mimicking the basic scan: n_positions centres × 8 perturbed yaw gears."""
    poses: list[Pose] = []
    for _ in range(n_positions):
        r = radius_m * math.sqrt(float(rng.random()))
        phi = float(rng.uniform(0.0, 2.0 * math.pi))
        cx, cy = object_xy_m[0] + r * math.cos(phi), object_xy_m[1] + r * math.sin(phi)
        for gear in range(SCAN_GEARS):
            jitter = math.radians(float(rng.uniform(-SCAN_GEAR_JITTER_DEG, SCAN_GEAR_JITTER_DEG)))
            poses.append(camera_pose(cx, cy, height_m, gear * 2.0 * math.pi / SCAN_GEARS + jitter))
    return poses


def heldout_camera_poses(
    object_xy_m: tuple[float, float],
    rng: np.random.Generator,
    *,
    n: int,
    height_m: float = SCAN_HEIGHT_M,
    height_jitter_m: float = 0.05,
    radius_m: float = 0.10,
) -> list[Pose]:
    """Held-out camera poses: any yaw, centres within radius_m, height ± height_jitter_m."""
    poses = []
    for _ in range(n):
        r = radius_m * math.sqrt(float(rng.random()))
        phi = float(rng.uniform(0.0, 2.0 * math.pi))
        z = height_m + float(rng.uniform(-height_jitter_m, height_jitter_m))
        yaw = float(rng.uniform(-math.pi, math.pi))
        poses.append(
            camera_pose(
                object_xy_m[0] + r * math.cos(phi), object_xy_m[1] + r * math.sin(phi), z, yaw
            )
        )
    return poses


def workcell_intrinsics(workcell: Workcell) -> CameraIntrinsics:
    """The wrist camera's intrinsics for a workcell's SimConfig."""
    cfg = workcell.config
    return CameraIntrinsics.from_fovy(cfg.image_width_px, cfg.image_height_px, cfg.camera_fovy_deg)


def footprint_box(
    workcell: Workcell,
    instance: str,
    table_T_camera: Pose,
    *,
    margin_px: int = 4,
    intrinsics: CameraIntrinsics | None = None,
) -> BoundingBox:
    """Image box of the object's projected ground-truth bounding box (clipped to the image),
    through intrinsics (default: the workcell's pinhole)."""
    spec = workcell.object_spec(instance)
    ex, ey, ez = spec.extents_m
    corners_object = np.array(
        [[sx * ex / 2, sy * ey / 2, z] for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, ez)]
    )
    table_T_object = workcell.object_pose(instance).matrix()
    camera_T_table = table_T_camera.inverse().matrix()
    homog = np.c_[corners_object, np.ones(8)]
    points_camera = (camera_T_table @ table_T_object @ homog.T)[:3]  # (3, 8)
    if np.any(points_camera[2] <= 1e-3):
        raise ConfigError(f"object {instance!r} is not in front of the camera at {table_T_camera}")
    k = intrinsics or workcell_intrinsics(workcell)
    u = k.fx_px * points_camera[0] / points_camera[2] + k.cx_px
    v = k.fy_px * points_camera[1] / points_camera[2] + k.cy_px
    x0 = max(0, math.floor(float(u.min())) - margin_px)
    y0 = max(0, math.floor(float(v.min())) - margin_px)
    x1 = min(k.width_px, math.ceil(float(u.max())) + margin_px + 1)
    y1 = min(k.height_px, math.ceil(float(v.max())) + margin_px + 1)
    if x1 - x0 < 2 or y1 - y0 < 2:
        raise ConfigError(f"object {instance!r} is outside the image at {table_T_camera}")
    return BoundingBox(x_px=x0, y_px=y0, width_px=x1 - x0, height_px=y1 - y0)


@dataclass(frozen=True, kw_only=True, eq=False)
class ObjectView:
    """One rendered view: the crop, its box in the full image, the camera, the box's source."""

    crop: NDArray[np.uint8]  # (h, w, 3)
    bbox_px: BoundingBox
    table_T_camera: Pose
    box_source: str  # "proposal" or "truth"
    image: NDArray[np.uint8] | None = None  # the full (H, W, 3) frame when keep_image=True


def render_view(
    workcell: Workcell,
    instance: str,
    table_T_camera: Pose,
    *,
    light: Lighting | None = None,
    crop: CropSource = "truth",
    propose: Callable[[NDArray[np.uint8]], BoundingBox] | None = None,
    margin_px: int = 4,
    keep_image: bool = False,
) -> ObjectView:
    """Render the wrist camera's full frame at table_T_camera and crop the object.

    crop="proposal" crops the box propose(frame) gives (the real pipeline, e.g.
    moc.perception.proposals.single_object; its errors propagate), "truth" the projected
    ground-truth box (for measuring the detector apart from the proposals).
    """
    if crop not in CROP_SOURCES:
        raise ConfigError(f"crop must be one of {', '.join(CROP_SOURCES)}, got {crop!r}")
    if crop == "proposal" and propose is None:
        raise ConfigError('crop="proposal" needs propose=, the function giving the box')
    with lighting(workcell, light or DEFAULT_LIGHTING):
        rgb = workcell.render(table_T_camera, show_robot=False)
    if crop == "proposal":
        assert propose is not None
        box, source = propose(rgb), "proposal"
    else:
        box, source = (
            footprint_box(workcell, instance, table_T_camera, margin_px=margin_px),
            "truth",
        )
    patch = rgb[box.y_px : box.y_px + box.height_px, box.x_px : box.x_px + box.width_px]
    return ObjectView(
        crop=np.ascontiguousarray(patch),
        bbox_px=box,
        table_T_camera=table_T_camera,
        box_source=source,
        image=rgb if keep_image else None,
    )
