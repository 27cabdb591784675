"""Evaluate a checkpoint: success over seeded episodes, latency, peak memory, parameter counts."""

from __future__ import annotations

import platform
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import gymnasium
import numpy as np
import torch

from vita_bench import __version__
from vita_bench.envs import get_task
from vita_bench.evaluation.efficiency import (
    MEMORY_METHOD,
    count_parameters,
    latency_threads,
    measure_latency,
    peak_memory_bytes,
    resident_bytes,
)
from vita_bench.evaluation.rollout import run_episodes
from vita_bench.evaluation.stats import wilson_interval
from vita_bench.policies.runner import PolicyRunner
from vita_bench.training.checkpoint import load_checkpoint, runner_from_checkpoint


@dataclass
class Efficiency:
    latency_ms_median: float
    latency_ms_p90: float
    head_latency_ms_median: float
    head_latency_ms_p90: float
    peak_infer_mem_bytes: int
    """Head only (shared observation encoder excluded), as the paper reports: weights + activations."""
    infer_activation_bytes: int
    """The activation part of ``peak_infer_mem_bytes``."""
    peak_infer_mem_bytes_total: int
    params_total: int
    params_head: int
    memory_method: str
    latency_threads: int | None


def sample_observation(runner: PolicyRunner, batch_size: int = 1, seed: int = 0) -> dict[str, torch.Tensor]:
    """A normalized observation batch of the policy's shapes, for timing and memory."""
    spec = runner.spec
    gen = torch.Generator().manual_seed(seed)
    obs = {"state": torch.randn(batch_size, spec.state_dim, generator=gen)}
    if spec.image_shape is not None:
        obs["image"] = torch.rand(batch_size, *spec.image_shape, generator=gen)
    return {k: v.to(runner.device) for k, v in obs.items()}


@torch.no_grad()
def measure_efficiency(runner: PolicyRunner, calls: int = 100, warmup: int = 10) -> Efficiency:
    """Latency per chunk at batch size 1 and peak inference memory, whole policy and head."""
    policy, device = runner.policy.eval(), runner.device
    obs = sample_observation(runner)
    with latency_threads(device) as threads:
        features = policy.encode_observation(obs)
        whole = measure_latency(lambda: policy.predict_chunk(obs), device, warmup, calls)
        head = measure_latency(lambda: policy.predict_from_features(features), device, warmup, calls)
    total_params = count_parameters(policy)
    encoder_params = count_parameters(policy.encoder_modules())
    head_weights = resident_bytes(policy) - resident_bytes(policy.encoder_modules())
    head_activations = peak_memory_bytes(lambda: policy.predict_from_features(features), device)
    return Efficiency(
        latency_ms_median=whole.median_ms,
        latency_ms_p90=whole.p90_ms,
        head_latency_ms_median=head.median_ms,
        head_latency_ms_p90=head.p90_ms,
        peak_infer_mem_bytes=head_weights + head_activations,
        infer_activation_bytes=head_activations,
        peak_infer_mem_bytes_total=resident_bytes(policy) + peak_memory_bytes(lambda: policy.predict_chunk(obs), device),
        params_total=total_params,
        params_head=total_params - encoder_params,
        memory_method=MEMORY_METHOD[device.type],
        latency_threads=threads,
    )


def versions() -> dict[str, str]:
    return {
        "vita_bench_version": __version__,
        "torch_version": torch.__version__,
        "gymnasium_version": gymnasium.__version__,
        "python_version": platform.python_version(),
    }


def evaluate_checkpoint(
    checkpoint: str | Path,
    episodes: int = 50,
    eval_seed: int = 100_000,
    num_envs: int = 25,
    device: torch.device = torch.device("cpu"),
    vectorization: str = "async",
    latency_calls: int = 100,
    progress: bool = True,
) -> dict:
    """One results row for a checkpoint (see README, "Results columns")."""
    checkpoint = Path(checkpoint)
    ckpt = load_checkpoint(checkpoint)
    runner = runner_from_checkpoint(ckpt).to(device)
    task = ckpt["task"]
    spec = get_task(task)
    torch.manual_seed(eval_seed)
    t0 = time.perf_counter()
    result = run_episodes(runner.predict_actions, task, ckpt["obs_mode"], episodes, eval_seed,
                          num_envs=num_envs, vectorization=vectorization, progress=progress)
    rollout_s = time.perf_counter() - t0
    eff = measure_efficiency(runner, calls=latency_calls)
    successes = int(np.sum(result.successes))
    low, high = wilson_interval(successes, result.n)
    config = ckpt["config"]
    row = {
        "time": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "task": task,
        "policy": ckpt["policy"],
        "variant": config.get("variant", "default"),
        "preset": ckpt.get("preset") or "paper",
        "obs_mode": ckpt["obs_mode"],
        "seed": ckpt.get("train_config", {}).get("seed"),
        "train_steps": ckpt.get("step"),
        "demo_episodes": ckpt.get("demo_episodes"),
        "eval_seed": eval_seed,
        "episodes": result.n,
        "successes": successes,
        "success_rate": successes / result.n,
        "success_ci_low": low,
        "success_ci_high": high,
        "best_success_rate": ckpt.get("best_success"),
        "best_success_episodes": ckpt.get("best_episodes") or None,
        **{f"mean_{m}": float(np.mean(v)) for m, v in result.metrics.items()},
        "mean_episode_length": float(np.mean(result.lengths)),
        "rollout_seconds": rollout_s,
        "latency_ms_median": eff.latency_ms_median,
        "latency_ms_p90": eff.latency_ms_p90,
        "head_latency_ms_median": eff.head_latency_ms_median,
        "head_latency_ms_p90": eff.head_latency_ms_p90,
        "latency_threads": eff.latency_threads,
        "peak_infer_mem_bytes": eff.peak_infer_mem_bytes,
        "infer_activation_bytes": eff.infer_activation_bytes,
        "peak_infer_mem_bytes_total": eff.peak_infer_mem_bytes_total,
        "memory_method": eff.memory_method,
        "params_total": eff.params_total,
        "params_head": eff.params_head,
        "device": device.type if device.type == "cpu" else torch.cuda.get_device_name(device),
        "fps": spec.fps,
        "checkpoint": str(checkpoint),
        "overrides": " ".join(f"{k}={v}" for k, v in sorted((ckpt.get("overrides") or {}).items())),
        **versions(),
    }
    return row
