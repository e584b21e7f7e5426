"""The reference system's scan procedure run on a robot (plan: moc.scan.reference_plan).

The same calibration, place and locate as moc's plan, then the reference's order: the 4
registration templates, the IR raster (basic scans) and the 144 stop-and-go crops. The
reference's person set the raster height by hand; this plan finds the object's top with the
same coarse IR cross as moc's plan.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from moc.geometry import Pose, crane_pose
from moc.model import Crop, RegistrationCrop
from moc.scan.reference_plan import (
    ReferencePlanConfig,
    plan_reference_raster,
    plan_reference_views,
)
from moc.scan.scanner import Measurements, _Scanner
from moc.types import RangeSample


class _ReferenceScanner(_Scanner):
    """A scan that runs the reference's procedure with moc's calibration, place and locate."""

    @property
    def ref(self) -> ReferencePlanConfig:
        return self.config.reference

    def measure(self, centre_xy_m: tuple[float, float], radius_m: float) -> Measurements:
        """The reference's order after locate: registration, raster (basic), crops."""
        registration = self.reference_registration(centre_xy_m)
        raster = self.reference_raster(centre_xy_m) if self.config.kind == "basic" else None
        return Measurements.of(self.reference_crops(centre_xy_m, radius_m), registration, raster)

    def reference_crops(
        self, centre_xy_m: tuple[float, float], radius_m: float
    ) -> tuple[tuple[Crop, ...], int]:
        """The photospins: one move, stop and capture per crop; (crops, fallback boxes)."""
        self.clock.start("crops")
        cfg = self.ref
        # The hand is centred as for a camera over the object at yaw 0 (the servoed pose);
        # the photospin turns the hand in place, so the camera circles the wrist axis.
        base = self.camera_pose(centre_xy_m[0], centre_xy_m[1], cfg.camera_height_m, 0.0)
        bx, by, bz = (float(v) for v in base.position_m)
        views = plan_reference_views(cfg, self.rng, self.robot.crane_yaw_range_rad(base))
        crops: list[Crop] = []
        fallbacks = 0
        for i, view in enumerate(views):
            pose = crane_pose(bx + view.dx_m, by + view.dy_m, bz, view.yaw_rad)
            self.robot.move_hand(pose, speed=cfg.cruise_speed)  # one stop (settle) per crop
            crop, fallback = self.crop_of(self.robot.camera(), centre_xy_m, radius_m)
            crops.append(crop)
            fallbacks += fallback
            self._report("crops", i + 1, len(views))
        return tuple(crops), fallbacks

    def reference_registration(
        self, centre_xy_m: tuple[float, float]
    ) -> tuple[RegistrationCrop, ...]:
        """One stop and capture at each registration height, lowest first."""
        self.clock.start("registration")
        heights = sorted(self.config.calibration.camera_heights_m)  # Ein: height 0 to 3
        out: list[RegistrationCrop] = []
        for i, height in enumerate(heights):
            out.append(self.registration_crop(centre_xy_m[0], centre_xy_m[1], height))
            self._report("registration", i + 1, len(heights))
        return tuple(out)

    def reference_raster(
        self, centre_xy_m: tuple[float, float]
    ) -> tuple[tuple[RangeSample, ...], NDArray[np.float64], float]:
        """Ein's raster passes: (readings, their table points, the object's top height)."""
        self.clock.start("raster")
        cfg = self.ref
        robot = self.robot
        hand_T_range = self.hand_T_range()
        coarse, top_z = self.coarse_top(centre_xy_m, hand_T_range)
        hand_z = max(top_z, self.cal.table_z_m) + cfg.clearance_m
        lines = plan_reference_raster(centre_xy_m, cfg)
        samples: list[RangeSample] = list(coarse)
        fine: list[NDArray[np.float64]] = []
        total = cfg.raster_passes * len(lines)
        for p in range(cfg.raster_passes):
            yaw = 2.0 * math.pi / cfg.gears * p  # Ein: the next gear for the next pass

            def hand_at(x_m: float, y_m: float, yaw: float = yaw) -> Pose:
                return self.beam_hand_pose(hand_T_range, x_m, y_m, hand_z, yaw)

            # To the pass's first line (Ein prepareForSearch), then line by line.
            robot.move_hand(hand_at(*lines[0][0]), speed=cfg.cruise_speed)
            for i, (start, end) in enumerate(lines):
                if i > 0:
                    robot.move_hand(hand_at(*start), speed=cfg.raster_speed)  # 1 cm, a stop
                for goal in (end, start):  # out and back
                    line = robot.sweep_range(
                        hand_at(*goal), speed=cfg.raster_speed, rate_hz=cfg.rate_hz
                    )
                    samples += line
                    fine.append(self._points(line))
                self._report("raster", p * len(lines) + i + 1, total)
        points = np.concatenate(fine) if fine else np.zeros((0, 3))
        return tuple(samples), points, top_z
