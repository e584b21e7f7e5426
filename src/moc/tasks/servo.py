"""Visual servoing: bring the wrist camera back over an object's registered frame.

Each iteration moves the camera straight over the current estimate at the chosen
template's height, aligned with the estimated registered x axis (so the image matches the
template unrotated), captures, and localizes with moc.perception.registration. The loop
stops when the correction is below tolerance.

Pixel offsets are turned into metres at the table plane, but the texture the template
matches may sit higher up (the top of a mug), where an image offset means less table
motion. The loop therefore learns this gain from its own motion (a secant estimate: how far
the measured offset changed per metre the camera moved) and divides it out; at convergence
the camera is straight over the registered origin, where the gain no longer matters.

Symmetric templates (RegistrationCrop.rotational_symmetry) give yaw modulo 360/n: the loop
turns the camera only to the nearest equivalent yaw, and for continuous symmetry not at all
(ServoResult.yaw_defined is False).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from moc.errors import ConfigError, LocalizationError
from moc.geometry import FloatArray, Pose, crane_pose
from moc.model import CONTINUOUS_SYMMETRY, RegistrationCrop
from moc.perception.registration import (
    Localizer,
    Registration,
    RegistrationConfig,
    SearchPrior,
    centre_on_symmetry,
    confirm_symmetry,
    make_registration_crop,
    pixel_ray_table,
    planar_pose,
    servo_template,
    texture_height_m,
)
from moc.robot import Robot
from moc.tasks.heights import camera_above_hand_m
from moc.types import Image

# Limits of the learned gain (image offset at the table per metre of real offset): 1 for
# texture on the table, larger for texture above it; outside this range a secant estimate
# is noise (for example when the camera barely moved).
_GAIN_MIN = 0.8
_GAIN_MAX = 3.0
# The camera must move at least this far between two views for a secant gain estimate.
_GAIN_MIN_MOVE_M = 0.004


@dataclass(frozen=True, kw_only=True)
class ServoResult:
    """Outcome of servo_to_object: the final estimate of the registered frame and its history."""

    table_T_object: Pose  # registered frame now, in the table frame
    registration: Registration  # the last localization
    iterations: int  # capture + localize cycles
    converged: bool
    residuals_m: tuple[float, ...]  # position correction per iteration
    residuals_rad: tuple[float, ...]  # yaw correction per iteration
    estimates: tuple[Pose, ...]  # the registered-frame estimate after each iteration
    robot_time_s: float  # robot clock time spent in this servo
    table_T_hand: Pose  # hand pose at the last capture
    # The template's rotational symmetry: yaw is known modulo 2π/order; for
    # CONTINUOUS_SYMMETRY it is undefined and table_T_object carries the last camera's yaw.
    symmetry_order: int = 1

    @property
    def yaw_defined(self) -> bool:
        """False when the template is continuously symmetric (any yaw is equally right)."""
        return self.symmetry_order != CONTINUOUS_SYMMETRY


def hand_pose_for_camera(
    hand_T_camera: Pose,
    *,
    x_m: float,
    y_m: float,
    camera_z_m: float,
    camera_x_yaw_rad: float,
) -> Pose:
    """Crane hand pose that puts the camera straight over (x, y) at camera_z, its image x
    axis at camera_x_yaw in the table (hand_camera = hand_T_camera)."""
    cam_in_hand_yaw = math.atan2(
        float(hand_T_camera.rotation[1, 0]), float(hand_T_camera.rotation[0, 0])
    )
    # For a crane hand (z down) the hand-frame yaw of the camera x axis flips sign in the table.
    hand_yaw = math.remainder(camera_x_yaw_rad + cam_in_hand_yaw, 2.0 * math.pi)
    probe = crane_pose(0.0, 0.0, 0.0, hand_yaw)
    offset = probe.rotation @ hand_T_camera.position_m
    return crane_pose(x_m - offset[0], y_m - offset[1], camera_z_m - offset[2], hand_yaw)


def _look(
    robot: Robot,
    hand_T_camera: Pose,
    x_m: float,
    y_m: float,
    camera_z_m: float,
    camera_x_yaw_rad: float,
) -> Image:
    robot.move_hand(
        hand_pose_for_camera(
            hand_T_camera,
            x_m=x_m,
            y_m=y_m,
            camera_z_m=camera_z_m,
            camera_x_yaw_rad=camera_x_yaw_rad,
        )
    )
    return robot.camera()


def capture_registration_crops(
    robot: Robot,
    hand_T_camera: Pose,
    *,
    x_m: float,
    y_m: float,
    camera_heights_m: Sequence[float],
    camera_x_yaw_rad: float,
    table_z_m: float = 0.0,
    detect_symmetry: bool = True,
) -> list[RegistrationCrop]:
    """Registration crops with the camera straight over (x, y) at each camera height.

    Magnification comes from the intrinsics and the camera height (no calibration); the
    scan's own registration phase uses its calibrated magnification instead. With
    detect_symmetry the first listed height's template decides the object's rotational
    symmetry (see moc.perception.registration.centre_on_symmetry) and the template to servo
    with must agree (confirm_symmetry): a symmetric object's crops are retaken centred on
    its rotation centre and all record that order.
    """
    if not camera_heights_m:
        raise ConfigError("need at least one camera height for registration crops")

    def capture(x: float, y: float) -> list[RegistrationCrop]:
        return [
            make_registration_crop(
                _look(robot, hand_T_camera, x, y, camera_z_m, camera_x_yaw_rad),
                table_z_m=table_z_m,
            )
            for camera_z_m in camera_heights_m
        ]

    crops = capture(x_m, y_m)
    if not detect_symmetry:
        return crops
    x_c, y_c, order = centre_on_symmetry(
        crops[0],
        lambda x, y: make_registration_crop(
            _look(robot, hand_T_camera, x, y, camera_heights_m[0], camera_x_yaw_rad),
            table_z_m=table_z_m,
        ),
        x_m=x_m,
        y_m=y_m,
    )
    if order == 1:
        return crops
    if (x_c, y_c) != (x_m, y_m):
        crops = capture(x_c, y_c)
    order = confirm_symmetry(order, crops[servo_template(crops)])
    if order == 1:
        return crops
    return [dataclasses.replace(crop, rotational_symmetry=order) for crop in crops]


def servo_to_object(
    robot: Robot,
    templates: Sequence[RegistrationCrop],
    *,
    start_xy_m: tuple[float, float],
    yaw_rad: float,
    height_m: float,
    max_iterations: int = 5,
    tolerance_m: float = 0.001,
    tolerance_rad: float = math.radians(1.0),
    table_z_m: float = 0.0,
    localizer: Localizer | None = None,
    first_min_score: float = 0.25,
    max_start_offset_m: float = 0.08,
    track_radius_m: float = 0.03,
    object_masks: Sequence[NDArray[np.float32] | None] | None = None,
) -> ServoResult:
    """Servo the camera onto a registered object starting near start_xy_m.

    height_m selects the template (closest camera height above the table); the camera is
    flown at that template's exact height. yaw_rad is the hand yaw of the first view. The
    first move puts the *hand* over start_xy_m, and hand_T_camera is read off the first
    image, so the loop works on any Robot; if that view finds the object only weakly or not
    at all, a second look puts the camera itself over start_xy_m (see _first_fix). A first
    fix farther than max_start_offset_m from start_xy_m (where the object was detected) is
    not believed: it is a false match elsewhere, and following it would fly the hand away;
    later views search within track_radius_m of the last estimate. LocalizationError: not
    seen (or too far off); UnreachableError: a view out of reach. Yaw is modulo symmetry.
    """
    _check_servo(max_iterations, tolerance_m, tolerance_rad, max_start_offset_m)
    loc, index = _localizer_for(localizer or Localizer(), templates, height_m, object_masks)
    template = templates[index]
    camera_z_m = table_z_m + template.height_m
    start_time_s = robot.clock.now_s
    chosen = [template]
    image, hand, hand_T_camera = _first_view(robot, start_xy_m, yaw_rad, camera_z_m)
    residuals_m: list[float] = []
    residuals_rad: list[float] = []
    estimates: list[Pose] = []  # the object's pose after each view; the last is the answer
    gain = _scan_gain(templates, index)  # until the camera has moved (then: secant)
    previous: tuple[FloatArray, FloatArray] | None = None  # the last view's centre, offset
    converged, iterations = False, 0
    # The first view may see a tall object far off-centre, in strong perspective: accept a
    # weaker match there as a coarse fix; every later (centred) view must pass the full
    # threshold, so a wrong first fix still ends in LocalizationError, not a bad pose.
    reg, image = _first_fix(
        robot, loc, chosen, image, hand_T_camera=hand_T_camera,
        start_xy_m=start_xy_m, camera_z_m=camera_z_m, table_z_m=table_z_m,
        min_score=first_min_score, max_start_offset_m=max_start_offset_m,
    )  # fmt: skip
    hand = robot.hand_pose()
    for iterations in range(1, max_iterations + 1):
        if iterations > 1:
            reg = _tracked(loc, image, chosen, table_z_m, estimates[-1], track_radius_m * gain)
        step = _step(reg, image, table_z_m, gain, previous)
        gain, new_xy, new_theta = step.gain, step.xy_m, step.theta_rad
        step_m, step_rad = step.step_m, step.step_rad
        residuals_m.append(step_m)
        residuals_rad.append(step_rad)
        estimates.append(planar_pose(float(new_xy[0]), float(new_xy[1]), table_z_m, new_theta))
        previous = (step.centre, step.offset)
        if step_m <= tolerance_m and step_rad <= tolerance_rad:
            converged = True
            break
        if iterations == max_iterations:
            break
        image, hand = _look_from(robot, hand_T_camera, new_xy, camera_z_m, new_theta)
    assert estimates
    return ServoResult(
        table_T_object=estimates[-1],
        registration=reg,
        iterations=iterations,
        converged=converged,
        residuals_m=tuple(residuals_m),
        residuals_rad=tuple(residuals_rad),
        estimates=tuple(estimates),
        robot_time_s=robot.clock.now_s - start_time_s,
        table_T_hand=hand,
        symmetry_order=template.rotational_symmetry,
    )


def _localizer_for(
    loc: Localizer,
    templates: Sequence[RegistrationCrop],
    height_m: float,
    object_masks: Sequence[NDArray[np.float32] | None] | None,
) -> tuple[Localizer, int]:
    """The template for height_m and a localizer that matches its object pixels, if known."""
    index = loc.choose_template(templates, height_m)
    if object_masks is None:
        return loc, index
    if len(object_masks) != len(templates):
        raise ConfigError(f"{len(object_masks)} object masks for {len(templates)} templates")
    return _Masked(loc.config, object_masks[index]), index


class _Masked(Localizer):
    """A localizer that matches only the object's pixels of the one template it is given."""

    def __init__(self, config: RegistrationConfig, mask: NDArray[np.float32] | None) -> None:
        super().__init__(config)
        self.mask = mask

    def locate(  # type: ignore[override]
        self, image: Image, templates: Sequence[RegistrationCrop], **kwargs: Any
    ) -> Registration:
        """Localizer.locate with this mask for every template given."""
        return super().locate(image, templates, object_masks=[self.mask] * len(templates), **kwargs)


def _tracked(
    loc: Localizer,
    image: Image,
    chosen: Sequence[RegistrationCrop],
    table_z_m: float,
    last: Pose,
    radius_m: float,
) -> Registration:
    """The object in a view taken over the last estimate, searched only near it.

    radius_m is the caller's radius times the parallax gain: a tall object's apparent offset
    is gain times its true one. A match farther off is what moves with the camera (the
    arm's shadow). The turn stays free: the first, off-centre view may have taken a
    near-symmetric object's other turn, which the centred views' tie-breaks put right.
    """
    prior = SearchPrior(
        xy_m=(float(last.position_m[0]), float(last.position_m[1])), radius_m=radius_m
    )
    return loc.locate(image, chosen, table_z_m=table_z_m, prior=prior)


@dataclass(frozen=True, kw_only=True)
class _Step:
    """What one view says: where its optical axis meets the table (centre) and the object's
    offset from there, the gain, the new estimate and the size of the correction."""

    centre: FloatArray
    offset: FloatArray
    gain: float
    xy_m: FloatArray
    theta_rad: float
    step_m: float
    step_rad: float


def _step(
    reg: Registration,
    image: Image,
    table_z_m: float,
    gain: float,
    previous: tuple[FloatArray, FloatArray] | None,
) -> _Step:
    """The estimate from one view's registration (the gain re-measured against the previous
    view's centre and offset, when there was one)."""
    intr = image.intrinsics
    centre = pixel_ray_table(image.table_T_camera, intr, intr.cx_px, intr.cy_px, table_z_m)[:2]
    offset = np.array([reg.x_m, reg.y_m]) - centre
    if previous is not None:
        gain = _secant_gain(gain, centre - previous[0], previous[1] - offset)
    # Continuous symmetry: no yaw to servo to, so the camera keeps its own.
    theta = reg.theta_rad if reg.theta_rad is not None else reg.camera_yaw_rad
    # The correction relative to where the camera looks now (after the first iteration that
    # is the previous estimate): the position step and the template's image rotation.
    return _Step(
        centre=centre,
        offset=offset,
        gain=gain,
        xy_m=centre + offset / gain,
        theta_rad=theta,
        step_m=float(np.linalg.norm(offset / gain)),
        step_rad=abs(reg.rotation_rad),
    )


def _look_from(
    robot: Robot, hand_T_camera: Pose, xy_m: FloatArray, camera_z_m: float, yaw_rad: float
) -> tuple[Image, Pose]:
    """Fly the camera over xy_m at camera_z_m with its x axis at yaw_rad; image and hand."""
    robot.move_hand(
        hand_pose_for_camera(
            hand_T_camera,
            x_m=float(xy_m[0]),
            y_m=float(xy_m[1]),
            camera_z_m=camera_z_m,
            camera_x_yaw_rad=yaw_rad,
        )
    )
    return robot.camera(), robot.hand_pose()


def _check_servo(
    max_iterations: int, tolerance_m: float, tolerance_rad: float, max_start_offset_m: float
) -> None:
    """ConfigError naming the first of servo_to_object's settings out of range."""
    if max_iterations < 1:
        raise ConfigError(f"max_iterations must be >= 1, got {max_iterations}")
    if tolerance_m <= 0 or tolerance_rad <= 0:
        raise ConfigError("tolerance_m and tolerance_rad must be > 0")
    if max_start_offset_m <= 0:
        raise ConfigError(f"max_start_offset_m must be > 0, got {max_start_offset_m}")


def _first_view(
    robot: Robot, start_xy_m: tuple[float, float], yaw_rad: float, camera_z_m: float
) -> tuple[Image, Pose, Pose]:
    """The first view over start_xy_m: its image, the hand pose, and hand_T_camera read off it.

    The hand goes over the start point at the height that puts the camera at camera_z_m by
    the robot's nominal camera mount (a first guess only; a crane pose keeps the camera
    level); the real offset is read off the image and the height corrected if needed.
    """
    hand_z_m = camera_z_m - camera_above_hand_m(robot)
    robot.move_hand(crane_pose(start_xy_m[0], start_xy_m[1], hand_z_m, yaw_rad))
    image = robot.camera()
    hand = robot.hand_pose()
    hand_T_camera = hand.inverse() @ image.table_T_camera
    dz = camera_z_m - float(image.table_T_camera.position_m[2])
    if abs(dz) > 0.003:
        # Fix the height before the first measurement so the scale matches the template.
        robot.move_hand(crane_pose(start_xy_m[0], start_xy_m[1], hand_z_m + dz, yaw_rad))
        image = robot.camera()
        hand = robot.hand_pose()
    return image, hand, hand_T_camera


def _scan_gain(templates: Sequence[RegistrationCrop], index: int) -> float:
    """The first guess of the gain, from the scan itself (the texture's height from two
    templates): 1 for texture on the table."""
    template = templates[index]
    z_texture_m = texture_height_m(templates, index)
    if z_texture_m is None or z_texture_m >= template.height_m:
        return 1.0
    return float(np.clip(template.height_m / (template.height_m - z_texture_m), 1.0, _GAIN_MAX))


def _secant_gain(gain: float, moved: FloatArray, offset_change: FloatArray) -> float:
    """The gain measured from how the offset changed as the camera moved (a secant), when
    the camera moved far enough and the measurement is plausible; else gain as it was."""
    dist2 = float(moved @ moved)
    if dist2 <= _GAIN_MIN_MOVE_M**2:
        return gain
    measured = float(offset_change @ moved) / dist2
    return measured if _GAIN_MIN <= measured <= _GAIN_MAX else gain


def _first_fix(
    robot: Robot,
    loc: Localizer,
    templates: Sequence[RegistrationCrop],
    image: Image,
    *,
    hand_T_camera: Pose,
    start_xy_m: tuple[float, float],
    camera_z_m: float,
    table_z_m: float,
    min_score: float,
    max_start_offset_m: float,
) -> tuple[Registration, Image]:
    """The first localization and the image it came from.

    The first view has the hand, not the camera, over the start point, so a small object
    may sit near the image border, seen from the side. If that view gives no match, only
    a weak one (below the localizer's full threshold, where a false match on table texture
    can win) or one farther than max_start_offset_m from the start point, look again with
    the camera straight over the start point and keep the better of the plausible ones.
    """

    def offset_m(reg: Registration) -> float:
        return math.hypot(reg.x_m - start_xy_m[0], reg.y_m - start_xy_m[1])

    first_error: LocalizationError | None = None
    reg: Registration | None = None
    # Only near the start point: a match farther off is not believed anyway, and searched
    # for over the whole view a busy table's pattern (a cloth's print) outscores the object
    # where it was detected.
    near = SearchPrior(xy_m=start_xy_m, radius_m=max_start_offset_m)
    try:
        reg = loc.locate(image, templates, table_z_m=table_z_m, min_score=min_score, prior=near)
    except LocalizationError as exc:
        first_error = exc
    if (
        reg is not None
        and reg.score >= loc.config.min_score
        and offset_m(reg) <= max_start_offset_m
    ):
        return reg, image
    x_axis = image.table_T_camera.rotation[:, 0]
    robot.move_hand(
        hand_pose_for_camera(
            hand_T_camera,
            x_m=start_xy_m[0],
            y_m=start_xy_m[1],
            camera_z_m=camera_z_m,
            camera_x_yaw_rad=math.atan2(float(x_axis[1]), float(x_axis[0])),
        )
    )
    centred = robot.camera()
    again: Registration | None = None
    try:
        again = loc.locate(centred, templates, table_z_m=table_z_m, min_score=min_score, prior=near)
    except LocalizationError as exc:
        if reg is None:
            raise LocalizationError(
                f"object not found near the start point ({start_xy_m[0]:.3f}, "
                f"{start_xy_m[1]:.3f}) m, within max_start_offset_m = {max_start_offset_m} m: "
                f"{first_error or exc}"
            ) from None
    looks = [(r, view) for r, view in ((reg, image), (again, centred)) if r is not None]
    plausible = [(r, view) for r, view in looks if offset_m(r) <= max_start_offset_m]
    if not plausible:
        nearest = min(offset_m(r) for r, _ in looks)
        raise LocalizationError(
            f"object not found near the start point ({start_xy_m[0]:.3f}, "
            f"{start_xy_m[1]:.3f}) m: the best matches lie {nearest:.3f} m away, more than "
            f"max_start_offset_m = {max_start_offset_m} m"
        )
    best, view = max(plausible, key=lambda item: item[0].score)
    return best, view
