"""The ``sb3`` policy's configuration: which Stable-Baselines3 actor it holds and how it was built.

An SB3 model is imported, not trained by vita-bench's imitation trainer, so these fields describe
the imported network (read from the model file, never guessed): the algorithm, SB3's ``net_arch``
and activation, and VecNormalize's observation clip.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

from vita_bench.errors import UsageError
from vita_bench.policies.config import PolicyConfig, check_choice, check_positive

ALGOS = ("ppo", "a2c", "sac", "td3", "ddpg")
"""SB3's algorithms with continuous actions (vita-bench tasks have Box actions)."""
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu", "gelu", "silu")


@dataclass
class SB3Config(PolicyConfig):
    algo: str = "ppo"
    net_arch: str = ""
    """SB3's ``net_arch`` as JSON (``[64, 64]`` or ``{"pi": [...], "qf": [...]}``); empty: the algorithm's default."""
    activation: str = ""
    """SB3's ``activation_fn`` by name; empty: the algorithm's default (tanh for PPO/A2C, ReLU otherwise)."""
    clip_obs: float | None = None
    """VecNormalize's clip of normalized observations; ``None`` without VecNormalize."""
    residual_scale: float = 0.1
    """Residual mode: the largest correction, as a fraction of each action's half range."""
    base: str = ""
    """Residual mode: the frozen base policy the actor corrects, as JSON
    (:func:`vita_bench.rl.sb3.residual.base_description`); empty: the actor acts alone. Its
    identity is the run's ``rl.base_run_id``, so it is left out of the run's overrides."""

    def validate(self) -> None:
        super().validate()
        check_choice(self, "algo", ALGOS)
        if self.activation:
            check_choice(self, "activation", ACTIVATIONS)
        if self.clip_obs is not None:
            check_positive(self, "clip_obs")
        if not isinstance(self.residual_scale, (int, float)) or not 0 <= self.residual_scale <= 2:
            raise UsageError(f"bad value {self.residual_scale!r} for residual_scale: expected a number in [0, 2]")
        if self.net_arch:
            try:
                arch = json.loads(self.net_arch)
            except json.JSONDecodeError:
                raise UsageError(f"bad value {self.net_arch!r} for net_arch: expected JSON such as [64, 64]") from None
            if not isinstance(arch, (list, dict)):
                raise UsageError(f"bad value {self.net_arch!r} for net_arch: expected a JSON list or object")

    @property
    def on_policy(self) -> bool:
        return self.algo in ("ppo", "a2c")

    @property
    def residual(self) -> bool:
        return bool(self.base)

    def identity(self) -> SB3Config:
        """The config as the run's overrides name it (the base is named by the run's RLSpec instead)."""
        return dataclasses.replace(self, base="")
