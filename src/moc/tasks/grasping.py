"""Picking and learning a model's object on any robot: the fingers its grasps are for
mounted, the servo at the model's heights with fallbacks."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from moc.model import ObjectModel
from moc.robot import Operator, Robot
from moc.tasks.fingers import finger_groups, mount_fingers, pick_config
from moc.tasks.heights import servo_fallback_heights_m, servo_height_m
from moc.tasks.learn import LearnResult, LearnState, learn_grasps
from moc.tasks.pick import PickResult, locate_and_pick
from moc.tasks.servo import ServoResult

# Learning moves to wider fingers after this many attempts with the mounted ones all fail.
ESCALATE_AFTER_FAILURES = 8


def pick_with_model(
    robot: Robot,
    operator: Operator,
    model: ObjectModel,
    start_xy_m: tuple[float, float],
    grasp_index: int,
    *,
    shake: bool = True,
) -> tuple[PickResult, ServoResult | None]:
    """locate_and_pick at the model's servo height, then its higher registration heights,
    with the fingers the grasp is for; shake=False skips the shake after the lift (an
    object to be placed should not swing in the fingers)."""
    mount_fingers(robot, operator, model.grasps.proposals[grasp_index].finger_gap_m)
    config = pick_config(robot)
    return locate_and_pick(
        robot,
        model,
        start_xy_m=start_xy_m,
        height_m=servo_height_m(robot, model),
        fallback_heights_m=servo_fallback_heights_m(robot, model),
        grasp_index=grasp_index,
        config=config if shake else dataclasses.replace(config, shake_m=0.0),
    )


def learn_with_model(
    robot: Robot,
    operator: Operator,
    model: ObjectModel,
    object_name: str,
    start_xy_m: tuple[float, float],
    *,
    algorithm: str,
    budget: int,
    seed: int,
    on_attempt: Callable[[int, PickResult], None] | None = None,
) -> LearnResult:
    """learn_grasps at the model's servo height and its fallbacks, one finger slot at a
    time, in the model's order (finger_groups).

    Wider fingers are mounted (human time) only when ESCALATE_AFTER_FAILURES attempts with
    the narrower ones lifted nothing or their learner gave up; the budget is shared.
    """
    groups = finger_groups(model)
    robot_t0, human_t0 = robot.clock.now_s, operator.clock.now_s
    current = model
    made = successes = lost = 0
    state = LearnState.BUDGET
    for number, (gap, indices) in enumerate(groups):
        if made + lost >= budget:
            break
        mount_fingers(robot, operator, gap)
        last = number == len(groups) - 1
        done = made + lost

        def forward(n: int, result: PickResult, done: int = done) -> None:
            if on_attempt is not None:
                on_attempt(done + n, result)

        learned = learn_grasps(
            robot,
            operator,
            current,
            object_name=object_name,
            start_xy_m=start_xy_m,
            height_m=servo_height_m(robot, current),
            fallback_heights_m=servo_fallback_heights_m(robot, current),
            algorithm=algorithm,
            budget=budget - done,
            seed=seed,
            config=pick_config(robot),
            arms=indices,
            stop_after_failures=None if last else ESCALATE_AFTER_FAILURES,
            on_attempt=forward,
        )
        current = learned.model
        made += learned.attempts
        successes += learned.successes
        lost += learned.not_localized
        state = learned.state
        if not state.moves_on:
            break  # accepted, or the budget ran out
    return LearnResult(
        model=current,
        attempts=made,
        successes=successes,
        not_localized=lost,
        robot_time_s=robot.clock.now_s - robot_t0,
        human_time_s=operator.clock.now_s - human_t0,
        state=state,
        chosen_index=current.grasps.chosen_index,
    )
