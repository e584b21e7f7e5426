"""How imperfect one simulated Baxter is: the `lab` profile's drawn errors, `ideal`'s none.

Each robot instance draws its errors once from its own seed (robot_seed), as a real robot
comes out of the factory with its own; the robot's code never sees them (they live on the
simulator's side of the Robot interface). Sizes and their sources: docs/realism.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np

from moc.errors import ConfigError


class Realism(StrEnum):
    """The simulated world's profile: a lab's imperfect robot, or today's perfect one."""

    LAB = "lab"
    IDEAL = "ideal"


REALISMS = tuple(r.value for r in Realism)

# Table surfaces a lab robot may stand at (moc.sim.table): one per robot, drawn.
TABLE_SURFACES = ("procedural", "wood_table_worn", "rosewood_veneer", "laminate", "cloth")


def realism_of(value: str) -> Realism:
    """The Realism named value; ConfigError listing the valid names otherwise."""
    try:
        return Realism(value)
    except ValueError:
        raise ConfigError(f"unknown realism {value!r}; valid: {', '.join(REALISMS)}") from None


@dataclass(frozen=True, kw_only=True)
class ArmErrors:
    """The arm's kinematic errors: what the joint encoders say differs from where it is."""

    # Fixed per joint (s0 s1 e0 e1 w0 w1 w2): true angle minus the encoder's reading.
    joint_offset_rad: tuple[float, ...] = (0.0,) * 7
    # Per joint and per move: where a series-elastic joint comes to rest around its target.
    repeat_sigma_rad: float = 0.0

    def __post_init__(self) -> None:
        if len(self.joint_offset_rad) != 7:
            raise ConfigError("ArmErrors.joint_offset_rad needs 7 values (one per joint)")
        if not all(abs(v) <= math.radians(2.0) for v in self.joint_offset_rad):
            raise ConfigError("ArmErrors.joint_offset_rad values must be at most 2 degrees")
        if not 0.0 <= self.repeat_sigma_rad <= math.radians(0.5):
            raise ConfigError("ArmErrors.repeat_sigma_rad must be in [0, 0.5 degrees]")


@dataclass(frozen=True, kw_only=True)
class CameraErrors:
    """The wrist camera as built: its true mount, lens and sensor, against the published ones."""

    # True hand_T_camera = published hand_T_camera @ this offset (camera frame, OpenCV axes).
    mount_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mount_rotvec_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # True focal length over the published one, and the principal point's offset from the
    # image centre (pixels).
    focal_scale: float = 1.0
    principal_offset_px: tuple[float, float] = (0.0, 0.0)
    # OpenCV plumb-bob distortion (k1, k2, p1, p2, k3).
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    noise_sigma: float = 0.0  # sensor noise, 8-bit grey levels
    gain: float = 1.0  # exposure x gain against the published setting
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)  # R, G, B multipliers
    # Exposure and white balance wander between captures: a random walk of this step.
    drift_per_capture: float = 0.0
    show_fingers: bool = False  # Baxter's own gripper fingers in the wrist view
    # A frame taken while the arm moves (Robot.sweep_camera) is exposed this long, starting
    # this much after the instant it is stamped with: the view smears and lags.
    exposure_s: float = 0.0
    frame_latency_s: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.exposure_s <= 0.1:
            raise ConfigError(
                f"CameraErrors.exposure_s must be in [0, 0.1] s, got {self.exposure_s}"
            )
        if not 0.0 <= self.frame_latency_s <= 0.1:
            raise ConfigError(
                f"CameraErrors.frame_latency_s must be in [0, 0.1] s, got {self.frame_latency_s}"
            )

    @property
    def is_ideal(self) -> bool:
        """Whether the camera is exactly the published pinhole with no noise."""
        return self == CameraErrors(show_fingers=self.show_fingers)


@dataclass(frozen=True, kw_only=True)
class RangeErrors:
    """The IR range sensor as built and as it behaves on real surfaces."""

    mount_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # range frame
    noise_sigma_m: float = 0.005
    # The beam is a cone, not a ray: readings at an edge mix the surfaces it spans.
    cone_half_angle_rad: float = 0.0
    # No reading when the surface turns further than this from the beam (None: never).
    steep_dropout_deg: float | None = None
    # Chance of no reading on a specular (metal) surface and on a dark one.
    specular_dropout: float = 0.0
    dark_dropout: float = 0.0


@dataclass(frozen=True, kw_only=True)
class LightingErrors:
    """The room's light in one episode and how it drifts while the robot works."""

    intensity: float = 1.0  # the lamps' brightness against the nominal
    tilt_deg: float = 0.0  # the shadow-casting light's angle from straight down
    azimuth_deg: float = 0.0
    colour_rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)  # colour temperature
    drift_per_capture: float = 0.0  # brightness random-walk step between captures


@dataclass(frozen=True, kw_only=True)
class OperatorErrors:
    """How precisely the person beside the robot puts things where asked."""

    place_sigma_m: float = 0.0  # per axis, around the asked spot
    place_max_m: float = 0.0
    yaw_sigma_rad: float = 0.0
    yaw_max_rad: float = 0.0
    # A reset puts the object back near where it was asked to be, drawn anew each time
    # (not exactly where it last stood).
    reset_anew: bool = False
    # Asked to put an object down any way up (SimOperator.place_anywhere), the chance a
    # person lays it on a side or upside down rather than upright.
    other_pose_fraction: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.other_pose_fraction <= 1.0:
            raise ConfigError(
                f"other_pose_fraction must be in [0, 1], got {self.other_pose_fraction}"
            )


@dataclass(frozen=True, kw_only=True)
class Imperfections:
    """Everything about one simulated robot and its room that its code does not know."""

    realism: Realism = Realism.IDEAL
    arm: ArmErrors = field(default_factory=ArmErrors)
    camera: CameraErrors = field(default_factory=CameraErrors)
    range: RangeErrors = field(default_factory=RangeErrors)
    lighting: LightingErrors = field(default_factory=LightingErrors)
    operator: OperatorErrors = field(default_factory=OperatorErrors)
    table_surface: str = "procedural"

    def __post_init__(self) -> None:
        if self.table_surface not in TABLE_SURFACES:
            raise ConfigError(
                f"unknown table surface {self.table_surface!r}; valid: {', '.join(TABLE_SURFACES)}"
            )


def _arm(rng: np.random.Generator) -> ArmErrors:
    # Joint zeros: 0.15 deg per joint, clipped at the SDK's 0.5 deg "arrived" tolerance;
    # repeatability: 0.03 deg per joint per move (about 1 mm at the hand).
    offsets = np.clip(rng.normal(0.0, math.radians(0.15), 7), -math.radians(0.5), math.radians(0.5))
    return ArmErrors(
        joint_offset_rad=tuple(float(v) for v in offsets), repeat_sigma_rad=math.radians(0.03)
    )


def _camera(rng: np.random.Generator) -> CameraErrors:
    xyz = np.clip(rng.normal(0.0, 0.0015, 3), -0.004, 0.004)
    rot = np.clip(rng.normal(0.0, math.radians(0.5), 3), -math.radians(1.5), math.radians(1.5))
    # Baxter's hand cameras: f 401-412 px (±1.5 %), principal point up to ~25 px off centre
    # at full frame, mild distortion between the two published hand cameras' coefficients.
    return CameraErrors(
        mount_xyz_m=(float(xyz[0]), float(xyz[1]), float(xyz[2])),
        mount_rotvec_rad=(float(rot[0]), float(rot[1]), float(rot[2])),
        focal_scale=float(1.0 + np.clip(rng.normal(0.0, 0.012), -0.03, 0.03)),
        principal_offset_px=(float(rng.normal(0.0, 6.0)), float(rng.normal(0.0, 6.0))),
        distortion=(
            float(rng.uniform(0.012, 0.032)),
            float(rng.uniform(-0.09, -0.04)),
            float(rng.normal(0.0, 0.0012)),
            float(rng.normal(0.0, 0.0015)),
            float(rng.uniform(0.005, 0.035)),
        ),
        noise_sigma=float(rng.uniform(3.0, 5.0)),
        gain=float(rng.uniform(0.85, 1.15)),
        white_balance=(
            float(rng.uniform(0.92, 1.08)),
            1.0,
            float(rng.uniform(0.92, 1.08)),
        ),
        drift_per_capture=0.004,
        show_fingers=True,
    )


def _range(rng: np.random.Generator) -> RangeErrors:
    xyz = np.clip(rng.normal(0.0, 0.002, 3), -0.006, 0.006)
    return RangeErrors(
        mount_xyz_m=(float(xyz[0]), float(xyz[1]), float(xyz[2])),
        noise_sigma_m=0.005,
        cone_half_angle_rad=math.radians(2.5),  # the emulator's 5 degree field of view
        steep_dropout_deg=65.0,
        specular_dropout=0.5,
        dark_dropout=0.25,
    )


def _lighting(rng: np.random.Generator) -> LightingErrors:
    # Colour temperature from warm (~3000 K) to cool daylight (~6500 K), as RGB gains.
    warm = float(rng.uniform(0.0, 1.0))
    colour = (1.0, 1.0 - 0.12 * warm, 1.0 - 0.3 * warm)
    return LightingErrors(
        intensity=float(rng.uniform(0.7, 1.3)),
        tilt_deg=float(rng.uniform(5.0, 35.0)),
        azimuth_deg=float(rng.uniform(0.0, 360.0)),
        colour_rgb=colour,
        drift_per_capture=0.003,
    )


# A person setting an object on a marked spot: within a few cm and tens of degrees.
LAB_OPERATOR = OperatorErrors(
    place_sigma_m=0.012,
    place_max_m=0.025,
    yaw_sigma_rad=math.radians(12.0),
    yaw_max_rad=math.radians(25.0),
    reset_anew=True,
    # Not measured: a guess that one put-down in four, when the pose does not matter to the
    # person, is not the upright one.
    other_pose_fraction=0.25,
)


def draw_imperfections(
    realism: Realism | str, *, robot_seed: int, episode_seed: int
) -> Imperfections:
    """The imperfections of robot robot_seed in episode episode_seed (lighting varies per
    episode; the robot's own errors and its table do not)."""
    profile = realism_of(str(realism))
    if profile is Realism.IDEAL:
        return Imperfections()
    robot = np.random.default_rng([robot_seed, 17_017])
    episode = np.random.default_rng([robot_seed, episode_seed, 23_023])
    arm, camera, sensor = _arm(robot), _camera(robot), _range(robot)
    surface = TABLE_SURFACES[int(robot.integers(len(TABLE_SURFACES)))]
    # Drawn from a stream of their own, so adding them left every other drawn error as it was.
    shutter = np.random.default_rng([robot_seed, 29_029])
    camera = replace(
        camera,
        # Indoor auto-exposure at the SDK's 20 frames/s, and a USB camera's frame arriving
        # after the joint state it is stamped with (neither is published for Baxter).
        exposure_s=float(shutter.uniform(0.008, 0.025)),
        frame_latency_s=float(shutter.uniform(0.0, 0.015)),
    )
    return Imperfections(
        realism=profile,
        arm=arm,
        camera=camera,
        range=sensor,
        lighting=_lighting(episode),
        operator=LAB_OPERATOR,
        table_surface=surface,
    )
