"""The results schema: one :class:`ResultRow` per evaluation, one :class:`EpisodeRow` per episode.

These dataclasses are the CSV columns (``results.csv`` and ``results_episodes.csv``); the README's
column list, the CLI and the leaderboard all read their names from here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True)
class ResultRow:
    # the row and the run it measured
    row_id: str
    """Unique per evaluation; links the row to its episodes."""
    time: str
    run_id: str
    """Hash of the full run identity (RunSpec); names the run directory."""
    config_id: str
    """Hash of the run identity without the seed: rows sharing it differ only in the seed."""
    task: str
    policy: str
    variant: str
    obs_mode: str
    preset: str
    """``paper`` when no preset was given; empty for an RL run."""
    overrides: str
    """Canonical ``key=value`` pairs that differ from the preset, space-separated."""
    seed: int
    """Training seed."""
    steps: int
    """Training budget of the run."""
    batch_size: int
    demo_episodes: int | None
    """Empty for an RL run (it has no demos)."""
    demo_seed: int | None
    demo_store: str
    """Fingerprint of a store given by path; empty for scripted demos."""
    origin: str
    """What trained the weights: ``imitation`` (demos), or an RL run: ``<algo>-trained`` (``vita-bench
    rl``) or ``<algo>-imported`` (an SB3 model file)."""
    # the evaluation protocol (rows under different protocols are never merged)
    protocol_id: str
    eval_checkpoint: str
    """``last``, ``best`` or ``file``."""
    episodes: int
    eval_seed: int
    precision: str
    runtime: str
    """``eager``, ``compile`` or ``onnx`` (:mod:`vita_bench.policies.runtimes`)."""
    action_steps: int | None
    """Actions executed of each predicted chunk; empty in a row written before the column existed (the
    policy's own count). The periodic evaluations behind ``best_success_rate`` use the policy's own."""
    # how the rollouts ran (recorded; results do not depend on it)
    envs: int
    vectorization: str
    batch_inference: bool
    # the weights measured
    checkpoint: str
    checkpoint_sha256: str
    """First 16 hex digits of the checkpoint file's SHA-256."""
    checkpoint_step: int
    # success
    successes: int
    success_rate: float
    success_ci_low: float
    success_ci_high: float
    """95% Wilson interval."""
    best_success_rate: float | None
    """Best periodic evaluation during training (the paper's "best SR"), if there were any."""
    best_success_episodes: int | None
    best_success_step: int | None
    metric_name: str
    """The task's extra metric (``coverage``, ``stage``) or empty."""
    metric_mean: float | None
    """Episode maximum of that metric, averaged over episodes."""
    mean_episode_length: float
    rollout_seconds: float
    # efficiency (batch 1)
    latency_ms_median: float
    latency_ms_p90: float
    head_latency_ms_median: float
    head_latency_ms_p90: float
    latency_threads: int | None
    peak_infer_mem_bytes: int
    infer_activation_bytes: int
    peak_infer_mem_bytes_total: int
    memory_method: str
    params_total: int
    params_head: int
    device: str
    fps: float
    # versions
    vita_bench_version: str
    torch_version: str
    gymnasium_version: str
    python_version: str

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class EpisodeRow:
    row_id: str
    """The :class:`ResultRow` this episode belongs to."""
    run_id: str
    episode: int
    seed: int
    success: bool
    length: int
    metric_name: str
    metric: float | None


@dataclass(frozen=True)
class Kind:
    """What a column's CSV text may be: ``type`` (``str``, ``int``, ``float``, ``bool``), empty when
    ``optional`` (a ``None``), and for text, non-empty when ``required``."""

    type: str
    optional: bool
    required: bool = False


REQUIRED_TEXT = ("row_id", "time", "run_id", "config_id", "task", "policy", "obs_mode", "protocol_id")
"""Text columns every row fills (an RL run's row leaves ``preset`` and ``demo_store`` empty, but not these)."""


def column_kinds(row_class: type) -> dict[str, Kind]:
    """Each column of ``row_class`` (a row dataclass) with the kind its annotation names."""
    kinds = {}
    for f in dataclasses.fields(row_class):
        names = [part.strip() for part in str(f.type).split("|")]
        kinds[f.name] = Kind(names[0], "None" in names, f.name in REQUIRED_TEXT)
    return kinds


RESULT_COLUMNS = [f.name for f in dataclasses.fields(ResultRow)]
EPISODE_COLUMNS = [f.name for f in dataclasses.fields(EpisodeRow)]
RESULT_KINDS = column_kinds(ResultRow)
EPISODE_KINDS = column_kinds(EpisodeRow)
RUN_COLUMNS = ["task", "policy", "variant", "obs_mode", "preset", "overrides", "steps", "batch_size",
               "demo_episodes", "demo_seed", "demo_store", "origin"]
"""The readable fields of ``config_id`` (every RunSpec field but the seed)."""
PROTOCOL_COLUMNS = ["eval_checkpoint", "episodes", "eval_seed", "precision", "runtime", "action_steps"]
"""The readable fields of ``protocol_id``."""
