"""Reinforcement learning with Stable-Baselines3 on vita-bench tasks (`vita-bench rl`)."""

RL_ALGOS = ("ppo", "sac")
"""The algorithms ``vita-bench rl`` ships hyperparameters for (``hyperparams/<algo>.yml``)."""
