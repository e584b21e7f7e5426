"""Grasp bandits against analytic posteriors and synthetic Bernoulli problems with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from moc.errors import ConfigError
from moc.learning import BANDITS, StopRule, make_bandit
from moc.learning.bandits import APT, UCB1, PriorConfidenceBound, kl_bound


def test_stop_rule_matches_the_beta_posterior_in_closed_form() -> None:
    rule = StopRule()
    # Beta(a, 1) has P(μ > k) = 1 - k^a: three straight successes (a = 4) pass 0.7, two do not.
    assert float(rule.p_good(4.0, 1.0)) == pytest.approx(1 - 0.7**4)
    assert rule.accepts(4.0, 1.0) and not rule.accepts(3.0, 1.0)
    # Beta(1, b) has P(μ <= k) = 1 - (1 - k)^b: rejected after two failures, not after one.
    assert rule.rejects(1.0, 3.0) and not rule.rejects(1.0, 2.0)
    # The "near k" clause: P(0.5 < μ < 0.9) of Beta(8, 4) is about 0.75, P(μ > 0.7) only 0.42.
    assert float(rule.p_good(8.0, 4.0)) < 0.7 and rule.accepts(8.0, 4.0)
    with pytest.raises(ConfigError, match=r"threshold must be in \(0, 1\)"):
        StopRule(threshold=1.0)
    with pytest.raises(ConfigError, match="max_pulls"):
        StopRule(max_pulls=0)


def test_pcb_pulls_the_best_prior_first_and_its_first_trial_replaces_the_prior() -> None:
    bandit = PriorConfidenceBound([0.2, 0.9, 0.5], prior_strength=5.0)
    assert bandit.choose() == 1
    bandit.update(1, success=False)
    s, f = bandit.pseudo_counts()
    assert (s[1], f[1]) == (0.0, 1.0)  # the prior's 4.5 / 0.5 are gone
    assert (s[2], f[2]) == (2.5, 2.5)  # untried arms keep theirs
    assert bandit.choose() == 2  # (2.5 + 1) / 7 beats (0 + 1) / 3 and (1 + 1) / 7
    for _ in range(3):
        bandit.update(2, success=True)
    assert bandit.outcome.state == "accepted" and bandit.outcome.arm == 2
    assert bandit.choose() is None
    with pytest.raises(ConfigError, match="stopped"):
        bandit.update(0, success=True)


def test_ucb1_and_apt_indices_are_the_published_formulas() -> None:
    ucb = UCB1([0.5, 0.5, 0.5], prior_strength=0.0)
    for arm, wins in ((0, (True, True, False)), (1, (False,)), (2, (True, False))):
        for win in wins:
            ucb.successes[arm] += win
            ucb.failures[arm] += not win
    n = np.array([3.0, 1.0, 2.0])
    expected = np.array([2 / 3, 0.0, 0.5]) + np.sqrt(2 * math.log(7.0) / n)
    np.testing.assert_allclose(ucb._index(), expected)
    apt = APT([0.5, 0.9], prior_strength=2.0)
    # n = 2 pseudo-counts, posterior mean (S + 1) / (n + 2): 0.5 and 0.7.
    expected_apt = -math.sqrt(2.0) * (np.abs(np.array([0.5, 0.7]) - 0.7) + 0.2)
    np.testing.assert_allclose(apt._index(), expected_apt)
    assert apt.choose() == 1  # the arm sitting on the threshold is the least settled


def test_kl_bounds_solve_the_kl_equation() -> None:
    mean = np.array([0.5, 0.1, 0.9])
    n = np.array([10.0, 40.0, 5.0])
    level = 2.0
    upper = kl_bound(mean, n, level, upper=True)
    lower = kl_bound(mean, n, level, upper=False)
    assert np.all(upper > mean) and np.all(lower < mean)
    for q in (upper, lower):
        kl = mean * np.log(mean / q) + (1 - mean) * np.log((1 - mean) / (1 - q))
        np.testing.assert_allclose(n * kl, level, rtol=1e-3)
    assert kl_bound(np.array([0.3]), np.array([0.0]), level, upper=True)[0] == 1.0


def _run(name: str, payout: np.ndarray, seed: int) -> tuple[str, int | None, int]:
    rng = np.random.default_rng([seed, 9])
    bandit = make_bandit(name, np.full(len(payout), 0.5), prior_strength=0.0, seed=seed)
    while (arm := bandit.choose()) is not None:
        bandit.update(arm, bool(rng.random() < payout[arm]))
    outcome = bandit.outcome
    return outcome.state, outcome.arm, outcome.pulls


@pytest.mark.parametrize("name", sorted(BANDITS))
def test_every_bandit_stops_on_the_one_good_arm(name: str) -> None:
    payout = np.full(10, 0.05)
    payout[6] = 0.97
    for seed in range(5):
        state, arm, pulls = _run(name, payout, seed)
        assert (state, arm) == ("accepted", 6), (seed, state, arm, pulls)
        assert pulls <= 50


@pytest.mark.parametrize("name", sorted(BANDITS))
def test_every_bandit_gives_up_when_no_arm_is_good(name: str) -> None:
    payout = np.full(6, 0.02)
    state, arm, pulls = _run(name, payout, seed=0)
    assert state in ("exhausted", "gave_up") and arm is not None
    assert pulls <= 50


def test_bandits_are_seeded_and_bad_input_is_named() -> None:
    payout = np.linspace(0.1, 0.9, 12)
    assert _run("thompson", payout, 3) == _run("thompson", payout, 3)
    with pytest.raises(ConfigError, match="valid choices: pcb, thompson, ucb1"):
        make_bandit("greedy", [0.5])
    with pytest.raises(ConfigError, match=r"\[0, 1\]"):
        make_bandit("pcb", [0.5, 1.5])
    with pytest.raises(ConfigError, match="1-D"):
        make_bandit("pcb", np.zeros((2, 2)))
    with pytest.raises(ConfigError, match="prior_strength"):
        make_bandit("pcb", [0.5], prior_strength=-1.0)
    with pytest.raises(ConfigError, match=r"arm must be in \[0, 2\)"):
        make_bandit("ucb1", [0.5, 0.5]).update(2, success=True)


def test_probably_good_ranks_by_posterior_mass_above_k_and_accepts_at_its_own_confidence() -> None:
    bandit = make_bandit("probably-good", [0.5, 0.5, 0.8], prior_strength=1.0)
    rule = bandit.rule
    assert (rule.accept_probability, rule.epsilon) == (0.9, 0.0)
    # Prior Beta(1.8, 1.2) has more mass above 0.7 than Beta(1.5, 1.5): arm 2 goes first.
    assert bandit.choose() == 2
    for pull in range(6):
        assert bandit.outcome.state == "running", pull  # five straight successes: 0.88 < 0.9
        bandit.update(2, success=True)
    assert bandit.outcome.state == "accepted" and bandit.outcome.arm == 2
    # A given rule overrides the method's own.
    assert make_bandit("probably-good", [0.5], rule=StopRule()).rule == StopRule()
