"""The grasp-learning loop: a bandit picks grasps, the robot tries them, every try is kept.

One arm per grasp proposal of the model, with the proposal's prior pseudo-counts (S = μ,
F = 1 − μ). Each attempt localizes the object, executes the arm's grasp and judges it from
the robot's own sensors (moc.tasks.pick); a success is put back down where it was picked, a
failure is reset by the operator (human time). Every attempt goes into the model's
grasps.yaml with its outcome, robot time and evidence, and the posterior of each tried
proposal into its estimates, so a later pick uses the learned grasp and learning can resume
where it stopped: earlier attempts are replayed into the bandit before new ones are made.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from enum import StrEnum

from moc.errors import ConfigError
from moc.learning import Bandit, make_bandit
from moc.model import GraspAttempt, GraspData, GraspEstimate, ObjectModel
from moc.robot import Operator, Robot
from moc.tasks.pick import PickConfig, PickResult, locate_and_pick
from moc.tasks.place import put_back
from moc.tasks.servo import ServoResult


class LearnState(StrEnum):
    """How a learning run ended (a str, so reports carry the plain word)."""

    ACCEPTED = "accepted"  # the bandit accepted a grasp
    GAVE_UP = "gave_up"  # the bandit judged no grasp good enough
    EXHAUSTED = "exhausted"  # every grasp was rejected
    BUDGET = "budget"  # the attempts ran out first
    NO_SUCCESS = "no_success"  # stop_after_failures attempts on these arms all failed

    @property
    def moves_on(self) -> bool:
        """Whether wider fingers (the next finger slot) are worth trying after this end."""
        return self in (LearnState.NO_SUCCESS, LearnState.GAVE_UP, LearnState.EXHAUSTED)


@dataclass(frozen=True, kw_only=True)
class LearnResult:
    """The model with the new attempts and estimates, and what learning cost."""

    model: ObjectModel
    attempts: int  # new grasp attempts this run (recorded in the model)
    successes: int
    not_localized: int  # tries that found no object to grasp (not grasp attempts)
    robot_time_s: float
    human_time_s: float
    state: LearnState
    # when stop_after_failures attempts lifted nothing
    chosen_index: int | None


def replay(bandit: Bandit, model: ObjectModel, arms: Sequence[int] | None = None) -> int:
    """Feed the model's recorded attempts to a fresh bandit; how many it took.

    arms: the proposal index of each bandit arm (default: arm i is proposal i); attempts on
    other proposals are skipped.
    """
    indices = range(len(model.grasps.proposals)) if arms is None else arms
    arm_of = {index: arm for arm, index in enumerate(indices)}
    taken = 0
    for attempt in model.grasps.attempts:
        if bandit.outcome.state != "running":
            break
        arm = arm_of.get(attempt.grasp_index)
        if arm is None:
            continue
        bandit.update(arm, attempt.outcome == "success")
        taken += 1
    return taken


def best_grasp_index(model: ObjectModel) -> int:
    """The grasp a pick should use: the learned one if any, else the most successful
    estimate with at least one success, else the first proposal.

    A model lists its proposals best first: a scan by score, fit_grasps the best-fitting
    fingers' grasps first (comfortable before tight). The top score across every finger
    slot is no choice: scores a few percent apart flip between slots with small changes of
    the height map, and a grasp for wide fingers closes on nothing of a thin object."""
    grasps = model.grasps
    if not grasps.proposals:
        raise ConfigError(f"model {model.metadata.id} has no grasp proposals")
    if grasps.chosen_index is not None:
        return grasps.chosen_index
    tried = [e for e in grasps.estimates if e.successes > 0]
    if tried:
        return max(tried, key=lambda e: e.mean).grasp_index
    return 0


def learn_grasps(
    robot: Robot,
    operator: Operator,
    model: ObjectModel,
    *,
    object_name: str,
    start_xy_m: tuple[float, float],
    height_m: float,
    fallback_heights_m: Sequence[float] = (),
    algorithm: str = "probably-good",
    budget: int = 50,
    seed: int = 0,
    config: PickConfig | None = None,
    arms: Sequence[int] | None = None,
    stop_after_failures: int | None = None,
    on_attempt: Callable[[int, PickResult], None] | None = None,
) -> LearnResult:
    """Run up to budget new grasp attempts on the object the operator has put near start_xy_m.

    height_m (then fallback_heights_m) selects the servo's registration template; arms are
    the proposals to learn over (default: all; e.g. those of the fingers now mounted).
    stop_after_failures: end (state "no_success") once that many attempts on these arms,
    earlier ones included, have all failed. on_attempt(number, result) is called after each
    try, while a picked object is still held (progress, or a benchmark's ground-truth check
    of the self-label).
    """
    indices = _learn_arms(model, budget, arms, stop_after_failures)
    proposals = model.grasps.proposals
    bandit = make_bandit(
        algorithm, [proposals[i].score for i in indices], prior_strength=1.0, seed=seed
    )
    replay(bandit, model, indices)
    attempts = list(model.grasps.attempts)
    tried, lifted = _tried_and_lifted(attempts, indices)
    state: LearnState | None = None
    robot_t0, human_t0 = robot.clock.now_s, operator.clock.now_s
    made = successes = lost = 0
    xy = start_xy_m
    while made + lost < budget and (arm := bandit.choose()) is not None:
        if stop_after_failures is not None and tried >= stop_after_failures and not lifted:
            state = LearnState.NO_SUCCESS
            break
        result, servo = locate_and_pick(
            robot, model, start_xy_m=xy, height_m=height_m,
            fallback_heights_m=fallback_heights_m, grasp_index=indices[arm], config=config,
        )  # fmt: skip
        if on_attempt is not None:
            on_attempt(made + lost + 1, result)  # before the object is put down or reset
        xy = _ready_table(robot, operator, model, object_name, result, servo, config) or xy
        if result.grasp_index is None:
            # The servo found nothing: no grasp was tried, so the arm learns nothing. It still
            # spends the budget, so an object that has gone cannot loop forever.
            lost += 1
            continue
        bandit.update(arm, result.success)
        tried += 1
        lifted += int(result.success)
        attempts.append(_attempt_record(indices[arm], result))
        made += 1
        successes += int(result.success)
    if state is None:
        running = bandit.outcome.state == "running"
        state = LearnState.BUDGET if running else LearnState(bandit.outcome.state)
    chosen = _chosen_index(bandit, model, indices)
    grasps = GraspData(
        proposals=proposals,
        attempts=tuple(attempts),
        estimates=tuple(_estimates(bandit, model, indices, attempts)),
        chosen_index=chosen,
    )
    return LearnResult(
        model=dataclasses.replace(model, grasps=grasps),
        attempts=made,
        successes=successes,
        not_localized=lost,
        robot_time_s=robot.clock.now_s - robot_t0,
        human_time_s=operator.clock.now_s - human_t0,
        state=state,
        chosen_index=chosen,
    )


def _learn_arms(
    model: ObjectModel, budget: int, arms: Sequence[int] | None, stop_after_failures: int | None
) -> list[int]:
    """The proposal indices to learn over; ConfigError naming what is out of range."""
    if budget < 0:
        raise ConfigError(f"budget must be >= 0, got {budget}")
    if stop_after_failures is not None and stop_after_failures < 1:
        raise ConfigError(f"stop_after_failures must be >= 1, got {stop_after_failures}")
    proposals = model.grasps.proposals
    if not proposals:
        raise ConfigError(f"model {model.metadata.id} has no grasp proposals to learn from")
    indices = list(range(len(proposals))) if arms is None else [int(i) for i in arms]
    if not indices or len(set(indices)) != len(indices):
        raise ConfigError(f"arms must be distinct proposal indices, got {list(indices)}")
    if not all(0 <= i < len(proposals) for i in indices):
        raise ConfigError(
            f"arms must be proposal indices in [0, {len(proposals)}), got {list(indices)}"
        )
    return indices


def _chosen_index(bandit: Bandit, model: ObjectModel, indices: Sequence[int]) -> int | None:
    """The grasp learning settled on: the bandit's accepted arm, else a grasp accepted
    earlier on other arms (other fingers), which stays chosen."""
    if bandit.accepted is not None:
        return indices[bandit.accepted]
    previous = model.grasps.chosen_index
    return previous if previous is not None and previous not in set(indices) else None


def _estimates(
    bandit: Bandit, model: ObjectModel, indices: Sequence[int], attempts: Sequence[GraspAttempt]
) -> list[GraspEstimate]:
    """Each tried grasp's counts and mean: the bandit's posterior for its arms, the earlier
    estimate (or the counts' Laplace mean) for grasps of other arms."""
    arm_of = {index: arm for arm, index in enumerate(indices)}
    earlier = {e.grasp_index: e for e in model.grasps.estimates}
    estimates = []
    alpha, beta = bandit.posterior()
    for index in sorted({a.grasp_index for a in attempts}):
        wins = sum(a.grasp_index == index and a.outcome == "success" for a in attempts)
        losses = sum(a.grasp_index == index and a.outcome == "failure" for a in attempts)
        if index in arm_of:
            mean = float(alpha[arm_of[index]] / (alpha[arm_of[index]] + beta[arm_of[index]]))
        else:
            mean = earlier[index].mean if index in earlier else (wins + 1.0) / (wins + losses + 2.0)
        estimates.append(
            GraspEstimate(
                grasp_index=index,
                successes=float(wins),
                failures=float(losses),
                mean=mean,
            )
        )
    return estimates


def _ready_table(
    robot: Robot,
    operator: Operator,
    model: ObjectModel,
    object_name: str,
    result: PickResult,
    servo: ServoResult | None,
    config: PickConfig | None,
) -> tuple[float, float] | None:
    """Make the table ready for the next try: a held object is put down where it was (no
    human needed; where it is now is returned), anything else is reset by the operator."""
    if result.success and servo is not None:
        put_back(robot, result, servo, model, config=config)
        position = servo.table_T_object.position_m
        return float(position[0]), float(position[1])
    robot.open_gripper()
    operator.reset_object(object_name)
    return None


def _attempt_record(grasp_index: int, result: PickResult) -> GraspAttempt:
    """The experience a try leaves in the model: the grasp, success or failure, evidence."""
    return GraspAttempt(
        grasp_index=grasp_index,
        outcome="success" if result.success else "failure",
        robot_time_s=result.robot_time_s,
        timestamp=datetime.now(UTC),
        evidence={"outcome": result.outcome.value, **result.evidence},
    )


def _tried_and_lifted(attempts: Sequence[GraspAttempt], indices: Sequence[int]) -> tuple[int, int]:
    """How many earlier attempts used these arms, and how many of those lifted the object."""
    members = set(indices)
    tried = sum(a.grasp_index in members for a in attempts)
    lifted = sum(a.grasp_index in members and a.outcome == "success" for a in attempts)
    return tried, lifted
