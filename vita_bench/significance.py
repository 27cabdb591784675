"""Whether two success rates differ: exact tests on episodes and on seeds, and the episodes it would take.

- :func:`episodes_test`: a two-sided exact test on the 2x2 table of successes and failures.
  Barnard's (unconditional, pooled statistic: more powerful than Fisher's for binomial samples) up
  to :data:`BARNARD_MAX_EPISODES` episodes a side; Fisher's (conditional) beyond, where Barnard's
  enumeration of every table takes minutes. The result names the test it ran.
- :func:`seeds_test`: an exact permutation test of the difference of the seed means (every
  relabelling of the seeds enumerated): do the seeds of A and B differ by more than the seeds of
  one configuration do? With 3 seeds a side there are 20 relabellings, so no p is below 0.1.
- :func:`episodes_to_separate`: episodes per side for a two-sided test of two proportions at
  ``alpha`` with ``power``, if the rates were the observed ones (the normal-approximation formula
  without continuity correction, Fleiss et al., Statistical Methods for Rates and Proportions).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np
from scipy import stats

BARNARD_MAX_EPISODES = 200
"""Barnard's test enumerates every (n1 + 1) x (n2 + 1) table at 32 nuisance values: about a second at
50 episodes a side and a minute at 500 on one CPU core; beyond this, Fisher's."""
ALPHA = 0.05
POWER = 0.8


@dataclass(frozen=True)
class Significance:
    p_value: float
    method: str
    """What was run, in words (``Barnard's exact test ...``)."""


def episodes_test(successes_a: int, episodes_a: int, successes_b: int, episodes_b: int) -> Significance:
    """Two-sided exact test of equal success rates from the episodes of A and of B (module docstring)."""
    table = [[successes_a, successes_b], [episodes_a - successes_a, episodes_b - successes_b]]
    where = f"{episodes_a} vs {episodes_b} episodes"
    if max(episodes_a, episodes_b) <= BARNARD_MAX_EPISODES:
        p = stats.barnard_exact(table, alternative="two-sided", pooled=True).pvalue
        if np.isfinite(p):
            return Significance(float(min(1.0, p)), f"Barnard's exact test (two-sided, pooled), {where}")
        reason = "Barnard's gave no p-value"
    else:
        reason = f"Barnard's is used up to {BARNARD_MAX_EPISODES} episodes a side"
    p = stats.fisher_exact(table, alternative="two-sided").pvalue
    return Significance(float(min(1.0, p)), f"Fisher's exact test (two-sided; {reason}), {where}")


def seeds_test(rates_a: list[float], rates_b: list[float]) -> Significance | None:
    """Exact two-sided permutation test of the seed means of A and B; ``None`` unless each side
    has at least two seeds."""
    if len(rates_a) < 2 or len(rates_b) < 2:
        return None
    relabellings = math.comb(len(rates_a) + len(rates_b), len(rates_a))
    result = stats.permutation_test((np.asarray(rates_a, float), np.asarray(rates_b, float)),
                                    lambda a, b, axis: np.mean(a, axis=axis) - np.mean(b, axis=axis),
                                    permutation_type="independent", n_resamples=np.inf, alternative="two-sided",
                                    vectorized=True)
    smallest = min(1.0, 2 / relabellings)
    return Significance(float(result.pvalue),
                      f"exact permutation test of the seed means, {len(rates_a)} vs {len(rates_b)} seeds, "
                      f"{relabellings} relabellings: no p below {smallest:.3g}")


def episodes_to_separate(rate_a: float, rate_b: float, alpha: float = ALPHA, power: float = POWER) -> int | None:
    """Episodes per side a two-sided test at ``alpha`` needs to detect ``rate_a`` vs ``rate_b`` with
    ``power``: ``(z_(1-alpha/2) sqrt(2 pq) + z_power sqrt(p_a q_a + p_b q_b))^2 / (p_a - p_b)^2``,
    ``p`` the mean of the two rates, rounded up; ``None`` for equal rates (no number does)."""
    if rate_a == rate_b:
        return None
    z_alpha, z_power = NormalDist().inv_cdf(1 - alpha / 2), NormalDist().inv_cdf(power)
    mean = (rate_a + rate_b) / 2
    spread = z_alpha * math.sqrt(2 * mean * (1 - mean)) + z_power * math.sqrt(
        rate_a * (1 - rate_a) + rate_b * (1 - rate_b))
    return math.ceil(spread**2 / (rate_a - rate_b) ** 2)
