"""Baxter's right arm and electric gripper: kinematic facts and the MJCF that models them.

Kinematics (joint origins, axes, position limits, velocity and effort limits) are the values
of Rethink Robotics' public description, `RethinkRobotics/baxter_common`,
file `baxter_description/urdf/baxter_simple.urdf` (generated there from baxter.urdf.xacro).
The gripper facts come from
`baxter_description/urdf/electric_gripper/rethink_electric_gripper.xacro` and
`.../electric_gripper/fingers/standard_narrow.xacro`; the wrist camera and IR range sensor
facts from `baxter_description/urdf/baxter_base/baxter_base.gazebo.xacro`.

Only the right arm is modelled (the left arm is a mirror image and not needed for one-arm
scanning); the torso and pedestal are one static body. Frames:

* the MuJoCo world frame is the table frame: table top at z = 0, z up, x away from the robot;
* the hand frame (site `hand`) sits midway between the fingertips, in the plane of the finger
  ends; its z axis is the approach direction (out of the gripper) and its x axis the finger
  closing axis. It is Baxter's `right_hand` frame turned by +90° about z (Baxter's fingers
  slide along its y axis) and moved out to the finger ends.
"""

from __future__ import annotations

import math

import numpy as np

from moc.errors import ConfigError
from moc.geometry import FloatArray, Pose, matrix_to_quat
from moc.robot.kinematics import SerialChain
from moc.types import Fingers, Workspace

JOINT_NAMES: tuple[str, ...] = ("s0", "s1", "e0", "e1", "w0", "w1", "w2")

# Position limits, rad (baxter_simple.urdf, joints right_s0 ... right_w2, <limit lower/upper>).
JOINT_LOWER_RAD = np.array(
    [-1.70167993878, -2.147, -3.05417993878, -0.05, -3.059, -1.57079632679, -3.059]
)
JOINT_UPPER_RAD = np.array([1.70167993878, 1.047, 3.05417993878, 2.618, 3.059, 2.094, 3.059])
# Velocity limits, rad/s (same file, <limit velocity>): shoulder/elbow 1.5, wrist 4.0.
JOINT_MAX_SPEED_RAD_S = np.array([1.5, 1.5, 1.5, 1.5, 4.0, 4.0, 4.0])
# Effort limits, N m (same file, <limit effort>); used as actuator force ranges.
JOINT_EFFORT_NM = np.array([50.0, 100.0, 50.0, 50.0, 15.0, 15.0, 15.0])

# Joint origins parent -> child as URDF (xyz m, rpy rad) for the right arm chain:
# torso -> right_arm_mount (fixed), then the 7 revolute joints, then right_wrist -> right_hand.
ARM_MOUNT_XYZ_M = (0.024645, -0.219645, 0.118588)
ARM_MOUNT_RPY_RAD = (0.0, 0.0, -0.7854)
_HALF_PI = math.pi / 2.0
JOINT_ORIGINS: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = (
    ((0.055695, 0.0, 0.011038), (0.0, 0.0, 0.0)),  # s0: mount -> upper_shoulder
    ((0.069, 0.0, 0.27035), (-_HALF_PI, 0.0, 0.0)),  # s1: upper_shoulder -> lower_shoulder
    ((0.102, 0.0, 0.0), (_HALF_PI, 0.0, _HALF_PI)),  # e0: lower_shoulder -> upper_elbow
    ((0.069, 0.0, 0.26242), (-_HALF_PI, -_HALF_PI, 0.0)),  # e1: upper_elbow -> lower_elbow
    ((0.10359, 0.0, 0.0), (_HALF_PI, 0.0, _HALF_PI)),  # w0: lower_elbow -> upper_forearm
    ((0.01, 0.0, 0.2707), (-_HALF_PI, -_HALF_PI, 0.0)),  # w1: upper_forearm -> lower_forearm
    ((0.115975, 0.0, 0.0), (_HALF_PI, 0.0, _HALF_PI)),  # w2: lower_forearm -> wrist
)
WRIST_TO_HAND_Z_M = 0.11355  # right_wrist -> right_hand (fixed joint "right_hand")
# Link masses, kg (URDF <inertial><mass>) and centres of mass in the link frame.
LINK_MASS_KG = (5.70044, 3.22698, 4.31272, 2.07206, 2.24665, 1.60979, 0.35093)
LINK_COM_M = (
    (0.01783, 0.00086, 0.19127),
    (0.06845, 0.00269, -0.00529),
    (-0.00276, 0.00132, 0.18086),
    (0.02611, 0.00159, -0.01117),
    (-0.00168, 0.0046, 0.13952),
    (0.06041, 0.00697, 0.006),
    (0.00198, 0.00125, 0.01855),
)
# Collision cylinders per link from the URDF (<collision> radius, length, centre z); the
# upper arm and forearm have a second cylinder on their "_visual" fixed links, expressed here
# in the moving link's frame (same axis; right_e0_fixed sits 0.005 m further out than
# right_e0, right_w0_fixed 0.01559 m further in than right_w0).
LINK_CYLINDERS: tuple[tuple[tuple[float, float, float], ...], ...] = (
    ((0.06, 0.2722, 0.1361),),
    ((0.06, 0.12, 0.0),),
    ((0.06, 0.107, -0.0535), (0.06, 0.273, 0.1415)),
    ((0.06, 0.10, 0.0),),
    ((0.06, 0.088, -0.044), (0.06, 0.272, 0.12041)),
    ((0.06, 0.10, 0.0),),
    ((0.06, 0.165, 0.0),),
)

# Electric gripper (rethink_electric_gripper.xacro, standard_narrow.xacro): the electric base
# sits 0.025 m out of right_hand, the finger joints 0.02 m further, fingers are 0.075 m long.
GRIPPER_BASE_Z_M = 0.025
FINGER_JOINT_Z_M = 0.02
FINGER_LENGTH_M = 0.075
FINGER_THICKNESS_M = 0.0135  # along the closing axis (finger_box_width)
FINGER_DEPTH_M = 0.01  # across the closing axis (finger_box_height)
FINGER_MASS_KG = 0.02
GRIPPER_MASS_KG = 0.3
# Stroke: Rethink's spec for the electric gripper gives 44 mm of travel (the URDF's two
# prismatic joints travel 2 x 20.833 mm); each finger moves half of it.
GRIPPER_STROKE_M = 0.044
HAND_SITE_Z_M = GRIPPER_BASE_Z_M + FINGER_JOINT_Z_M + FINGER_LENGTH_M  # right_hand -> finger ends
# The gripper base has finger slots 9.5 mm apart (rethink_electric_gripper.xacro: the finger
# offset is (slot - 1) * 0.0095 m): each slot further out widens the gap by 19 mm. The
# closed gap in the innermost slot is this simulation's choice (SimConfig).
FINGER_SLOT_PITCH_M = 0.0095
FINGER_SLOTS: tuple[str, ...] = ("slot-1", "slot-2", "slot-3", "slot-4")


def finger_slot_gap_m(slot: str, *, innermost_closed_gap_m: float = 0.005) -> float:
    """The closed finger gap with both fingers in a slot; ConfigError listing the slots."""
    if slot not in FINGER_SLOTS:
        raise ConfigError(f"unknown finger slot {slot!r}; choose from {', '.join(FINGER_SLOTS)}")
    return innermost_closed_gap_m + 2.0 * FINGER_SLOT_PITCH_M * FINGER_SLOTS.index(slot)


def finger_geometry(closed_gap_m: float) -> Fingers:
    """The fingers as moc.perception sees them, with the given closed gap."""
    return Fingers(
        closed_gap_m=closed_gap_m,
        open_gap_m=closed_gap_m + GRIPPER_STROKE_M,
        thickness_m=FINGER_THICKNESS_M,
        width_m=FINGER_DEPTH_M,
    )


# Sensor placements in Baxter's right_hand frame (baxter_simple.urdf joints right_hand_camera
# and right_hand_range); both look along right_hand +z.
CAMERA_XYZ_IN_RIGHT_HAND_M = (0.03825, 0.012, 0.015355)
RANGE_XYZ_IN_RIGHT_HAND_M = (0.032, -0.020245, 0.0288)
# Hand camera horizontal field of view (baxter_base.gazebo.xacro: horizontal_fov 1.3962634).
CAMERA_HFOV_DEG = 80.0
# IR range limits and noise (baxter_base.gazebo.xacro, sensor ir_right: range min 0.004,
# max 0.4, gaussianNoise 0.005).
RANGE_MIN_M = 0.004
RANGE_MAX_M = 0.4
RANGE_NOISE_SIGMA_M = 0.005

# Baxter on its stock pedestal has its base frame about 0.93 m above the floor; beside a
# standard 0.75 m table that puts the base 0.18 m above the table top. The base stands
# behind the table's near edge, offset in y so the right arm's reach is centred on y = 0.
BASE_XYZ_IN_TABLE_M = (-0.47, 0.305, 0.18)

# A few crane-ready joint configurations (hand pointing down in front of the right arm) used
# as IK seeds; chosen by hand, not from Baxter's software.
CRANE_SEEDS_RAD: tuple[tuple[float, ...], ...] = (
    (0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0),
    (0.3, -0.3, 0.0, 1.2, 0.0, 0.7, 0.0),
    (-0.4, -0.6, 0.0, 1.0, 0.0, 1.15, 0.0),
    (0.5, -0.9, 0.0, 1.9, 0.0, 0.6, 0.0),
    (-0.2, 0.2, 0.0, 1.8, 0.0, 1.1, 0.0),
)
HOME_Q_RAD = CRANE_SEEDS_RAD[0]

# Geom groups of the workcell (objects use moc.sim.objects.VISUAL_GROUP / COLLISION_GROUP).
TABLE_GROUP = 0
ROBOT_GROUP = 2


def rpy_to_matrix(rpy_rad: tuple[float, float, float]) -> FloatArray:
    """Rotation (3, 3) of URDF roll-pitch-yaw: Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    r, p, y = rpy_rad
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]], dtype=np.float64)
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]], dtype=np.float64)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]], dtype=np.float64)
    return np.asarray(rz @ ry @ rx)


# Baxter right_hand -> our hand-body frame: +90° about z, so x is the closing axis.
_RIGHT_HAND_R_GRIPPER = rpy_to_matrix((0.0, 0.0, _HALF_PI))


def _to_gripper(xyz: tuple[float, float, float]) -> FloatArray:
    """A point given in Baxter's right_hand frame, in the gripper-body frame."""
    return np.asarray(_RIGHT_HAND_R_GRIPPER.T @ np.asarray(xyz, dtype=np.float64))


_CAMERA_IN_GRIPPER = _to_gripper(CAMERA_XYZ_IN_RIGHT_HAND_M)
_RANGE_IN_GRIPPER = _to_gripper(RANGE_XYZ_IN_RIGHT_HAND_M)

# Camera frame, OpenCV convention. Baxter's right_hand_camera frame is right_hand turned by
# -90° about z; in our hand frame that is a half turn about z (x right = -hand x).
hand_T_camera = Pose.from_rotation(
    np.diag([-1.0, -1.0, 1.0]),
    np.array([_CAMERA_IN_GRIPPER[0], _CAMERA_IN_GRIPPER[1], _CAMERA_IN_GRIPPER[2] - HAND_SITE_Z_M]),
)
# Range frame: the IR beam leaves the origin along +z (the approach direction).
hand_T_range = Pose(
    position_m=np.array(
        [_RANGE_IN_GRIPPER[0], _RANGE_IN_GRIPPER[1], _RANGE_IN_GRIPPER[2] - HAND_SITE_Z_M]
    )
)


# Crane poses are reachable at any yaw over this region for hand heights 0.02 to
# WORKSPACE_MAX_HAND_Z_M (camera up to ~0.65 m, the highest registration view of the reference); found
# by sweeping moc.sim.ik over a grid on this model, checked by tests/sim/test_ik.py. Lower
# down the arm reaches further (to x ~ +0.3 at hand heights up to 0.45 m).
WORKSPACE_MAX_HAND_Z_M = 0.55
WORKSPACE = Workspace(x_min_m=-0.10, x_max_m=0.16, y_min_m=-0.36, y_max_m=0.30)


def _fmt(values: FloatArray | tuple[float, ...]) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def _quat_attr(rot: FloatArray) -> str:
    return _fmt(matrix_to_quat(rot))


# Geom attributes shared by the arm's links and the gripper body (the fingers have their own).
_ROBOT_ATTRS = (
    f'group="{ROBOT_GROUP}" contype="2" conaffinity="1" rgba="0.5 0.1 0.1 1" '
    'friction="0.8 0.01 0.001"'
)


def arm_xml(*, finger_closed_width_m: float) -> str:
    """The MJCF <body> of Baxter's base, right arm and gripper (a worldbody child)."""
    parts: list[str] = []
    base_pos = _fmt(BASE_XYZ_IN_TABLE_M)
    parts.append(f'<body name="baxter_base" pos="{base_pos}">')
    robot = _ROBOT_ATTRS
    # Static torso and pedestal: simple boxes/cylinders (the URDF uses meshes here).
    parts.append(f'<geom name="torso" type="box" size="0.12 0.16 0.3" pos="-0.06 0 0.25" {robot}/>')
    parts.append(
        f'<geom name="pedestal" type="cylinder" size="0.14 0.45" pos="-0.06 0 -0.5" {robot}/>'
    )
    mount_quat = _quat_attr(rpy_to_matrix(ARM_MOUNT_RPY_RAD))
    parts.append(f'<body name="right_arm_mount" pos="{_fmt(ARM_MOUNT_XYZ_M)}" quat="{mount_quat}">')
    for i, name in enumerate(JOINT_NAMES):
        # Each link body stays open: the next link nests inside it, the gripper in the last.
        parts.extend(_link_xml(i, name))
    parts.extend(_gripper_xml(finger_closed_width_m=finger_closed_width_m))
    parts.append("</body>" * len(JOINT_NAMES))
    parts.append("</body></body>")  # mount, base
    return "\n".join(parts)


def _link_xml(i: int, name: str) -> list[str]:
    """The opening of arm link i's <body>: its joint, inertia and collision cylinders."""
    robot = _ROBOT_ATTRS
    parts: list[str] = []
    xyz, rpy = JOINT_ORIGINS[i]
    quat = _quat_attr(rpy_to_matrix(rpy))
    parts.append(f'<body name="{name}_link" pos="{_fmt(xyz)}" quat="{quat}" gravcomp="1">')
    parts.append(
        f'<joint name="{name}" axis="0 0 1" range="{JOINT_LOWER_RAD[i]:.6f} '
        f'{JOINT_UPPER_RAD[i]:.6f}" armature="{0.5 if i < 4 else 0.1}" damping="1"/>'
    )
    mass = LINK_MASS_KG[i]
    inertia = 0.02 * mass if i < 6 else 0.0005
    parts.append(
        f'<inertial pos="{_fmt(LINK_COM_M[i])}" mass="{mass}" '
        f'diaginertia="{inertia:.5g} {inertia:.5g} {inertia:.5g}"/>'
    )
    for k, (radius, length, z_c) in enumerate(LINK_CYLINDERS[i]):
        parts.append(
            f'<geom name="{name}_col{k}" type="cylinder" size="{radius} {length / 2:.5f}" '
            f'pos="0 0 {z_c}" {robot}/>'
        )
    return parts


def _gripper_xml(*, finger_closed_width_m: float) -> list[str]:
    """The gripper <body> (inside the w2 link): hand, electric base, fingers and sensor sites."""
    robot = _ROBOT_ATTRS
    parts: list[str] = []
    # Inside the w2 link: right_hand and the gripper (our hand-body frame, x = closing axis).
    grip_quat = _quat_attr(_RIGHT_HAND_R_GRIPPER)
    parts.append(
        f'<body name="gripper" pos="0 0 {WRIST_TO_HAND_Z_M}" quat="{grip_quat}" gravcomp="1">'
    )
    parts.append(
        f'<inertial pos="0 0 0.03" mass="{GRIPPER_MASS_KG + 0.19125}" diaginertia="0.0006 0.0006 0.0004"/>'
    )
    parts.append(
        f'<geom name="hand_col" type="cylinder" size="0.04 0.0232" pos="0 0 -0.0232" {robot}/>'
    )
    # Electric gripper base: a cylinder along the closing axis (URDF radius 0.029, length 0.1).
    parts.append(
        f'<geom name="gripper_base_col" type="cylinder" size="0.029 0.05" '
        f'pos="0 0 {GRIPPER_BASE_Z_M}" quat="0.7071068 0 0.7071068 0" {robot}/>'
    )
    parts.extend(_fingers_xml(finger_closed_width_m=finger_closed_width_m))
    parts.append(
        f'<site name="hand" pos="0 0 {HAND_SITE_Z_M}" size="0.004" rgba="0 1 0 1" group="4"/>'
    )
    parts.append(
        f'<site name="ir_range" pos="{_fmt(_RANGE_IN_GRIPPER)}" size="0.003" rgba="0 0 1 1" group="4"/>'
    )
    parts.append(
        f'<site name="camera_mount" pos="{_fmt(_CAMERA_IN_GRIPPER)}" size="0.003" '
        'rgba="0 0 1 1" group="4"/>'
    )
    parts.append("</body>")  # gripper
    return parts


def _fingers_xml(*, finger_closed_width_m: float) -> list[str]:
    """The two finger bodies on their slide joints, finger_closed_width_m apart when closed."""
    parts: list[str] = []
    half_t, half_d, half_l = FINGER_THICKNESS_M / 2, FINGER_DEPTH_M / 2, FINGER_LENGTH_M / 2
    finger_z = GRIPPER_BASE_Z_M + FINGER_JOINT_Z_M
    half_stroke = GRIPPER_STROKE_M / 2
    finger = (
        f'group="{ROBOT_GROUP}" contype="2" conaffinity="1" rgba="0.15 0.15 0.15 1" '
        'friction="1.2 0.02 0.001" condim="4" solref="0.004 1" solimp="0.95 0.99 0.001"'
    )
    for side, sign in (("l", 1.0), ("r", -1.0)):
        x0 = sign * (finger_closed_width_m / 2 + half_t)
        parts.append(f'<body name="finger_{side}" pos="{x0:.6f} 0 {finger_z}" gravcomp="1">')
        parts.append(
            f'<joint name="finger_{side}" type="slide" axis="{sign:.0f} 0 0" '
            f'range="0 {half_stroke}" armature="0.1" damping="300" solreflimit="0.004 1"/>'
        )
        parts.append(
            f'<geom name="finger_{side}_col" type="box" size="{half_t} {half_d} {half_l}" '
            f'pos="0 0 {half_l}" mass="{FINGER_MASS_KG}" {finger}/>'
        )
        parts.append("</body>")
    return parts


def arm_actuators_xml(*, gripper_force_n: float) -> str:
    """The <actuator> children: a position servo per arm joint and the gripper drive."""
    lines = []
    for i, name in enumerate(JOINT_NAMES):
        kp = 3000.0 if i < 4 else 600.0
        lines.append(
            f'<position name="{name}" joint="{name}" kp="{kp}" dampratio="1" '
            f'ctrlrange="{JOINT_LOWER_RAD[i]:.6f} {JOINT_UPPER_RAD[i]:.6f}" '
            f'forcerange="{-JOINT_EFFORT_NM[i]} {JOINT_EFFORT_NM[i]}"/>'
        )
    # The gripper squeezes with a saturated position servo: its target lies beyond the fully
    # closed stop, so any object between the fingers feels the force limit.
    lines.append(
        f'<position name="gripper" joint="finger_l" kp="5000" ctrlrange="{-GRIPPER_CTRL_OVERSHOOT_M} '
        f'{GRIPPER_STROKE_M / 2 + GRIPPER_CTRL_OVERSHOOT_M}" '
        f'forcerange="{-2 * gripper_force_n} {2 * gripper_force_n}"/>'
    )
    return "\n".join(lines)


GRIPPER_CTRL_OVERSHOOT_M = 0.02


def arm_equality_xml() -> str:
    """The <equality> children: the two fingers move together like Baxter's single drive."""
    return '<joint joint1="finger_r" joint2="finger_l" polycoef="0 1 0 0 0" solref="0.004 1"/>'


def serial_chain() -> SerialChain:
    """The right arm's kinematic chain as Baxter publishes it (the URDF origins above): what
    a driver hands the calibration, the same chain the simulated arm is built from."""

    def origin(xyz: tuple[float, float, float], rpy: tuple[float, float, float]) -> Pose:
        return Pose.from_rotation(rpy_to_matrix(rpy), np.asarray(xyz, dtype=np.float64))

    base = Pose(position_m=np.asarray(BASE_XYZ_IN_TABLE_M, dtype=np.float64))
    return SerialChain(
        table_T_base=base @ origin(ARM_MOUNT_XYZ_M, ARM_MOUNT_RPY_RAD),
        joint_origins=tuple(origin(xyz, rpy) for xyz, rpy in JOINT_ORIGINS),
        flange_T_hand=Pose.from_rotation(
            _RIGHT_HAND_R_GRIPPER, np.array([0.0, 0.0, WRIST_TO_HAND_Z_M])
        )
        @ Pose(position_m=np.array([0.0, 0.0, HAND_SITE_Z_M])),
    )
