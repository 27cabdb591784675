"""Shared fixtures: a tiny PushT episode store built from seeded random-walk rollouts."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import numpy as np
import pytest
import torch

import vita_bench  # noqa: F401  (registers the tasks)
from vita_bench.datasets.demos import LOWDIM_KEYS
from vita_bench.datasets.normalization import compute_stats
from vita_bench.datasets.store import EpisodeStore

torch.set_num_threads(1)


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


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """A fresh working directory: commands write data/, runs/ and results/ here."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.fixture(scope="session")
def pusht_store_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "demos.zarr"
    random_walk_store().save(path)
    return path
