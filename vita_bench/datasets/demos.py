"""Scripted demonstrations: roll out a task's expert, keep the successful episodes."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from vita_bench.progress import progress_bar

from vita_bench.datasets.normalization import compute_stats
from vita_bench.datasets.store import EpisodeStore
from vita_bench.envs import get_task, make_env, make_expert

LOWDIM_KEYS = ("agent_pos", "environment_state", "action")


@dataclass
class DemoReport:
    task: str
    kept: int
    attempts: int
    seconds: float

    @property
    def expert_success_rate(self) -> float:
        return self.kept / max(self.attempts, 1)

    @property
    def episodes_per_minute(self) -> float:
        return 60.0 * self.attempts / max(self.seconds, 1e-9)

    def summary(self) -> str:
        return (
            f"{self.task}: kept {self.kept} successful episodes of {self.attempts} "
            f"(expert success {100 * self.expert_success_rate:.1f}%), "
            f"{self.episodes_per_minute:.1f} episodes/min"
        )


def record_episode(env, expert, seed: int, camera: str | None, store_info_keys=()) -> tuple[dict, bool]:
    """One expert episode as per-step arrays, and whether it succeeded."""
    obs, info = env.reset(seed=seed)
    expert.reset(obs, info)
    steps: dict[str, list] = {k: [] for k in LOWDIM_KEYS + tuple(store_info_keys)}
    if camera is not None:
        steps["img"] = []
    success = False
    while True:
        action = np.asarray(expert.act(obs, info), dtype=np.float32)
        steps["agent_pos"].append(obs["agent_pos"])
        steps["environment_state"].append(obs["environment_state"])
        steps["action"].append(action)
        for key in store_info_keys:
            steps[key].append(info[key])
        if camera is not None:
            steps["img"].append(obs["pixels"][camera])
        obs, _, terminated, truncated, info = env.step(action)
        success = success or bool(info.get("is_success", False))
        if terminated or truncated:
            break
    episode = {k: np.asarray(v, dtype=np.uint8 if k == "img" else np.float32) for k, v in steps.items()}
    return episode, success


def generate_demos(
    task: str,
    n_episodes: int,
    seed: int = 0,
    with_images: bool = True,
    max_attempts: int | None = None,
    progress: bool = True,
) -> tuple[EpisodeStore, DemoReport]:
    """Run the expert on seeds ``seed, seed+1, ...`` until ``n_episodes`` succeed.

    Gives up after ``max_attempts`` (default 2 * n_episodes + 10) episodes.
    """
    spec = get_task(task)
    camera = spec.camera if with_images else None
    env = make_env(task, render_pixels=with_images)
    expert = make_expert(task, env, seed=seed)
    max_attempts = max_attempts or 2 * n_episodes + 10
    episodes, attempts, t0 = [], 0, time.perf_counter()
    bar = progress_bar(total=n_episodes, desc=f"demos {task}", unit="ep", disable=not progress)
    try:
        while len(episodes) < n_episodes and attempts < max_attempts:
            episode, success = record_episode(env, expert, seed + attempts, camera, spec.store_info_keys)
            attempts += 1
            if success:
                episodes.append(episode)
                bar.update(1)
            bar.set_postfix(success=f"{len(episodes) / attempts:.0%}")
    finally:
        bar.close()
        env.close()
    report = DemoReport(task, len(episodes), attempts, time.perf_counter() - t0)
    if not episodes:
        raise RuntimeError(f"the {task} expert succeeded in none of {attempts} episodes")
    store = EpisodeStore.from_episodes(episodes)
    store.attrs.update(
        task=task,
        seed=seed,
        expert_success_rate=report.expert_success_rate,
        attempts=attempts,
        camera=camera,
        stats=compute_stats(store.data, LOWDIM_KEYS),
    )
    return store, report


def default_store_path(data_root: str | Path, task: str) -> Path:
    return Path(data_root) / task / "demos.zarr"
