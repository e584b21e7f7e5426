"""Inverse kinematics for the simulated Baxter arm: damped least squares with restarts."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from moc.errors import UnreachableError
from moc.geometry import FloatArray, Pose
from moc.sim import baxter

# What counts as reached: well inside the 1 mm / 0.5° promised to callers.
ACCEPT_POS_M = 5e-4
ACCEPT_ROT_RAD = math.radians(0.25)
# Iteration stops early once this close.
_TOL_POS_M = 5e-5
_TOL_ROT_RAD = math.radians(0.02)
_MAX_STEP_RAD = 0.25
_LIMIT_MARGIN_RAD = 1e-4


def _rotvec(rot: FloatArray) -> FloatArray:
    """Axis-angle vector (3,) of a rotation matrix (3, 3)."""
    cos_a = max(-1.0, min(1.0, (float(np.trace(rot)) - 1.0) / 2.0))
    angle = math.acos(cos_a)
    vee = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    if angle < 1e-6:
        return np.asarray(0.5 * vee)
    if angle > math.pi - 1e-4:
        # Near a half turn the skew part vanishes; take the axis from the symmetric part.
        sym = (rot + np.eye(3)) / 2.0
        axis = sym[:, int(np.argmax(np.diag(sym)))]
        axis = axis / np.linalg.norm(axis)
        return np.asarray(axis * angle)
    return np.asarray(vee * (angle / (2.0 * math.sin(angle))))


def _pose_str(pose: Pose) -> str:
    p = pose.position_m
    q = pose.quat_wxyz
    return (
        f"table_T_hand(position_m=({p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}), "
        f"quat_wxyz=({q[0]:.4f}, {q[1]:.4f}, {q[2]:.4f}, {q[3]:.4f}))"
    )


class IKSolver:
    """Solves table_T_hand -> 7 arm joint angles on a private arm-only MuJoCo model."""

    def __init__(self, *, min_hand_z_m: float = 0.0, max_iters: int = 120) -> None:
        """min_hand_z_m: targets whose hand origin is lower (inside the table) are refused."""
        xml = (
            '<mujoco model="baxter_ik"><compiler angle="radian" autolimits="true"/>'
            f"<worldbody>{baxter.arm_xml(finger_closed_width_m=0.005)}"
            "</worldbody></mujoco>"
        )
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self.min_hand_z_m = min_hand_z_m
        self.max_iters = max_iters
        ids = [self.model.joint(n).id for n in baxter.JOINT_NAMES]
        self._qadr = np.array([self.model.jnt_qposadr[i] for i in ids])
        self._dofadr = np.array([self.model.jnt_dofadr[i] for i in ids])
        self._site = self.model.site("hand").id
        self._w2 = ids[-1]
        self._lo = baxter.JOINT_LOWER_RAD + _LIMIT_MARGIN_RAD
        self._hi = baxter.JOINT_UPPER_RAD - _LIMIT_MARGIN_RAD
        self._jacp = np.zeros((3, self.model.nv))
        self._jacr = np.zeros((3, self.model.nv))
        s1_body = self.model.body("s1_link").id
        mujoco.mj_kinematics(self.model, self.data)
        self._shoulder_m = self.data.xpos[s1_body].copy()
        # Longest possible shoulder -> hand distance: the sum of every link offset after s1.
        self._reach_m = float(
            sum(np.linalg.norm(xyz) for xyz, _ in baxter.JOINT_ORIGINS[2:])
            + baxter.WRIST_TO_HAND_Z_M
            + baxter.HAND_SITE_Z_M
        )

    def forward(self, q_rad: FloatArray) -> Pose:
        """table_T_hand for joint angles q_rad (7,)."""
        self._set(q_rad)
        return Pose.from_rotation(
            self.data.site_xmat[self._site].reshape(3, 3), self.data.site_xpos[self._site]
        )

    def _set(self, q_rad: FloatArray) -> None:
        self.data.qpos[self._qadr] = q_rad
        mujoco.mj_kinematics(self.model, self.data)

    def _error(self, pos_t: FloatArray, rot_t: FloatArray) -> FloatArray:
        pos = self.data.site_xpos[self._site]
        rot = self.data.site_xmat[self._site].reshape(3, 3)
        return np.concatenate([pos_t - pos, _rotvec(rot_t @ rot.T)])

    def _seeds(self, seed: FloatArray | None) -> list[FloatArray]:
        seeds: list[FloatArray] = []
        if seed is not None:
            seeds.append(np.clip(np.asarray(seed, dtype=np.float64), self._lo, self._hi))
        seeds.extend(np.array(base, dtype=np.float64) for base in baxter.CRANE_SEEDS_RAD)
        return seeds

    def _descend(
        self, q0: FloatArray, pos_t: FloatArray, rot_t: FloatArray, *, full: bool = True
    ) -> tuple[FloatArray, float, float]:
        """Damped least squares from q0; full=False ignores yaw about the approach axis."""
        q = q0.copy()
        damping = 1e-4
        best = (q.copy(), math.inf, math.inf)
        z_t = rot_t[:, 2]
        for _ in range(self.max_iters):
            self._set(q)
            if full:
                err = self._error(pos_t, rot_t)
            else:
                z_c = self.data.site_xmat[self._site].reshape(3, 3)[:, 2]
                err = np.concatenate([pos_t - self.data.site_xpos[self._site], np.cross(z_c, z_t)])
            pos_err = float(np.linalg.norm(err[:3]))
            rot_err = float(np.linalg.norm(err[3:]))
            if pos_err + 0.1 * rot_err < best[1] + 0.1 * best[2]:
                best = (q.copy(), pos_err, rot_err)
            if pos_err < _TOL_POS_M and rot_err < _TOL_ROT_RAD:
                break
            mujoco.mj_comPos(self.model, self.data)
            mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self._site)
            jac_r = self._jacr[:, self._dofadr]
            if not full:
                # Only the approach axis matters: drop rotation about it from the task.
                z_c = self.data.site_xmat[self._site].reshape(3, 3)[:, 2]
                jac_r = (np.eye(3) - np.outer(z_c, z_c)) @ jac_r
            jac = np.vstack([self._jacp[:, self._dofadr], jac_r])
            dq = jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(6), err)
            # Joints pinned at a limit and pushed outward drop out of this step.
            pinned = ((q <= self._lo) & (dq < 0)) | ((q >= self._hi) & (dq > 0))
            if np.any(pinned):
                jac[:, pinned] = 0.0
                dq = jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(6), err)
            step = float(np.max(np.abs(dq)))
            if step > _MAX_STEP_RAD:
                dq *= _MAX_STEP_RAD / step
            q = np.clip(q + dq, self._lo, self._hi)
        return best

    def _match_yaw(self, q: FloatArray, rot_t: FloatArray) -> FloatArray:
        """q with w2 turned so the hand's yaw about its approach axis matches rot_t."""
        q = q.copy()
        self._set(q)
        rot = self.data.site_xmat[self._site].reshape(3, 3)
        delta = float(np.dot(_rotvec(rot_t @ rot.T), self.data.xaxis[self._w2]))
        w2 = q[6] + delta
        for shift in (0.0, 2 * math.pi, -2 * math.pi):
            if self._lo[6] <= w2 + shift <= self._hi[6]:
                w2 += shift
                break
        q[6] = float(np.clip(w2, self._lo[6], self._hi[6]))
        return q

    def solve(
        self, table_T_hand: Pose, *, seed: FloatArray | None = None, restarts: bool = True
    ) -> FloatArray:
        """Joint angles (7,) that put the hand at table_T_hand within 1 mm and 0.5°.

        Tries the seed (normally the current joints) first, then crane-ready seeds; raises
        UnreachableError naming the pose when none converges inside the joint limits.
        """
        pos_t = np.asarray(table_T_hand.position_m, dtype=np.float64)
        rot_t = table_T_hand.rotation
        if pos_t[2] < self.min_hand_z_m:
            raise UnreachableError(
                f"{_pose_str(table_T_hand)} is unreachable: the hand would be "
                f"{self.min_hand_z_m - pos_t[2]:.3f} m below the table surface"
            )
        dist = float(np.linalg.norm(pos_t - self._shoulder_m))
        if dist > self._reach_m:
            raise UnreachableError(
                f"{_pose_str(table_T_hand)} is unreachable: {dist:.3f} m from the shoulder, "
                f"the arm reaches at most {self._reach_m:.3f} m"
            )
        seeds = self._seeds(seed) if restarts or seed is None else [np.asarray(seed)]
        best_pos, best_rot = math.inf, math.inf
        for i, q0 in enumerate(seeds):
            if i == 0 and seed is not None:
                # The current joints are usually close: refine directly, no repositioning.
                q, pos_err, rot_err = self._descend(q0, pos_t, rot_t)
                if pos_err <= ACCEPT_POS_M and rot_err <= ACCEPT_ROT_RAD:
                    return q
            # Reach the position and approach axis first, then set the yaw with w2 and refine;
            # turning w2 late keeps it from winding into its limit while the arm swings.
            q5, _, _ = self._descend(q0, pos_t, rot_t, full=False)
            q, pos_err, rot_err = self._descend(self._match_yaw(q5, rot_t), pos_t, rot_t)
            if pos_err <= ACCEPT_POS_M and rot_err <= ACCEPT_ROT_RAD:
                return q
            if pos_err + 0.1 * rot_err < best_pos + 0.1 * best_rot:
                best_pos, best_rot = pos_err, rot_err
        raise UnreachableError(
            f"{_pose_str(table_T_hand)} is unreachable within the joint limits: best attempt "
            f"missed by {best_pos * 1000:.1f} mm and {math.degrees(best_rot):.2f} deg"
        )
