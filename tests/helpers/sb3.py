"""Tiny SB3 models on PushT, saved as a user would save them (model.zip + vecnormalize.pkl)."""

from __future__ import annotations

from pathlib import Path

from stable_baselines3 import PPO, SAC
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from vita_bench.wrappers import make_sb3_env


def tiny_model(directory: Path, algo: str = "ppo", obs: str = "state", steps: int = 64):
    """``algo`` trained ``steps`` steps on ``make_sb3_env("PushT", obs)`` with VecNormalize; returns (model, venv)."""
    venv = VecNormalize(DummyVecEnv([lambda: make_sb3_env("PushT", obs)]),
                        norm_obs_keys=["agent_pos"] if obs == "image" else None)
    policy = "MlpPolicy" if obs == "state" else "MultiInputPolicy"
    if algo == "ppo":
        model = PPO(policy, venv, n_steps=steps, batch_size=32, n_epochs=1, seed=0, policy_kwargs={"net_arch": [16]})
    else:
        model = SAC(policy, venv, learning_starts=steps // 2, batch_size=16, seed=0, policy_kwargs={"net_arch": [16]})
    model.learn(steps)
    directory.mkdir(parents=True, exist_ok=True)
    model.save(directory / "model.zip")
    venv.save(str(directory / "vecnormalize.pkl"))
    return model, venv
