"""One scan in progress (_Scanner): each phase's robot motions and what it keeps of them.

run_scan (moc.scan.basic) calls the phases in order (measure: the phases after locate, in
the plan's order); _PhaseClock charges their time.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from moc.errors import (
    ConfigError,
    MocError,
    MultipleObjectsError,
    NoObjectError,
    ObjectTouchesBorderError,
    UnreachableError,
)
from moc.geometry import Pose, crane_pose
from moc.model import BoundingBox, Crop, RegistrationCrop
from moc.perception.change import appeared_box, changed_mask
from moc.perception.proposals import (
    border_sides,
    calibrate_reference_level,
    merged_if_one_cluster,
    single_object,
)
from moc.perception.registration import (
    centre_on_symmetry,
    confirm_symmetry,
    make_registration_crop,
    pixel_ray_table,
    servo_template,
)
from moc.robot.calibrated import calibrated
from moc.robot.interface import Operator, Robot
from moc.scan.calibration import Calibration
from moc.scan.camera_calibration import camera_centred_hand_pose, hand_T_camera_of
from moc.scan.data import PhaseTimes, ProgressCallback, ScanConfig
from moc.scan.plan import CropView, plan_crop_views, plan_raster_lines
from moc.scan.reach import sweep_line
from moc.scan.self_calibration import load_or_calibrate
from moc.types import Image, RangeSample


@dataclass(frozen=True, kw_only=True, eq=False)
class Measurements:
    """What a plan's phases after locate measured: crops, templates and the IR raster."""

    crops: tuple[Crop, ...]
    crop_fallbacks: int
    registration: tuple[RegistrationCrop, ...]
    raster_samples: tuple[RangeSample, ...] = ()
    raster_points_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    object_top_z_m: float | None = None

    @classmethod
    def of(
        cls,
        crops: tuple[tuple[Crop, ...], int],
        registration: tuple[RegistrationCrop, ...],
        raster: tuple[tuple[RangeSample, ...], NDArray[np.float64], float] | None = None,
        *,
        object_top_z_m: float | None = None,
    ) -> Measurements:
        """From what the phases return: (crops, fallbacks), templates, (samples, points, top);
        without a raster, the top measured otherwise (object_top_z_m)."""
        if raster is None:
            return cls(
                crops=crops[0],
                crop_fallbacks=crops[1],
                registration=registration,
                object_top_z_m=object_top_z_m,
            )
        return cls(
            crops=crops[0],
            crop_fallbacks=crops[1],
            registration=registration,
            raster_samples=raster[0],
            raster_points_m=raster[1],
            object_top_z_m=raster[2],
        )


class _PhaseClock:
    """Charges robot and human time to named phases and remembers what each phase took."""

    def __init__(self, robot: Robot, operator: Operator) -> None:
        self._robot = robot
        self._operator = operator
        self.phases: dict[str, PhaseTimes] = {}
        self._name: str | None = None
        self._start = (0.0, 0.0)

    def start(self, name: str) -> None:
        self.stop()
        self._name = name
        self._robot.clock.set_phase(name)
        self._operator.clock.set_phase(name)
        self._start = (self._robot.clock.now_s, self._operator.clock.now_s)

    def stop(self) -> None:
        if self._name is None:
            return
        before = self.phases.get(self._name, PhaseTimes())
        self.phases[self._name] = PhaseTimes(
            robot_time_s=before.robot_time_s + self._robot.clock.now_s - self._start[0],
            human_time_s=before.human_time_s + self._operator.clock.now_s - self._start[1],
        )
        self._name = None


def project_to_image(image: Image, point_table_m: NDArray[np.float64]) -> tuple[float, float]:
    """Pixel (u, v) of a table-frame point in an image."""
    p_cam = image.table_T_camera.inverse().transform_point(point_table_m)
    if p_cam[2] <= 1e-6:
        raise ConfigError("the point is behind the camera")
    k = image.intrinsics
    return (
        k.fx_px * float(p_cam[0]) / float(p_cam[2]) + k.cx_px,
        k.fy_px * float(p_cam[1]) / float(p_cam[2]) + k.cy_px,
    )


def _box_centre_xy(image: Image, box: BoundingBox, plane_z_m: float) -> NDArray[np.float64]:
    u = box.x_px + box.width_px / 2.0 - 0.5
    v = box.y_px + box.height_px / 2.0 - 0.5
    return pixel_ray_table(image.table_T_camera, image.intrinsics, u, v, plane_z_m)[:2]


def _table_slide_px(before: Image, after: Image, table_z_m: float) -> tuple[float, float]:
    """How far (u, v px) the table moved in the image from before to after (camera straight
    down at one height and yaw): a table point under before's centre, seen in both."""
    k = before.intrinsics
    point = pixel_ray_table(before.table_T_camera, k, k.cx_px, k.cy_px, table_z_m)
    u0, v0 = project_to_image(before, point)
    u1, v1 = project_to_image(after, point)
    return u1 - u0, v1 - v0


# A proposal and what appeared agree on the object when their boxes overlap this much.
_AGREE_IOU = 0.5


def _box_iou(a: BoundingBox, b: BoundingBox) -> float:
    """Intersection over union of two boxes."""
    w = min(a.x_px + a.width_px, b.x_px + b.width_px) - max(a.x_px, b.x_px)
    h = min(a.y_px + a.height_px, b.y_px + b.height_px) - max(a.y_px, b.y_px)
    inter = max(0, w) * max(0, h)
    union = a.width_px * a.height_px + b.width_px * b.height_px - inter
    return inter / union if union > 0 else 0.0


def _crop(image: Image, box: BoundingBox) -> tuple[NDArray[np.uint8], BoundingBox]:
    """The image inside box, clipped to the image; the clipped box."""
    h, w = image.rgb.shape[:2]
    x0, y0 = max(0, box.x_px), max(0, box.y_px)
    x1, y1 = min(w, box.x_px + box.width_px), min(h, box.y_px + box.height_px)
    if x1 - x0 < 1 or y1 - y0 < 1:
        raise ConfigError(f"crop box {box} lies outside the {w}x{h} image")
    clipped = BoundingBox(x_px=x0, y_px=y0, width_px=x1 - x0, height_px=y1 - y0)
    return np.ascontiguousarray(image.rgb[y0:y1, x0:x1]), clipped


class _Scanner:
    """One scan in progress: the robot, its operator, the calibration and the phase clock."""

    def __init__(
        self,
        robot: Robot,
        operator: Operator,
        config: ScanConfig,
        seed: int,
        progress: ProgressCallback | None,
    ) -> None:
        self.robot = robot
        self.operator = operator
        self.config = config
        self.rng = np.random.default_rng([seed, 4])
        self.progress = progress
        self.clock = _PhaseClock(robot, operator)
        self.hand_T_camera = Pose()
        self.calibration: Calibration | None = None
        self.reference_level: float | None = None
        # The scan spot seen empty from the locate height, just before the object was put
        # there: what appeared since is the object, on any table (moc.perception.change).
        self.bare_spot: Image | None = None
        self.appeared: BoundingBox | None = None  # what appeared there, seen from its pose
        # The calibration is cached under this name: one per physical robot.
        self.robot_id = config.robot_id or robot.identity

    def _report(self, phase: str, done: int, total: int) -> None:
        if self.progress is not None:
            self.progress(phase, done, total)

    @property
    def cal(self) -> Calibration:
        assert self.calibration is not None
        return self.calibration

    def camera_pose(self, x_m: float, y_m: float, camera_height_m: float, yaw_rad: float) -> Pose:
        return camera_centred_hand_pose(
            self.robot,
            x_m,
            y_m,
            self.cal.table_z_m + camera_height_m,
            yaw_rad,
            self.hand_T_camera,
        )

    def look(self, x_m: float, y_m: float, camera_height_m: float, yaw_rad: float) -> Image:
        self.robot.move_hand(self.camera_pose(x_m, y_m, camera_height_m, yaw_rad))
        return self.robot.camera()

    def measure(self, centre_xy_m: tuple[float, float], radius_m: float) -> Measurements:
        """moc's plan after locate: crops, the object's top (a fast IR cross), registration
        clear of that top, then (basic scans) the raster."""
        crops = self.crops(centre_xy_m, radius_m)
        # The lowest registration view puts the fingertips ~15 cm over the table: a tall
        # object's top is higher, and the hand would push it over before its templates and
        # height map were taken. The IR cross measures the top first (minimal scans too).
        self.clock.start("registration")
        coarse, top_z = self.coarse_top(centre_xy_m, self.hand_T_range())
        registration = self.registration(centre_xy_m, top_z_m=top_z)
        if self.config.kind != "basic":
            return Measurements.of(crops, registration, object_top_z_m=top_z)
        return Measurements.of(crops, registration, self.raster(centre_xy_m, (coarse, top_z)))

    # ------------------------------------------------------------------ phases
    def calibrate(self) -> bool:
        self.clock.start("calibration")
        cfg = self.config
        self.calibration, measured = load_or_calibrate(
            self.robot,
            robot_id=self.robot_id,
            cache_dir=cfg.calibration_cache_dir,
            config=cfg.calibration,
            progress=self.progress,
            operator=self.operator,
        )
        # The rest of the scan sees through the calibrated camera (when there is one).
        self.robot = calibrated(self.robot, self.calibration.camera)
        self.hand_T_camera = hand_T_camera_of(self.robot)
        # The proposals' reference level: what the bare table looks like from the crop and
        # locate heights (re-measured every scan: cheap, and the table may have changed).
        cx, cy = cfg.calibration.centre_xy_m
        first = self.look(cx, cy, cfg.crops.camera_height_m, 0.0)
        bare = [first.rgb]
        if cfg.locate_camera_height_m != cfg.crops.camera_height_m:
            bare.append(self.look(cx, cy, cfg.locate_camera_height_m, 0.0).rgb)
        # The robot's own fingers are no table texture: left out (one mask for every view).
        self.reference_level = calibrate_reference_level(bare, valid_mask=first.valid_mask)
        return measured

    def place(self, object_name: str) -> None:
        self.clock.start("place")
        cfg = self.config
        angle = float(self.rng.uniform(-math.pi, math.pi))
        radius = cfg.placement_error_m * math.sqrt(float(self.rng.uniform()))
        turn = float(self.rng.uniform(-math.pi, math.pi))
        if cfg.placement_yaw_rad is not None:
            # The same draw, scaled: seeds give the same positions either way.
            turn = cfg.placement_yaw_rad + cfg.placement_yaw_error_rad * turn / math.pi
        # The bare look is the locate's (robot time); the putting down is the operator's.
        self.clock.start("locate")
        cx, cy = cfg.scan_centre_xy_m
        self.bare_spot = self.look(cx, cy, cfg.locate_camera_height_m, 0.0)
        self.clock.start("place")
        self.operator.place_object(
            object_name,
            x_m=cfg.scan_centre_xy_m[0] + radius * math.cos(angle),
            y_m=cfg.scan_centre_xy_m[1] + radius * math.sin(angle),
            yaw_rad=turn,
        )

    def locate(self) -> tuple[tuple[float, float], float]:
        """Find the object from above and centre the camera over it: (x, y), radius."""
        self.clock.start("locate")
        cfg = self.config
        xy = np.asarray(cfg.scan_centre_xy_m, dtype=np.float64)
        height = cfg.locate_camera_height_m
        box: BoundingBox | None = None
        image: Image | None = None
        for i in range(cfg.locate_iterations):
            image = self.look(float(xy[0]), float(xy[1]), height, 0.0)
            try:
                box = self._located_box(image)
            except ObjectTouchesBorderError as error:
                # Cut off at the border: move towards it and look again.
                if i + 1 == cfg.locate_iterations or not isinstance(error.box, BoundingBox):
                    raise
                box = error.box
            xy = _box_centre_xy(image, box, self.cal.table_z_m)
            self._report("locate", i + 1, cfg.locate_iterations)
        assert box is not None and image is not None
        m_per_px = self.cal.m_per_px_at(float(image.table_T_camera.position_m[2]))
        radius = 0.5 * math.hypot(box.width_px, box.height_px) * m_per_px
        return (float(xy[0]), float(xy[1])), radius

    def _located_box(self, image: Image) -> BoundingBox:
        """The placed object's box in a locate view.

        What appeared since the spot was seen bare is the object on any table (a busy one
        hides it from the edge proposals, breaks it up, or shows them a knot in the wood
        instead); of the proposals, the one that box overlaps most is kept when it agrees
        (tighter: the change holds the object's shadow too). Without a bare view, the
        proposals alone.
        """
        appeared = None
        if self.bare_spot is not None:
            try:
                appeared = self._appeared_box(image)
            except NoObjectError:
                appeared = None  # nothing stood out from the bare view: the proposals say
        try:
            proposed = [
                single_object(
                    image.rgb, reference_level=self.reference_level, valid_mask=image.valid_mask
                )
            ]
        except MultipleObjectsError as error:
            # Things cut by the border (the table's edge) are not the placed object, and
            # pieces side by side are pieces of it: one object was put down here.
            inside = self._clear_of_border(image, error.boxes)
            m_per_px = self.cal.m_per_px_at(float(image.table_T_camera.position_m[2]))
            one = merged_if_one_cluster(inside, self.config.pieces_gap_m / m_per_px)
            if one is None and appeared is None:
                raise
            proposed = [one] if one is not None else inside
        except (NoObjectError, ObjectTouchesBorderError):
            if appeared is None:
                raise
            proposed = []
        if appeared is None:
            return proposed[0]
        agreeing = [b for b in proposed if _box_iou(b, appeared) >= _AGREE_IOU]
        return max(agreeing, key=lambda b: _box_iou(b, appeared)) if agreeing else appeared

    def _appeared_box(self, image: Image) -> BoundingBox:
        """The box of what appeared on the scan spot since it was seen bare (raises
        ObjectTouchesBorderError with the box when it reaches the border).

        Compared only from where the bare view was taken: from anywhere else the arm's own
        shadow, which moves with the camera, would be a change too. Other views get the box
        found there, slid with the table.
        """
        bare = self.bare_spot
        assert bare is not None
        found = self.appeared
        dx, dy = _table_slide_px(bare, image, self.cal.table_z_camera_m)
        if math.hypot(dx, dy) < 1.0 or found is None:
            change = changed_mask(bare.rgb, image.rgb, valid_mask=image.valid_mask)
            self.appeared = appeared_box(change)
            return self.appeared
        return BoundingBox(
            x_px=round(found.x_px + dx),
            y_px=round(found.y_px + dy),
            width_px=found.width_px,
            height_px=found.height_px,
        )

    @staticmethod
    def _clear_of_border(image: Image, boxes: Sequence[object]) -> list[BoundingBox]:
        shape = (image.rgb.shape[0], image.rgb.shape[1])
        return [b for b in boxes if isinstance(b, BoundingBox) and not border_sides(b, shape)]

    def _object_box(self, image: Image, u_px: float, v_px: float) -> BoundingBox | None:
        """The proposal box of the object expected at pixel (u, v), None when unclear.

        Beside the object a view may see other things (the table's edge): of several
        proposals the one holding the expected pixel and clear of the border is the object.
        """
        try:
            return single_object(
                image.rgb, reference_level=self.reference_level, valid_mask=image.valid_mask
            )
        except MultipleObjectsError as error:
            holding = [
                b
                for b in self._clear_of_border(image, error.boxes)
                if b.x_px <= u_px < b.x_px + b.width_px and b.y_px <= v_px < b.y_px + b.height_px
            ]
            return holding[0] if len(holding) == 1 else None
        except MocError:
            return None

    def crop_of(
        self, image: Image, centre_xy_m: tuple[float, float], radius_m: float
    ) -> tuple[Crop, bool]:
        """The object's crop in a view of it; True when its box came from the footprint."""
        centre = np.array([centre_xy_m[0], centre_xy_m[1], self.cal.table_z_m])
        u, v = project_to_image(image, centre)
        box = self._object_box(image, u, v)
        fallback = box is None
        if box is None:
            # The proposals could not say; the footprint found by locate, projected
            # into this view, still frames the object.
            cam_z = float(image.table_T_camera.position_m[2])
            half = radius_m / self.cal.m_per_px_at(cam_z)
            box = BoundingBox(
                x_px=round(u - half),
                y_px=round(v - half),
                width_px=max(1, round(2 * half)),
                height_px=max(1, round(2 * half)),
            )
        rgb, clipped = _crop(image, box)
        crop = Crop(
            rgb=rgb,
            table_T_camera=image.table_T_camera,
            bbox_px=clipped,
            robot_time_s=image.robot_time_s,
        )
        return crop, fallback

    def crops(
        self, centre_xy_m: tuple[float, float], radius_m: float
    ) -> tuple[tuple[Crop, ...], int]:
        self.clock.start("crops")
        cfg = self.config.crops
        over = self.camera_pose(centre_xy_m[0], centre_xy_m[1], cfg.camera_height_m, 0.0)
        views = plan_crop_views(centre_xy_m, cfg, self.rng, self.robot.crane_yaw_range_rad(over))
        crops: list[Crop] = []
        fallbacks = 0
        for image in self._crop_images(views):
            crop, fallback = self.crop_of(image, centre_xy_m, radius_m)
            crops.append(crop)
            fallbacks += fallback
            self._report("crops", len(crops), len(views))
        return tuple(crops), fallbacks

    def _crop_images(self, views: list[CropView]) -> Iterator[Image]:
        """The crop views' images in order: one wrist spin per position (sweep_camera), or
        a stop per view when the plan has no spin speed."""
        cfg = self.config.crops
        if cfg.spin_speed is None:
            for view in views:
                yield self.look(view.x_m, view.y_m, cfg.camera_height_m, view.yaw_rad)
            return
        for _, spin in itertools.groupby(views, key=lambda view: view.position_index):
            group = list(spin)
            poses = [self.camera_pose(v.x_m, v.y_m, cfg.camera_height_m, v.yaw_rad) for v in group]
            try:
                yield from self.robot.sweep_camera(poses, speed=cfg.spin_speed)
            except UnreachableError:
                # The wrist's reach was planned over the object; off to its side a spin can
                # end past a joint limit: each view alone, those out of reach left out.
                for view in group:
                    try:
                        yield self.look(view.x_m, view.y_m, cfg.camera_height_m, view.yaw_rad)
                    except UnreachableError:
                        continue

    def registration_crop(self, x_m: float, y_m: float, height: float) -> RegistrationCrop:
        """A registration template from a camera (yaw 0) at height above (x, y)."""
        cfg = self.config
        image = self.look(x_m, y_m, height, 0.0)
        cam_z = float(image.table_T_camera.position_m[2])
        m_per_px = self.cal.m_per_px_at(cam_z) * cfg.registration_crop_px / cfg.registration_out_px
        return make_registration_crop(
            image,
            table_z_m=self.cal.table_z_m,
            crop_px=cfg.registration_crop_px,
            out_px=cfg.registration_out_px,
            m_per_px=m_per_px,
        )

    def registration_heights_m(self, top_z_m: float | None) -> list[float]:
        """The camera heights of the templates, highest first: the configured ones whose hand
        clears the object's top by registration_clearance_m, and, in place of those that do
        not, the lowest height that does."""
        cfg = self.config
        heights = sorted(cfg.calibration.camera_heights_m, reverse=True)
        if top_z_m is None:
            return heights
        above = -float(self.hand_T_camera.position_m[2])  # camera over the hand, crane pose
        lowest_safe = top_z_m - self.cal.table_z_m + cfg.registration_clearance_m + above
        safe = [h for h in heights if h >= lowest_safe]
        if len(safe) < len(heights) and (not safe or safe[-1] - lowest_safe > 0.01):
            safe.append(lowest_safe)
        return safe

    def registration(
        self, centre_xy_m: tuple[float, float], *, top_z_m: float | None = None
    ) -> tuple[RegistrationCrop, ...]:
        """Templates at registration_heights_m over the object (down towards the raster)."""
        self.clock.start("registration")
        heights = self.registration_heights_m(top_z_m)  # then down to raster
        crop_at = self.registration_crop

        out: list[RegistrationCrop] = []
        for i, height in enumerate(heights):
            out.append(crop_at(centre_xy_m[0], centre_xy_m[1], height))
            self._report("registration", i + 1, len(heights))
        # The lowest (finest) template decides the object's rotational symmetry and the
        # template the robot will servo with must agree (confirm_symmetry); a symmetric
        # object's templates are retaken centred on its rotation centre, so the registered
        # origin sits on the symmetry axis (no extra motion for an asymmetric object).
        lowest = heights[-1]
        x_c, y_c, order = centre_on_symmetry(
            out[-1],
            lambda x, y: crop_at(x, y, lowest),
            x_m=centre_xy_m[0],
            y_m=centre_xy_m[1],
        )
        if order != 1:
            if (x_c, y_c) != centre_xy_m:
                out = [crop_at(x_c, y_c, height) for height in heights]
            order = confirm_symmetry(order, out[servo_template(out)])
        if order != 1:
            out = [replace(crop, rotational_symmetry=order) for crop in out]
        # Templates are stored lowest first, like the heights in the reference.
        return tuple(sorted(out, key=lambda r: r.height_m))

    def hand_T_range(self) -> Pose:
        """The IR sensor's mounting on the hand from the robot's kinematics (+ calibration).

        A sweep to where the hand already is takes one reading and no robot time.
        """
        here = self.robot.hand_pose()
        sample = self.robot.sweep_range(here)[0]
        hand_T_range = here.inverse() @ sample.table_T_range
        if self.cal.range_xy_offset_m is not None:
            dx, dy = self.cal.range_xy_offset_m
            hand_T_range = hand_T_range @ Pose(position_m=np.array([dx, dy, 0.0]))
        return hand_T_range

    def _points(self, samples: list[RangeSample]) -> NDArray[np.float64]:
        # Corrected along the beam and, when calibrated, across it (the sensor's real mount).
        return self.cal.range_points_m(samples)

    def beam_hand_pose(
        self, hand_T_range: Pose, x_m: float, y_m: float, z_m: float, yaw_rad: float = 0.0
    ) -> Pose:
        """The crane hand pose (height z, yaw) that puts the IR beam through table (x, y)."""
        offset = crane_pose(0.0, 0.0, 0.0, yaw_rad).rotation @ hand_T_range.position_m
        return crane_pose(x_m - offset[0], y_m - offset[1], z_m, yaw_rad)

    def coarse_top(
        self, centre_xy_m: tuple[float, float], hand_T_range: Pose
    ) -> tuple[list[RangeSample], float]:
        """A fast IR cross from high up: its readings and the object's top height."""
        cfg = self.config.raster
        cx, cy = centre_xy_m
        hz = self.cal.table_z_m + cfg.coarse_hand_z_m
        reach = cfg.half_width_m

        def hand_at(x_m: float, y_m: float) -> Pose:
            return self.beam_hand_pose(hand_T_range, x_m, y_m, hz)

        cross = (((cx - reach, cy), (cx + reach, cy)), ((cx, cy - reach), (cx, cy + reach)))
        coarse: list[RangeSample] = []
        for start, end in cross:
            coarse += sweep_line(self.robot, hand_at, start, end, speed=cfg.coarse_speed)
        z = self._points(coarse)[:, 2]
        if len(z) == 0:
            raise ConfigError("the coarse IR pass saw nothing: is the object in the scan area?")
        # The 98th percentile, not the max: one noisy reading must not lift the raster.
        return coarse, float(np.percentile(z, 98))

    def raster(
        self,
        centre_xy_m: tuple[float, float],
        coarse_top: tuple[list[RangeSample], float] | None = None,
    ) -> tuple[tuple[RangeSample, ...], NDArray[np.float64], float]:
        """The fine IR raster clear of the object's top (coarse_top's cross, else its own)."""
        self.clock.start("raster")
        cfg = self.config.raster
        robot = self.robot
        table_z = self.cal.table_z_m
        hand_T_range = self.hand_T_range()
        coarse, top_z = coarse_top or self.coarse_top(centre_xy_m, hand_T_range)
        hand_z = max(top_z, table_z) + cfg.clearance_m

        def hand_at(x_m: float, y_m: float) -> Pose:
            return self.beam_hand_pose(hand_T_range, x_m, y_m, hand_z)

        lines = plan_raster_lines(centre_xy_m, cfg)
        samples: list[RangeSample] = list(coarse)
        fine_points: list[NDArray[np.float64]] = []
        speed = 0.12  # first guess; each line adjusts it to the measured reading spacing
        for i, (start, end) in enumerate(lines):
            line = sweep_line(robot, hand_at, start, end, speed=speed, rate_hz=cfg.rate_hz)
            samples += line
            fine_points.append(self._points(line))
            pos = np.array([s.table_T_range.position_m[:2] for s in line])
            if len(pos) > 4:
                steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
                spacing = float(np.percentile(steps, 90))  # cruise, not the ramps
                if spacing > 0:
                    speed = float(np.clip(speed * cfg.reading_spacing_m / spacing, 0.01, 1.0))
            self._report("raster", i + 1, len(lines))
        points = np.concatenate(fine_points) if fine_points else np.zeros((0, 3))
        return tuple(samples), points, top_z
