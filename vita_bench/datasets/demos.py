"""Scripted demonstrations: roll out a task's expert, keep the successful episodes.

Episode ``k`` of a run from ``seed`` is ``reset(seed=seed + k)`` with the expert reseeded from
the same number, so every episode is a function of its seed alone and the store is the same
whether one process records it or several worker processes do.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from vita_bench.datasets.normalization import compute_stats
from vita_bench.datasets.store import (
    EXTRA_CAMERA_PREFIX,
    LOWDIM_KEYS,
    EpisodeStore,
    is_image_key,
)
from vita_bench.envs import get_task, make_env, make_expert
from vita_bench.envs.processes import die_with, worker_start_method
from vita_bench.errors import UsageError
from vita_bench.progress import progress_bar
from vita_bench.stats import wilson_interval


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


def record_episode(env, expert, seed: int, camera: str | None, store_info_keys=(),
                   on_frame: Callable[[], None] | None = None,
                   extra_cameras: tuple[str, ...] = ()) -> tuple[dict, bool]:
    """One expert episode as per-step arrays, and whether it succeeded.

    Step ``t`` holds the observation, the expert's action and the ``reward`` the environment
    returned for that action. ``extra_cameras`` are rendered beside the observation into
    ``img_<camera>`` at the environment's image size (the MuJoCo tasks' ``render_camera``).
    ``on_frame`` is called after the reset and after every step (to record a video)."""
    obs, info = env.reset(seed=seed)
    if on_frame is not None:
        on_frame()
    expert.reseed(seed)
    expert.reset(obs, info)
    steps: dict[str, list] = {k: [] for k in (*LOWDIM_KEYS, "reward", *store_info_keys)}
    if camera is not None:
        steps["img"] = []
    for name in extra_cameras:
        steps[EXTRA_CAMERA_PREFIX + name] = []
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
        for name in extra_cameras:  # before the step, as the observation
            steps[EXTRA_CAMERA_PREFIX + name].append(env.unwrapped.render_camera(name))
        obs, reward, terminated, truncated, info = env.step(action)
        steps["reward"].append(reward)
        if on_frame is not None:
            on_frame()
        success = success or bool(info.get("is_success", False))
        if terminated or truncated:
            break
    episode = {k: np.asarray(v, dtype=np.uint8 if is_image_key(k) else np.float32) for k, v in steps.items()}
    return episode, success


def check_cameras(task: str, cameras: str | tuple[str, ...] | None, with_images: bool) -> tuple[str, ...]:
    """The cameras to record besides the policy's ``img``: ``"all"`` is the task's every other camera,
    names are checked against them (:class:`UsageError` naming the valid ones)."""
    if not cameras:
        return ()
    spec = get_task(task)
    if not with_images:
        raise UsageError("--cameras records images besides the policy's camera; drop --no-images to use it")
    valid = spec.cameras
    if cameras == "all":
        cameras = valid
    unknown = [c for c in cameras if c not in valid]
    if unknown:
        raise UsageError(f"task {spec.name} has no camera {', '.join(map(repr, unknown))}; valid cameras: all, "
                         + ", ".join(valid))
    # the policy's camera is already data/img
    return tuple(dict.fromkeys(c for c in cameras if c != spec.camera))


class _Recorder:
    """An environment and its expert that record episodes by seed."""

    def __init__(self, task: str, with_images: bool, extra_cameras: tuple[str, ...] = (),
                 image_size: tuple[int, int] | None = None):
        spec = get_task(task)
        self.camera = spec.camera if with_images else None
        self.info_keys = spec.store_info_keys
        self.extra_cameras = extra_cameras
        sized = {"image_size": tuple(image_size)} if image_size is not None and with_images else {}
        self.env = make_env(task, render_pixels=with_images, **sized)
        self.expert = make_expert(task, self.env)

    def __call__(self, seed: int) -> tuple[dict, bool]:
        return record_episode(self.env, self.expert, seed, self.camera, self.info_keys,
                              extra_cameras=self.extra_cameras)


_WORKER_RECORDER: _Recorder | None = None


def _init_worker(task: str, with_images: bool, extra_cameras: tuple[str, ...],
                 image_size: tuple[int, int] | None, caller: int) -> None:
    global _WORKER_RECORDER
    die_with(caller)  # a kill -9 of the caller must not leave this worker (and the forkserver) running
    _WORKER_RECORDER = _Recorder(task, with_images, extra_cameras, image_size)


def _record_in_worker(seed: int) -> tuple[dict, bool]:
    return _WORKER_RECORDER(seed)


@contextlib.contextmanager
def recorded_episodes(
    task: str, seeds: Iterable[int], with_images: bool = True, workers: int = 1, extra_cameras: tuple[str, ...] = (),
    image_size: tuple[int, int] | None = None,
) -> Iterator[Iterator[tuple[dict, bool]]]:
    """``(episode, success)`` for each seed, in seed order, from ``workers`` processes (cameras
    rendered at ``image_size``, by default the task's).

    Leaving the context stops the workers, so a consumer may stop early.
    """
    if workers <= 1:
        recorder = _Recorder(task, with_images, extra_cameras, image_size)
        try:
            yield map(recorder, seeds)
        finally:
            recorder.env.close()
    else:
        # a worker that dies raises BrokenProcessPool here instead of hanging the run
        context = multiprocessing.get_context(worker_start_method())
        with ProcessPoolExecutor(workers, context, initializer=_init_worker,
                                 initargs=(task, with_images, extra_cameras, image_size, os.getpid())) as pool:
            try:
                yield pool.map(_record_in_worker, seeds)
            finally:
                pool.shutdown(cancel_futures=True)  # seeds not started yet are not needed


def generate_demos(
    task: str,
    n_episodes: int,
    seed: int = 0,
    with_images: bool = True,
    max_attempts: int | None = None,
    progress: bool = True,
    workers: int = 1,
    cameras: str | tuple[str, ...] | None = None,
    image_size: tuple[int, int] | None = None,
) -> tuple[EpisodeStore, DemoReport]:
    """Run the expert on seeds ``seed, seed+1, ...`` until ``n_episodes`` succeed.

    Gives up after ``max_attempts`` (default 2 * n_episodes + 10) episodes. ``workers`` > 1
    records in that many processes; the store is the same as with one. ``cameras`` (``"all"`` or
    names, see :func:`check_cameras`) adds ``img_<camera>`` arrays beside ``img``; every camera
    renders at ``image_size`` (default: the task's).
    """
    spec = get_task(task)
    extra_cameras = check_cameras(task, cameras, with_images)
    max_attempts = max_attempts or 2 * n_episodes + 10
    episodes, attempts, t0 = [], 0, time.perf_counter()
    bar = progress_bar(total=n_episodes, desc=f"demos {task}", unit="ep", disable=not progress)
    seeds = range(seed, seed + max_attempts)
    try:
        with recorded_episodes(task, seeds, with_images, workers, extra_cameras, image_size) as results:
            for episode, success in results:
                attempts += 1
                if success:
                    episodes.append(episode)
                    bar.update(1)
                bar.set_postfix(success=f"{len(episodes) / attempts:.0%}", refresh=False)
                if len(episodes) == n_episodes:
                    break
    finally:
        bar.close()
    report = DemoReport(task, len(episodes), attempts, time.perf_counter() - t0)
    if not episodes:
        raise RuntimeError(f"the {task} expert succeeded in none of {attempts} episodes")
    store = EpisodeStore.from_episodes(episodes)
    store.attrs.update(
        task=task,
        seed=seed,
        expert_success_rate=report.expert_success_rate,
        attempts=attempts,
        camera=spec.camera if with_images else None,
        extra_cameras=list(extra_cameras),
        stats=compute_stats(store.data, LOWDIM_KEYS),
    )
    return store, report


def expert_trial(task: str, episodes: int, seed: int = 0, with_images: bool = False, workers: int = 1) -> dict:
    """The expert on seeds ``seed .. seed + episodes - 1``, the episodes demos are made of.

    Returns successes, the success rate with its 95% Wilson interval, the mean episode length,
    episodes per minute and the seeds that failed.
    """
    wins, lengths, failed, t0 = 0, [], [], time.perf_counter()
    seeds = range(seed, seed + episodes)
    with recorded_episodes(task, seeds, with_images, workers) as results:
        for s, (episode, success) in zip(seeds, results):
            wins += success
            lengths.append(len(episode["action"]))
            if not success:
                failed.append(s)
    seconds = time.perf_counter() - t0
    return {
        "episodes": episodes,
        "successes": wins,
        "success_rate": wins / max(episodes, 1),
        "wilson95": [round(x, 3) for x in wilson_interval(wins, episodes)],
        "mean_length": float(np.mean(lengths)) if lengths else 0.0,
        "episodes_per_min": 60.0 * episodes / max(seconds, 1e-9),
        "failed_seeds": failed,
    }

