"""SimRobot: the moc.robot.Robot interface on the MuJoCo workcell (its operator: moc.sim.operator)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from moc.errors import ConfigError, UnreachableError
from moc.geometry import FloatArray, Pose, crane_pose, crane_yaw, wrap_angle
from moc.robot.clock import Clock, TimeModel, joint_move_time_s
from moc.robot.kinematics import SerialChain
from moc.robot.lifecycle import Closes
from moc.sim import baxter, camera_sweep
from moc.sim.config import SimConfig
from moc.sim.ik import IKSolver
from moc.sim.operator import DISTRACTOR_SEED0, SimOperator
from moc.sim.range_sensor import RangeSensor
from moc.sim.workcell import Workcell
from moc.sim.wrist_camera import WristCamera

__all__ = ["DISTRACTOR_SEED0", "HOME_POSE", "SimOperator", "SimRobot"]
from moc.types import CameraIntrinsics, Fingers, GripResult, Image, RangeSample, Workspace

# Where the arm starts: a crane pose over the middle of the workspace.
HOME_POSE = crane_pose(0.0, 0.0, 0.40, 0.0)
# Cartesian waypoint spacing for straight-line hand motions.
_STEP_M = 0.01
_STEP_RAD = math.radians(3.0)
# Joint-space waypoint spacing when a straight line is not possible.
_JOINT_STEP_RAD = 0.02
# The joint limits (lower, upper), for the wrist's last joint's reach in yaw.
_W_LIMITS = (baxter.JOINT_LOWER_RAD, baxter.JOINT_UPPER_RAD)
# A straight-line waypoint may not jump further than this in any joint.
_MAX_WAYPOINT_JUMP_RAD = 0.3
# Baxter's published chain (its URDF), the same for every simulated arm.
_CHAIN = baxter.serial_chain()
# The gripper reports holding when the fingers stop this much short of fully closed.
HOLDING_MARGIN_M = 0.001


def profile_fraction(t_s: float, duration_s: float, ramp_s: float) -> float:
    """Fraction of a move done at t_s under the symmetric trapezoid of joint_move_time_s.

    ramp_s is the acceleration time; moves shorter than two ramps follow a triangle.
    """
    if duration_s <= 0.0:
        return 1.0
    t = min(max(t_s, 0.0), duration_s)
    ramp = min(ramp_s, duration_s / 2.0)
    if ramp <= 0.0:
        return t / duration_s
    v_max = 1.0 / (duration_s - ramp)  # the area under the velocity profile is 1
    if t < ramp:
        return 0.5 * v_max * t * t / ramp
    if t <= duration_s - ramp:
        return 0.5 * v_max * ramp + v_max * (t - ramp)
    return 1.0 - 0.5 * v_max * (duration_s - t) ** 2 / ramp


def joint_line(q0: FloatArray, q1: FloatArray) -> list[FloatArray]:
    """Waypoints (q0 first, q1 last) of a straight line in the joints, _JOINT_STEP_RAD apart."""
    steps = max(1, math.ceil(float(np.max(np.abs(q1 - q0))) / _JOINT_STEP_RAD))
    return [q0 + (q1 - q0) * (i / steps) for i in range(steps + 1)]


def path_travel_rad(path_q: list[FloatArray]) -> FloatArray:
    """Total angle (7,) each joint travels along a waypoint path."""
    return np.asarray(np.abs(np.diff(np.asarray(path_q), axis=0)).sum(axis=0))


class SimRobot(Closes):
    """Baxter's right arm in MuJoCo behind the moc.robot.Robot interface.

    Robot time follows moc.robot.TimeModel and Baxter's joint speed limits; free-space moves
    are executed kinematically (checked for collisions), moves that touch objects or carry
    one run full physics with the joint servos.
    """

    def __init__(
        self, config: SimConfig | None = None, *, time_model: TimeModel | None = None
    ) -> None:
        """A robot at its home crane pose with the gripper open."""
        self.config = config or SimConfig()
        self.time_model = time_model or TimeModel()
        self.clock = Clock()
        self.workcell = Workcell(self.config)
        self.operator = SimOperator(self.workcell)
        self.ik = IKSolver(min_hand_z_m=0.0)
        self._noise = np.random.default_rng([self.config.seed, 7])
        # The published camera (what the robot reports); the built one forms the images.
        self._intrinsics = CameraIntrinsics.from_fovy(
            self.config.image_width_px, self.config.image_height_px, self.config.camera_fovy_deg
        )
        flaws = self.workcell.imperfections
        self._wrist = WristCamera(
            flaws.camera, self._intrinsics, np.random.default_rng([self.config.seed, 31])
        )
        self._range = RangeSensor(flaws.range, np.random.default_rng([self.config.seed, 37]))
        self._arm_flaws = flaws.arm
        self._arm_ideal = flaws.arm == type(flaws.arm)()
        self._arm_rng = np.random.default_rng([self.config.seed, 41])
        # Where each joint came to rest around its last target (series-elastic play).
        self._rest_error = np.zeros(7)
        # What the encoders say: the robot's belief about its joints (the truth is the
        # workcell's, offset by the joints' zero errors and where they came to rest).
        self._q_belief = self.workcell.arm_q()
        self._set_arm(self.ik.solve(HOME_POSE, seed=self._q_belief))
        self.last_path_q: list[FloatArray] = [self._q_belief]

    def _encoders(self) -> FloatArray:
        """What the encoders read for the arm's true joints (physics may leave it off target)."""
        offset = np.asarray(self._arm_flaws.joint_offset_rad)
        return np.asarray(self.workcell.arm_q() - offset - self._rest_error)

    def _true_q(self, q_belief: FloatArray, rest_error: FloatArray) -> FloatArray:
        """Where the joints really are when the encoders read q_belief."""
        offset = np.asarray(self._arm_flaws.joint_offset_rad)
        return np.asarray(np.asarray(q_belief) + offset + rest_error, dtype=np.float64)

    def true_hand_pose(self, table_T_hand: Pose) -> Pose:
        """Where the hand truly ends up sent to table_T_hand (the arm's fixed joint errors,
        without a move's random rest error): for scoring, never for deciding."""
        q = self.ik.solve(table_T_hand, seed=np.asarray(self._q_belief))
        return self.ik.forward(self._true_q(q, np.zeros(7)))

    def _settle_error(self) -> FloatArray:
        """A new rest error for the next move (repeatability), drawn per joint."""
        sigma = self._arm_flaws.repeat_sigma_rad
        return np.asarray(self._arm_rng.normal(0.0, sigma, 7)) if sigma > 0 else np.zeros(7)

    def _set_arm(self, q_belief: FloatArray) -> None:
        """Put the arm kinematically where a command to q_belief leaves it."""
        self._q_belief = np.asarray(q_belief, dtype=np.float64).copy()
        if self._arm_ideal:
            self.workcell.set_arm_q(self._q_belief)
            return
        self._rest_error = self._settle_error()
        self.workcell.set_arm_q(self._true_q(self._q_belief, self._rest_error))

    def _true_path(self, path_q: list[FloatArray], rest_error: FloatArray) -> list[FloatArray]:
        """The joint path the arm really follows for a commanded one ending at rest_error."""
        if self._arm_ideal:
            return path_q
        n = max(1, len(path_q) - 1)
        start = self._rest_error
        return [
            self._true_q(q, start + (rest_error - start) * (i / n)) for i, q in enumerate(path_q)
        ]

    @property
    def identity(self) -> str:
        """This simulated robot's name (SimConfig.robot_identity: its profile and seed)."""
        return self.config.robot_identity

    @property
    def wrist_truth(self) -> WristCamera:
        """The wrist camera as built (true lens and mount): for scoring, never for deciding."""
        return self._wrist

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The wrist camera's intrinsics."""
        return self._intrinsics

    @property
    def kinematics(self) -> SerialChain:
        """The arm's published kinematic chain (moc.robot.kinematics.JointSensing): the one
        hand_pose() applies to the encoders."""
        return _CHAIN

    def joint_positions(self) -> FloatArray:
        """Arm joint angles (7,), rad, order s0 s1 e0 e1 w0 w1 w2, as the encoders read them."""
        return self._encoders() if self._arm_ideal else self._q_belief.copy()

    def hand_pose(self) -> Pose:
        """The hand's pose in the table frame as the robot knows it: its kinematics applied
        to its encoders (a lab arm's joint errors make this differ from the truth)."""
        if self._arm_ideal:
            return self.workcell.hand_pose()
        return self.ik.forward(self._q_belief)

    def _straight_path(self, q0: FloatArray, start: Pose, goal: Pose) -> list[FloatArray] | None:
        dist = float(np.linalg.norm(goal.position_m - start.position_m))
        angle = start.distance_to(goal)[1]
        n = max(1, math.ceil(dist / _STEP_M), math.ceil(angle / _STEP_RAD))
        rots = Rotation.from_quat(
            [np.roll(start.quat_wxyz, -1), np.roll(goal.quat_wxyz, -1)]
        )  # scipy wants x, y, z, w
        slerp = Slerp([0.0, 1.0], rots)
        path = [q0]
        for i in range(1, n + 1):
            s = i / n
            rot = slerp([s]).as_matrix()[0]
            pos = (1 - s) * start.position_m + s * goal.position_m
            try:
                q = self.ik.solve(Pose.from_rotation(rot, pos), seed=path[-1], restarts=False)
            except UnreachableError:
                return None
            if float(np.max(np.abs(q - path[-1]))) > _MAX_WAYPOINT_JUMP_RAD:
                return None
            path.append(q)
        return path

    def move_hand(self, table_T_hand: Pose, *, speed: float = 1.0) -> None:
        """Move the hand to a pose; raises UnreachableError naming the pose if it cannot."""
        wc = self.workcell
        q0 = self.joint_positions()
        start = self.hand_pose()
        # Solve the goal with restarts first: unreachable goals fail here, by name.
        q_goal = self.ik.solve(table_T_hand, seed=q0)
        path = self._straight_path(q0, start, table_T_hand)
        if path is None:
            path = joint_line(q0, q_goal)
        q_end = path[-1]
        # A straight hand line need not move each joint monotonically: charge what each
        # joint really travels along the path, not just its end-to-end change.
        duration = joint_move_time_s(
            path_travel_rad(path), baxter.JOINT_MAX_SPEED_RAD_S, self.time_model, speed=speed
        )
        self.last_path_q = path
        rest_error = self._settle_error() if not self._arm_ideal else self._rest_error
        true_path = self._true_path(path, rest_error)
        held = wc.held_object()
        touched = wc.check_path(true_path, f"move_hand to {table_T_hand}")
        if held is not None or touched:
            wc.run_arm_path(true_path, duration)
        else:
            wc.set_arm_q(true_path[-1])
        self._rest_error = rest_error
        self._q_belief = self._encoders() if held is not None or touched else np.array(q_end)
        self.clock.advance(duration)

    def camera(self) -> Image:
        """Capture a wrist-camera image (OpenCV camera frame in table_T_camera)."""
        wrist = self._wrist
        rgb = wrist.form(self.workcell.render_wrist(fovy_deg=wrist.render_fovy_deg))
        self.clock.advance(self.time_model.capture_time_s)
        return Image(
            rgb=rgb,
            intrinsics=self._intrinsics,
            # Where the robot believes the camera is: its hand pose and the published mount.
            table_T_camera=self.hand_pose() @ baxter.hand_T_camera,
            robot_time_s=self.clock.now_s,
        )

    def crane_yaw_range_rad(self, table_T_hand: Pose) -> tuple[float, float]:
        """The yaws the last joint (w2) alone turns a crane pose through, from the arm's
        solution for table_T_hand (seeded where the arm is): its joint limits mapped to yaw."""
        q = self.ik.solve(table_T_hand, seed=self.joint_positions())
        yaw = crane_yaw(self.ik.forward(q))
        turned = q.copy()
        turned[6] += 1e-3
        sign = 1.0 if wrap_angle(crane_yaw(self.ik.forward(turned)) - yaw) > 0 else -1.0
        ends = [yaw + sign * (float(limit[6]) - float(q[6])) for limit in _W_LIMITS]
        return min(ends), max(ends)

    def sweep_camera(self, waypoints: Sequence[Pose], *, speed: float = 1.0) -> list[Image]:
        """Move the hand through waypoints without stopping, a frame as it passes each.

        Each leg is a straight line in the joints. Each frame is posed where the robot
        believed the camera was when it asked for it, and is exposed the camera's latency
        later, over its exposure: a lab camera's frames are smeared by the motion
        (moc.sim.camera_sweep). Robot time is the one move's time.
        """
        if not waypoints:
            raise ConfigError("sweep_camera needs at least one waypoint")
        wc = self.workcell
        path = [self.joint_positions()]
        marks: list[int] = []
        for goal in waypoints:
            q0 = path[-1]
            q_goal = self._wrist_turn(q0, goal)
            if q_goal is None:
                q_goal = self.ik.solve(goal, seed=q0)  # unreachable goals fail here, by name
            path.extend(joint_line(q0, q_goal)[1:])
            marks.append(len(path) - 1)
        duration = joint_move_time_s(
            path_travel_rad(path), baxter.JOINT_MAX_SPEED_RAD_S, self.time_model, speed=speed
        )
        rest_error = self._settle_error() if not self._arm_ideal else self._rest_error
        true_path = np.asarray(self._true_path(path, rest_error))
        wc.check_path(list(true_path), f"sweep_camera through {len(waypoints)} poses")
        frames = self._sweep_frames(np.asarray(path), true_path, marks, duration)
        self.last_path_q = path
        self._rest_error = rest_error
        self._q_belief = np.array(path[-1])
        wc.set_arm_q(true_path[-1])
        self.clock.advance(duration)
        return frames

    def _wrist_turn(self, q0: FloatArray, goal: Pose) -> FloatArray | None:
        """q0 with only the last joint turned to reach goal, if that does (a crane pose
        turned in place): a fresh IK solution would wander in the arm's null space."""
        here = self.ik.forward(q0)
        turn = goal.distance_to(here)[1]
        for sign in (1.0, -1.0):
            q = np.array(q0, dtype=np.float64)
            q[6] += sign * turn
            if not baxter.JOINT_LOWER_RAD[6] <= q[6] <= baxter.JOINT_UPPER_RAD[6]:
                continue
            position_m, angle_rad = goal.distance_to(self.ik.forward(q))
            if position_m < 2e-4 and angle_rad < 1e-3:  # as close as an IK solution
                return q
        return None

    def _sweep_frames(
        self, path: FloatArray, true_path: FloatArray, marks: list[int], duration_s: float
    ) -> list[Image]:
        """The frames of a sweep (see sweep_camera), the clock still at the sweep's start."""
        motion_s = max(0.0, duration_s - self.time_model.settle_time_s)
        ramp = self.time_model.accel_time_s

        def progress(t_s: float, total_s: float) -> float:
            return profile_fraction(t_s, total_s, ramp)

        def fraction(t_s: float) -> float:
            return progress(min(max(t_s, 0.0), motion_s), motion_s)

        errors = self.workcell.imperfections.camera
        last = max(1, len(path) - 1)
        frames: list[Image] = []
        for mark in marks:
            t_s = camera_sweep.time_at_fraction(mark / last, motion_s, progress)
            centre_s = t_s + errors.frame_latency_s
            # The true camera at each instant, from one kinematic model so that only the
            # motion between instants shows (the smear), never a model's own offset.
            instants = [
                self.ik.forward(camera_sweep.path_point(true_path, fraction(centre_s + d)))
                @ self._wrist.hand_T_camera
                for d in (0.0, *camera_sweep.exposure_offsets_s(errors.exposure_s))
            ]
            centre = instants.pop(0)
            self.workcell.set_arm_q(camera_sweep.path_point(true_path, fraction(centre_s)))
            rendered = self.workcell.render_wrist(fovy_deg=self._wrist.render_fovy_deg)
            rgb = camera_sweep.smear(rendered, self._wrist.render_intrinsics, centre, instants)
            frames.append(
                Image(
                    rgb=self._wrist.form(rgb),
                    intrinsics=self._intrinsics,
                    # Where the robot believes the camera was when it asked for the frame.
                    table_T_camera=self.ik.forward(path[mark]) @ baxter.hand_T_camera,
                    robot_time_s=self.clock.now_s + t_s,
                )
            )
        return frames

    def _true_range_m(self) -> float | None:
        """What the IR sensor measures from its true pose, before noise."""
        wc = self.workcell
        return self._range.read(wc, wc.hand_pose() @ wc.true_hand_T_range)

    def range_m(self) -> float | None:
        """The IR range reading (distance from hand_T_range along +z), None when out of range.

        Gaussian noise (moc.sim.realism.RangeErrors.noise_sigma_m) is added to in-range
        readings.
        """
        true_m = self._true_range_m()
        self.clock.advance(self.time_model.range_read_time_s)
        return self._noisy_range(true_m)

    def _noisy_range(self, true_m: float | None) -> float | None:
        cfg = self.config
        if true_m is None or not cfg.range_min_m <= true_m <= cfg.range_max_m:
            return None
        sigma = self._range.errors.noise_sigma_m
        return float(true_m + self._noise.normal(0.0, sigma))

    def _sweep_reconfigure(self, start: Pose, goal: Pose) -> list[FloatArray] | None:
        """Joint-move to another IK branch at start from which a straight line reaches goal."""
        wc = self.workcell
        q0 = self.joint_positions()
        for seed in baxter.CRANE_SEEDS_RAD:
            try:
                q_start = self.ik.solve(start, seed=np.asarray(seed), restarts=False)
            except UnreachableError:
                continue
            path = self._straight_path(q_start, start, goal)
            if path is None:
                continue
            joint_path = joint_line(q0, q_start)
            wc.check_path(
                self._true_path(joint_path, self._rest_error),
                f"reconfigure at {start} for a range sweep",
            )
            self.clock.advance(
                joint_move_time_s(
                    path_travel_rad(joint_path), baxter.JOINT_MAX_SPEED_RAD_S, self.time_model
                )
            )
            self._set_arm(q_start)
            return path
        return None

    def sweep_range(
        self, table_T_hand_goal: Pose, *, speed: float = 1.0, rate_hz: float = 30.0
    ) -> list[RangeSample]:
        """Move the hand in a straight line to a pose, streaming range readings at rate_hz.

        Readings are taken along the kinematic path at the times the arm's speed profile
        puts the hand there; robot time is the move's time, with no stop per reading.
        """
        if not 0.0 < rate_hz <= 1000.0:
            raise ConfigError(f"rate_hz must be in (0, 1000], got {rate_hz}")
        wc = self.workcell
        q0 = self.joint_positions()
        start = self.hand_pose()
        self.ik.solve(table_T_hand_goal, seed=q0)  # unreachable goals fail here, by name
        path = self._straight_path(q0, start, table_T_hand_goal)
        if path is None:
            # The arm's current branch cannot follow the line: reconfigure at the start
            # pose (an ordinary joint move, charged) to a branch that can.
            path = self._sweep_reconfigure(start, table_T_hand_goal)
        if path is None:
            raise UnreachableError(
                f"no straight hand line from {start} to {table_T_hand_goal} for a range sweep"
            )
        duration = joint_move_time_s(
            path_travel_rad(path), baxter.JOINT_MAX_SPEED_RAD_S, self.time_model, speed=speed
        )
        wc.check_path(
            self._true_path(path, self._rest_error), f"sweep_range to {table_T_hand_goal}"
        )
        motion_s = max(0.0, duration - self.time_model.settle_time_s)
        t0 = self.clock.now_s
        waypoints = np.asarray(path)
        last = len(waypoints) - 1
        samples: list[RangeSample] = []
        for k in range(math.floor(motion_s * rate_hz) + 1):
            t_s = k / rate_hz
            s = profile_fraction(t_s, motion_s, self.time_model.accel_time_s) * last
            i = min(int(s), last - 1) if last > 0 else 0
            frac = s - i
            q = waypoints[i] if last == 0 else (1 - frac) * waypoints[i] + frac * waypoints[i + 1]
            wc.set_arm_q(self._true_q(q, self._rest_error) if not self._arm_ideal else q)
            # The reading is stamped with the pose the robot believes the sensor had.
            believed = wc.hand_pose() if self._arm_ideal else self.ik.forward(q)
            samples.append(
                RangeSample(
                    table_T_range=believed @ baxter.hand_T_range,
                    range_m=self._noisy_range(self._true_range_m()),
                    robot_time_s=t0 + t_s,
                )
            )
        self.last_path_q = path
        self._set_arm(path[-1])
        self.clock.advance(duration)
        return samples

    @property
    def fingers(self) -> Fingers:
        """The gripper's fingers as they are now mounted."""
        return baxter.finger_geometry(self.workcell.config.finger_closed_width_m)

    @property
    def finger_slots(self) -> Mapping[str, Fingers]:
        """The fingers of every slot of Baxter's gripper, innermost first."""
        innermost = self.operator.innermost_gap_m
        return {
            slot: baxter.finger_geometry(
                baxter.finger_slot_gap_m(slot, innermost_closed_gap_m=innermost)
            )
            for slot in baxter.FINGER_SLOTS
        }

    @property
    def hand_T_camera(self) -> Pose:
        """Where the wrist camera sits on the hand (Baxter's camera mount)."""
        return baxter.hand_T_camera

    @property
    def workspace(self) -> Workspace:
        """The region where the simulated arm reaches crane poses at every yaw."""
        return baxter.WORKSPACE

    @property
    def max_hand_z_m(self) -> float:
        """The highest hand height at which crane poses reach the whole workspace."""
        return baxter.WORKSPACE_MAX_HAND_Z_M

    def close(self) -> None:
        """Release the MuJoCo workcell (its renderer)."""
        self.workcell.close()

    def open_gripper(self) -> None:
        """Open the gripper fully (physics runs, so a held object drops)."""
        self.workcell.run_gripper(closed=False)
        self.clock.advance(self.time_model.gripper_time_s)

    def close_gripper(self) -> GripResult:
        """Close the gripper until the fingers stop; report the opening and whether it holds."""
        force_n = self.workcell.run_gripper(closed=True)
        self.clock.advance(self.time_model.gripper_time_s)
        width_m = self.workcell.finger_width_m()
        holding = width_m > self.workcell.config.finger_closed_width_m + HOLDING_MARGIN_M
        return GripResult(width_m=width_m, holding=holding, force_n=force_n if holding else 0.0)
