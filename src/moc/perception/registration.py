"""Registration crops and the NCC localizer: where is a scanned object now, as (x, y, θ)?

Frames
------
The *registered frame* of an object is fixed to the object at scan time by its registration
crop (the crop is centred on the scan camera's principal point, with the camera straight over
the object):

- origin: where the camera ray through the principal point (cx, cy) meets the table plane
  z = table_z at scan time;
- x axis: the scan camera's image x axis (+u, to the right in the image) projected onto the
  table plane and normalised; z axis: the table normal (up); y = z × x, which is the image's
  *up* direction (−v) projected on the table, because the camera looks down.

All model data (grasps, height map) live in the scan-time table frame. After the object has
moved, `Localizer.locate` returns the registered frame's *current* pose in the table frame,
table_T_object = (x, y, θ); the object's rigid motion since the scan is
table_T_object @ registered_frame(crop).inverse(), which maps scan-time data to now.

Method
------
Mean-subtracted, L2-normalised cross-correlation (cv2.matchTemplate, TM_CCOEFF_NORMED) of the
template whose height is closest to the current camera height against the current image,
resampled so one image pixel covers the template's metres per pixel at the table. Rotated
templates are scored only inside their inscribed circle (a matchTemplate mask; "square"
support cuts them to the square inside it instead), so no interpolated corner takes part.
Template pixels that the current image still shows unchanged at their scan-time place on the
table are table texture, which does not move with the object; they are masked out too
(`suppress_static`), otherwise a template with much table in it would "find" the object
where it was at scan time. The search is coarse to fine: all rotations at half resolution
over the whole image, the best few candidates refined in rotation (a shrinking bracket) and
scale (3 scales, step 1.02) at full resolution in a small window, then a parabolic sub-pixel
fit of the correlation peak in x, y and rotation. When turns more than 10° apart score
within tie_margin of each other (a near-symmetric view, whose whole-disc NCC hardly sees
the detail that tells them apart, or one whose shading, which stays with the light while
the object turns, favours a wrong turn), every turn is swept at once on what the template
has beyond its rotational average: both images (high-passed lightness plus weighted Lab
chroma) are resampled on polar grids about the point the template is most symmetric about,
each ring's mean and first angular harmonic (the shading of a surface of revolution by a
fixed light) are dropped, and one FFT along the angle correlates all turns. The sweep's
turn replaces the grey one unless they agree within sweep_agree_deg; the grey image then
only places the object at that turn. tie_criterion="colour" re-ranks the near-tie turns by
their NCC on the colour image instead, "wedge" by their worst wedge's grey NCC.

Which template to servo with: `servo_template` takes the lowest that shows the whole
object (its disc's outer band is table), since a template that cuts the object off can
hide what tells its turns apart (a mug's lowest template is its rim; the handle is outside).

Symmetry
--------
A template whose top view repeats under rotation (a can's lid, an orange, a Rubik's cube
face) gives a yaw only modulo its symmetry. `detect_rotational_symmetry` decides this from
the template alone at scan time: the template, rotated about a common centre, is compared
with itself (NCC in each of 24 wedges of its disc, the worst wedge counting, so a small
handle is not outvoted by a large symmetric rim); order n if it matches at every multiple
of 360/n degrees, continuous if it matches at every sampled rotation. The table's texture
does not turn with the object, so a template mostly of table (a small cap) that looks
asymmetric is tested again with its table-coloured pixels flattened to one grey. The scan
then centres the camera on that rotation centre, so the registered frame's origin sits on the symmetry
axis, and stores the order in the crop (RegistrationCrop.rotational_symmetry). `locate`
reports yaw modulo 360/n (the representative nearest the current camera's x axis) and, for
continuous symmetry, no yaw at all (Registration.theta_rad is None).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError, LocalizationError
from moc.geometry import Pose, rot_z
from moc.model import CONTINUOUS_SYMMETRY, RegistrationCrop
from moc.perception.features import object_mask
from moc.types import CameraIntrinsics, Image

FloatArray = NDArray[np.float64]

CHANNEL_MODES: tuple[str, ...] = ("gray", "rgb")
# "coarse_to_fine": all rotations at half resolution, the best few refined at full
# resolution; "exhaustive": every rotation × scale over the whole full-resolution image
# (the reference's 37 × 3 grid; a baseline, ~10x slower).
SEARCH_MODES: tuple[str, ...] = ("coarse_to_fine", "exhaustive")
# How rotated templates avoid their interpolated corners: "circle" masks the score to the
# inscribed circle (more of the template counts, ~3x slower), "square" cuts the template
# to the square inside that circle.
SUPPORT_MODES: tuple[str, ...] = ("circle", "square")
# How near-ties between turns are re-ranked: "wedge" by the worst wedge's grey NCC,
# "colour" by the whole disc's NCC on a shading-insensitive colour image (high-passed
# lightness plus weighted Lab chroma, see _prepare_colour); "residual" by a sweep of every
# turn on what the template has beyond its rotational average (see Localizer._turn_sweep).
TIE_CRITERIA: tuple[str, ...] = ("residual", "wedge", "colour")


def _check_positive(value: float, name: str) -> None:
    if not value > 0:
        raise ConfigError(f"{name} must be > 0, got {value!r}")


def pixel_ray_table(
    table_T_camera: Pose, intrinsics: CameraIntrinsics, u_px: float, v_px: float, table_z_m: float
) -> FloatArray:
    """Table point (3,) where the camera ray through pixel (u, v) meets the plane z = table_z."""
    d_cam = np.array(
        [
            (u_px - intrinsics.cx_px) / intrinsics.fx_px,
            (v_px - intrinsics.cy_px) / intrinsics.fy_px,
            1.0,
        ]
    )
    d_table = table_T_camera.rotation @ d_cam
    if d_table[2] > -1e-6:
        raise ConfigError(
            f"the camera ray through pixel ({u_px:.1f}, {v_px:.1f}) does not hit the table "
            "(camera must look down)"
        )
    origin = table_T_camera.position_m
    t = (table_z_m - origin[2]) / d_table[2]
    if t <= 0:
        raise ConfigError(
            f"the camera at z = {origin[2]:.3f} m is not above the table plane z = {table_z_m} m"
        )
    return np.asarray(origin + t * d_table)


def _axis_yaw(table_T_camera: Pose, du: float, dv: float) -> float:
    """Yaw (rad) of the image direction (du, dv) projected on the table."""
    direction = table_T_camera.rotation @ np.array([du, dv, 0.0])
    return math.atan2(float(direction[1]), float(direction[0]))


def planar_pose(x_m: float, y_m: float, z_m: float, theta_rad: float) -> Pose:
    """Pose at (x, y, z) rotated by theta about the table's z axis."""
    return Pose.from_rotation(rot_z(theta_rad), np.array([x_m, y_m, z_m]))


def registered_frame(crop: RegistrationCrop) -> Pose:
    """table_T_registered at scan time for a registration crop (see the module docstring)."""
    cam = crop.table_T_camera
    table_z_m = float(cam.position_m[2]) - crop.height_m
    # The template is centred on the principal point; the ray through it is the optical axis
    # only when the principal point is where the crop was centred, which make_registration_crop
    # guarantees by sampling the crop sub-pixel around (cx, cy).
    d_table = cam.rotation @ np.array([0.0, 0.0, 1.0])
    if d_table[2] > -1e-6:
        raise ConfigError("a registration crop's camera must look down at the table")
    t = (table_z_m - cam.position_m[2]) / d_table[2]
    origin = cam.position_m + t * d_table
    return planar_pose(float(origin[0]), float(origin[1]), table_z_m, _axis_yaw(cam, 1.0, 0.0))


def make_registration_crop(
    image: Image,
    *,
    table_z_m: float,
    crop_px: int = 200,
    out_px: int = 100,
    m_per_px: float | None = None,
) -> RegistrationCrop:
    """The constant-size registration template of an image taken straight over the object.

    A crop_px × crop_px square centred on the principal point, resized to out_px × out_px.
    height_m is the camera's height above the table plane z = table_z_m; m_per_px (metres on
    the table per template pixel) follows from the intrinsics and that height unless the
    caller passes a calibrated value (metres per template pixel, after resizing).
    """
    if crop_px < 8 or out_px < 8 or out_px > crop_px:
        raise ConfigError(f"need 8 <= out_px <= crop_px, got crop_px={crop_px}, out_px={out_px}")
    intr = image.intrinsics
    h_px, w_px = image.rgb.shape[:2]
    if crop_px > min(h_px, w_px):
        raise ConfigError(f"crop_px={crop_px} does not fit the {w_px}x{h_px} image")
    height_m = float(image.table_T_camera.position_m[2]) - table_z_m
    _check_positive(height_m, "camera height above the table")
    patch = cv2.getRectSubPix(image.rgb, (crop_px, crop_px), (intr.cx_px, intr.cy_px))
    rgb = cv2.resize(patch, (out_px, out_px), interpolation=cv2.INTER_AREA)
    if m_per_px is None:
        m_per_px = height_m / intr.fx_px * (crop_px / out_px)
    _check_positive(m_per_px, "m_per_px")
    return RegistrationCrop(
        rgb=np.ascontiguousarray(rgb, dtype=np.uint8),
        height_m=height_m,
        table_T_camera=image.table_T_camera,
        m_per_px=float(m_per_px),
    )


@dataclass(frozen=True, kw_only=True)
class RegistrationConfig:
    """Settings of the NCC localizer (defaults measured by benchmarks/localization.py)."""

    # Coarse rotations over the full turn (the reference searched 37 rotations).
    coarse_rotations: int = 36
    # Candidates (distinct rotations) carried from the coarse to the fine stage.
    candidates: int = 3
    # Fine rotation refinement: steps around each candidate (±span, then ±span/4 ...).
    fine_rotation_step_deg: float = 2.5
    fine_rounds: int = 3
    # Scales searched around the nominal magnification (the reference: 3 scales, step 1.02).
    scales: int = 3
    scale_step: float = 1.02
    # Half-size of the full-resolution search window around a coarse peak, template pixels.
    fine_window_px: int = 6
    # Below this best score the object is declared absent.
    min_score: float = 0.45
    channels: str = "gray"
    support: str = "circle"
    search: str = "coarse_to_fine"
    # Parabolic sub-pixel (and sub-step rotation) refinement of the correlation peak.
    subpixel: bool = True
    # Drop template pixels that still look the same in the current image at their scan-time
    # place on the table: that is table texture, which does not move with the object.
    suppress_static: bool = True
    static_diff_threshold: float = 18.0  # grey levels
    # Blur (sigma, template pixels) applied to both images before matching.
    blur_sigma_px: float = 0.7
    # Near-ties between turns (asymmetric templates only): candidates whose score is within
    # tie_margin of the best, at least tie_min_turn_deg away, are re-ranked by tie_criterion
    # (TIE_CRITERIA; "wedge" uses tie_wedges wedges); up to tie_candidates coarse turns are
    # refined for it. tie_margin = 0 turns this off.
    tie_margin: float = 0.08
    tie_candidates: int = 8
    tie_min_turn_deg: float = 10.0
    tie_wedges: int = 24
    tie_criterion: str = "residual"
    # The residual sweep: turns sampled over the full circle, and the largest offset
    # (template pixels) searched for the centre the template is most symmetric about.
    sweep_turns: int = 360
    sweep_centre_search_px: int = 25
    # Within this of the sweep's turn the grey NCC's own (finer) turn is kept.
    sweep_agree_deg: float = 3.0
    # The sweep's image: lightness high-passed at this sigma (template pixels) and chroma
    # weighted so (chosen on servo views of mustard, lemon, orange, banana and a mug kept
    # apart from the benchmark's placements: 5 wrong turns of 158, vs 9 with the colour
    # criterion's 3 px / 3x and 30 with the grey NCC alone).
    sweep_highpass_sigma_px: float = 6.0
    sweep_chroma_weight: float = 1.0
    # The colour image of the "colour" criterion: lightness minus its Gaussian blur of this
    # sigma (template pixels; removes the smooth shading that moves with the light, not
    # with the object) and the Lab chroma channels times colour_chroma_weight (the table is
    # nearly grey, so chroma is the object's own).
    colour_highpass_sigma_px: float = 3.0
    colour_chroma_weight: float = 3.0
    # Each near-tie turn is refined on the colour image over ±colour_turn_steps steps of
    # fine_rotation_step_deg at its grey scale (colour_full_refine: the whole _refine,
    # ~2x slower for the same result on the benchmark's final views).
    colour_turn_steps: int = 2
    colour_full_refine: bool = False

    def __post_init__(self) -> None:
        if self.coarse_rotations < 1:
            raise ConfigError(f"coarse_rotations must be >= 1, got {self.coarse_rotations}")
        if self.candidates < 1:
            raise ConfigError(f"candidates must be >= 1, got {self.candidates}")
        if self.fine_rounds < 0:
            raise ConfigError(f"fine_rounds must be >= 0, got {self.fine_rounds}")
        if self.scales < 1 or self.scales % 2 == 0:
            raise ConfigError(f"scales must be an odd number >= 1, got {self.scales}")
        for name in ("fine_rotation_step_deg", "scale_step"):
            _check_positive(getattr(self, name), name)
        if self.fine_window_px < 1:
            raise ConfigError(f"fine_window_px must be >= 1, got {self.fine_window_px}")
        if not -1.0 <= self.min_score <= 1.0:
            raise ConfigError(f"min_score must be in [-1, 1], got {self.min_score}")
        if self.channels not in CHANNEL_MODES:
            raise ConfigError(
                f"unknown channels {self.channels!r}; valid: {', '.join(CHANNEL_MODES)}"
            )
        if self.search not in SEARCH_MODES:
            raise ConfigError(f"unknown search {self.search!r}; valid: {', '.join(SEARCH_MODES)}")
        if self.support not in SUPPORT_MODES:
            raise ConfigError(
                f"unknown support {self.support!r}; valid: {', '.join(SUPPORT_MODES)}"
            )
        if self.blur_sigma_px < 0:
            raise ConfigError(f"blur_sigma_px must be >= 0, got {self.blur_sigma_px}")
        if not 0.0 <= self.tie_margin <= 1.0:
            raise ConfigError(f"tie_margin must be in [0, 1], got {self.tie_margin}")
        if self.tie_candidates < 1 or self.tie_wedges < 1:
            raise ConfigError("tie_candidates and tie_wedges must be >= 1")
        if not 0.0 <= self.sweep_agree_deg <= 45.0:
            raise ConfigError(f"sweep_agree_deg must be in [0, 45], got {self.sweep_agree_deg}")
        if self.sweep_turns < 36:
            raise ConfigError(f"sweep_turns must be >= 36, got {self.sweep_turns}")
        if self.sweep_centre_search_px < 0:
            raise ConfigError(
                f"sweep_centre_search_px must be >= 0, got {self.sweep_centre_search_px}"
            )
        if self.colour_turn_steps < 1:
            raise ConfigError(f"colour_turn_steps must be >= 1, got {self.colour_turn_steps}")
        if self.tie_criterion not in TIE_CRITERIA:
            raise ConfigError(
                f"unknown tie_criterion {self.tie_criterion!r}; valid: {', '.join(TIE_CRITERIA)}"
            )
        for name in (
            "colour_highpass_sigma_px",
            "colour_chroma_weight",
            "sweep_highpass_sigma_px",
            "sweep_chroma_weight",
        ):
            _check_positive(getattr(self, name), name)


@dataclass(frozen=True, kw_only=True)
class Registration:
    """Where a registered object is now: its registered frame's pose (x, y, θ) in the table.

    offset_px is where the template centre was found in the image, relative to the
    principal point (u right, v down, full-resolution image pixels); rotation_rad is the
    template's rotation in the image (from +u towards +v), reduced modulo the template's
    symmetry to the turn nearest zero (0 for continuous symmetry); scale the magnification
    ratio found. theta_rad is the registered x axis's yaw modulo 2π/symmetry_order, or None
    when the template is continuously symmetric (yaw undefined); raw_theta_rad is the yaw
    of the best match ignoring symmetry (for diagnostics only: with symmetry it is one of
    several equally good answers).
    """

    x_m: float
    y_m: float
    theta_rad: float | None
    table_z_m: float
    score: float
    template_index: int
    offset_px: tuple[float, float]
    rotation_rad: float
    scale: float
    symmetry_order: int = 1  # the template's RegistrationCrop.rotational_symmetry
    raw_theta_rad: float = 0.0
    camera_yaw_rad: float = 0.0  # yaw of the image's x axis on the table

    @property
    def yaw_defined(self) -> bool:
        """False for a continuously symmetric template: any yaw is equally right."""
        return self.theta_rad is not None

    def table_T_object(self, *, yaw_if_undefined_rad: float | None = None) -> Pose:
        """The registered frame's current pose in the table frame.

        For a continuously symmetric template the yaw is undefined: pass the yaw to use
        (any is equally right, e.g. the current camera's, camera_yaw_rad) or get a
        LocalizationError.
        """
        theta = self.theta_rad
        if theta is None:
            if yaw_if_undefined_rad is None:
                raise LocalizationError(
                    "the template is continuously symmetric, so its yaw is undefined; "
                    "pass yaw_if_undefined_rad to choose one"
                )
            theta = yaw_if_undefined_rad
        return planar_pose(self.x_m, self.y_m, self.table_z_m, theta)


@dataclass(frozen=True)
class _Candidate:
    score: float
    x_px: float  # template centre in the working image, working pixels
    y_px: float
    angle_rad: float
    scale: float


def _prepare(rgb: NDArray[np.uint8], channels: str, blur_sigma_px: float) -> NDArray[np.float32]:
    if channels == "gray":
        work = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    else:
        work = rgb.astype(np.float32)
    if blur_sigma_px > 0:
        work = np.asarray(cv2.GaussianBlur(work, (0, 0), blur_sigma_px), dtype=np.float32)
    return np.asarray(work, dtype=np.float32)


def _prepare_colour(
    rgb: NDArray[np.uint8],
    cfg: RegistrationConfig,
    *,
    highpass_sigma_px: float | None = None,
    chroma_weight: float | None = None,
) -> NDArray[np.float32]:
    """(H, W, 3) image for the tie-breaks: high-passed L, weighted a and b (Lab); the
    high-pass sigma and chroma weight default to the colour criterion's."""
    sigma = cfg.colour_highpass_sigma_px if highpass_sigma_px is None else highpass_sigma_px
    weight = cfg.colour_chroma_weight if chroma_weight is None else chroma_weight
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    if cfg.blur_sigma_px > 0:
        lab = np.asarray(cv2.GaussianBlur(lab, (0, 0), cfg.blur_sigma_px), dtype=np.float32)
    light = lab[..., 0]
    lab[..., 0] = light - cv2.GaussianBlur(light, (0, 0), sigma)
    lab[..., 1:] *= weight
    return np.ascontiguousarray(lab, dtype=np.float32)


def _support_side(side_px: int, scale: float, support: str) -> int:
    # circle: the whole (scaled) template, scored inside its inscribed circle; square: the
    # square inside that circle. Both are rotation-safe.
    side = side_px * scale if support == "circle" else side_px * scale / math.sqrt(2.0)
    n = math.floor(side)
    return n - 1 if n % 2 == 0 else n  # odd, so the centre is a pixel centre


_MASKS: dict[int, NDArray[np.uint8]] = {}


def _circle_mask(side: int) -> NDArray[np.uint8]:
    if side not in _MASKS:
        mask = np.zeros((side, side), dtype=np.uint8)
        c = (side - 1) // 2
        cv2.circle(mask, (c, c), c - 1, 255, -1)
        _MASKS[side] = mask
    return _MASKS[side]


def _rotated(
    template: NDArray[np.float32], angle_rad: float, scale: float, support: str
) -> NDArray[np.float32]:
    """The template rotated by angle (from +u towards +v) and scaled about its centre, cut
    to its rotation-safe support (odd side, centred on the template centre)."""
    n = template.shape[0]
    side = _support_side(n, scale, support)
    c_src = (n - 1) / 2.0
    c_dst = (side - 1) / 2.0
    cos_a, sin_a = math.cos(angle_rad) * scale, math.sin(angle_rad) * scale
    # Forward map src -> dst: p' = c_dst + S R (p - c_src), with R rotating +u towards +v.
    mat = np.array(
        [
            [cos_a, -sin_a, c_dst - (cos_a * c_src - sin_a * c_src)],
            [sin_a, cos_a, c_dst - (sin_a * c_src + cos_a * c_src)],
        ]
    )
    out = cv2.warpAffine(template, mat, (side, side), flags=cv2.INTER_LINEAR)
    return np.asarray(out, dtype=np.float32)


def _moving_weights(
    image: Image, crop: RegistrationCrop, table_z_m: float, cfg: RegistrationConfig
) -> NDArray[np.float32] | None:
    """1 where a template pixel differs from what the current image shows at the same table
    point (the object, or something that moved), 0 where it is unchanged table; None when
    too little would be left (the object did not move, or its old place is out of view)."""
    n = crop.rgb.shape[0]
    cam0 = crop.table_T_camera
    # Template pixel -> table point at scan time -> current image pixel: a homography of the
    # table plane through four template corners.
    scan_k = crop.height_m / crop.m_per_px  # template pixels per unit of ray slope
    corners_t = np.array([[0.0, 0.0], [n - 1.0, 0.0], [n - 1.0, n - 1.0], [0.0, n - 1.0]])
    c_t = (n - 1) / 2.0
    intr = image.intrinsics
    cam1 = image.table_T_camera
    world_to_cam1 = cam1.inverse()
    pts_img = []
    for u_t, v_t in corners_t:
        d_cam = np.array([(u_t - c_t) / scan_k, (v_t - c_t) / scan_k, 1.0])
        d_table = cam0.rotation @ d_cam
        t = (table_z_m - cam0.position_m[2]) / d_table[2]
        p_cam = world_to_cam1.transform_point(cam0.position_m + t * d_table)
        if p_cam[2] <= 1e-6:
            return None
        pts_img.append(
            [
                intr.fx_px * p_cam[0] / p_cam[2] + intr.cx_px,
                intr.fy_px * p_cam[1] / p_cam[2] + intr.cy_px,
            ]
        )
    homography = cv2.getPerspectiveTransform(
        corners_t.astype(np.float32), np.asarray(pts_img, dtype=np.float32)
    )
    gray_img = cv2.GaussianBlur(
        cv2.cvtColor(image.rgb, cv2.COLOR_RGB2GRAY).astype(np.float32), (0, 0), 1.5
    )
    valid = np.full(image.rgb.shape[:2], 255, dtype=np.uint8)
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    now = cv2.warpPerspective(gray_img, homography, (n, n), flags=flags)
    seen = cv2.warpPerspective(
        valid, homography, (n, n), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
    )
    then = cv2.GaussianBlur(
        cv2.cvtColor(crop.rgb, cv2.COLOR_RGB2GRAY).astype(np.float32), (0, 0), 1.0
    )
    moving = (np.abs(now - then) > cfg.static_diff_threshold) | (seen == 0)
    moving_u8 = cv2.morphologyEx(moving.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    moving_u8 = cv2.dilate(moving_u8, np.ones((5, 5), np.uint8))
    inside = _circle_mask(n if n % 2 else n - 1)
    area = float(np.count_nonzero(inside))
    kept = float(
        np.count_nonzero((moving_u8[: inside.shape[0], : inside.shape[1]] > 0) & (inside > 0))
    )
    if kept > 0.9 * area or kept < 0.03 * area:
        return None
    return np.asarray(moving_u8, dtype=np.float32)


def _object_weights(crop: RegistrationCrop) -> NDArray[np.float32] | None:
    """1 on the template's object (the proposals' mask, dilated 5 px), 0 on the table; None
    when the mask is not trusted or leaves too little or too much of the disc."""
    mask = object_mask(crop.rgb, dilate_px=5)
    n = mask.shape[0]
    inside = _circle_mask(n if n % 2 else n - 1) > 0
    share = float(np.count_nonzero(mask[: inside.shape[0], : inside.shape[1]] & inside))
    share /= float(np.count_nonzero(inside))
    if not 0.03 <= share <= 0.9:
        return None
    return mask.astype(np.float32)


def _parabola_offset(left: float, centre: float, right: float) -> float:
    denom = left - 2.0 * centre + right
    if denom >= 0:  # not a maximum: keep the sample
        return 0.0
    return float(np.clip(0.5 * (left - right) / denom, -0.5, 0.5))


# The outer band of a template's disc (as fractions of its inscribed radius) that an object
# wholly inside the disc leaves to the table.
_CUT_BAND = (0.85, 1.0)
SERVO_MAX_CUT = 0.05


def object_cut_fraction(crop: RegistrationCrop) -> float:
    """Share of the outer band of the template's disc covered by the object (the proposals'
    object mask, moc.perception.features.object_mask): about 0 when the whole object lies
    inside the disc, large when the template shows only part of it."""
    mask = object_mask(crop.rgb, dilate_px=0)
    n = mask.shape[0]
    c0 = (n - 1) / 2.0
    yy, xx = np.mgrid[0:n, 0:n]
    r = np.hypot(yy - c0, xx - c0)
    band = (r >= _CUT_BAND[0] * c0) & (r <= _CUT_BAND[1] * c0 - 1.0)
    return float(mask[band].mean())


def servo_template(
    templates: Sequence[RegistrationCrop],
    *,
    min_height_m: float = 0.0,
    max_cut: float = SERVO_MAX_CUT,
) -> int:
    """Index of the template to servo with: the lowest at or above min_height_m that shows
    the whole object (object_cut_fraction <= max_cut), else the least cut (the lowest of
    equals). A template that cuts the object off can hide what tells its turns apart: a
    mug's lowest template is its rim, whose handle lies outside it."""
    usable = [i for i, t in enumerate(templates) if t.height_m >= min_height_m - 1e-9]
    if not usable:
        heights = ", ".join(f"{t.height_m:.3f}" for t in templates) or "none"
        raise ConfigError(
            f"no registration template at or above {min_height_m:.3f} m; heights: {heights}"
        )
    usable.sort(key=lambda i: templates[i].height_m)
    cuts = {i: object_cut_fraction(templates[i]) for i in usable}
    for i in usable:
        if cuts[i] <= max_cut:
            return i
    return min(usable, key=lambda i: (cuts[i], templates[i].height_m))


def _polar(
    image: NDArray[np.float32],
    centre: tuple[float, float],
    radius_px: float,
    rings: int,
    turns: int,
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """image (H, W, C) resampled on a polar grid about centre: (turns, rings, C), row k at the
    angle 2πk/turns from +u towards +v, ring j at radius (j + 0.5) / rings · radius_px; and
    (turns, rings) True where the sample lies inside the image."""
    angles = 2.0 * math.pi * np.arange(turns) / turns
    radii = (np.arange(rings) + 0.5) / rings * radius_px
    map_x = (centre[0] + np.cos(angles)[:, None] * radii[None, :]).astype(np.float32)
    map_y = (centre[1] + np.sin(angles)[:, None] * radii[None, :]).astype(np.float32)
    out = cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    h, w = image.shape[:2]
    inside = (map_x >= 0) & (map_x <= w - 1) & (map_y >= 0) & (map_y <= h - 1)
    return np.asarray(out.reshape(turns, rings, -1), dtype=np.float32), inside


def _deviation(
    polar: NDArray[np.float32], valid: NDArray[np.bool_], axes: tuple[int, ...]
) -> NDArray[np.float32]:
    """A polar image (turns, rings, C) minus its mean over axes (valid samples only), zero
    where not valid, weighted by sqrt(radius) so every ring counts by its area."""
    rings = polar.shape[1]
    w = valid.astype(np.float32)[..., None]
    mean = (polar * w).sum(axis=axes, keepdims=True) / np.maximum(
        w.sum(axis=axes, keepdims=True), 1.0
    )
    weight = np.sqrt((np.arange(rings) + 0.5) / rings).astype(np.float32)[None, :, None]
    return np.asarray((polar - mean) * w * weight, dtype=np.float32)


def _residual(polar: NDArray[np.float32], valid: NDArray[np.bool_]) -> NDArray[np.float32]:
    """What a polar image (turns, rings, C) has beyond its rotational average (each ring's
    mean), as _deviation weights it."""
    return _deviation(polar, valid, (0,))


_SYMMETRY_CENTRES: dict[tuple[int, int, bytes], tuple[float, float]] = {}


def _most_symmetric_offset(template: NDArray[np.float32], search_px: int) -> tuple[float, float]:
    """The offset (du, dv) from the template centre of the point the template (N, N, C) is
    most nearly rotationally symmetric about (least residual energy, as a share of all,
    over the disc of the template's inscribed radius; samples off the template ignored)."""
    digest = hashlib.blake2b(template.tobytes(), digest_size=16).digest()
    key = (template.shape[0], search_px, digest)
    if key in _SYMMETRY_CENTRES:
        return _SYMMETRY_CENTRES[key]
    n = template.shape[0]
    c0 = (n - 1) / 2.0
    radius = c0 - 1.0
    rings = max(4, int(radius) // 2)

    def share(du: float, dv: float) -> float:
        polar, valid = _polar(template, (c0 + du, c0 + dv), radius, rings, 72)
        total = float(np.square(_deviation(polar, valid, (0, 1))).sum())
        return float(np.square(_residual(polar, valid)).sum()) / max(total, 1e-9)

    best = (share(0.0, 0.0), (0.0, 0.0))
    for step, span in ((3, search_px), (1, 2)):
        du0, dv0 = best[1]
        for du in np.arange(du0 - span, du0 + span + 0.5, step):
            for dv in np.arange(dv0 - span, dv0 + span + 0.5, step):
                if math.hypot(du, dv) <= search_px:
                    value = share(float(du), float(dv))
                    if value < best[0]:
                        best = (value, (float(du), float(dv)))
    if len(_SYMMETRY_CENTRES) > 256:
        _SYMMETRY_CENTRES.clear()
    _SYMMETRY_CENTRES[key] = best[1]
    return best[1]


def _peak_offset(res: NDArray[np.float32], ix: int, iy: int) -> tuple[float, float]:
    """Parabolic sub-pixel offset (dx, dy) of the peak at (ix, iy) of a response (H, W);
    0 along an axis where the peak is on the border."""
    dx = dy = 0.0
    if 0 < ix < res.shape[1] - 1:
        dx = _parabola_offset(float(res[iy, ix - 1]), float(res[iy, ix]), float(res[iy, ix + 1]))
    if 0 < iy < res.shape[0] - 1:
        dy = _parabola_offset(float(res[iy - 1, ix]), float(res[iy, ix]), float(res[iy + 1, ix]))
    return dx, dy


class Localizer:
    """Finds a registered object in a camera image by rotation- and scale-searched NCC."""

    def __init__(self, config: RegistrationConfig | None = None) -> None:
        """A localizer with the given settings (defaults: RegistrationConfig())."""
        self.config = config or RegistrationConfig()
        self._weights: NDArray[np.float32] | None = None

    def choose_template(self, templates: Sequence[RegistrationCrop], height_m: float) -> int:
        """Index of the template whose height is closest to height_m."""
        if not templates:
            raise ConfigError("no registration templates given: the model has none")
        return int(np.argmin([abs(t.height_m - height_m) for t in templates]))

    def _match(
        self, image: NDArray[np.float32], template: NDArray[np.float32], angle: float, scale: float
    ) -> tuple[NDArray[np.float32], int]:
        support = self.config.support
        tpl = _rotated(template, angle, scale, support)
        side = tpl.shape[0]
        if image.shape[0] < side or image.shape[1] < side:
            return np.full((1, 1), -1.0, dtype=np.float32), side
        if self._weights is not None:
            weights = _rotated(self._weights, angle, scale, support)
            mask = np.where(weights > 0.5, _circle_mask(side), 0).astype(np.uint8)
            res = cv2.matchTemplate(image, tpl, cv2.TM_CCOEFF_NORMED, mask=mask)
            res = np.nan_to_num(res, nan=-1.0, posinf=-1.0, neginf=-1.0)
        elif support == "circle":
            res = cv2.matchTemplate(image, tpl, cv2.TM_CCOEFF_NORMED, mask=_circle_mask(side))
            # Flat (zero-variance) windows give inf/NaN under a mask: they match nothing.
            res = np.nan_to_num(res, nan=-1.0, posinf=-1.0, neginf=-1.0)
        else:
            res = cv2.matchTemplate(image, tpl, cv2.TM_CCOEFF_NORMED)
        return np.asarray(res, dtype=np.float32), side

    def _coarse(
        self, image: NDArray[np.float32], template: NDArray[np.float32]
    ) -> list[_Candidate]:
        small_img = np.asarray(cv2.pyrDown(image), dtype=np.float32)
        small_tpl = np.asarray(cv2.pyrDown(template), dtype=np.float32)
        full_weights = self._weights
        if full_weights is not None:
            self._weights = np.asarray(
                cv2.resize(full_weights, small_tpl.shape[1::-1], interpolation=cv2.INTER_AREA),
                dtype=np.float32,
            )
        try:
            results = self._coarse_scan(small_img, small_tpl)
        finally:
            self._weights = full_weights
        return self._pick_candidates(results)

    def _coarse_scan(
        self, small_img: NDArray[np.float32], small_tpl: NDArray[np.float32]
    ) -> list[_Candidate]:
        cfg = self.config
        results: list[_Candidate] = []
        for k in range(cfg.coarse_rotations):
            angle = 2.0 * math.pi * k / cfg.coarse_rotations
            res, side = self._match(small_img, small_tpl, angle, 1.0)
            _, best, _, loc = cv2.minMaxLoc(res)
            c = (side - 1) / 2.0
            # pyrDown halves: working pixel x maps to small pixel (x - 0.5) / 2.
            results.append(
                _Candidate(
                    score=float(best),
                    x_px=2.0 * (loc[0] + c) + 0.5,
                    y_px=2.0 * (loc[1] + c) + 0.5,
                    angle_rad=angle,
                    scale=1.0,
                )
            )
        return results

    def _pick_candidates(self, results: list[_Candidate]) -> list[_Candidate]:
        cfg = self.config
        results = sorted(results, key=lambda cand: -cand.score)
        chosen: list[_Candidate] = []
        min_sep = 2.0 * math.pi / cfg.coarse_rotations * 1.5
        # Beyond cfg.candidates, more only while they score nearly as well as the best: a
        # near-symmetric view (a ring with a small handle) needs its true turn among them.
        limit = max(cfg.candidates, cfg.tie_candidates if cfg.tie_margin > 0 else 0)
        for cand in results:
            if len(chosen) >= cfg.candidates and cand.score < results[0].score - cfg.tie_margin:
                break
            if all(
                abs(math.remainder(cand.angle_rad - other.angle_rad, 2 * math.pi)) > min_sep
                or math.hypot(cand.x_px - other.x_px, cand.y_px - other.y_px) > 8
                for other in chosen
            ):
                chosen.append(cand)
            if len(chosen) == limit:
                break
        return chosen

    def _break_tie(
        self,
        image: NDArray[np.float32],
        template: NDArray[np.float32],
        refined: list[_Candidate],
        best: _Candidate,
        colour_rgb: tuple[NDArray[np.uint8], NDArray[np.uint8]] | None = None,
    ) -> _Candidate:
        """Among refined candidates scoring within tie_margin of the best at other turns,
        the one whose worst wedge matches best (see _wedge_score) or, given colour_rgb (the
        working image's and the template's RGB), the one that matches best on the
        _prepare_colour images after refining it there: the whole-disc grey NCC of a near-symmetric view hardly sees the
        detail that tells its turns apart, and the shading, which follows the light and not
        the object, can favour a wrong turn."""
        cfg = self.config
        rivals = [
            cand
            for cand in refined
            if cand is not best
            and cand.score >= best.score - cfg.tie_margin
            and abs(math.remainder(cand.angle_rad - best.angle_rad, 2 * math.pi))
            > math.radians(cfg.tie_min_turn_deg)
        ]
        if not rivals:
            return best
        if cfg.tie_criterion == "residual" and colour_rgb is not None:
            sweep_look = {
                "highpass_sigma_px": cfg.sweep_highpass_sigma_px,
                "chroma_weight": cfg.sweep_chroma_weight,
            }
            img_c = _prepare_colour(colour_rgb[0], cfg, **sweep_look)
            tpl_c = _prepare_colour(colour_rgb[1], cfg, **sweep_look)
            angle, x, y = self._turn_sweep(img_c, tpl_c, best)
            if abs(math.remainder(angle - best.angle_rad, 2 * math.pi)) <= math.radians(
                cfg.sweep_agree_deg
            ):
                return best  # the grey turn agrees, and is the finer of the two
            # Otherwise the sweep's turn stands, and the grey image only places the object
            # at it: refined in turn too, the grey optimum slides back towards where the
            # light falls as it did at scan time (degrees, on a tall shiny bottle).
            swept = _Candidate(score=-2.0, x_px=x, y_px=y, angle_rad=angle, scale=best.scale)
            placed = self._refine_position(image, template, swept)
            return placed if placed.score >= cfg.min_score else best
        if colour_rgb is not None:
            img_c = _prepare_colour(colour_rgb[0], cfg)
            tpl_c = _prepare_colour(colour_rgb[1], cfg)
            # Each turn is refined again on the colour image: the grey optimum of a wrong
            # turn's neighbourhood may sit degrees away from where the colour agrees best.
            refine = self._refine if cfg.colour_full_refine else self._refine_turn
            again = [refine(img_c, tpl_c, cand)[0] for cand in [best, *rivals]]
            pick = max(again, key=lambda cand: cand.score)
            # Keep the grey score (what min_score is set against) at the chosen pose.
            grey = self._score_at(image, template, pick, pick.angle_rad, pick.scale)[0]
            return dataclasses.replace(pick, score=grey)
        scored = [(self._wedge_score(image, template, cand), cand) for cand in [best, *rivals]]
        return max(scored, key=lambda item: item[0])[1]

    def _turn_sweep(
        self,
        image_c: NDArray[np.float32],
        template_c: NDArray[np.float32],
        best: _Candidate,
    ) -> tuple[float, float, float]:
        """The template's turn in the image from a sweep of every turn: (angle_rad, x_px,
        y_px of the template centre at that turn).

        Both images (colour-prepared, see _prepare_colour) are resampled on polar grids about
        the point the template is most symmetric about (in the image: where best puts it) and
        reduced to their residuals, what differs from their rotational average (a ring's
        mean). A near-symmetric object's whole-disc NCC is dominated by its symmetric part,
        which matches at any turn, so shading decides; the residual is what tells its turns
        apart (a handle, a label, the tip of a lemon). One FFT along the angle correlates
        every turn at once; static table pixels (the moving weights) do not count.
        """
        cfg = self.config
        n = template_c.shape[0]
        c0 = (n - 1) / 2.0
        du, dv = _most_symmetric_offset(template_c, cfg.sweep_centre_search_px)
        radius = c0 - 1.0
        rings, turns = max(4, int(radius)), cfg.sweep_turns
        cos_a, sin_a = math.cos(best.angle_rad), math.sin(best.angle_rad)
        s = best.scale
        px = best.x_px + s * (cos_a * du - sin_a * dv)
        py = best.y_px + s * (sin_a * du + cos_a * dv)
        centre_t = (c0 + du, c0 + dv)
        polar_t, valid_t = _polar(template_c, centre_t, radius, rings, turns)
        if self._weights is not None:
            moving = _polar(self._weights[..., None], centre_t, radius, rings, turns)[0]
            valid_t &= moving[..., 0] > 0.5
        tpl = _residual(polar_t, valid_t)
        polar_i, valid_i = _polar(image_c, (px, py), radius * s, rings, turns)
        img = _residual(polar_i, valid_i)
        # Angular harmonics 0 and 1 are dropped: a light that stays put while the object
        # turns shades a surface of revolution as cos(angle - light) about its axis (n · l),
        # which is harmonic 1 alone; what turns with the object (a handle, a label, a tip)
        # has most of its energy in higher harmonics.
        f_tpl = np.fft.rfft(tpl, axis=0)
        f_img = np.fft.rfft(img, axis=0)
        f_tpl[:2] = 0.0
        f_img[:2] = 0.0
        corr = np.fft.irfft(np.conj(f_tpl) * f_img, n=turns, axis=0).sum(axis=(1, 2))
        energy = float(np.sqrt(np.sum(np.abs(f_tpl) ** 2) * np.sum(np.abs(f_img) ** 2)))
        corr *= turns / max(2.0 * energy, 1e-9)
        k = int(np.argmax(corr))
        step = 2.0 * math.pi / turns
        angle = k * step + step * _parabola_offset(
            float(corr[k - 1]), float(corr[k]), float(corr[(k + 1) % turns])
        )
        cos_b, sin_b = math.cos(angle), math.sin(angle)
        x = px - s * (cos_b * du - sin_b * dv)
        y = py - s * (sin_b * du + cos_b * dv)
        return angle, x, y

    def _wedge_score(
        self, image: NDArray[np.float32], template: NDArray[np.float32], cand: _Candidate
    ) -> float:
        """The worst, over cfg.tie_wedges wedges of the template's disc, NCC of the template
        turned and scaled as cand against the image around cand (static table masked)."""
        tpl = _rotated(template, cand.angle_rad, cand.scale, "circle")
        side = tpl.shape[0]
        patch = cv2.getRectSubPix(image, (side, side), (cand.x_px, cand.y_px))
        keep = _circle_mask(side) > 0
        if self._weights is not None:
            keep &= _rotated(self._weights, cand.angle_rad, cand.scale, "circle") > 0.5
        c = (side - 1) / 2.0
        yy, xx = np.mgrid[0:side, 0:side]
        wedge = (
            np.floor(
                (np.arctan2(yy - c, xx - c) + math.pi) * self.config.tie_wedges / (2 * math.pi)
            ).astype(int)
            % self.config.tie_wedges
        )
        worst = 1.0
        for k in range(self.config.tie_wedges):
            m = keep & (wedge == k)
            if np.count_nonzero(m) < 20:
                continue
            a = patch[m] - patch[m].mean()
            b = tpl[m] - tpl[m].mean()
            denom = float(np.linalg.norm(a) * np.linalg.norm(b))
            if denom > 0:
                worst = min(worst, float(a @ b) / denom)
        return worst

    def _exhaustive(self, image: NDArray[np.float32], template: NDArray[np.float32]) -> _Candidate:
        """Every rotation × scale over the whole image (the reference's search; a baseline)."""
        cfg = self.config
        half_steps = (cfg.scales - 1) // 2
        best: tuple[float, float, float, float, float, NDArray[np.float32], tuple[int, int]]
        best = (-2.0, 0.0, 0.0, 0.0, 1.0, np.zeros((1, 1), np.float32), (0, 0))
        for k in range(cfg.coarse_rotations):
            angle = 2.0 * math.pi * k / cfg.coarse_rotations
            for j in range(-half_steps, half_steps + 1):
                scale = cfg.scale_step**j
                res, side = self._match(image, template, angle, scale)
                _, score, _, loc = cv2.minMaxLoc(res)
                if score > best[0]:
                    c = (side - 1) / 2.0
                    best = (
                        float(score),
                        loc[0] + c,
                        loc[1] + c,
                        angle,
                        scale,
                        res,
                        (loc[0], loc[1]),
                    )
        score, x, y, angle, scale, res, (ix, iy) = best
        if cfg.subpixel:
            dx, dy = _peak_offset(res, ix, iy)
            x, y = x + dx, y + dy
        return _Candidate(score=score, x_px=x, y_px=y, angle_rad=angle, scale=scale)

    def _score_at(
        self,
        image: NDArray[np.float32],
        template: NDArray[np.float32],
        cand: _Candidate,
        angle: float,
        scale: float,
    ) -> tuple[float, float, float, NDArray[np.float32], tuple[int, int], int]:
        """Best score near cand for (angle, scale): (score, x, y, response, argmax, side)."""
        w = self.config.fine_window_px
        side = _support_side(template.shape[0], scale, self.config.support)
        half = (side - 1) // 2
        h_img, w_img = image.shape[:2]
        cx, cy = round(cand.x_px), round(cand.y_px)
        x0 = max(0, cx - half - w)
        y0 = max(0, cy - half - w)
        x1 = min(w_img, cx + half + w + 1)
        y1 = min(h_img, cy + half + w + 1)
        roi = image[y0:y1, x0:x1]
        res, side = self._match(roi, template, angle, scale)
        _, best, _, loc = cv2.minMaxLoc(res)
        c = (side - 1) / 2.0
        return float(best), x0 + loc[0] + c, y0 + loc[1] + c, res, (loc[0], loc[1]), side

    def _refine(
        self, image: NDArray[np.float32], template: NDArray[np.float32], cand: _Candidate
    ) -> tuple[_Candidate, float]:
        """Refine one coarse candidate in rotation, scale and sub-pixel position."""
        cfg = self.config
        half_steps = (cfg.scales - 1) // 2
        scales = [cfg.scale_step**k for k in range(-half_steps, half_steps + 1)]
        best = cand
        best_score = -2.0
        best_scale = 1.0
        step = math.radians(360.0 / cfg.coarse_rotations) / 2.0
        fine = math.radians(cfg.fine_rotation_step_deg)
        angle = cand.angle_rad
        # Rotation: a shrinking bracket around the current best angle, at the nominal scale.
        evaluated: dict[float, float] = {}
        for _ in range(cfg.fine_rounds + 1):
            for k in (-1, 0, 1):
                a = angle + k * step
                key = round(a, 9)
                if key not in evaluated:
                    s, x, y, _, _, _ = self._score_at(image, template, best, a, 1.0)
                    evaluated[key] = s
                    if s > best_score:
                        best_score = s
                        best = _Candidate(score=s, x_px=x, y_px=y, angle_rad=a, scale=1.0)
            angle = best.angle_rad
            if step <= fine:
                break
            step = max(step / 2.0, fine)
        # Parabolic refinement of the angle from the last bracket.
        left = evaluated.get(round(angle - step, 9))
        right = evaluated.get(round(angle + step, 9))
        if left is None:
            left = self._score_at(image, template, best, angle - step, 1.0)[0]
        if right is None:
            right = self._score_at(image, template, best, angle + step, 1.0)[0]
        angle_refined = angle
        if cfg.subpixel:
            angle_refined = angle + step * _parabola_offset(left, best_score, right)
        # Scale at the refined angle; then the sub-pixel peak at the best scale.
        final: tuple[float, float, float, NDArray[np.float32], tuple[int, int], int] | None = None
        for sc in scales:
            result = self._score_at(image, template, best, angle_refined, sc)
            if final is None or result[0] > final[0]:
                final = result
                best_scale = sc
        assert final is not None
        score, x, y, res, (ix, iy), _ = final
        dx, dy = _peak_offset(res, ix, iy) if cfg.subpixel else (0.0, 0.0)
        refined = _Candidate(
            score=score, x_px=x + dx, y_px=y + dy, angle_rad=angle_refined, scale=best_scale
        )
        return refined, score

    def _refine_position(
        self, image: NDArray[np.float32], template: NDArray[np.float32], cand: _Candidate
    ) -> _Candidate:
        """cand's best (sub-pixel) position at its own turn and scale."""
        score, x, y, res, (ix, iy), _ = self._score_at(
            image, template, cand, cand.angle_rad, cand.scale
        )
        if self.config.subpixel:
            dx, dy = _peak_offset(res, ix, iy)
            x, y = x + dx, y + dy
        return dataclasses.replace(cand, score=score, x_px=x, y_px=y)

    def _refine_turn(
        self, image: NDArray[np.float32], template: NDArray[np.float32], cand: _Candidate
    ) -> tuple[_Candidate, float]:
        """A cheaper _refine: rotations cand ± k fine steps (k <= colour_turn_steps) at
        cand's scale, then the parabolic sub-step angle and sub-pixel peak."""
        cfg = self.config
        step = math.radians(cfg.fine_rotation_step_deg)
        ks = range(-cfg.colour_turn_steps, cfg.colour_turn_steps + 1)
        results = [
            self._score_at(image, template, cand, cand.angle_rad + k * step, cand.scale) for k in ks
        ]
        i = max(range(len(results)), key=lambda j: results[j][0])
        score, x, y, res, (ix, iy), _ = results[i]
        angle = cand.angle_rad + (i - cfg.colour_turn_steps) * step
        if cfg.subpixel and 0 < i < len(results) - 1:
            angle += step * _parabola_offset(results[i - 1][0], score, results[i + 1][0])
        if cfg.subpixel:
            dx, dy = _peak_offset(res, ix, iy)
            x, y = x + dx, y + dy
        return _Candidate(score=score, x_px=x, y_px=y, angle_rad=angle, scale=cand.scale), score

    def locate(
        self,
        image: Image,
        templates: Sequence[RegistrationCrop],
        *,
        table_z_m: float = 0.0,
        min_score: float | None = None,
    ) -> Registration:
        """The registered frame's current pose, from the template of the closest height.

        Raises LocalizationError when the best correlation is below min_score (default
        config.min_score): the object is not in view.
        """
        cfg = self.config
        threshold = cfg.min_score if min_score is None else min_score
        cam = image.table_T_camera
        height_m = float(cam.position_m[2]) - table_z_m
        _check_positive(height_m, "camera height above the table")
        index = self.choose_template(templates, height_m)
        crop = templates[index]
        intr = image.intrinsics
        # Resample the image so one pixel covers the template's metres per pixel at the table.
        image_m_per_px = height_m / intr.fx_px
        factor = image_m_per_px / crop.m_per_px
        work_rgb = cv2.resize(image.rgb, None, fx=factor, fy=factor, interpolation=cv2.INTER_AREA)
        work = _prepare(np.asarray(work_rgb, dtype=np.uint8), cfg.channels, cfg.blur_sigma_px)
        tpl = _prepare(crop.rgb, cfg.channels, cfg.blur_sigma_px)
        if tpl.shape[0] != tpl.shape[1]:
            raise ConfigError(f"registration templates must be square, got {tpl.shape[:2]}")
        self._weights = None
        if cfg.suppress_static:
            # Only the object's own pixels (where the template shows it) that changed: the
            # table around it, unchanged or out of view now, would otherwise let a template
            # that is mostly table find the same table texture somewhere else.
            moving = _moving_weights(image, crop, table_z_m, cfg)
            own = _object_weights(crop)
            if moving is not None and own is not None:
                both = moving * own
                self._weights = both if float(both.mean()) >= 0.03 else own
            else:
                self._weights = moving if moving is not None else own
        if cfg.search == "exhaustive":
            best = self._exhaustive(work, tpl)
        else:
            refined = [self._refine(work, tpl, cand)[0] for cand in self._coarse(work, tpl)]
            best = max(refined, key=lambda cand: cand.score)
            if cfg.tie_margin > 0 and crop.rotational_symmetry == 1:
                colour_rgb = None
                if cfg.tie_criterion in ("colour", "residual"):
                    colour_rgb = (np.asarray(work_rgb, dtype=np.uint8), crop.rgb)
                best = self._break_tie(work, tpl, refined, best, colour_rgb)
        assert best is not None
        if best.score < threshold:
            raise LocalizationError(
                f"object not found: best registration score {best.score:.3f} is below "
                f"min_score {threshold} (template {index}, height {crop.height_m:.3f} m); "
                "is the object in the camera's view?"
            )
        # Working pixel -> full-resolution pixel (cv2.resize maps pixel centres this way).
        sx = work_rgb.shape[1] / image.rgb.shape[1]
        sy = work_rgb.shape[0] / image.rgb.shape[0]
        u_px = (best.x_px + 0.5) / sx - 0.5
        v_px = (best.y_px + 0.5) / sy - 0.5
        point = pixel_ray_table(cam, intr, u_px, v_px, table_z_m)
        raw_theta = _axis_yaw(cam, math.cos(best.angle_rad), math.sin(best.angle_rad))
        order = crop.rotational_symmetry
        theta: float | None
        if order == CONTINUOUS_SYMMETRY:
            rotation, theta = 0.0, None
        else:
            # Of the n equally good turns, the one nearest the camera's own x axis.
            rotation = math.remainder(best.angle_rad, 2 * math.pi / order)
            theta = _axis_yaw(cam, math.cos(rotation), math.sin(rotation))
        return Registration(
            x_m=float(point[0]),
            y_m=float(point[1]),
            theta_rad=theta,
            table_z_m=table_z_m,
            score=best.score,
            template_index=index,
            offset_px=(u_px - intr.cx_px, v_px - intr.cy_px),
            rotation_rad=rotation,
            scale=best.scale,
            symmetry_order=order,
            raw_theta_rad=raw_theta,
            camera_yaw_rad=_axis_yaw(cam, 1.0, 0.0),
        )


@dataclass(frozen=True, kw_only=True)
class SymmetryConfig:
    """Settings of detect_rotational_symmetry (defaults measured on the localization
    benchmark's objects)."""

    # The self-match counts if the rotated template scores at least this: masked NCC of
    # the whole disc when finding the rotation centre, then the worst wedge's NCC.
    min_score: float = 0.93
    sectors: int = 24
    # Orders tested for n-fold symmetry; continuous is tested on a grid of this step.
    max_order: int = 8
    continuous_step_deg: float = 15.0
    # Radius of the compared disc, as a fraction of the template side; the rotation centre
    # may sit up to search_fraction of the side away from the template centre.
    disc_fraction: float = 0.4
    search_fraction: float = 0.1
    blur_sigma_px: float = 1.0
    # Table texture does not turn with the object (a small object on a textured table looks
    # asymmetric), so a template found asymmetric is checked again with the pixels of the
    # table's colour flattened to one grey (only when the table fills most of it). The
    # table is taken to be the colour of the template's border ring when that is nearly
    # neutral (Lab chroma within table_max_chroma of grey); a pixel is table when its
    # chroma is within table_chroma_tol of the table's and its lightness inside the
    # border's range (widened by table_light_margin). flatten_table = False turns this off.
    flatten_table: bool = True
    table_max_chroma: float = 10.0
    table_chroma_tol: float = 6.0
    table_light_margin: float = 25.0

    def __post_init__(self) -> None:
        if not -1.0 <= self.min_score <= 1.0:
            raise ConfigError(f"min_score must be in [-1, 1], got {self.min_score}")
        if self.sectors < 1:
            raise ConfigError(f"sectors must be >= 1, got {self.sectors}")
        if self.max_order < 2:
            raise ConfigError(f"max_order must be >= 2, got {self.max_order}")
        if not 0.0 < self.continuous_step_deg <= 90.0:
            raise ConfigError(
                f"continuous_step_deg must be in (0, 90], got {self.continuous_step_deg}"
            )
        if not 0.05 <= self.disc_fraction <= 0.5:
            raise ConfigError(f"disc_fraction must be in [0.05, 0.5], got {self.disc_fraction}")
        if not 0.0 <= self.search_fraction <= 0.2:
            raise ConfigError(f"search_fraction must be in [0, 0.2], got {self.search_fraction}")
        if self.disc_fraction + self.search_fraction > 0.5:
            raise ConfigError("disc_fraction + search_fraction must be <= 0.5")
        _check_positive(self.blur_sigma_px, "blur_sigma_px")
        for name in ("table_max_chroma", "table_chroma_tol"):
            _check_positive(getattr(self, name), name)
        if self.table_light_margin < 0:
            raise ConfigError(f"table_light_margin must be >= 0, got {self.table_light_margin}")


@dataclass(frozen=True, kw_only=True)
class SymmetryEstimate:
    """A template's rotational symmetry and the rotation centre it was found about.

    order: 1 none, n >= 2 n-fold, CONTINUOUS_SYMMETRY (0) continuous. centre_offset_px is the
    rotation centre relative to the template centre (u right, v down, template pixels;
    (0, 0) when order is 1). scores_by_deg: the self-match score at each tested turn.
    """

    order: int
    centre_offset_px: tuple[float, float]
    scores_by_deg: dict[float, float]


def _self_match(
    gray: NDArray[np.float32], angle_deg: float, centre: tuple[float, float], cfg: SymmetryConfig
) -> tuple[float, tuple[float, float], NDArray[np.float64]]:
    """Best score of gray rotated by angle about centre against gray within a small window:
    (score, shift found, the rotation's 2x2 matrix)."""
    n = gray.shape[0]
    r = int(cfg.disc_fraction * n)
    w = max(1, int(cfg.search_fraction * n))
    mat = cv2.getRotationMatrix2D(centre, angle_deg, 1.0)
    rotated = cv2.warpAffine(gray, mat, (n, n), flags=cv2.INTER_LINEAR)
    ci = round((n - 1) / 2.0)
    patch = rotated[ci - r : ci + r + 1, ci - r : ci + r + 1]
    window = gray[ci - r - w : ci + r + w + 1, ci - r - w : ci + r + w + 1]
    res = cv2.matchTemplate(window, patch, cv2.TM_CCOEFF_NORMED, mask=_disc_mask(2 * r + 1))
    res = np.nan_to_num(res, nan=-1.0, posinf=-1.0, neginf=-1.0)
    _, score, _, loc = cv2.minMaxLoc(res)
    return float(score), (float(loc[0] - w), float(loc[1] - w)), np.asarray(mat[:, :2])


def _sector_match(
    gray: NDArray[np.float32], angle_deg: float, centre: tuple[float, float], cfg: SymmetryConfig
) -> float:
    """The worst, over cfg.sectors wedges of the disc, NCC of gray rotated by angle about
    centre against gray: a small asymmetric detail (a handle, a label's edge) spoils its own
    wedge even when it barely moves the NCC of the whole disc."""
    n = gray.shape[0]
    c0 = (n - 1) / 2.0
    mat = cv2.getRotationMatrix2D(centre, angle_deg, 1.0)
    rotated = cv2.warpAffine(gray, mat, (n, n), flags=cv2.INTER_LINEAR)
    yy, xx = np.mgrid[0:n, 0:n]
    inside = np.hypot(yy - c0, xx - c0) <= cfg.disc_fraction * n
    wedge = ((np.arctan2(yy - c0, xx - c0) + math.pi) * cfg.sectors / (2 * math.pi)).astype(int)
    worst = 1.0
    for k in range(cfg.sectors):
        m = inside & (wedge % cfg.sectors == k)
        a = gray[m] - gray[m].mean()
        b = rotated[m] - rotated[m].mean()
        std_a, std_b = float(a.std()), float(b.std())
        if min(std_a, std_b) < _FLAT_STD:
            # Nearly uniform: no pattern to correlate, so compare how much pattern there is.
            score = 1.0 if max(std_a, std_b) < 3.0 * _FLAT_STD else 0.0
        else:
            score = float(a @ b) / float(np.linalg.norm(a) * np.linalg.norm(b))
        worst = min(worst, score)
    return worst


_FLAT_STD = 2.0  # grey levels: a wedge this uniform has no pattern to compare


def _disc_mask(side: int) -> NDArray[np.uint8]:
    mask = np.zeros((side, side), dtype=np.uint8)
    c = (side - 1) // 2
    cv2.circle(mask, (c, c), c, 255, -1)
    return mask


_MIN_TABLE_FRACTION = 0.6  # of the compared disc, for flatten_table to apply
_SPECK_PX = 12  # smaller non-table blobs are table texture that missed the colour test
_BORDER_PX = 4  # width of the template's border ring that samples the table's colour


def _flatten_table(
    rgb: NDArray[np.uint8], gray: NDArray[np.float32], cfg: SymmetryConfig
) -> NDArray[np.float32]:
    """gray with the table's pixels (see SymmetryConfig.flatten_table) set to their mean;
    gray unchanged when the border is not a grey table or too little of either is left."""
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    lab = np.asarray(cv2.GaussianBlur(lab, (0, 0), cfg.blur_sigma_px), dtype=np.float32)
    n = lab.shape[0]
    ring = np.ones((n, n), dtype=bool)
    ring[_BORDER_PX:-_BORDER_PX, _BORDER_PX:-_BORDER_PX] = False
    # OpenCV's 8-bit Lab stores a and b offset by 128 (grey).
    a0, b0 = float(np.median(lab[..., 1][ring])), float(np.median(lab[..., 2][ring]))
    if math.hypot(a0 - 128.0, b0 - 128.0) > cfg.table_max_chroma:
        return gray
    near = np.hypot(lab[..., 1][ring] - a0, lab[..., 2][ring] - b0) < cfg.table_chroma_tol
    if np.count_nonzero(near) < 0.5 * np.count_nonzero(ring):
        return gray  # the border is mostly something else, so its colour is not the table's
    light_ring = lab[..., 0][ring][near]
    lo = float(np.percentile(light_ring, 2)) - cfg.table_light_margin
    hi = float(np.percentile(light_ring, 98)) + cfg.table_light_margin
    table = (np.hypot(lab[..., 1] - a0, lab[..., 2] - b0) < cfg.table_chroma_tol) & (
        (lab[..., 0] >= lo) & (lab[..., 0] <= hi)
    )
    # Drop specks of table texture that fall outside the colour test (components under
    # _SPECK_PX pixels). The object is not grown: a rim of textured table around it would
    # be as asymmetric as the table itself.
    count, labels, stats, _ = cv2.connectedComponentsWithStats(
        (~table).astype(np.uint8), connectivity=8
    )
    big = np.zeros(count, dtype=bool)
    big[1:] = np.asarray(stats)[1:, cv2.CC_STAT_AREA] >= _SPECK_PX
    table = ~big[np.asarray(labels)]
    c0 = (n - 1) / 2.0
    yy, xx = np.mgrid[0:n, 0:n]
    disc = np.hypot(yy - c0, xx - c0) <= cfg.disc_fraction * n
    frac_table = np.count_nonzero(table & disc) / np.count_nonzero(disc)
    # Only where the table fills most of the disc can its texture outweigh the object; a
    # large object keeps its own table-coloured details (a handle's hole, a grey label).
    if not _MIN_TABLE_FRACTION <= frac_table <= 0.99:
        return gray
    out = gray.copy()
    out[table] = float(gray[table].mean())
    return out


def detect_rotational_symmetry(
    rgb: NDArray[np.uint8], config: SymmetryConfig | None = None
) -> SymmetryEstimate:
    """The rotational symmetry of a square registration template (see the module docstring).

    Pass 1 rotates the template about its centre and lets the self-match slide a little, so
    a rotation centre off the template centre is found (rotating about the centre o when
    the pattern is symmetric about c shows up as a shift (I - R)(c - o)); pass 2 checks the
    orders again rotating about that one centre, so every turn must agree on it, and
    scores each turn by its worst wedge of the disc (see _sector_match). A template found
    asymmetric is checked once more with the table flattened (SymmetryConfig.flatten_table).
    """
    cfg = config or SymmetryConfig()
    if rgb.ndim != 3 or rgb.shape[0] != rgb.shape[1] or rgb.shape[0] < 16:
        raise ConfigError(f"need a square (N, N, 3) template with N >= 16, got {rgb.shape}")
    gray = _prepare(np.asarray(rgb, dtype=np.uint8), "gray", cfg.blur_sigma_px)
    estimate = _symmetry_of(gray, cfg)
    if estimate.order == 1 and cfg.flatten_table:
        flat = _flatten_table(np.asarray(rgb, dtype=np.uint8), gray, cfg)
        if flat is not gray:
            again = _symmetry_of(flat, cfg)
            if again.order != 1:
                return again
    return estimate


def _symmetry_of(gray: NDArray[np.float32], cfg: SymmetryConfig) -> SymmetryEstimate:
    """detect_rotational_symmetry on a prepared (N, N) grey template."""
    n = gray.shape[0]
    c0 = (n - 1) / 2.0
    order_angles = {
        order: [360.0 * k / order for k in range(1, order)] for order in range(2, cfg.max_order + 1)
    }
    steps = round(360.0 / cfg.continuous_step_deg)
    grid = [360.0 * k / steps for k in range(1, steps)]
    angles = sorted({round(a, 6) for a in grid + [a for v in order_angles.values() for a in v]})

    def orders_passing(scores: dict[float, float]) -> int:
        if all(scores[round(a, 6)] >= cfg.min_score for a in grid):
            return CONTINUOUS_SYMMETRY
        found = 1
        for order, turns in order_angles.items():
            if all(scores[round(a, 6)] >= cfg.min_score for a in turns):
                found = order  # the largest passing order (a 4-fold pattern is also 2-fold)
        return found

    first: dict[float, tuple[float, tuple[float, float], NDArray[np.float64]]] = {
        a: _self_match(gray, a, (c0, c0), cfg) for a in angles
    }
    order = orders_passing({a: v[0] for a, v in first.items()})
    if order == 1:
        return SymmetryEstimate(
            order=1, centre_offset_px=(0.0, 0.0), scores_by_deg={a: v[0] for a, v in first.items()}
        )
    # Least-squares rotation centre from the shifts of the turns that matched.
    used = [a for a in angles if first[a][0] >= cfg.min_score]
    if order != CONTINUOUS_SYMMETRY:
        used = [a for a in used if a in {round(t, 6) for t in order_angles[order]}]
    rows = np.vstack([np.eye(2) - first[a][2] for a in used])
    rhs = np.concatenate([np.asarray(first[a][1]) for a in used])
    offset = np.linalg.lstsq(rows, rhs, rcond=None)[0]
    centre = (c0 + float(offset[0]), c0 + float(offset[1]))
    second = {a: _sector_match(gray, a, centre, cfg) for a in angles}
    order = orders_passing(second)
    if order == 1:
        return SymmetryEstimate(order=1, centre_offset_px=(0.0, 0.0), scores_by_deg=second)
    return SymmetryEstimate(
        order=order,
        centre_offset_px=(float(offset[0]), float(offset[1])),
        scores_by_deg=second,
    )


def confirm_symmetry(
    order: int, crop: RegistrationCrop, config: SymmetryConfig | None = None
) -> int:
    """order if crop (another template of the same object) is symmetric under it too, else 1.

    The lowest template sees the most detail, so it decides the symmetry; but it may show
    only a symmetric part of a large object (a mug's rim without its handle), so the
    template the robot servos with must agree: continuous, or a multiple of order.
    """
    if order == 1:
        return 1
    seen = detect_rotational_symmetry(crop.rgb, config).order
    if seen == CONTINUOUS_SYMMETRY or (order != CONTINUOUS_SYMMETRY and seen % order == 0):
        return order
    return 1


# A secant gain outside this range (texture far above the table, or a tiny move) is noise.
_CENTRING_GAIN_RANGE = (0.8, 3.0)


def centre_on_symmetry(
    crop: RegistrationCrop,
    crop_at: Callable[[float, float], RegistrationCrop],
    *,
    x_m: float,
    y_m: float,
    max_moves: int = 4,
    tolerance_px: float = 0.5,
    config: SymmetryConfig | None = None,
) -> tuple[float, float, int]:
    """Where a symmetric object's templates should be centred: (x, y, order).

    crop was taken with the camera straight over (x_m, y_m); crop_at(x, y) takes another
    from straight over (x, y) at the same height. An asymmetric crop returns (x_m, y_m, 1)
    without moving. Otherwise the camera steps onto the rotation centre (found in template
    pixels at the table plane; texture above the table shifts less than the camera moves,
    so each step is divided by a gain learned from the previous one) until it is within
    tolerance_px; if the symmetry does not survive the centring, (x_m, y_m, 1).
    """
    estimate = detect_rotational_symmetry(crop.rgb, config)
    if estimate.order == 1:
        return x_m, y_m, 1
    xy = np.array([x_m, y_m])
    gain = 1.0
    prev: tuple[FloatArray, FloatArray] | None = None
    for _ in range(max_moves):
        du, dv = estimate.centre_offset_px
        if math.hypot(du, dv) <= tolerance_px:
            break
        offset = crop.table_T_camera.rotation @ np.array([du, dv, 0.0]) * crop.m_per_px
        offset_xy = np.asarray(offset[:2], dtype=np.float64)
        if prev is not None:
            moved = xy - prev[0]
            dist2 = float(moved @ moved)
            if dist2 > 1e-8:
                measured = float((prev[1] - offset_xy) @ moved) / dist2
                if _CENTRING_GAIN_RANGE[0] <= measured <= _CENTRING_GAIN_RANGE[1]:
                    gain = measured
        prev = (xy.copy(), offset_xy)
        xy = xy + offset_xy / gain
        crop = crop_at(float(xy[0]), float(xy[1]))
        estimate = detect_rotational_symmetry(crop.rgb, config)
        if estimate.order == 1:
            return x_m, y_m, 1
    return float(xy[0]), float(xy[1]), estimate.order


def texture_height_m(
    templates: Sequence[RegistrationCrop],
    index: int,
    *,
    max_fraction: float = 0.85,
    steps: int = 80,
    blur_sigma_px: float = 0.7,
) -> float | None:
    """Height above the table of the texture template `index` mostly shows, or None.

    Two templates taken straight over the same point from different heights see a feature at
    height z scaled by (h_a - z) / (h_b - z) relative to each other, so the scale that best
    maps template a into its neighbour b gives z. Servoing uses it to turn image offsets
    (converted at the table plane) into motion of the object's visible surface. None when
    there is no neighbour or the match is poor.
    """
    if not 0 <= index < len(templates):
        raise ConfigError(f"template index {index} is outside 0..{len(templates) - 1}")
    a = templates[index]
    others = [i for i in range(len(templates)) if abs(templates[i].height_m - a.height_m) > 0.02]
    if not others:
        return None
    # The closest other height: the two views differ least apart from scale.
    j = min(others, key=lambda i: abs(templates[i].height_m - a.height_m))
    b = templates[j]
    h_a, h_b = a.height_m, b.height_m
    ratio = (h_b * a.m_per_px) / (h_a * b.m_per_px)  # 1 for ideal m_per_px = k * height
    gray_a = _prepare(a.rgb, "gray", blur_sigma_px)
    gray_b = _prepare(b.rgb, "gray", blur_sigma_px)
    # Compare the smaller view inside the larger one: shrink the template of the lower camera.
    low, high, h_low, h_high, c = (
        (gray_a, gray_b, h_a, h_b, ratio) if h_a < h_b else (gray_b, gray_a, h_b, h_a, 1.0 / ratio)
    )
    z_grid = np.linspace(-0.02, max_fraction * h_low, steps)
    scores = np.full(steps, -1.0)
    for k, z in enumerate(z_grid):
        s = c * (h_low - z) / (h_high - z)
        side = round(low.shape[0] * s)
        if side < 9 or side > high.shape[0]:
            continue
        small = cv2.resize(low, (side, side), interpolation=cv2.INTER_AREA)
        res = cv2.matchTemplate(high, small, cv2.TM_CCOEFF_NORMED)
        scores[k] = float(res.max())
    best = int(np.argmax(scores))
    if scores[best] < 0.5:
        return None
    z_best = float(z_grid[best])
    if 0 < best < steps - 1:
        dz = float(z_grid[1] - z_grid[0])
        z_best += dz * _parabola_offset(scores[best - 1], scores[best], scores[best + 1])
    return z_best
