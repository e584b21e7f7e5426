"""Pick and place in the simulator: a scanned box is localized, grasped, judged and put down."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from moc.errors import CollisionError, ConfigError
from moc.geometry import Pose, crane_pose, crane_yaw
from moc.model import GraspData, ObjectModel, read_model, write_model
from moc.perception.registration import registered_frame
from moc.scan.basic import scan_object
from moc.sim.config import SimConfig
from moc.sim.robot import SimRobot
from moc.tasks.heights import servo_height_m
from moc.tasks.learn import LearnResult, best_grasp_index, learn_grasps
from moc.tasks.pick import (
    PICK_OUTCOMES,
    START_OFFSET_M,
    PickConfig,
    PickResult,
    axis_grasp,
    locate_and_pick,
    servo_view,
    start_gate_m,
    template_masks,
    view_change,
)
from moc.tasks.place import place
from moc.tasks.servo import servo_to_object

# A textured 3.1 x 6.1 x 6.5 cm box (proc:box:6). A plain one-colour box is not localized:
# its template is mostly table texture, which stays where the box was scanned.
BOX = "proc:box:6"


@pytest.fixture(scope="module")
def scanned(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[SimRobot, ObjectModel]]:
    """One basic scan of the box, shared by the tests below."""
    cache = tmp_path_factory.mktemp("pick_cache")
    robot = SimRobot(SimConfig(realism="ideal", cache_dir=str(cache)))
    result = scan_object(
        robot,
        robot.operator,
        BOX,
        kind="basic",
        seed=2,
        calibration_cache_dir=Path(cache) / "calibration",
    )
    # Simulator truth at scan time, only to score where the box ends up.
    SCAN_POSE[BOX] = robot.workcell.object_pose(robot.operator.instance(BOX))
    yield robot, result.model
    robot.workcell.close()


SCAN_POSE: dict[str, Pose] = {}


def _true_registered(robot: SimRobot, model: ObjectModel, template: int) -> Pose:
    """Where the model's registered frame truly is now (simulator truth, for scoring only)."""
    now_T = robot.workcell.object_pose(robot.operator.instance(BOX))
    return now_T @ SCAN_POSE[BOX].inverse() @ registered_frame(model.registration[template])


@pytest.mark.slow
def test_a_box_is_picked_and_placed_within_a_centimetre(
    scanned: tuple[SimRobot, ObjectModel],
) -> None:
    robot, model = scanned
    robot.operator.place_object(BOX, x_m=0.04, y_m=-0.10, yaw_rad=0.6)
    # Detection's box centre is near the object, not on it: start the servo 2 cm off.
    grasp = axis_grasp(model)  # across the narrow side, in the middle
    picked, servo = locate_and_pick(
        robot, model, start_xy_m=(0.055, -0.085), height_m=servo_height_m(robot, model), grasp=grasp
    )
    assert servo is not None
    assert picked.outcome == "success", picked.evidence
    assert robot.workcell.held_object() == robot.operator.instance(BOX)
    assert picked.evidence["lifted_width_m"] == pytest.approx(0.031, abs=0.004)
    # The camera's look from the servo's view: the box is no longer standing there.
    assert picked.evidence["camera_view_change"] > PickConfig().look_back_min_change
    target = (-0.03, 0.12, -0.4)
    seconds = place(
        robot,
        picked,
        model=model,
        servo_template_index=servo.registration.template_index,
        x_m=target[0],
        y_m=target[1],
        yaw_rad=target[2],
    )
    assert seconds > 0 and robot.workcell.held_object() is None
    now = _true_registered(robot, model, servo.registration.template_index)
    assert math.dist(now.position_m[:2], target[:2]) < 0.01
    # A box looks the same turned by 180°: yaw is judged modulo that. (It turns a few
    # degrees as the fingers let go: 5.1° in the last run.)
    yaw_error = (crane_yaw(now) - target[2] + math.pi / 2) % math.pi - math.pi / 2
    assert abs(yaw_error) < math.radians(6)


@pytest.mark.slow
def test_self_labels_agree_with_the_simulator_on_scripted_grasps(
    scanned: tuple[SimRobot, ObjectModel],
) -> None:
    """Scripted successes and failures: the robot's own verdict against the simulator's truth."""
    robot, model = scanned
    proposals = model.grasps.proposals
    instance = robot.operator.instance(BOX)
    centre = axis_grasp(model)
    # The same grasp turned 90°: the fingers close along the 6.1 cm side, but only 1 cm of
    # stroke past the 3.1 cm the box leaves them, so they land on its top or push it away.
    along = replace(centre, theta_rad=centre.theta_rad + math.pi / 2)
    # Shifted 5 cm off the box: the fingers close on air.
    beside = replace(
        centre,
        x_m=centre.x_m + 0.05 * math.cos(centre.theta_rad + math.pi / 2),
        y_m=centre.y_m + 0.05 * math.sin(centre.theta_rad + math.pi / 2),
    )
    cases = {
        "good": (centre, PickConfig()),
        # Fingertips stopping 8 cm above the table close over the 6.5 cm box top: nothing held.
        "too_high": (centre, PickConfig(grasp_depth_m=1e-3, min_grasp_z_m=0.08)),
        "beside": (beside, PickConfig()),
        "along": (along, PickConfig()),
        "proposal_0": (proposals[0], PickConfig()),
    }
    verdicts = {}
    for name, (grasp, config) in cases.items():
        robot.operator.place_object(BOX, x_m=0.0, y_m=0.05, yaw_rad=0.2)
        picked, _ = locate_and_pick(
            robot,
            model,
            start_xy_m=(0.0, 0.05),
            height_m=servo_height_m(robot, model),
            grasp=grasp,
            config=config,
        )
        assert picked.outcome in PICK_OUTCOMES
        truly_held = robot.workcell.in_hand(instance)
        verdicts[name] = (picked.success, truly_held, picked.outcome)
        robot.open_gripper()
        robot.operator.reset_object(BOX)
    assert verdicts["good"][:2] == (True, True), verdicts
    assert verdicts["too_high"][2] == verdicts["beside"][2] == "missed", verdicts
    # Every verdict, success or not, agrees with the simulator.
    assert all(said == truth for said, truth, _ in verdicts.values()), verdicts
    assert len(proposals) > 0 and np.isfinite(proposals[0].score)
    # Not a successful pick: nothing to place.
    with pytest.raises(ConfigError, match="successful pick"):
        place(robot, picked, model=model, servo_template_index=0, x_m=0.0, y_m=0.0, yaw_rad=0.0)


@pytest.mark.slow
def test_learning_records_every_attempt_and_resumes(
    scanned: tuple[SimRobot, ObjectModel], tmp_path: Path
) -> None:
    robot, model = scanned
    instance = robot.operator.instance(BOX)
    robot.operator.place_object(BOX, x_m=0.02, y_m=0.0, yaw_rad=-0.3)
    agree: list[bool] = []

    def check(number: int, result: PickResult) -> None:
        held = robot.workcell.in_hand(instance)
        agree.append(result.success == held)

    def learn(start: ObjectModel, budget: int, **extra: object) -> LearnResult:
        return learn_grasps(
            robot,
            robot.operator,
            start,
            object_name=BOX,
            start_xy_m=(0.02, 0.0),
            height_m=servo_height_m(robot, model),
            budget=budget,
            **extra,  # type: ignore[arg-type]
        )

    first = learn(model, 4, on_attempt=check)
    assert first.attempts + first.not_localized == 4 or first.state != "budget"
    assert all(agree) and len(agree) == first.attempts + first.not_localized
    grasps = first.model.grasps
    assert len(grasps.attempts) == first.attempts >= 1
    assert all(a.evidence["outcome"] in PICK_OUTCOMES for a in grasps.attempts)
    assert first.robot_time_s > 0 and first.human_time_s >= 0
    tried = {a.grasp_index for a in grasps.attempts}
    assert {e.grasp_index for e in grasps.estimates} == tried
    # Written and read back, then resumed: the earlier attempts are replayed, not redone.
    write_model(first.model, tmp_path / "box")
    again = read_model(tmp_path / "box")
    assert again.grasps.attempts == grasps.attempts
    second = learn(again, 1)
    assert second.model.grasps.attempts[: len(grasps.attempts)] == grasps.attempts
    assert len(second.model.grasps.attempts) == len(grasps.attempts) + second.attempts
    assert best_grasp_index(second.model) in range(len(model.grasps.proposals))


@pytest.mark.slow
def test_learning_over_some_arms_stops_when_they_lift_nothing(
    scanned: tuple[SimRobot, ObjectModel],
) -> None:
    """arms restricts learning to some proposals; stop_after_failures ends a hopeless set."""
    robot, model = scanned
    robot.operator.place_object(BOX, x_m=0.0, y_m=0.02, yaw_rad=0.2)
    good = axis_grasp(model)
    # The fingers close on the table beside it, on either side.
    beside = (replace(good, x_m=good.x_m + 0.07), replace(good, x_m=good.x_m - 0.07))
    three = replace(model, grasps=GraspData(proposals=(good, *beside)))

    def learn(start: ObjectModel, arms: list[int], **extra: object) -> LearnResult:
        return learn_grasps(
            robot,
            robot.operator,
            start,
            object_name=BOX,
            start_xy_m=(0.0, 0.02),
            height_m=servo_height_m(robot, model),
            algorithm="pcb",
            arms=arms,
            **extra,  # type: ignore[arg-type]
        )

    # pcb would try the other arm next; one failure with nothing lifted ends it here.
    hopeless = learn(three, [1, 2], budget=10, stop_after_failures=1)
    assert hopeless.state == "no_success" and hopeless.attempts == 1
    (first,) = hopeless.model.grasps.attempts
    assert first.grasp_index in (1, 2) and first.outcome == "failure"
    assert hopeless.chosen_index is None
    # The other arm, resumed from that model: its attempt is kept, the new ones are on 0.
    resumed = learn(hopeless.model, [0], budget=3, stop_after_failures=1)
    attempts = resumed.model.grasps.attempts
    assert attempts[0] == first
    assert {a.grasp_index for a in attempts[1:]} == {0} and resumed.successes >= 1
    estimates = {e.grasp_index: e for e in resumed.model.grasps.estimates}
    assert (estimates[first.grasp_index].successes, estimates[first.grasp_index].failures) == (0, 1)
    assert estimates[0].successes == resumed.successes
    with pytest.raises(ConfigError, match="arms must be"):
        learn(three, [0, 0], budget=1)
    with pytest.raises(ConfigError, match=r"arms must be proposal indices in \[0, 3\)"):
        learn(three, [3], budget=1)


@pytest.mark.slow
def test_the_camera_look_sees_an_object_that_stayed(
    scanned: tuple[SimRobot, ObjectModel],
) -> None:
    """The look-back check: the same view with the box still there barely changes; with
    the box gone, much of it does."""
    robot, model = scanned
    robot.operator.place_object(BOX, x_m=-0.02, y_m=0.05, yaw_rad=1.0)
    servo = servo_to_object(
        robot,
        model.registration,
        start_xy_m=(-0.02, 0.05),
        yaw_rad=0.0,
        height_m=servo_height_m(robot, model),
    )
    before = servo_view(robot, servo)
    robot.move_hand(crane_pose(0.1, -0.1, 0.3, 0.0))  # away and back, as a pick does
    stayed = view_change(before, servo_view(robot, servo))
    assert stayed < PickConfig().look_back_min_change / 3
    robot.operator.place_object(BOX, x_m=0.15, y_m=-0.15, yaw_rad=0.0)
    gone = view_change(before, servo_view(robot, servo))
    assert gone > 3 * PickConfig().look_back_min_change
    with pytest.raises(ConfigError, match="views differ in size"):
        view_change(before, before[:-1])


def test_the_template_masks_reach_past_the_object_on_its_own_robot_only(
    scanned: tuple[SimRobot, ObjectModel],
) -> None:
    robot, model = scanned
    own = template_masks(model, robot.identity)
    other = template_masks(model, "another-robot")
    assert own is not None and other is not None and len(own) == len(model.registration)
    for wide, narrow in zip(own, other, strict=True):
        assert wide is not None and narrow is not None
        # The other robot's mask lies inside the own one, a ring narrower all round.
        assert np.all(narrow <= wide) and narrow.sum() < 0.8 * wide.sum()
    assert template_masks(replace(model, depth=None), robot.identity) is None


def test_the_servo_start_gate_widens_with_a_tall_objects_parallax() -> None:
    """An 18 cm box seen from 52 cm lands 1.5 times as far out: the gate grows with it."""
    assert start_gate_m(None, 0.52) == pytest.approx(START_OFFSET_M)
    assert start_gate_m(0.0, 0.52) == pytest.approx(START_OFFSET_M)
    assert start_gate_m(0.18, 0.52) == pytest.approx(START_OFFSET_M * 0.52 / 0.34)
    assert start_gate_m(0.40, 0.52) == pytest.approx(2 * START_OFFSET_M)  # capped
    assert start_gate_m(0.60, 0.52) == pytest.approx(START_OFFSET_M)  # above the camera


def test_an_unlearned_pick_takes_the_models_first_grasp_not_the_top_score() -> None:
    from moc.model import GraspEstimate, GraspProposal

    narrow = (0.005, 0.049)
    wide = (0.062, 0.106)
    # fit_grasps' order: the best-fitting (narrow) fingers first; a wide-finger grasp
    # scoring a few percent higher comes later and is not the first pick's.
    proposals = (
        GraspProposal(x_m=0.0, y_m=0.0, theta_rad=0.0, score=0.80, finger_gap_m=narrow),
        GraspProposal(x_m=0.01, y_m=0.0, theta_rad=0.0, score=0.78, finger_gap_m=narrow),
        GraspProposal(x_m=0.0, y_m=0.01, theta_rad=1.0, score=0.83, finger_gap_m=wide),
    )
    grasps = GraspData(proposals=proposals)
    # best_grasp_index reads only the model's grasps.
    assert best_grasp_index(SimpleNamespace(grasps=grasps)) == 0
    # Experience outranks the order: a grasp that worked is the one to use.
    tried = replace(
        grasps, estimates=(GraspEstimate(grasp_index=2, successes=2.0, failures=0.0, mean=0.9),)
    )
    assert best_grasp_index(SimpleNamespace(grasps=tried)) == 2


class _TableHigherHere:
    """The robot with the table 8 mm higher than it believes near one point: a lab arm's
    joint errors put its hand lower there than where it picked (the simulator would refuse
    the move as a collision; here the double refuses it first)."""

    def __init__(self, robot: SimRobot, xy_m: tuple[float, float], floor_z_m: float) -> None:
        self.inner, self.xy_m, self.floor_z_m = robot, xy_m, floor_z_m
        self.refused: list[float] = []

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)

    def move_hand(self, table_T_hand: Pose, *, speed: float = 1.0) -> None:
        """SimRobot.move_hand, refused below floor_z_m within 10 cm of xy_m."""
        z_m = float(table_T_hand.position_m[2])
        if math.dist(table_T_hand.position_m[:2], self.xy_m) < 0.1 and z_m < self.floor_z_m:
            self.refused.append(z_m)
            raise CollisionError(f"move_hand to z {z_m:.3f} m would hit the table")
        self.inner.move_hand(table_T_hand, speed=speed)


@pytest.mark.slow
def test_a_place_the_fingers_cannot_reach_is_put_down_a_little_higher(
    scanned: tuple[SimRobot, ObjectModel],
) -> None:
    robot, model = scanned
    robot.operator.place_object(BOX, x_m=0.04, y_m=-0.10, yaw_rad=0.6)
    picked, servo = locate_and_pick(
        robot,
        model,
        start_xy_m=(0.04, -0.10),
        height_m=servo_height_m(robot, model),
        grasp=axis_grasp(model),
    )
    assert servo is not None and picked.outcome == "success", picked.evidence
    assert picked.table_T_grasp is not None
    grasp_z_m = float(picked.table_T_grasp.position_m[2])
    target = (-0.03, 0.12)
    higher = _TableHigherHere(robot, target, floor_z_m=grasp_z_m + 0.008)
    place(
        higher,  # type: ignore[arg-type]
        picked,
        model=model,
        servo_template_index=servo.registration.template_index,
        x_m=target[0],
        y_m=target[1],
        yaw_rad=0.0,
    )
    # 2 and 6 mm up were refused, 12 mm was clear: put down there, not dropped from the lift.
    assert [round(z - grasp_z_m, 3) for z in higher.refused] == [0.002, 0.006]
    assert robot.workcell.held_object() is None
    now = _true_registered(robot, model, servo.registration.template_index)
    assert math.dist(now.position_m[:2], target) < 0.015
