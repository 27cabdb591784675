"""Which recipe an image run uses on this machine: the paper's on CUDA, the CPU image recipe without.

Image training at the paper's sizes takes days on a CPU (ResNet-18 on 224x308 crops). When
``eval`` or ``train`` is asked for image observations without a preset on a machine without CUDA,
:func:`plan_for_device` times a few training steps of the paper recipe, says what it would cost
here, and plans the run under the policy's ``cpu`` preset instead, which with images is the task's
CPU image recipe (:data:`vita_bench.policies.config.CPU_IMAGE_RECIPE` at the family's
``cpu_image_size``, with the budget and settings of
:attr:`vita_bench.envs.spec.TaskSpec.image_recipe`). ``--preset paper`` keeps the paper recipe, with
the estimate printed first. A run whose checkpoint is already trained is used as it is.
:func:`vita_bench.pipeline.plan` calls it for ``eval`` and ``train``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import torch

from vita_bench.datasets.action_frame import RELATIVE_STATS_KEY
from vita_bench.policies.config import CPU_PRESET, PAPER_PRESET
from vita_bench.policies.registry import load_policy_class
from vita_bench.policies.runner import build_runner, camera_size
from vita_bench.runspec import RunSpec
from vita_bench.threads import compute_threads

Say = Callable[[str], None]


class Planned(Protocol):
    """A validated run (a :class:`vita_bench.pipeline.PlannedRun`): its identity and its policy config."""

    spec: RunSpec
    config: Any

TIMED_BATCH = 8
"""The larger batch the paper recipe is timed at (with batch 2); see :func:`extrapolate`."""


def identity_stats(task: str) -> dict:
    """Normalization statistics of ``task``'s widths that leave values as they are (for timing)."""
    from vita_bench.envs import get_task

    t = get_task(task)
    widths = {"agent_pos": t.state_dim, "environment_state": t.env_state_dim, "action": t.action_dim,
              RELATIVE_STATS_KEY: t.action_dim}
    return {k: {"mean": [0.0] * d, "std": [1.0] * d, "min": [-1.0] * d, "max": [1.0] * d} for k, d in widths.items()}


def extrapolate(small: tuple[int, float], large: tuple[int, float], batch: int) -> float:
    """Step seconds at ``batch`` from (rows, seconds) timed at two smaller batches: a fixed part
    (the optimizer over every weight, per-step kernels) plus a per-row part."""
    (b1, t1), (b2, t2) = small, large
    if b2 == b1:
        return t2 * batch / b2
    per_row = max((t2 - t1) / (b2 - b1), 0.0)
    return max(t2 + per_row * (batch - b2), t2)


def _timed_steps(runner, batch: int, steps: int, optimizer) -> float:
    spec, rng = runner.spec, np.random.default_rng(0)
    rows = {"state": rng.standard_normal((batch, spec.state_dim), dtype=np.float32),
            "action": rng.standard_normal((batch, spec.horizon, spec.action_dim), dtype=np.float32),
            "action_is_pad": np.zeros((batch, spec.horizon), dtype=bool)}
    if spec.image_shape is not None:
        rows["image"] = rng.integers(0, 256, (batch, *spec.image_shape[1:], 3), dtype=np.uint8)
    for i in range(steps + 1):  # the first step (allocations, kernel choice) is not timed
        if i == 1:
            start = time.perf_counter()
        loss, _ = runner.policy.compute_loss(runner.training_batch(rows))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return (time.perf_counter() - start) / steps


def step_seconds(run: Planned, device: torch.device, steps: int = 2, batch: int = TIMED_BATCH) -> float:
    """Seconds one training step of ``run`` takes here: ``steps`` timed steps of random rows at
    batch 2 and at ``batch`` (at most the run's), extrapolated to the run's batch size."""
    large = min(batch, run.spec.batch_size)
    runner = build_runner(run.spec.policy, run.spec.task, run.spec.obs_mode, identity_stats(run.spec.task),
                          config=run.config).to(device)
    optimizer = torch.optim.AdamW(runner.parameters(), lr=1e-6)
    runner.train()
    with compute_threads(device):
        small = min(2, large)
        timed = [(b, _timed_steps(runner, b, steps, optimizer)) for b in sorted({small, large})]
    return extrapolate(timed[0], timed[-1], run.spec.batch_size)


def duration_text(seconds: float) -> str:
    if seconds >= 2 * 86400:
        return f"{seconds / 86400:.1f} days"
    if seconds >= 2 * 3600:
        return f"{seconds / 3600:.0f} hours"
    minutes = max(1, round(seconds / 60))
    return f"{minutes} minute{'s' if minutes != 1 else ''}"


def trunk_text(config: Any) -> str:
    """The image trunk a config trains, in words: its backbone, how it is pretrained, whether frozen."""
    backbone = getattr(config, "vision_backbone", "image")
    pretrain = getattr(config, "trunk_pretrain_steps", 0)
    weights = getattr(config, "backbone_weights", None)
    if not pretrain and weights is None:
        return f"{backbone} trunk"
    how = f"pretrained to regress environment_state ({pretrain} steps)" if pretrain else f"{weights} weights"
    return f"{backbone} trunk {how}, {'frozen' if getattr(config, 'frozen_backbone', False) else 'fine-tuned'}"


def _paper_cost(run: Planned, device: torch.device) -> str:
    seconds = step_seconds(run, device)
    h, w = camera_size(run.spec.task, run.config)
    return (f"the paper's image recipe ({run.spec.policy} on {run.spec.task}, {h}x{w} images, "
            f"{getattr(run.config, 'vision_backbone', 'its encoder')}, batch {run.spec.batch_size}, "
            f"{run.spec.steps} steps) would take about {duration_text(seconds * run.spec.steps)} of training "
            f"here ({seconds:.1f} s a step, from 2 timed steps each at batch 2 and {min(TIMED_BATCH, run.spec.batch_size)})")


def plan_for_device(plan: Callable[[str | None], Planned], preset: str | None, obs_mode: str,
                    device: torch.device, trained: Callable[[Planned], bool], say: Say = print) -> Planned:
    """The run ``eval``/``train`` should use: ``plan(preset)``, except that image training without a
    preset on a CPU-only machine becomes ``plan("cpu")`` (when the policy has that preset), and says so.

    ``trained(run)`` tells whether a run's checkpoint is complete (then nothing is trained and the
    run is used as named)."""
    run = plan(preset)
    if obs_mode != "image" or device.type != "cpu" or run.spec.preset is not None or trained(run):
        return run
    has_cpu_recipe = CPU_PRESET in getattr(load_policy_class(run.spec.policy).config_class, "presets", {})
    cost = _paper_cost(run, device)
    if preset == PAPER_PRESET or not has_cpu_recipe:
        hint = (f"; `--preset {CPU_PRESET}` is the CPU image recipe" if has_cpu_recipe
                else f"; policy {run.spec.policy!r} has no {CPU_PRESET!r} preset, so it trains as asked")
        say(f"no CUDA here: {cost}{hint}")
        return run
    cpu = plan(CPU_PRESET)
    h, w = camera_size(cpu.spec.task, cpu.config)
    say(f"no CUDA here: {cost}. Using the CPU image recipe instead (--preset {CPU_PRESET}: {h}x{w} images, "
        f"{trunk_text(cpu.config)}, batch {cpu.spec.batch_size}, {cpu.spec.steps} steps); "
        f"pass --preset {PAPER_PRESET} for the paper's")
    return cpu
