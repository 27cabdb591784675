"""Evaluate a checkpoint: success over seeded episodes, latency, peak memory, parameter counts."""

from __future__ import annotations

import hashlib
import platform
import time
import uuid
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import gymnasium
import numpy as np
import torch

from vita_bench.envs import get_task
from vita_bench.evaluation.efficiency import Efficiency, device_name, measure_efficiency
from vita_bench.evaluation.rollout import run_episodes
from vita_bench.leaderboard.schema import EpisodeRow, ResultRow
from vita_bench.policies.precision import check_precision
from vita_bench.policies.runner import PolicyRunner
from vita_bench.policies.runtimes import ExportCache, apply_inference, check_runtime
from vita_bench.runspec import EvalProtocol
from vita_bench.stats import wilson_interval
from vita_bench.threads import compute_threads
from vita_bench.training.checkpoint import Checkpoint
from vita_bench.version import __version__

LATENCY_CALLS = 100
"""Timed calls per latency figure of an evaluation (after 10 warm-up calls)."""


def sample_observation(runner: PolicyRunner, batch_size: int = 1, seed: int = 0) -> dict[str, torch.Tensor]:
    """A normalized observation batch of the policy's shapes, for timing and memory."""
    spec = runner.spec
    gen = torch.Generator().manual_seed(seed)
    obs = {"state": torch.randn(batch_size, spec.state_dim, generator=gen)}
    if spec.image_shape is not None:
        obs["image"] = torch.rand(batch_size, *spec.image_shape, generator=gen)
    return runner.to_policy_dtype({k: v.to(runner.device) for k, v in obs.items()})


def runner_efficiency(runner: PolicyRunner, calls: int = 100, warmup: int = 10) -> Efficiency:
    """:func:`~vita_bench.evaluation.efficiency.measure_efficiency` of a runner's policy, at its precision
    and runtime."""
    return measure_efficiency(runner.policy, sample_observation(runner), runner.device, calls, warmup,
                              engine=runner.engine)


def versions() -> dict[str, str]:
    return {
        "vita_bench_version": __version__,
        "torch_version": torch.__version__,
        "gymnasium_version": gymnasium.__version__,
        "python_version": platform.python_version(),
    }


@dataclass
class EvalResult:
    row: ResultRow
    episodes: list[EpisodeRow]
    unstable_episodes: list[int] = field(default_factory=list)
    """Episodes (their index) the environment truncated because its physics went unstable."""


def file_sha256(path: Path, length: int = 16) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()[:length]


def evaluate_checkpoint(
    checkpoint: str | Path,
    protocol: EvalProtocol = EvalProtocol(),
    num_envs: int = 25,
    vectorization: str = "async",
    batch_inference: bool = False,
    device: torch.device = torch.device("cpu"),
    latency_calls: int | None = None,
    progress: bool = True,
    recorder=None,
) -> EvalResult:
    """Evaluate a checkpoint file under ``protocol``: one results row and its episodes.

    The rollouts and the latency figures both run at ``protocol.precision`` and ``protocol.runtime``
    (an exported graph is cached beside the checkpoint); ``recorder``
    (:class:`~vita_bench.evaluation.video.EpisodeVideos`) records rollout videos.
    """
    check_precision(protocol.precision, device)  # before loading anything
    check_runtime(protocol.runtime, device, protocol.precision)
    checkpoint = Path(checkpoint)
    ckpt = Checkpoint.load(checkpoint)
    run = ckpt.run
    sha256 = file_sha256(checkpoint)
    runner = apply_inference(ckpt.build_runner().to(device), protocol.precision, protocol.runtime,
                             ExportCache.beside(checkpoint, sha256))
    periodic_steps = runner.spec.n_action_steps  # what training's periodic evaluations executed
    if protocol.action_steps is not None:
        runner.set_action_steps(protocol.action_steps)
    # Training's best periodic rate belongs to this row only if it was measured under the same K.
    best_rate, best_episodes, best_step = ((ckpt.best_success, ckpt.best_episodes or None, ckpt.best_step)
                                           if runner.spec.n_action_steps == periodic_steps else (None, None, None))
    spec = get_task(run.task)
    t0 = time.perf_counter()
    with compute_threads(device):
        result = run_episodes(runner.predict_actions, run.task, run.obs_mode, protocol.episodes, protocol.eval_seed,
                              num_envs=num_envs, vectorization=vectorization, progress=progress,
                              batch_inference=batch_inference, recorder=recorder, image_size=runner.camera_size)
    rollout_s = time.perf_counter() - t0
    eff = runner_efficiency(runner, calls=latency_calls or LATENCY_CALLS)
    successes = int(np.sum(result.successes))
    low, high = wilson_interval(successes, result.n)
    metric = spec.extra_metrics[0] if spec.extra_metrics else ""
    row_id = uuid.uuid4().hex[:12]
    row = ResultRow(
        row_id=row_id,
        time=datetime.now(timezone.utc).isoformat(timespec="seconds"),
        run_id=run.run_id, config_id=run.config_id,
        task=run.task, policy=run.policy, variant=run.variant, obs_mode=run.obs_mode,
        preset=run.preset or ("paper" if run.demos else ""),
        overrides=run.overrides_text, seed=run.seed, steps=run.steps, batch_size=run.batch_size,
        demo_episodes=run.demos.episodes if run.demos else None, demo_seed=run.demos.seed if run.demos else None,
        demo_store=(run.demos.store or "") if run.demos else "", origin=run.origin,
        protocol_id=protocol.protocol_id, eval_checkpoint=protocol.checkpoint, episodes=result.n,
        eval_seed=protocol.eval_seed, precision=protocol.precision, runtime=protocol.runtime,
        action_steps=runner.spec.n_action_steps,
        envs=min(num_envs, protocol.episodes), vectorization=vectorization, batch_inference=batch_inference,
        checkpoint=str(checkpoint.resolve()), checkpoint_sha256=sha256, checkpoint_step=ckpt.step,  # found from any cwd
        successes=successes, success_rate=successes / result.n, success_ci_low=low, success_ci_high=high,
        best_success_rate=best_rate, best_success_episodes=best_episodes, best_success_step=best_step,
        metric_name=metric, metric_mean=float(np.mean(result.metrics[metric])) if metric else None,
        mean_episode_length=float(np.mean(result.lengths)), rollout_seconds=rollout_s,
        latency_ms_median=eff.latency_ms_median, latency_ms_p90=eff.latency_ms_p90,
        head_latency_ms_median=eff.head_latency_ms_median, head_latency_ms_p90=eff.head_latency_ms_p90,
        latency_threads=eff.latency_threads, peak_infer_mem_bytes=eff.peak_infer_mem_bytes,
        infer_activation_bytes=eff.infer_activation_bytes, peak_infer_mem_bytes_total=eff.peak_infer_mem_bytes_total,
        memory_method=eff.memory_method, params_total=eff.params_total, params_head=eff.params_head,
        device=device_name(device),
        fps=spec.fps, **versions(),
    )
    episodes = [
        EpisodeRow(row_id=row_id, run_id=run.run_id, episode=k, seed=seed, success=bool(ok), length=length,
                   metric_name=metric, metric=result.metrics[metric][k] if metric else None)
        for k, (seed, ok, length) in enumerate(zip(result.seeds, result.successes, result.lengths))
    ]
    return EvalResult(row, episodes, [k for k, bad in enumerate(result.unstable) if bad])
