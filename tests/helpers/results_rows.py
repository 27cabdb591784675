"""Result rows with chosen outcomes, every column of the store's schema filled, for tests that
read a results store (leaderboard, compare)."""

from __future__ import annotations

from pathlib import Path

from vita_bench.leaderboard.results import append_rows
from vita_bench.leaderboard.schema import RESULT_COLUMNS
from vita_bench.stats import wilson_interval


def result_row(run_id: str, successes: int, episodes: int = 50, *, config_id: str = "c0ffee00", seed: int = 0,
               task: str = "PushT", policy: str = "vita", steps: int = 300, protocol_id: str = "p0000000",
               time: str = "2026-12-17T12:00:00", row_id: str | None = None) -> dict:
    """One evaluation of ``run_id``: ``successes`` of ``episodes``, the rest plausible constants."""
    low, high = wilson_interval(successes, episodes)
    row = dict.fromkeys(RESULT_COLUMNS, "")
    row.update(row_id=row_id or f"{run_id}ee", time=time, run_id=run_id, config_id=config_id, task=task,
               policy=policy, variant="mlp", obs_mode="state", preset="cpu", seed=seed, steps=steps, batch_size=8,
               demo_episodes=10, demo_seed=0, origin="imitation", protocol_id=protocol_id, eval_checkpoint="last",
               episodes=episodes, eval_seed=0, precision="fp32", runtime="eager", envs=1, vectorization="sync",
               batch_inference=True, checkpoint="last.pt", checkpoint_sha256="0" * 16, checkpoint_step=steps,
               successes=successes, success_rate=successes / episodes, success_ci_low=low, success_ci_high=high,
               metric_name="coverage", metric_mean=0.5, mean_episode_length=100.0, rollout_seconds=1.0,
               latency_ms_median=1.0, latency_ms_p90=1.1, head_latency_ms_median=0.5, head_latency_ms_p90=0.6,
               latency_threads=1, peak_infer_mem_bytes=1, infer_activation_bytes=1, peak_infer_mem_bytes_total=2,
               memory_method="test", params_total=10, params_head=5, device="cpu", fps=10.0,
               vita_bench_version="0", torch_version="0", gymnasium_version="0", python_version="3")
    return row


def write_store(path: Path, rows: list[dict]) -> Path:
    """``rows`` appended to a new results store at ``path``."""
    append_rows(path, rows)
    return path
