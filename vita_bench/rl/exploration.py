"""The progressive exploration schedule of a residual (Policy Decorator, arXiv 2412.13630).

Early in training the residual is random, and a random correction at every step wrecks the base's
episodes, so the data would say little about what the base does well. The schedule lets the
residual act only with a probability that ramps linearly from 0 to 1 over ``ramp`` environment
steps; otherwise the base's own action is executed (a zero residual, which is also what the replay
buffer stores). ``unit`` says whether the draw is made once per episode (the residual acts for a
whole episode or not at all) or at every step. ``ramp`` 0 turns the schedule off: the residual
always acts. Evaluation never gates the residual.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vita_bench.errors import UsageError

UNITS = ("episode", "step")


@dataclass(frozen=True)
class ExplorationSchedule:
    ramp: int = 0
    """Environment steps over which the probability goes from 0 to 1 (0: the residual always acts)."""
    unit: str = "episode"
    """``episode``: one draw per episode; ``step``: one draw per step."""

    def __post_init__(self) -> None:
        if isinstance(self.ramp, bool) or not isinstance(self.ramp, int) or self.ramp < 0:
            raise UsageError(f"bad value {self.ramp!r} for exploration_ramp: expected a whole number of steps >= 0 "
                             "(0: the residual always acts)")
        if self.unit not in UNITS:
            raise UsageError(f"bad value {self.unit!r} for exploration_unit; valid values: {', '.join(UNITS)}")

    @property
    def active(self) -> bool:
        return self.ramp > 0

    def probability(self, step: int) -> float:
        """The probability that the residual acts at environment step ``step`` (0 at step 0, 1 from ``ramp`` on)."""
        if not self.active:
            return 1.0
        return min(1.0, max(0, step) / self.ramp)

    def draw(self, step: int, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` booleans: whether the residual acts, each with :meth:`probability` at ``step``."""
        return rng.random(n) < self.probability(step)
