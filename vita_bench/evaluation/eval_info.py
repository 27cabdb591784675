"""Per-evaluation outputs beside the results store: ``eval_info.json`` and the rollout videos.

An evaluation appended to ``results/results.csv`` as row ``R`` gets the directory
``results/results_evals/R/`` with ``eval_info.json`` (LeRobot's ``eval_info.json`` shape:
``per_episode``, ``aggregated``, ``video_paths``; plus the row's identity) and, with
``--videos``, ``videos/*.mp4``. The directory is written atomically, videos included.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from vita_bench.fileio import TEMP_SUFFIX, atomic_write_dir, temp_prefix

if TYPE_CHECKING:  # a sweep's driver and Ray workers place these files without importing torch
    from vita_bench.evaluation.evaluate import EvalResult


def evals_root(results: str | Path) -> Path:
    """``results/results.csv`` -> ``results/results_evals``."""
    results = Path(results)
    return results.with_name(f"{results.stem}_evals")


def eval_info(result: EvalResult, video_paths: list[str] = ()) -> dict:
    """The evaluation as LeRobot's ``eval_info.json`` dict (episode metric: its per-episode maximum)."""
    row = result.row
    per_episode = []
    for e in result.episodes:
        entry = {"episode_ix": e.episode, "seed": e.seed, "success": e.success, "length": e.length}
        if e.metric_name:
            entry[f"max_{e.metric_name}"] = e.metric
        entry["physics_unstable"] = e.episode in result.unstable_episodes
        per_episode.append(entry)
    aggregated = {
        "pc_success": 100.0 * row.success_rate,
        "pc_success_ci95": [100.0 * row.success_ci_low, 100.0 * row.success_ci_high],
        "n_episodes": row.episodes,
        "avg_length": row.mean_episode_length,
        "eval_s": row.rollout_seconds,
        "eval_ep_s": row.rollout_seconds / max(row.episodes, 1),
        "n_physics_unstable": len(result.unstable_episodes),
    }
    if row.metric_name:
        aggregated[f"avg_max_{row.metric_name}"] = row.metric_mean
    identity = {k: getattr(row, k) for k in ("row_id", "run_id", "protocol_id", "task", "policy", "obs_mode",
                                             "seed", "checkpoint", "checkpoint_step", "eval_seed", "device")}
    return {**identity, "per_episode": per_episode, "aggregated": aggregated, "video_paths": list(video_paths)}


@contextmanager
def video_staging(results: str | Path) -> Iterator[Path]:
    """A temporary directory for the videos of an evaluation whose row id is not known yet."""
    root = evals_root(results)
    root.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=temp_prefix(root / "videos"), suffix=TEMP_SUFFIX, dir=root))
    try:
        yield staging
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def save_eval_outputs(result: EvalResult, results: str | Path, videos: list[Path] = ()) -> Path:
    """``results_evals/<row_id>/``: ``eval_info.json`` and the ``videos`` (moved in), atomically."""
    target = evals_root(results) / result.row.row_id

    def write(tmp: Path) -> None:
        names = []
        if videos:
            (tmp / "videos").mkdir()
            for video in videos:
                os.replace(video, tmp / "videos" / video.name)
                names.append(f"videos/{video.name}")
        (tmp / "eval_info.json").write_text(json.dumps(eval_info(result, names), indent=2) + "\n")

    return atomic_write_dir(target, write)


def save_eval_info_text(text: str, row_id: str, results: str | Path) -> Path:
    """``results_evals/<row_id>/eval_info.json`` from its text (a sweep job's, written elsewhere), atomically."""
    return atomic_write_dir(evals_root(results) / row_id, lambda tmp: (tmp / "eval_info.json").write_text(text))
