"""One placement: the operator puts the object at random, the robot servos to it."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from moc.errors import MocError, UnreachableError
from moc.geometry import Pose, crane_pose
from moc.jobs.common import REACH_Z_M
from moc.perception.registration import Localizer, registered_frame
from moc.robot.calibrated import sent_pose
from moc.robot.interface import Robot
from moc.sim.baxter import WORKSPACE
from moc.sim.robot import SimRobot
from moc.sim.truth import SimTruth
from moc.tasks.servo import servo_to_object

from .methods import final_view_ablations
from .scan import Scanned
from .scoring import errors, yaw_modulo_deg

START_RADIUS_M = 0.03
MARGIN_M = 0.03  # placements stay this far inside WORKSPACE


def gripper_scorer(
    robot: Robot, sim: SimRobot, motion: Pose, scanned: Scanned, k: int
) -> Callable[[Pose], tuple[float, float]]:
    """(position error mm of the gripper sent to an estimate, yaw error deg) for estimates
    of an object moved by motion since the scan, registered with template k (robot: as it
    sees itself, sim: the same robot simulated, for the truth)."""
    truth = SimTruth(sim)
    target = motion.transform_point(np.asarray(scanned.reached_m[k]))
    frame = motion @ registered_frame(scanned.crops[k])

    def score(estimate: Pose) -> tuple[float, float]:
        x_m, y_m = (float(v) for v in estimate.position_m[:2])
        try:
            sent = sent_pose(robot, crane_pose(x_m, y_m, REACH_Z_M, 0.0))
            reached = truth.hand_pose_reached(sent).position_m
        except UnreachableError:
            # An estimate the arm cannot reach (a method's wild miss): the gripper does not
            # get there; its miss is the estimate's own distance from the target.
            reached = estimate.position_m
        _, yaw_deg = errors(estimate, frame)
        return 1000.0 * math.hypot(target[0] - reached[0], target[1] - reached[1]), yaw_deg

    return score


def placement(
    robot: Robot,
    sim: SimRobot,
    rng: np.random.Generator,
    name: str,
    p: int,
    scanned: Scanned,
    localizers: dict[str, Localizer],
) -> dict[str, object]:
    """The operator places the object at random; the robot servos to it from near the mark
    (robot acts and sees; sim is the same simulated robot, for its operator and the truth).

    The position error is the gripper's: where the hand truly goes sent to the estimate,
    against where it truly went sent over the registered frame at scan time, moved with the
    object since (the robot acts in its own frame, which a lab arm's joint errors put a few
    mm off the world's; moc.jobs.common.truth_errors scores the jobs the same way). In the
    ideal world both are the frames themselves."""
    x = float(rng.uniform(WORKSPACE.x_min_m + MARGIN_M, WORKSPACE.x_max_m - MARGIN_M))
    y = float(rng.uniform(WORKSPACE.y_min_m + MARGIN_M, WORKSPACE.y_max_m - MARGIN_M))
    yaw = float(rng.uniform(-math.pi, math.pi))
    sim.operator.place_object(name, x_m=x, y_m=y, yaw_rad=yaw)
    r = START_RADIUS_M * math.sqrt(float(rng.uniform()))
    a = float(rng.uniform(-math.pi, math.pi))
    start = (x + r * math.cos(a), y + r * math.sin(a))
    now_T_object = sim.workcell.object_pose(scanned.inst)
    row: dict[str, object] = {
        "object": name,
        "placement": p,
        "x_m": x,
        "y_m": y,
        "yaw_deg": math.degrees(yaw),
        "servo_height_m": scanned.servo_h,
    }
    crops = scanned.crops
    try:
        t0 = time.perf_counter()
        res = servo_to_object(
            robot,
            crops,
            start_xy_m=start,
            yaw_rad=0.0,
            height_m=scanned.servo_h,
            localizer=localizers["ours"],
        )
        wall = time.perf_counter() - t0
    except MocError as exc:
        row.update(failed=f"{type(exc).__name__}: {exc}")
        return row
    # The servo's one template: the crop nearest its height (its registration's index
    # counts in that one-template list).
    k = min(range(len(crops)), key=lambda i: abs(crops[i].height_m - scanned.servo_h))
    score = gripper_scorer(robot, sim, now_T_object @ scanned.scan_T_object.inverse(), scanned, k)
    pos, yaw_raw = score(res.table_T_object)
    pos1, yaw1_raw = score(res.estimates[0])
    row.update(
        pos_err_mm=pos,
        yaw_err_deg=yaw_modulo_deg(yaw_raw, scanned.scored_order),
        yaw_err_deg_raw=yaw_raw,
        yaw_defined=res.yaw_defined,
        symmetry_order=res.symmetry_order,
        single_shot_yaw_err_deg_raw=yaw1_raw,
        iterations=res.iterations,
        converged=res.converged,
        score=res.registration.score,
        single_shot_pos_err_mm=pos1,
        single_shot_yaw_err_deg=yaw_modulo_deg(yaw1_raw, scanned.scored_order),
        robot_time_s=res.robot_time_s,
        wall_time_s=wall,
    )
    row.update(final_view_ablations(robot, crops[k], score, scanned.scored_order, localizers))
    return row
