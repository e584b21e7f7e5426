"""Settings of the simulated workcell and its sensors (SimConfig), checked when made."""

from __future__ import annotations

import math
from dataclasses import dataclass

from moc.errors import ConfigError
from moc.sim import baxter
from moc.sim.realism import (
    CameraErrors,
    Imperfections,
    RangeErrors,
    draw_imperfections,
    realism_of,
)


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """Settings of the simulated workcell and its sensors."""

    image_width_px: int = 640
    image_height_px: int = 400
    # Horizontal field of view of the wrist camera (Baxter's hand camera in baxter_common's
    # Gazebo description: 80°); the vertical one follows from the image aspect ratio.
    camera_hfov_deg: float = baxter.CAMERA_HFOV_DEG
    timestep_s: float = 0.002
    seed: int = 0  # range noise and random object placement
    table_texture_seed: int = 0
    range_noise_sigma_m: float = baxter.RANGE_NOISE_SIGMA_M
    range_min_m: float = baxter.RANGE_MIN_M
    range_max_m: float = baxter.RANGE_MAX_M
    # The IR sensor's true mounting minus the published one (baxter.hand_T_range, which the
    # robot reports), in the range frame: a badly mounted sensor for the self-calibration.
    range_mount_error_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # Finger gap when fully closed (Baxter's finger slots). 5 mm: utensil handles (~8 mm and
    # wider, grasped across their width) are still squeezed, and with the 44 mm stroke the
    # gripper opens to 49 mm, so ~4 cm boxes fit with 4-5 mm to spare on each side.
    finger_closed_width_m: float = 0.005
    gripper_force_n: float = 30.0  # squeeze per finger; chosen, Rethink publishes no figure
    show_robot_in_wrist_camera: bool = False
    settle_time_max_s: float = 3.0
    cache_dir: str | None = None  # table texture cache; default $XDG_CACHE_HOME/moc
    # The world's profile (moc.sim.realism): "lab" draws this robot's own errors from
    # robot_seed (its identity) and the room's lighting from seed; "ideal" has none, and
    # takes range_mount_error_m, range_noise_sigma_m and show_robot_in_wrist_camera as set.
    realism: str = "lab"
    robot_seed: int = 0
    # Exactly these imperfections instead of drawn ones (ablations: one error alone).
    imperfections: Imperfections | None = None

    def __post_init__(self) -> None:
        if self.image_width_px < 16 or self.image_height_px < 16:
            raise ConfigError("image_width_px and image_height_px must be >= 16")
        if not 10.0 <= self.camera_hfov_deg <= 150.0:
            raise ConfigError(f"camera_hfov_deg must be in [10, 150], got {self.camera_hfov_deg}")
        if not 1e-4 <= self.timestep_s <= 0.01:
            raise ConfigError(f"timestep_s must be in [0.0001, 0.01], got {self.timestep_s}")
        if self.range_noise_sigma_m < 0:
            raise ConfigError("range_noise_sigma_m must be >= 0")
        if len(self.range_mount_error_m) != 3 or not all(
            abs(v) <= 0.02 for v in self.range_mount_error_m
        ):
            raise ConfigError(
                "range_mount_error_m must be 3 values (x, y, z) of at most 0.02 m each, "
                f"got {self.range_mount_error_m}"
            )
        if not 0.0 <= self.finger_closed_width_m <= 0.07:
            raise ConfigError(
                f"finger_closed_width_m must be in [0, 0.07], got {self.finger_closed_width_m}"
            )
        if self.gripper_force_n <= 0:
            raise ConfigError("gripper_force_n must be > 0")
        realism_of(self.realism)

    def resolved_imperfections(self) -> Imperfections:
        """The imperfections this workcell and robot have (the given, drawn, or ideal ones)."""
        if self.imperfections is not None:
            return self.imperfections
        drawn = draw_imperfections(self.realism, robot_seed=self.robot_seed, episode_seed=self.seed)
        if self.realism != "ideal":
            return drawn
        return Imperfections(
            camera=CameraErrors(show_fingers=self.show_robot_in_wrist_camera),
            range=RangeErrors(
                mount_xyz_m=self.range_mount_error_m, noise_sigma_m=self.range_noise_sigma_m
            ),
        )

    @property
    def robot_identity(self) -> str:
        """The name of this simulated robot: its profile and the seed its errors come from."""
        return f"sim-baxter-{self.realism}-{self.robot_seed}"

    @property
    def camera_fovy_deg(self) -> float:
        """Vertical field of view of the wrist camera, degrees."""
        half_h = math.radians(self.camera_hfov_deg) / 2.0
        aspect = self.image_height_px / self.image_width_px
        return math.degrees(2.0 * math.atan(math.tan(half_h) * aspect))

    @property
    def finger_open_width_m(self) -> float:
        """Finger gap when fully open."""
        return self.finger_closed_width_m + baxter.GRIPPER_STROKE_M
