"""The simulated workcell: a textured table, Baxter's right arm and gripper, sensors, objects.

The MuJoCo world frame is the table frame: table top at z = 0, z up, x away from the robot.
Objects are spawned from moc.sim.objects ObjectSpecs with a free joint; every add/remove
recompiles the model and carries the arm, gripper and other objects' state across.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray

from moc.errors import CollisionError, ConfigError
from moc.fileio import moc_cache_dir, write_png_atomic
from moc.geometry import FloatArray, Pose, rot_z
from moc.sim import baxter
from moc.sim.baxter import WORKSPACE
from moc.sim.objects import VISUAL_GROUP, ObjectSpec, load_object
from moc.types import Workspace

__all__ = ["WORKSPACE", "SimConfig", "Workcell", "Workspace", "table_texture_path"]

# Table top extents in the table frame (near edge just in front of Baxter's torso).
# The near edge runs under Baxter's torso (a static body, so no contact is computed) because
# the wrist camera at scan heights sees ~0.4 m to each side: with the edge in view, the void
# beyond it would be the strongest "object" in every image.
TABLE_X_RANGE_M = (-0.75, 0.90)
TABLE_Y_RANGE_M = (-0.95, 0.95)
TABLE_THICKNESS_M = 0.04
_TEXTURE_SIZE_PX = 2048
_TEXTURE_VERSION = 3  # bump whenever _table_texture changes: cached files are per version
# Objects count as at rest below these speeds.
_REST_LIN_M_S = 2e-3
_REST_ANG_RAD_S = 2e-2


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


def _cache_dir(config_dir: str | None) -> Path:
    return Path(config_dir) if config_dir else moc_cache_dir()


def _table_texture(seed: int, size_px: int) -> NDArray[np.uint8]:
    """A seeded table image (H, W, 3) RGB: grey-washed oak laminate, rich in luma, low in chroma.

    Everything that varies is luma (added equally to R, G and B) on a constant, slightly warm
    tint, so the texture gives SIFT and cross-correlation plenty to hold on to while a
    chroma-weighted edge detector (moc.perception.proposals) sees almost nothing: like the
    original system's table, "a generous amount of visual texture" that is not object-like.
    """
    rng = np.random.default_rng(seed)
    size = size_px

    def noise(rows: int, cols: int) -> NDArray[np.float32]:
        cells = rng.random((rows, cols), dtype=np.float32) - 0.5
        return np.asarray(cv2.resize(cells, (size, size), interpolation=cv2.INTER_CUBIC))

    # Soft clouding at coarse scales: weak, so it never makes an edge.
    luma = np.zeros((size, size), dtype=np.float32)
    amp = 0.06
    for cells in (3, 6, 12, 24):
        luma += amp * noise(cells, cells)
        amp *= 0.75
    # Wood grain along x: growth rings bent by a slow warp, plus long fibres.
    yy = np.arange(size, dtype=np.float32)[:, None]  # row = texture y
    period_px = float(rng.uniform(0.018, 0.03)) * size
    warp = 2.5 * period_px * noise(6, 3) + 0.6 * period_px * noise(24, 8)
    phase = (yy + warp) / period_px
    ring = np.abs(np.sin(np.pi * phase)) ** 8  # thin dark late-wood lines
    luma -= 0.05 * ring * (0.6 + noise(16, 4))
    luma += 0.06 * noise(size // 3, 10)  # fibres: stretched fine noise
    # Pores and flecks (speckled laminate): sparse dark and light dots of 1-3 texels.
    for sign, density, strength in ((-1.0, 0.012, 0.6), (1.0, 0.004, 0.5)):
        impulses = (rng.random((size, size), dtype=np.float32) < density).astype(np.float32)
        dots = cv2.GaussianBlur(impulses, (0, 0), float(rng.uniform(0.6, 0.8)))
        luma += sign * strength * dots * rng.uniform(0.5, 1.0, (size, size)).astype(np.float32)
    # Muted marks: faint grey scuffs, rings and wipes (luma only, low contrast, blurred).
    marks = np.zeros((size, size), dtype=np.float32)
    for _ in range(120):
        value = float(rng.uniform(-0.05, 0.05))
        centre = (int(rng.integers(0, size)), int(rng.integers(0, size)))
        kind = rng.random()
        if kind < 0.4:
            end = (centre[0] + int(rng.integers(-120, 120)), centre[1] + int(rng.integers(-40, 40)))
            cv2.line(marks, centre, end, value, int(rng.integers(1, 4)), cv2.LINE_AA)
        elif kind < 0.7:
            radius = int(rng.integers(15, 60))
            cv2.circle(marks, centre, radius, value, int(rng.integers(1, 3)), cv2.LINE_AA)
        else:
            axes = (int(rng.integers(10, 70)), int(rng.integers(5, 30)))
            cv2.ellipse(marks, centre, axes, float(rng.uniform(0, 180)), 0, 360, value, -1)
    luma += cv2.GaussianBlur(marks, (0, 0), 1.5)
    luma += rng.normal(0.0, 0.035, (size, size)).astype(np.float32)  # fine grain
    # Constant warm-grey tint; a trace of chroma noise so the surface is not perfectly grey.
    base = float(rng.uniform(0.40, 0.48))
    tint = np.array([0.035, 0.01, -0.03], dtype=np.float32) * float(rng.uniform(0.6, 1.2))
    rgb = base + tint[None, None, :] + luma[..., None]
    rgb += rng.normal(0.0, 0.004, (size, size, 3)).astype(np.float32)
    return np.asarray(np.clip(rgb * 255.0, 0, 255).astype(np.uint8))


def table_texture_path(seed: int = 0, cache_dir: str | None = None) -> Path:
    """The cached table texture PNG for seed, generated once and written atomically."""
    folder = _cache_dir(cache_dir)
    path = folder / f"table_texture_v{_TEXTURE_VERSION}_s{seed}_{_TEXTURE_SIZE_PX}.png"
    if path.is_file():
        return path
    write_png_atomic(path, _table_texture(seed, _TEXTURE_SIZE_PX))
    return path


@dataclass
class _Instance:
    """One spawned object: its spec and the name prefix used inside the model."""

    spec: ObjectSpec
    prefix: str


def _sanitize(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", name).strip("_") or "obj"


def _smoothstep(s: float) -> float:
    return s * s * (3.0 - 2.0 * s)


class Workcell:
    """Table + Baxter arm + gripper + wrist camera + IR range sensor + spawned objects."""

    def __init__(self, config: SimConfig | None = None) -> None:
        """Build the empty workcell with the arm at its home configuration, gripper open."""
        self.config = config or SimConfig()
        self.rng = np.random.default_rng(self.config.seed)
        self._texture = table_texture_path(self.config.table_texture_seed, self.config.cache_dir)
        self._instances: dict[str, _Instance] = {}
        self._counter = 0
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._compile(state=None)
        home = np.array(baxter.HOME_Q_RAD)
        self.set_arm_q(home)
        self.set_gripper_target(closed=False)
        self.data.qpos[self._finger_qadr] = baxter.GRIPPER_STROKE_M / 2.0
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------------ model building
    def _xml(self) -> str:
        cfg = self.config
        assets: list[str] = []
        bodies: list[str] = []
        for instance, item in self._instances.items():
            asset_xml, body_xml = item.spec.render(item.prefix)
            assets.append(asset_xml)
            bodies.append(
                f'<body name="{instance}" pos="0 0 0.5"><freejoint name="{instance}_free"/>'
                f"{body_xml}</body>"
            )
        tx0, tx1 = TABLE_X_RANGE_M
        ty0, ty1 = TABLE_Y_RANGE_M
        half = (tx1 - tx0) / 2, (ty1 - ty0) / 2, TABLE_THICKNESS_M / 2
        centre = (tx0 + tx1) / 2, (ty0 + ty1) / 2, -TABLE_THICKNESS_M / 2
        # One texture tile spans 1.2 m of table (2048 px: ~0.6 mm per pixel).
        repeat = 1.0 / 1.2
        max_w = max(cfg.image_width_px, 1280)
        max_h = max(cfg.image_height_px, 1024)
        arm = baxter.arm_xml(finger_closed_width_m=cfg.finger_closed_width_m)
        return f"""
<mujoco model="moc_workcell">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{cfg.timestep_s}" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <visual>
    <global offwidth="{max_w}" offheight="{max_h}"/>
    <quality shadowsize="2048" offsamples="4"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.35 0.35 0.35" specular="0.05 0.05 0.05"/>
    <map znear="0.005"/>
  </visual>
  <asset>
    <texture name="table_tex" type="2d" file="{self._texture}"/>
    <material name="table_mat" texture="table_tex" texuniform="true" texrepeat="{repeat} {repeat}"
      specular="0.1" shininess="0.1"/>
    {"".join(assets)}
  </asset>
  <worldbody>
    <light name="top" pos="0.1 0 2.5" dir="0 0 -1" directional="true" diffuse="0.55 0.55 0.55"
      castshadow="true"/>
    <light name="side" pos="1.5 -1.0 2.0" dir="-0.6 0.4 -0.7" directional="true"
      diffuse="0.15 0.15 0.15" castshadow="false"/>
    <geom name="table" type="box" size="{half[0]} {half[1]} {half[2]}"
      pos="{centre[0]} {centre[1]} {centre[2]}" material="table_mat" group="{baxter.TABLE_GROUP}"
      contype="1" conaffinity="1" friction="0.6 0.01 0.001"/>
    <camera name="view" pos="0 0 1" quat="1 0 0 0" fovy="{cfg.camera_fovy_deg}"/>
    {arm}
    {"".join(bodies)}
  </worldbody>
  <actuator>{baxter.arm_actuators_xml(gripper_force_n=cfg.gripper_force_n)}</actuator>
  <equality>{baxter.arm_equality_xml()}</equality>
</mujoco>
"""

    def _save_state(self) -> dict[str, tuple[FloatArray, FloatArray]]:
        state: dict[str, tuple[FloatArray, FloatArray]] = {}
        m, d = self.model, self.data
        for j in range(m.njnt):
            qa, da = m.jnt_qposadr[j], m.jnt_dofadr[j]
            nq = 7 if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE else 1
            nv = 6 if nq == 7 else 1
            state[f"j:{m.joint(j).name}"] = (
                d.qpos[qa : qa + nq].copy(),
                d.qvel[da : da + nv].copy(),
            )
        for a in range(m.nu):
            state[f"a:{m.actuator(a).name}"] = (d.ctrl[a : a + 1].copy(), np.zeros(1))
        return state

    def _compile(self, state: dict[str, tuple[FloatArray, FloatArray]] | None) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers = {}
        self.model = mujoco.MjModel.from_xml_string(self._xml())
        self.data = mujoco.MjData(self.model)
        m = self.model
        arm_ids = [m.joint(n).id for n in baxter.JOINT_NAMES]
        self._arm_qadr = np.array([m.jnt_qposadr[i] for i in arm_ids])
        self._arm_dofadr = np.array([m.jnt_dofadr[i] for i in arm_ids])
        self._arm_act = np.array([m.actuator(n).id for n in baxter.JOINT_NAMES])
        fingers = [m.joint("finger_l").id, m.joint("finger_r").id]
        self._finger_qadr = np.array([m.jnt_qposadr[i] for i in fingers])
        self._finger_dofadr = np.array([m.jnt_dofadr[i] for i in fingers])
        self._grip_act = m.actuator("gripper").id
        self._hand_site = m.site("hand").id
        self._view_cam = m.camera("view").id
        self._table_geom = m.geom("table").id
        base = m.body("baxter_base").id
        self._robot_geom = np.array(
            [m.body_rootid[m.geom_bodyid[g]] == base for g in range(m.ngeom)]
        )
        self._finger_geoms = {m.geom("finger_l_col").id, m.geom("finger_r_col").id}
        self._object_body: dict[str, int] = {name: m.body(name).id for name in self._instances}
        self._geom_object: dict[int, str] = {}
        for name, body in self._object_body.items():
            for g in range(m.ngeom):
                if m.body_rootid[m.geom_bodyid[g]] == body:
                    self._geom_object[g] = name
        if state is not None:
            d = self.data
            for j in range(m.njnt):
                key = f"j:{m.joint(j).name}"
                if key in state:
                    qa, da = m.jnt_qposadr[j], m.jnt_dofadr[j]
                    qpos, qvel = state[key]
                    d.qpos[qa : qa + len(qpos)] = qpos
                    d.qvel[da : da + len(qvel)] = qvel
            for a in range(m.nu):
                key = f"a:{m.actuator(a).name}"
                if key in state:
                    d.ctrl[a] = state[key][0][0]
        mujoco.mj_forward(self.model, self.data)

    def set_finger_closed_width(self, closed_width_m: float) -> None:
        """Move both fingers to other slots (a new closed gap); the rest of the state is kept."""
        self.config = dataclasses.replace(self.config, finger_closed_width_m=closed_width_m)
        self._compile(self._save_state())

    # ------------------------------------------------------------------ objects
    def objects(self) -> list[str]:
        """Instance names of every object in the workcell."""
        return list(self._instances)

    def object_spec(self, instance: str) -> ObjectSpec:
        """The ObjectSpec an instance was spawned from."""
        return self._instance(instance).spec

    def _instance(self, instance: str) -> _Instance:
        if instance not in self._instances:
            raise ConfigError(
                f"no object instance {instance!r} in the workcell; present: "
                f"{', '.join(self._instances) or '(none)'}"
            )
        return self._instances[instance]

    def _free_xy(
        self, spec: ObjectSpec, rng: np.random.Generator, exclude: str | None = None
    ) -> tuple[float, float]:
        radius = 0.5 * math.hypot(spec.extents_m[0], spec.extents_m[1])
        ws = WORKSPACE
        for _ in range(200):
            x = float(rng.uniform(ws.x_min_m, ws.x_max_m))
            y = float(rng.uniform(ws.y_min_m, ws.y_max_m))
            clear = True
            for other, item in self._instances.items():
                if other == exclude:
                    continue
                pos = self.object_pose(other).position_m
                r_other = 0.5 * math.hypot(item.spec.extents_m[0], item.spec.extents_m[1])
                if math.hypot(pos[0] - x, pos[1] - y) < radius + r_other + 0.01:
                    clear = False
                    break
            if clear:
                return x, y
        raise ConfigError(f"no free spot inside WORKSPACE {ws} for {spec.name!r}")

    def add_object(
        self,
        name: str,
        *,
        x_m: float | None = None,
        y_m: float | None = None,
        yaw_rad: float | None = None,
        rng: np.random.Generator | None = None,
    ) -> str:
        """Spawn the named object (see moc.sim.objects.load_object), let it settle; its instance name.

        Missing x/y/yaw are drawn at random (x, y inside WORKSPACE, clear of other objects).
        """
        spec = load_object(name)
        gen = rng if rng is not None else self.rng
        if x_m is None or y_m is None:
            rx, ry = self._free_xy(spec, gen)
            x_m = rx if x_m is None else x_m
            y_m = ry if y_m is None else y_m
        if yaw_rad is None:
            yaw_rad = float(gen.uniform(-math.pi, math.pi))
        instance = f"{_sanitize(name)}_{self._counter}"
        self._counter += 1
        state = self._save_state()
        self._instances[instance] = _Instance(spec=spec, prefix=f"{instance}_")
        self._compile(state)
        self.set_object_pose(instance, self.resting_pose(x_m, y_m, yaw_rad), settle=True)
        return instance

    def remove_object(self, instance: str) -> None:
        """Take an object out of the workcell."""
        self._instance(instance)
        state = self._save_state()
        del self._instances[instance]
        self._compile(state)

    @staticmethod
    def resting_pose(x_m: float, y_m: float, yaw_rad: float) -> Pose:
        """An upright object pose at (x, y, yaw), its bottom just above the table."""
        return Pose.from_rotation(rot_z(yaw_rad), np.array([x_m, y_m, 0.0005]))

    def object_pose(self, instance: str) -> Pose:
        """Ground-truth table_T_object (body frame: bottom centre) — for tests and scoring."""
        self._instance(instance)
        body = self._object_body[instance]
        return Pose(position_m=self.data.xpos[body].copy(), quat_wxyz=self.data.xquat[body].copy())

    def set_object_pose(self, instance: str, table_T_object: Pose, *, settle: bool = True) -> None:
        """Teleport an object (velocity zeroed); settle=True lets physics bring it to rest."""
        self._instance(instance)
        m = self.model
        joint = m.joint(f"{instance}_free").id
        qa, da = m.jnt_qposadr[joint], m.jnt_dofadr[joint]
        self.data.qpos[qa : qa + 3] = table_T_object.position_m
        self.data.qpos[qa + 3 : qa + 7] = table_T_object.quat_wxyz
        self.data.qvel[da : da + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)
        if settle:
            self.settle()

    def _objects_at_rest(self) -> bool:
        for body in self._object_body.values():
            vel = self.data.cvel[body]  # (angular, linear) at the subtree com frame
            if (
                float(np.linalg.norm(vel[3:])) > _REST_LIN_M_S
                or float(np.linalg.norm(vel[:3])) > _REST_ANG_RAD_S
            ):
                return False
        return True

    def settle(self, max_s: float | None = None) -> float:
        """Run physics until every object rests (or max_s passes); the simulated seconds run."""
        limit = self.config.settle_time_max_s if max_s is None else max_s
        dt = self.model.opt.timestep
        chunk = max(1, int(0.02 / dt))
        elapsed = 0.0
        quiet = 0
        while elapsed < limit:
            mujoco.mj_step(self.model, self.data, nstep=chunk)
            elapsed += chunk * dt
            quiet = quiet + 1 if self._objects_at_rest() else 0
            if quiet >= 3:
                break
        return elapsed

    def step_physics(self, duration_s: float) -> None:
        """Advance physics by duration_s simulated seconds with the current controls."""
        n = max(0, round(duration_s / self.model.opt.timestep))
        if n:
            mujoco.mj_step(self.model, self.data, nstep=n)

    # ------------------------------------------------------------------ arm and gripper
    def arm_q(self) -> FloatArray:
        """Current arm joint angles (7,), rad, in baxter.JOINT_NAMES order."""
        return np.asarray(self.data.qpos[self._arm_qadr].copy())

    def set_arm_q(self, q_rad: FloatArray) -> None:
        """Put the arm at q_rad kinematically (at rest, servos holding there)."""
        q = np.asarray(q_rad, dtype=np.float64)
        self.data.qpos[self._arm_qadr] = q
        self.data.qvel[self._arm_dofadr] = 0.0
        self.data.ctrl[self._arm_act] = q
        mujoco.mj_forward(self.model, self.data)

    def hand_pose(self) -> Pose:
        """table_T_hand from the current state."""
        return Pose.from_rotation(
            self.data.site_xmat[self._hand_site].reshape(3, 3), self.data.site_xpos[self._hand_site]
        )

    def finger_width_m(self) -> float:
        """Gap between the fingers' inner faces."""
        return float(self.config.finger_closed_width_m + np.sum(self.data.qpos[self._finger_qadr]))

    def set_gripper_target(self, *, closed: bool) -> None:
        """Command the gripper drive closed (squeeze) or open."""
        over = baxter.GRIPPER_CTRL_OVERSHOOT_M
        # Opening targets the open stop exactly, so nothing presses against it.
        self.data.ctrl[self._grip_act] = -over if closed else baxter.GRIPPER_STROKE_M / 2

    def gripper_closed(self) -> bool:
        """Whether the gripper is commanded closed."""
        return bool(self.data.ctrl[self._grip_act] < 0)

    def run_gripper(self, *, closed: bool, max_s: float = 1.5) -> float:
        """Drive the gripper and run physics until the fingers stop; the squeeze force, N."""
        self.set_gripper_target(closed=closed)
        dt = self.model.opt.timestep
        chunk = max(1, int(0.01 / dt))
        elapsed, still = 0.0, 0
        while elapsed < max_s:
            mujoco.mj_step(self.model, self.data, nstep=chunk)
            elapsed += chunk * dt
            speed = float(np.max(np.abs(self.data.qvel[self._finger_dofadr])))
            still = still + 1 if (speed < 2e-3 and elapsed > 0.05) else 0
            if still >= 5:
                break
        if not closed:
            self.settle(0.5)
        # The drive pushes the left finger; the coupling shares it, so each face gets half.
        return float(abs(self.data.actuator_force[self._grip_act]) / 2.0)

    def held_object(self) -> str | None:
        """The object both fingers touch while the gripper is closed, if any."""
        if not self.gripper_closed():
            return None
        touching: dict[str, set[int]] = {}
        d = self.data
        for c in range(d.ncon):
            g1, g2 = int(d.contact.geom1[c]), int(d.contact.geom2[c])
            for finger, other in ((g1, g2), (g2, g1)):
                if finger in self._finger_geoms and other in self._geom_object:
                    touching.setdefault(self._geom_object[other], set()).add(finger)
        for name, fingers in touching.items():
            if len(fingers) == 2:
                return name
        return None

    def in_hand(self, instance: str, *, min_lift_m: float = 0.03, reach_m: float = 0.12) -> bool:
        """Simulator truth for "picked": the gripper is closed and the object hangs off the
        table (raised over min_lift_m, touching no table) within reach_m of the hand across.

        Unlike held_object this does not need both fingers in contact at this instant: a
        curved object (a banana) can be carried wedged against one finger.
        """
        if not self.gripper_closed():
            return False
        pose = self.object_pose(instance)  # ConfigError for an unknown instance
        if float(pose.position_m[2]) <= min_lift_m:
            return False
        d = self.data
        for c in range(d.ncon):
            g1, g2 = int(d.contact.geom1[c]), int(d.contact.geom2[c])
            if self._table_geom in (g1, g2) and instance in (
                self._geom_object.get(g1),
                self._geom_object.get(g2),
            ):
                return False
        # Across only: a tall object held at its top has its origin far below the hand.
        hand = self.hand_pose().position_m
        return float(np.linalg.norm(pose.position_m[:2] - hand[:2])) <= reach_m

    # ------------------------------------------------------------------ motion
    def path_contacts(self, path_q: list[FloatArray]) -> tuple[list[str], list[str]]:
        """Along arm configurations: (robot geoms hitting the table, objects touched)."""
        scratch = mujoco.MjData(self.model)
        scratch.qpos[:] = self.data.qpos
        table_hits: list[str] = []
        touched: list[str] = []
        m = self.model
        for q in path_q:
            scratch.qpos[self._arm_qadr] = q
            mujoco.mj_kinematics(m, scratch)
            mujoco.mj_collision(m, scratch)
            for c in range(scratch.ncon):
                g1, g2 = int(scratch.contact.geom1[c]), int(scratch.contact.geom2[c])
                for robot, other in ((g1, g2), (g2, g1)):
                    if not self._robot_geom[robot] or self._robot_geom[other]:
                        continue
                    if other == self._table_geom:
                        name = m.geom(robot).name
                        if name not in table_hits:
                            table_hits.append(name)
                    elif other in self._geom_object:
                        obj = self._geom_object[other]
                        if obj not in touched:
                            touched.append(obj)
        return table_hits, touched

    def check_path(self, path_q: list[FloatArray], what: str) -> list[str]:
        """Raise CollisionError if the path hits the table; the objects it would touch."""
        table_hits, touched = self.path_contacts(path_q)
        if table_hits:
            raise CollisionError(f"{what} would hit the table with {', '.join(table_hits)}")
        return touched

    def run_arm_path(self, path_q: list[FloatArray], duration_s: float) -> None:
        """Follow arm waypoints with the position servos under full physics, then settle."""
        m, d = self.model, self.data
        dt = m.opt.timestep
        n = max(1, math.ceil(duration_s / dt))
        waypoints = np.asarray(path_q)
        last = len(waypoints) - 1
        chunk = 5
        for k in range(0, n, chunk):
            s = _smoothstep(min(1.0, (k + chunk) / n)) * last
            i = min(int(s), last - 1) if last > 0 else 0
            frac = s - i
            q = waypoints[i] if last == 0 else (1 - frac) * waypoints[i] + frac * waypoints[i + 1]
            d.ctrl[self._arm_act] = q
            mujoco.mj_step(m, d, nstep=chunk)
        d.ctrl[self._arm_act] = waypoints[-1]
        elapsed = 0.0
        while elapsed < 1.0:
            mujoco.mj_step(m, d, nstep=10)
            elapsed += 10 * dt
            if float(np.max(np.abs(d.qvel[self._arm_dofadr]))) < 2e-3:
                break

    # ------------------------------------------------------------------ sensors
    def wrist_camera_pose(self) -> Pose:
        """table_T_camera of the wrist camera (OpenCV convention)."""
        return self.hand_pose() @ baxter.hand_T_camera

    def _renderer(self, width_px: int, height_px: int) -> mujoco.Renderer:
        key = (width_px, height_px)
        if key not in self._renderers:
            self._renderers[key] = mujoco.Renderer(self.model, height=height_px, width=width_px)
        return self._renderers[key]

    def render(
        self,
        table_T_camera: Pose,
        *,
        width_px: int | None = None,
        height_px: int | None = None,
        fovy_deg: float | None = None,
        show_robot: bool = True,
    ) -> NDArray[np.uint8]:
        """RGB (H, W, 3) seen by a pinhole camera at table_T_camera (OpenCV convention)."""
        w = width_px or self.config.image_width_px
        h = height_px or self.config.image_height_px
        m = self.model
        # MuJoCo cameras look along -z with y up: flip the OpenCV y and z axes.
        rot_mj = table_T_camera.rotation @ np.diag([1.0, -1.0, -1.0])
        m.cam_pos[self._view_cam] = table_T_camera.position_m
        m.cam_quat[self._view_cam] = Pose.from_rotation(rot_mj, np.zeros(3)).quat_wxyz
        m.cam_fovy[self._view_cam] = self.config.camera_fovy_deg if fovy_deg is None else fovy_deg
        mujoco.mj_camlight(m, self.data)
        option = mujoco.MjvOption()
        option.geomgroup[:] = 0
        option.geomgroup[baxter.TABLE_GROUP] = 1
        option.geomgroup[VISUAL_GROUP] = 1
        option.geomgroup[baxter.ROBOT_GROUP] = 1 if show_robot else 0
        renderer = self._renderer(w, h)
        renderer.update_scene(self.data, camera=self._view_cam, scene_option=option)
        return np.asarray(renderer.render().copy())

    def render_wrist(self) -> NDArray[np.uint8]:
        """The wrist camera's RGB image (H, W, 3)."""
        return self.render(
            self.wrist_camera_pose(), show_robot=self.config.show_robot_in_wrist_camera
        )

    @property
    def true_hand_T_range(self) -> Pose:
        """Where the IR sensor really sits on the hand: the published mount plus the error."""
        error = np.asarray(self.config.range_mount_error_m, dtype=np.float64)
        return baxter.hand_T_range @ Pose(position_m=error)

    def range_true_m(self) -> float | None:
        """Noise-free IR reading: distance from the range origin along the beam, None if no hit.

        The beam only sees the table and objects' visual geoms, never the robot's own fingers.
        """
        table_T_range = self.hand_pose() @ self.true_hand_T_range
        groups = np.zeros(6, dtype=np.uint8)
        groups[baxter.TABLE_GROUP] = 1
        groups[VISUAL_GROUP] = 1
        geomid = np.zeros(1, dtype=np.int32)
        dist = mujoco.mj_ray(
            self.model,
            self.data,
            table_T_range.position_m,
            table_T_range.rotation[:, 2].copy(),
            groups,
            True,
            -1,
            geomid,
        )
        return None if dist < 0 else float(dist)

    def close(self) -> None:
        """Release the renderers' GL contexts."""
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers = {}
