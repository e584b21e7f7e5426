"""Grasp bandits: one arm per crane grasp, Beta posteriors, a sampling rule and a stopping rule.

Every algorithm here shares one interface (Bandit: choose, update, recommend, outcome) and
the original system's stopping rule (StopRule, REFERENCE.md "Grasp learning"): an arm is
accepted when the Beta posterior of its own trials says P(μ > k) ≥ 0.7 or
P(k − ε < μ < k + ε) ≥ 0.7, rejected when P(μ ≤ k) > 0.95, and learning gives up after 50
pulls. They differ only in
which arm they pull next (the sampling rule) and, when stopped without an accepted arm,
which they recommend. Priors come from grasp proposals: an arm whose proposal scored μ₀ starts
with pseudo-counts S = e·μ₀ successes and F = e·(1 − μ₀) failures (prior strength e).

Pure NumPy and SciPy, seeded: the same seed, priors and rewards give the same pulls.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import beta as beta_dist

from moc.errors import ConfigError

State = Literal["running", "accepted", "gave_up", "exhausted"]


@dataclass(frozen=True, kw_only=True)
class StopRule:
    """The original's accept / reject / give-up rule under each arm's Beta posterior."""

    threshold: float = 0.7  # k: a grasp is good when it succeeds more often than this
    epsilon: float = 0.2
    accept_probability: float = 0.7
    reject_probability: float = 0.95
    max_pulls: int = 50

    def __post_init__(self) -> None:
        for name in ("threshold", "accept_probability", "reject_probability"):
            value = getattr(self, name)
            if not 0.0 < value < 1.0:
                raise ConfigError(f"StopRule.{name} must be in (0, 1), got {value}")
        if not 0.0 <= self.epsilon < 1.0:
            raise ConfigError(f"StopRule.epsilon must be in [0, 1), got {self.epsilon}")
        if self.max_pulls < 1:
            raise ConfigError(f"StopRule.max_pulls must be >= 1, got {self.max_pulls}")

    def p_good(self, alpha: ArrayLike, beta: ArrayLike) -> NDArray[np.float64]:
        """P(μ > k) under Beta(alpha, beta), elementwise."""
        return np.asarray(beta_dist.sf(self.threshold, alpha, beta), dtype=np.float64)

    def accepts(self, alpha: float, beta: float) -> bool:
        """Whether an arm with posterior Beta(alpha, beta) is good enough to stop on."""
        k, eps = self.threshold, self.epsilon
        near = float(beta_dist.cdf(min(1.0, k + eps), alpha, beta)) - float(
            beta_dist.cdf(max(0.0, k - eps), alpha, beta)
        )
        return float(self.p_good(alpha, beta)) >= self.accept_probability or (
            near >= self.accept_probability
        )

    def rejects(self, alpha: float, beta: float) -> bool:
        """Whether an arm with posterior Beta(alpha, beta) is surely below k."""
        return float(beta_dist.cdf(self.threshold, alpha, beta)) > self.reject_probability


@dataclass(frozen=True, kw_only=True)
class Outcome:
    """Where a bandit stands: running, accepted (arm), gave_up or exhausted (all rejected)."""

    state: State
    arm: int | None  # the accepted arm, or the recommendation once stopped otherwise
    pulls: int


class Bandit(ABC):
    """Beta-Bernoulli arms with proposal priors, the StopRule, and a sampling rule (_index)."""

    name: ClassVar[str]
    # The original replaced an arm's prior pseudo-counts by its first real trial.
    replaces_prior: ClassVar[bool] = False
    # The stopping rule used when none is given (the original's, unless a method has its own).
    default_rule: ClassVar[StopRule] = StopRule()

    def __init__(
        self,
        prior_mean: ArrayLike,
        *,
        prior_strength: float = 1.0,
        rule: StopRule | None = None,
        seed: int = 0,
    ) -> None:
        """Arms with prior success rates prior_mean (n,) in [0, 1] at pseudo-count strength."""
        mean = np.asarray(prior_mean, dtype=np.float64)
        if mean.ndim != 1 or len(mean) < 1:
            raise ConfigError(
                f"prior_mean must be a 1-D array of >= 1 arms, got shape {mean.shape}"
            )
        if not np.all(np.isfinite(mean)) or mean.min() < 0.0 or mean.max() > 1.0:
            raise ConfigError("prior_mean values must be finite success rates in [0, 1]")
        if not (math.isfinite(prior_strength) and prior_strength >= 0.0):
            raise ConfigError(f"prior_strength must be a number >= 0, got {prior_strength}")
        self.rule = rule or self.default_rule
        self.prior_successes = prior_strength * mean
        self.prior_failures = prior_strength * (1.0 - mean)
        self.successes = np.zeros(len(mean), dtype=np.int64)
        self.failures = np.zeros(len(mean), dtype=np.int64)
        self.rejected = np.zeros(len(mean), dtype=bool)
        self.pulls = 0
        self.accepted: int | None = None
        self._rng = np.random.default_rng(seed)

    @property
    def n_arms(self) -> int:
        """Number of arms."""
        return len(self.successes)

    def pseudo_counts(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(S, F) per arm: real successes and failures plus the prior's pseudo-counts."""
        keep = np.ones(self.n_arms)
        if self.replaces_prior:
            keep = (self.successes + self.failures == 0).astype(np.float64)
        return (
            self.successes + keep * self.prior_successes,
            self.failures + keep * self.prior_failures,
        )

    def posterior(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Beta posterior parameters (alpha, beta) = (S + 1, F + 1) per arm."""
        s, f = self.pseudo_counts()
        return s + 1.0, f + 1.0

    @property
    def outcome(self) -> Outcome:
        """The current state; once stopped, arm is the accepted or recommended arm."""
        if self.accepted is not None:
            return Outcome(state="accepted", arm=self.accepted, pulls=self.pulls)
        if self.pulls >= self.rule.max_pulls:
            return Outcome(state="gave_up", arm=self.recommend(), pulls=self.pulls)
        if self.rejected.all():
            return Outcome(state="exhausted", arm=self.recommend(), pulls=self.pulls)
        return Outcome(state="running", arm=None, pulls=self.pulls)

    def choose(self) -> int | None:
        """The arm to pull next, or None once stopped (accepted, gave up, all rejected)."""
        if self.outcome.state != "running":
            return None
        index = np.where(self.rejected, -np.inf, self._index())
        return self._argmax(index)

    def update(self, arm: int, success: bool) -> None:
        """Record one pull of arm and apply the stopping rule to it."""
        if not 0 <= arm < self.n_arms:
            raise ConfigError(f"arm must be in [0, {self.n_arms}), got {arm}")
        if self.outcome.state != "running":
            raise ConfigError(f"this bandit has stopped ({self.outcome.state}); no more pulls")
        if success:
            self.successes[arm] += 1
        else:
            self.failures[arm] += 1
        self.pulls += 1
        # The rule judges the arm's own trials, Beta(s + 1, f + 1), as on the robot where the
        # first trial replaced the prior: a strong prior orders the search but cannot accept
        # a grasp that has just failed.
        alpha, beta = self.successes[arm] + 1.0, self.failures[arm] + 1.0
        if self.rule.accepts(alpha, beta):
            self.accepted = arm
        elif self.rule.rejects(alpha, beta):
            self.rejected[arm] = True

    def recommend(self) -> int:
        """The arm to use now: the accepted one, else the best by _recommend_score among the
        arms not rejected (all arms once every one is)."""
        if self.accepted is not None:
            return self.accepted
        score = self._recommend_score()
        if not self.rejected.all():
            score = np.where(self.rejected, -np.inf, score)
        return self._argmax(score)

    def _recommend_score(self) -> NDArray[np.float64]:
        """Per-arm score of the recommendation: P(μ > k) under the posterior."""
        alpha, beta = self.posterior()
        return self.rule.p_good(alpha, beta)

    def _argmax(self, score: NDArray[np.float64]) -> int:
        """Index of the largest score, ties broken by the seeded generator."""
        best = np.flatnonzero(score >= score.max() - 1e-12)
        return int(best[0] if len(best) == 1 else self._rng.choice(best))

    @abstractmethod
    def _index(self) -> NDArray[np.float64]:
        """Per-arm score (n,) of the sampling rule; the largest non-rejected arm is pulled."""


class PriorConfidenceBound(Bandit):
    """The original (REFERENCE.md): pull the highest marginal estimate (S + 1) / (S + F + 2).

    The first real trial on an arm replaces its prior pseudo-counts, as on the robot.
    """

    name = "pcb"
    replaces_prior = True

    def _index(self) -> NDArray[np.float64]:
        alpha, beta = self.posterior()
        return np.asarray(alpha / (alpha + beta))

    def _recommend_score(self) -> NDArray[np.float64]:
        """The highest marginal estimate (the original's rule)."""
        return self._index()


class ThompsonSampling(Bandit):
    """Pull the arm whose posterior sample is largest (Thompson 1933)."""

    name = "thompson"

    def _index(self) -> NDArray[np.float64]:
        alpha, beta = self.posterior()
        return np.asarray(self._rng.beta(alpha, beta), dtype=np.float64)


class UCB1(Bandit):
    """Pull the largest mean + sqrt(2 ln t / n) (Auer et al. 2002); prior pseudo-counts count in n."""

    name = "ucb1"

    def _index(self) -> NDArray[np.float64]:
        s, f = self.pseudo_counts()
        n = s + f
        t = max(2.0, float(n.sum()) + 1.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            index = s / n + np.sqrt(2.0 * math.log(t) / n)
        return np.where(n > 0, index, np.inf)


class APT(Bandit):
    """Anytime Parameter-free Thresholding (Locatelli et al. 2016) at the rule's threshold k.

    Pulls the arm minimising sqrt(n) · (|μ̂ − k| + ε): the one whose side of k is least
    settled. ε (the precision) is the StopRule's.
    """

    name = "apt"

    def _index(self) -> NDArray[np.float64]:
        s, f = self.pseudo_counts()
        n = s + f
        mean = (s + 1.0) / (n + 2.0)
        return -np.sqrt(n) * (np.abs(mean - self.rule.threshold) + self.rule.epsilon)


def _kl_bernoulli(p: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """KL(Bernoulli(p) || Bernoulli(q)), elementwise, with the 0 log 0 = 0 convention."""
    p = np.clip(p, 1e-12, 1 - 1e-12)
    q = np.clip(q, 1e-12, 1 - 1e-12)
    return np.asarray(p * np.log(p / q) + (1 - p) * np.log((1 - p) / (1 - q)))


def kl_bound(
    mean: NDArray[np.float64], n: NDArray[np.float64], level: float, *, upper: bool
) -> NDArray[np.float64]:
    """KL confidence bound: the q farthest from mean (above if upper) with n · KL(mean, q) ≤ level.

    Solved by 40 bisection steps, vectorised over arms; n = 0 gives the trivial bound.
    """
    lo = np.array(mean, dtype=np.float64) if upper else np.zeros_like(mean, dtype=np.float64)
    hi = np.ones_like(mean, dtype=np.float64) if upper else np.array(mean, dtype=np.float64)
    for _ in range(40):
        mid = (lo + hi) / 2.0
        inside = n * _kl_bernoulli(mean, mid) <= level
        if upper:
            lo = np.where(inside, mid, lo)
            hi = np.where(inside, hi, mid)
        else:
            hi = np.where(inside, mid, hi)
            lo = np.where(inside, lo, mid)
    bound = lo if upper else hi
    return np.where(n > 0, bound, 1.0 if upper else 0.0)


class KLLUCB(Bandit):
    """KL-LUCB for the best arm (Kaufmann & Kalyanakrishnan 2013), one pull per round.

    The leader (highest mean) and the challenger (highest KL upper bound among the rest)
    are the two arms whose order is in doubt; the one with fewer observations is pulled.
    Exploration rate log(k1 · K · t^1.1 / δ) with k1 = 405.5, δ = 0.1.
    """

    name = "kl-lucb"
    delta: ClassVar[float] = 0.1

    def _index(self) -> NDArray[np.float64]:
        s, f = self.pseudo_counts()
        n = s + f
        mean = np.where(n > 0, s / np.maximum(n, 1e-12), 0.5)
        t = max(1.0, float(self.pulls))
        level = math.log(405.5 * self.n_arms * t**1.1 / self.delta)
        upper = kl_bound(mean, n, level, upper=True)
        open_mean = np.where(self.rejected, -np.inf, mean)
        leader = self._argmax(open_mean)
        rivals = np.where(self.rejected, -np.inf, upper)
        rivals[leader] = -np.inf
        index = np.full(self.n_arms, -1.0)
        if np.isfinite(rivals).any():
            challenger = self._argmax(rivals)
            pick = leader if n[leader] <= n[challenger] else challenger
        else:
            pick = leader
        index[pick] = 1.0
        return index


class ProbablyGood(Bandit):
    """Good-arm identification by posterior: pull the arm most probably above k, P(μ > k).

    A Bayesian counterpart of HDoC-style good-arm rules (Kano et al. 2019): instead of the
    best mean (PCB) it ranks arms by the posterior mass above the threshold, so a
    barely-tried arm with a high prior is not preferred to one that has shown it clears k,
    and it recommends by the same probability when learning stops. Like those rules it
    accepts at a confidence of its own, P(μ > k) ≥ 1 − δ with δ = 0.1 (six straight
    successes, where the original's 0.7 or "near k" clause takes three and accepts a
    μ = 0.6 grasp one time in five); benchmarks/bandits.py measures what that buys.
    """

    name = "probably-good"
    default_rule = StopRule(accept_probability=0.9, epsilon=0.0)

    def _index(self) -> NDArray[np.float64]:
        alpha, beta = self.posterior()
        return self.rule.p_good(alpha, beta)


# One explicit registry: algorithm name -> class.
BANDITS: dict[str, type[Bandit]] = {
    cls.name: cls
    for cls in (PriorConfidenceBound, ThompsonSampling, UCB1, APT, KLLUCB, ProbablyGood)
}


def make_bandit(
    name: str,
    prior_mean: ArrayLike,
    *,
    prior_strength: float = 1.0,
    rule: StopRule | None = None,
    seed: int = 0,
) -> Bandit:
    """A bandit of a registered algorithm; ConfigError lists the valid names."""
    if name not in BANDITS:
        raise ConfigError(f"unknown bandit algorithm {name!r}; valid choices: {', '.join(BANDITS)}")
    # rule None: the algorithm's own default (the original's rule, or its own confidence).
    return BANDITS[name](prior_mean, prior_strength=prior_strength, rule=rule, seed=seed)
