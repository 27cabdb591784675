"""Success-rate statistics."""

from __future__ import annotations

import math


def wilson_interval(successes: float, n: float, z: float = 1.959964) -> tuple[float, float]:
    """95% Wilson score interval of a binomial proportion (robust near 0 and 1, small n); ``n`` may be
    an effective (fractional) episode count."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1 + z * z / n
    center = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, center - half), min(1.0, center + half)


SEEDS_INTERVAL = "wilson-seeds"
"""The leaderboard's name for :func:`seeds_wilson_interval` over two or more seeds (``wilson``: one seed)."""


def design_effect(successes: list[int], episodes: list[int]) -> float:
    """How much more the seeds' success rates spread than binomial noise alone would make them:
    the variance of the per-seed rates over ``p(1-p)/m`` (``p`` the pooled rate, ``m`` the mean
    episodes per seed), at least 1. 1 for one seed, or when every episode failed or succeeded."""
    k, total = len(successes), sum(episodes)
    p = sum(successes) / total if total else 0.0
    if k < 2 or p in (0.0, 1.0):
        return 1.0
    rates = [s / n for s, n in zip(successes, episodes)]
    mean = sum(rates) / k
    spread = sum((r - mean) ** 2 for r in rates) / (k - 1)
    return max(1.0, spread / (p * (1 - p) / (total / k)))


def seeds_wilson_interval(successes: list[int], episodes: list[int]) -> tuple[float, float]:
    """95% interval of the success rate of a configuration trained with several seeds.

    The Wilson interval of all seeds' episodes pooled, with the episode count divided by the
    :func:`design_effect` of the seeds (Kish's effective sample size): when the seeds differ by more
    than their episodes explain, the interval widens; when they agree (0/10 on each of three seeds)
    it is the Wilson interval of the 30 episodes, 0-11%, not the [0, 0] a bootstrap over three
    identical seed means gives. One seed: the Wilson interval of its episodes."""
    total = sum(episodes)
    if total <= 0:
        return 0.0, 1.0
    effective = total / design_effect(successes, episodes)
    p = sum(successes) / total
    return wilson_interval(p * effective, effective)
