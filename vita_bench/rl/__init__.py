"""Reinforcement learning with Stable-Baselines3 on vita-bench tasks (`vita-bench rl`)."""

RL_ALGOS = ("ppo", "sac", "td3")
"""The algorithms ``vita-bench rl`` ships hyperparameters for (``hyperparams/<algo>.yml``)."""
