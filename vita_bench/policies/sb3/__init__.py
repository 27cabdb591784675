"""sb3: Stable-Baselines3 models (PPO, A2C, SAC, TD3, DDPG) as vita-bench policies."""

from vita_bench.policies.sb3.configuration import SB3Config
from vita_bench.policies.sb3.modeling import SB3Policy

__all__ = ["SB3Config", "SB3Policy"]
