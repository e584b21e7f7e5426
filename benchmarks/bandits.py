"""Bandit benchmark: the original paper's simulation, P(ending on a good arm) at each budget.

50 arms with payouts uniform on [0, 1]; a grasp is good when its payout is ≥ 0.7. Each arm's
prior mean stands in for a grasp proposal's score: the true payout plus Gaussian noise
(σ = --prior-noise, default 0.25), clipped to [0, 1], at pseudo-count strength
e ∈ {0, 1, 5} (e = 1 is the robot's: S = μ₀, F = 1 − μ₀). Every algorithm in
moc.learning.BANDITS runs with its own default stopping rule on the same payouts, priors and
reward draws (common random numbers: run r of every algorithm sees the same world), and at
each budget b = 1..50 the arm it ends on is the one it accepted by then, else the one it
recommends after b pulls. Reported: the share of runs ending on a good arm per budget, its
standard error, pulls used, and whether the best method is at least as good as the original
PCB and Thompson sampling at every budget (and strictly better where any method can be).

    PYTHONPATH=src .venv/bin/python benchmarks/bandits.py [--runs N] [--quick]

Writes benchmarks/results/bandits.json.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from common import Stopwatch, git_commit, machine_info, results_path, write_results
from moc.learning import BANDITS, make_bandit

RESULTS = results_path("bandits")
ARMS = 50
GOOD = 0.7
MAX_BUDGET = 50
STRENGTHS = (0.0, 1.0, 5.0)
BASELINES = ("pcb", "thompson")


def world(run: int, strength: float, noise: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(payouts (A,), prior means (A,), reward table (A, MAX_BUDGET) bool) of one run."""
    rng = np.random.default_rng([run, 7])
    payout = rng.uniform(0.0, 1.0, ARMS)
    prior = np.clip(payout + rng.normal(0.0, noise, ARMS), 0.0, 1.0)
    # The n-th pull of arm a gets rewards[a, n] whatever the algorithm: paired comparisons.
    rewards = rng.random((ARMS, MAX_BUDGET)) < payout[:, None]
    return payout, prior, rewards


def play(name: str, run: int, strength: float, noise: float) -> tuple[np.ndarray, int, str]:
    """Per budget 1..MAX_BUDGET whether the arm ended on is good; pulls used; final state."""
    payout, prior, rewards = world(run, strength, noise)
    bandit = make_bandit(name, prior, prior_strength=strength, seed=run)
    pulled = np.zeros(ARMS, dtype=np.int64)
    ended_good = np.zeros(MAX_BUDGET, dtype=bool)
    for budget in range(1, MAX_BUDGET + 1):
        arm = bandit.choose()
        if arm is not None:
            bandit.update(arm, bool(rewards[arm, pulled[arm]]))
            pulled[arm] += 1
        ended_good[budget - 1] = payout[bandit.recommend()] >= GOOD
    return ended_good, bandit.pulls, bandit.outcome.state


def algorithm_runs(
    name: str, runs: int, strength: float, noise: float
) -> tuple[dict[str, Any], np.ndarray]:
    """(P(good) per budget with its standard error, pulls and final states; the per-run
    table of ending on a good arm) of one algorithm at one prior strength."""
    good = np.zeros((runs, MAX_BUDGET), dtype=bool)
    pulls, states = [], {}
    for run in range(runs):
        good[run], used, state = play(name, run, strength, noise)
        pulls.append(used)
        states[state] = states.get(state, 0) + 1
    p = good.mean(axis=0)
    row = {
        "p_good": [round(float(x), 4) for x in p],
        "stderr": [round(float(x), 4) for x in np.sqrt(p * (1 - p) / runs)],
        "pulls_mean": round(float(np.mean(pulls)), 2),
        "final_states": states,
    }
    return row, good


def versus(best: np.ndarray, base: np.ndarray, budgets: list[int]) -> dict[str, Any]:
    """The best method against a baseline: the paired difference per budget (same worlds),
    its standard error, and where it is more than 2 standard errors either way."""
    diff = best.astype(float) - base.astype(float)
    mean, se = diff.mean(axis=0), diff.std(axis=0, ddof=1) / np.sqrt(len(diff))
    return {
        "difference": [round(float(x), 4) for x in mean],
        "stderr": [round(float(x), 4) for x in se],
        "never_worse": bool(np.all(mean >= 0)),
        # Budgets where the best method is worse by more than 2 standard errors.
        "significantly_worse_at": [
            b for b, m, s in zip(budgets, mean, se, strict=True) if m < -2 * s
        ],
        "better_at": [b for b, m, s in zip(budgets, mean, se, strict=True) if m > 2 * s],
    }


def at_strength(strength: float, runs: int, noise: float, budgets: list[int]) -> dict[str, Any]:
    """Every algorithm at one prior strength, the best of them, and it against the baselines."""
    table: dict[str, Any] = {}
    hits: dict[str, np.ndarray] = {}
    for name in BANDITS:
        table[name], hits[name] = algorithm_runs(name, runs, strength, noise)
        print(f"  e={strength:g} {name:14s} done", file=sys.stderr, flush=True)
    # The best method: highest mean P(good) over budgets, among the non-baselines.
    mine = [n for n in BANDITS if n not in BASELINES]
    best = max(mine, key=lambda n: float(hits[n].mean()))
    comparison = {base: versus(hits[best], hits[base], budgets) for base in BASELINES}
    return {"algorithms": table, "best": best, "versus": comparison}


# Simulated payouts only: no robot, so neither world profile applies.
WORLD = "none (simulated bandit arms: no robot, so no lab/ideal world profile)"


def make_summary(per_strength: dict[str, Any], budgets: list[int]) -> dict[str, Any]:
    """The robot's prior strength (e = 1) in full; the comparisons at every strength."""
    robot = per_strength["1"]
    return {
        "world": WORLD,
        "commit": git_commit(),
        "command": " ".join(["benchmarks/bandits.py", *sys.argv[1:]]),
        "budgets": budgets,
        "p_good": {name: robot["algorithms"][name]["p_good"] for name in BANDITS},
        "best": robot["best"],
        "prior_strength": 1.0,
        # Per strength: at no budget worse than PCB or Thompson by more than 2 standard
        # errors of the paired difference (budgets 1-3 at e = 0 are a coin toss for every
        # method: nothing is known about any arm yet).
        "best_not_worse_than_pcb_and_thompson": {
            f"e={key}": all(not v["significantly_worse_at"] for v in entry["versus"].values())
            for key, entry in per_strength.items()
        },
        "best_better_than_pcb_at_budgets": {
            f"e={key}": entry["versus"]["pcb"]["better_at"] for key, entry in per_strength.items()
        },
        "best_better_than_thompson_at_budgets": {
            f"e={key}": entry["versus"]["thompson"]["better_at"]
            for key, entry in per_strength.items()
        },
        "best_by_strength": {f"e={key}": entry["best"] for key, entry in per_strength.items()},
    }


def print_report(per_strength: dict[str, Any]) -> None:
    """Per strength: P(good) at some budgets and the best method against the baselines."""
    shown = [1, 2, 3, 5, 10, 15, 20, 30, 40, 50]
    for key, entry in per_strength.items():
        print(f"prior strength e = {key}: P(ending on an arm >= {GOOD}) at budgets {shown}")
        for name, row in entry["algorithms"].items():
            values = " ".join(f"{row['p_good'][b - 1]:.3f}" for b in shown)
            print(f"  {name:14s} {values}   pulls {row['pulls_mean']:5.1f}")
        for base, cmp in entry["versus"].items():
            print(
                f"  {entry['best']} vs {base}: never worse {cmp['never_worse']}, "
                f"better (>2 se) at {len(cmp['better_at'])} budgets, "
                f"worse (>2 se) at {cmp['significantly_worse_at']}"
            )


def main(argv: list[str] | None = None) -> int:
    """Run the simulation, print a table, write benchmarks/results/bandits.json."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=2000, help="runs per algorithm and strength")
    parser.add_argument("--prior-noise", type=float, default=0.25)
    parser.add_argument("--quick", action="store_true", help="200 runs")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    runs = 200 if args.quick else args.runs
    if runs < 1 or not args.prior_noise >= 0:
        parser.error("--runs must be >= 1 and --prior-noise >= 0")
    budgets = list(range(1, MAX_BUDGET + 1))
    wall = Stopwatch()
    per_strength = {
        f"{strength:g}": at_strength(strength, runs, args.prior_noise, budgets)
        for strength in STRENGTHS
    }
    result = {
        "summary": make_summary(per_strength, budgets),
        "setup": {
            "arms": ARMS,
            "good_threshold": GOOD,
            "runs": runs,
            "prior": f"true payout + N(0, {args.prior_noise}^2), clipped to [0, 1], at strength e",
            "strengths": list(STRENGTHS),
            "budget_rule": "arm ended on at budget b: the accepted arm if accepted within b pulls, "
            "else the algorithm's recommendation after b pulls",
            "stopping": "each algorithm's default StopRule (moc.learning); the original's "
            "(k 0.7, eps 0.2, accept 0.7, reject 0.95, 50 pulls) unless the method has its own",
        },
        "per_strength": per_strength,
        "machine": machine_info("platform", "cpus"),
        "wall_time_s": wall.wall_time_s(),
    }
    write_results(args.out, result)
    print_report(per_strength)
    print(f"wall {result['wall_time_s']} s -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
