"""Success rates with 95% confidence intervals, and the per-set / per-object aggregation.

One evaluation seed's episodes are one sample of the policy's behaviour; with several seeds the
interval is a bootstrap over seeds (their episodes resampled together), which also covers the
variation between seeds. With one seed it is Wilson's score interval over the episodes.
"""

from __future__ import annotations


import numpy as np
from scipy.stats import binomtest

from maniskill_tactile.episodes import REWARD_TERMS

Z_95 = 1.959963984540054  # two-sided 95% quantile of the standard normal
BOOTSTRAP_SAMPLES = 2000


def wilson_interval(successes: int, trials: int) -> tuple[float, float]:
    """Wilson's 95% score interval for a binomial proportion (SciPy's; inside [0, 1], also at 0/n, n/n)."""
    if trials < 1:
        raise ValueError(f"trials={trials} is not allowed; it must be >= 1")
    interval = binomtest(successes, trials).proportion_ci(confidence_level=0.95, method="wilson")
    return float(interval.low), float(interval.high)


def bootstrap_over_seeds(successes_by_seed: list[list[bool]], samples: int = BOOTSTRAP_SAMPLES,
                         seed: int = 0) -> tuple[float, float]:
    """Percentile interval of the success rate when whole seeds (all their episodes) are resampled."""
    counts = np.array([sum(s) for s in successes_by_seed], dtype=float)
    sizes = np.array([len(s) for s in successes_by_seed], dtype=float)
    picks = np.random.default_rng(seed).integers(0, len(counts), (samples, len(counts)))
    rates = counts[picks].sum(axis=1) / sizes[picks].sum(axis=1)
    low, high = np.percentile(rates, [2.5, 97.5])
    return float(low), float(high)


def success_summary(episodes: list[dict]) -> dict:
    """Success rate and its interval over `episodes` (each with 'eval_seed' and 'success')."""
    by_seed: dict[int, list[bool]] = {}
    for e in episodes:
        by_seed.setdefault(e["eval_seed"], []).append(bool(e["success"]))
    successes = sum(sum(s) for s in by_seed.values())
    if len(by_seed) > 1:
        (low, high), method = bootstrap_over_seeds(list(by_seed.values())), f"bootstrap over {len(by_seed)} seeds"
    else:
        (low, high), method = wilson_interval(successes, len(episodes)), "Wilson"
    return dict(rate=successes / len(episodes), low=low, high=high, method=method, successes=successes)


def aggregate(episodes: list[dict]) -> dict:
    """Episode count, success with its 95% interval, and the per-episode means of the grasp
    reward, t_inhand / t_total, the return and each reward term."""
    mean = lambda values: float(np.mean(values))  # noqa: E731
    return dict(
        episodes=len(episodes),
        success=success_summary(episodes),
        grasp_reward=mean([e["grasp_reward"] for e in episodes]),
        t_inhand_fraction=mean([e["t_inhand_fraction"] for e in episodes]),
        episode_return=mean([e["episode_return"] for e in episodes]),  # of the normalized reward (/ 1000)
        reward_terms={term: mean([e["reward_terms"][term] for e in episodes]) for term in REWARD_TERMS},
    )
