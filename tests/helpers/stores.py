"""A tiny PushT episode store built from seeded random-walk rollouts."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import vita_bench  # noqa: F401  (registers the tasks)
from vita_bench.datasets.demos import LOWDIM_KEYS
from vita_bench.datasets.normalization import compute_stats
from vita_bench.datasets.store import EpisodeStore


def random_walk_store(n_episodes: int = 3, steps: int = 30, seed: int = 0) -> EpisodeStore:
    """PushT episodes whose actions are a smooth random walk: enough to exercise the pipeline."""
    env = gym.make("vita_bench/PushT-v0")
    rng = np.random.default_rng(seed)
    episodes = []
    for k in range(n_episodes):
        obs, info = env.reset(seed=seed + k)
        target = obs["agent_pos"].copy()
        ep = {key: [] for key in ("img", *LOWDIM_KEYS, "state")}
        for _ in range(steps):
            target = np.clip(target + rng.normal(0, 10, 2), 0, 512).astype(np.float32)
            ep["img"].append(obs["pixels"]["top"])
            ep["agent_pos"].append(obs["agent_pos"])
            ep["environment_state"].append(obs["environment_state"])
            ep["state"].append(info["state"])
            ep["action"].append(target)
            obs, _, _, _, info = env.step(target)
        episodes.append({k: np.asarray(v) for k, v in ep.items()})
    env.close()
    store = EpisodeStore.from_episodes(episodes, {"task": "PushT"})
    store.attrs["stats"] = compute_stats(store.data, LOWDIM_KEYS)
    return store
