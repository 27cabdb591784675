"""The ``sb3`` policy's configuration: which Stable-Baselines3 actor it holds and how it was built.

An SB3 model is imported, not trained by vita-bench's imitation trainer, so these fields describe
the imported network (read from the model file, never guessed): the algorithm, SB3's ``net_arch``
and activation, and VecNormalize's observation clip.
"""

from __future__ import annotations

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

    def validate(self) -> None:
        super().validate()
        check_choice(self, "algo", ALGOS)
        if self.activation:
            check_choice(self, "activation", ACTIVATIONS)
        if self.clip_obs is not None:
            check_positive(self, "clip_obs")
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
