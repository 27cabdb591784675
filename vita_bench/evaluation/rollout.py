"""Policy rollouts in Gymnasium vector envs with fixed episode seeds.

Episode k runs with seed ``seed + k`` whichever worker runs it, and draws the policy's inference
noise from its own generator (:func:`vita_bench.policies.noise.episode_generator`), so a seed fixes
the result. Each worker slot executes ``n_action_steps`` actions of a predicted chunk before asking
for a new one (receding horizon). By default every episode's chunk is computed at batch size 1:
batched matrix products round differently from single-row ones (last-bit differences that a
chaotic simulation can amplify), so only per-episode inference makes the outcome independent of
``num_envs``. ``batch_inference=True`` batches the slots that need a chunk at the same step, which
is faster on a GPU and identical in distribution, not bit for bit. Each episode also owns a fresh
memory dict, active during its inference (:mod:`vita_bench.policies.episode_memory`), for policies
that keep state across steps.
"""

from __future__ import annotations

import os
from collections import deque
from dataclasses import dataclass, field
from functools import partial

import gymnasium as gym
import numpy as np
from gymnasium.vector import AsyncVectorEnv, AutoresetMode, SyncVectorEnv

from vita_bench.datasets.observation import policy_observation
from vita_bench.envs import get_task, make_env
from vita_bench.envs.processes import die_with, worker_start_method
from vita_bench.errors import UsageError
from vita_bench.policies import episode_memory
from vita_bench.policies.noise import episode_generator
from vita_bench.progress import progress_bar


@dataclass
class RolloutResult:
    seeds: list[int]
    successes: list[bool]
    metrics: dict[str, list[float]] = field(default_factory=dict)
    """Per-episode maximum of each of the task's ``extra_metrics``."""
    lengths: list[int] = field(default_factory=list)
    unstable: list[bool] = field(default_factory=list)
    """Per episode: whether its physics went unstable and the environment truncated it there."""

    @property
    def n(self) -> int:
        return len(self.successes)

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.successes)) if self.successes else 0.0

    def metric_means(self) -> dict[str, float]:
        """Each extra metric's mean over the episodes of its per-episode maximum."""
        return {name: float(np.mean(values)) for name, values in self.metrics.items() if values}


def _index(obs, rows):
    if isinstance(obs, dict):
        return {k: _index(v, rows) for k, v in obs.items()}
    return obs[rows]


def _made_in_worker(make, caller: int) -> gym.Env:
    if os.getpid() != caller:  # AsyncVectorEnv also builds one env in the caller, for its spaces
        die_with(caller)  # a kill -9 of the evaluation must not leave its env workers running
    return make()


def make_vector_env(task: str, num_envs: int, render_pixels: bool, vectorization: str,
                    make=make_env, image_size: tuple[int, int] | None = None) -> gym.vector.VectorEnv:
    """``num_envs`` copies of the task; ``image_size`` renders the camera at that size (default: the task's)."""
    kwargs = {"image_size": tuple(image_size)} if image_size is not None else {}
    fns = [partial(make, task, render_pixels=render_pixels, **kwargs) for _ in range(num_envs)]
    if vectorization == "async" and num_envs > 1:
        # each worker builds its env after it starts watching this process (die_with)
        fns = [partial(_made_in_worker, fn, os.getpid()) for fn in fns]
        return AsyncVectorEnv(fns, autoreset_mode=AutoresetMode.DISABLED, context=worker_start_method())
    if vectorization in ("sync", "async"):
        return SyncVectorEnv(fns, autoreset_mode=AutoresetMode.DISABLED)
    raise UsageError(f"unknown vectorization {vectorization!r}; valid: async, sync")


def run_episodes(
    predict,
    task: str,
    obs_mode: str,
    n_episodes: int,
    seed: int,
    num_envs: int = 25,
    vectorization: str = "async",
    progress: bool = True,
    batch_inference: bool = False,
    recorder=None,
    image_size: tuple[int, int] | None = None,
) -> RolloutResult:
    """Roll out ``predict`` on seeded episodes (image mode: the camera rendered at ``image_size``,
    by default the task's; a policy's is ``runner.camera_size``).

    ``predict(obs, generators)`` maps a policy observation batch and one noise generator per row
    to (B, n_steps, D) actions; it runs with the rows' episode memories active
    (:func:`vita_bench.policies.episode_memory.row_memories`). ``recorder`` (an
    :class:`~vita_bench.evaluation.video.EpisodeVideos`) records videos; it only reads the
    environments, so outcomes are the same with or without it.
    """
    if n_episodes < 1:
        raise UsageError("--episodes must be at least 1")
    spec = get_task(task)
    num_envs = max(1, min(num_envs, n_episodes))
    seeds = [seed + k for k in range(n_episodes)]
    envs = make_vector_env(task, num_envs, obs_mode == "image", vectorization,
                           make=recorder.make_env if recorder is not None else make_env,
                           image_size=image_size if obs_mode == "image" else None)
    noop = np.asarray(np.clip(np.zeros(envs.single_action_space.shape), envs.single_action_space.low,
                              envs.single_action_space.high), dtype=envs.single_action_space.dtype)
    pending = deque(range(n_episodes))
    slot_episode: list[int | None] = [None] * num_envs
    queues = [deque() for _ in range(num_envs)]
    streams: list = [None] * num_envs
    memories: list[dict] = [{} for _ in range(num_envs)]
    successes = [False] * n_episodes
    metrics = {m: [0.0] * n_episodes for m in spec.extra_metrics}
    lengths = [0] * n_episodes
    unstable = [False] * n_episodes
    idle_seed = seed + n_episodes  # slots with no episode left replay a throwaway episode

    def assign(mask: np.ndarray) -> dict:
        reset_seeds = []
        for i in range(num_envs):
            if mask[i]:
                slot_episode[i] = pending.popleft() if pending else None
                queues[i].clear()
                streams[i] = episode_generator(seeds[slot_episode[i]]) if slot_episode[i] is not None else None
                memories[i] = {}
            ep = slot_episode[i]
            reset_seeds.append(seeds[ep] if ep is not None else idle_seed)
        obs, _ = envs.reset(seed=reset_seeds, options={"reset_mask": mask})
        if recorder is not None:
            recorder.started(envs, slot_episode, np.flatnonzero(mask).tolist(), seeds)
        return obs

    bar = progress_bar(total=n_episodes, desc=f"eval {task}", unit="ep", disable=not progress)
    finished = finished_successes = 0
    try:
        obs = assign(np.ones(num_envs, dtype=bool))
        while any(ep is not None for ep in slot_episode):
            need = [i for i in range(num_envs) if slot_episode[i] is not None and not queues[i]]
            for rows in [need] if batch_inference and need else [[i] for i in need]:
                with episode_memory.active([memories[i] for i in rows]):
                    chunk = predict(policy_observation(_index(obs, rows), obs_mode, spec.camera),
                                    [streams[i] for i in rows])
                for row, i in enumerate(rows):
                    queues[i].extend(chunk[row])
            actions = np.stack([queues[i].popleft() if queues[i] else noop for i in range(num_envs)])
            obs, _, terminated, truncated, info = envs.step(actions.astype(noop.dtype))
            if recorder is not None:
                recorder.stepped(envs, slot_episode)
            done = np.zeros(num_envs, dtype=bool)
            for i, ep in enumerate(slot_episode):
                if ep is None:
                    done[i] = terminated[i] or truncated[i]
                    continue
                lengths[ep] += 1
                successes[ep] = successes[ep] or bool(info["is_success"][i])
                for m in metrics:
                    metrics[m][ep] = max(metrics[m][ep], float(info[m][i]))
                if "physics_unstable" in info:
                    unstable[ep] = unstable[ep] or bool(info["physics_unstable"][i])
                if terminated[i] or truncated[i]:
                    done[i] = True
                    finished += 1
                    finished_successes += successes[ep]
                    if recorder is not None:
                        recorder.end(ep, successes[ep], lengths[ep])
                    # the postfix first: update() redraws the bar, with the postfix set before it
                    bar.set_postfix(success=f"{finished_successes}/{finished}", refresh=False)
                    bar.update(1)
            if done.any():
                obs = assign(done)
    finally:
        bar.close()
        envs.close()
    return RolloutResult(seeds, successes, metrics, lengths, unstable)
