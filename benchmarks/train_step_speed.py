"""Training-step speed of the paper's image recipe and the CPU image recipe, per task family.

For each family's representative task, recipe (``paper``: the config's defaults at the task's
camera size; ``cpu``: ``--preset cpu``, the family's CPU image recipe), thread count and
precision (``fp32``, or ``bf16`` autocast around the forward pass), one process builds the
policy as ``vita-bench train`` would, feeds it from a :class:`WindowSampler` over an in-memory
store of random uint8 frames at the recipe's camera size, and times whole optimizer steps. It
prints the data time (sampling and conversion to tensors), the step time, steps/s and the data
share of the step. The paper recipe (tens of seconds a step at batch 128 on a 2-core CPU) is timed
at batch 2 and ``--paper-batch`` and extrapolated to its batch; those rows say so ("timed at").

    python benchmarks/train_step_speed.py                       # every family, both recipes
    python benchmarks/train_step_speed.py --families pusht --recipes cpu --threads 1,2
    python benchmarks/train_step_speed.py --obs state --families pusht --recipes cpu \
        --policies vita,fm,dp,act --threads 1,2 --precisions fp32 --compile off,on   # state rows
    python benchmarks/train_step_speed.py --obs state --families pusht --recipes cpu --threads 1 \
        --precisions fp32 --settings ",euler_steps=3,ot_pairing=false"             # config variants

With ``--obs state`` the store holds no frames and the policy trains on state observations.
``--compile on`` wraps the policy's ``compute_loss`` in ``torch.compile`` (the first steps compile
it; their seconds are printed as ``compile s`` and not counted in the step time). It computes
the eager step's losses (``tests/test_train_step_speed.py``, with inductor's random numbers
drawn from eager's generator).

Run it with nothing else on the machine: the figures are wall-clock times.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pandas as pd
import torch

from vita_bench.cli.options import parse_overrides
from vita_bench.datasets.sampler import WindowSampler
from vita_bench.datasets.store import EpisodeStore
from vita_bench.envs import get_task
from vita_bench.errors import UsageError
from vita_bench.pipeline import plan_run
from vita_bench.policies.runner import build_runner, camera_size
from vita_bench.recipes import extrapolate, identity_stats
from vita_bench.training.schedule import make_optimizer

FAMILY_TASKS = {"pusht": "PushT", "av_aloha": "ThreadNeedle", "robomimic": "Square", "closebox": "CloseBox"}
EPISODES, EPISODE_STEPS = 8, 120


def random_store(task: str, image_size: tuple[int, int] | None) -> EpisodeStore:
    """Episodes of random numbers in the task's widths, with random uint8 frames (none for ``None``)."""
    t, rng = get_task(task), np.random.default_rng(0)
    episodes = [{
        "agent_pos": rng.standard_normal((EPISODE_STEPS, t.state_dim), dtype=np.float32),
        "environment_state": rng.standard_normal((EPISODE_STEPS, t.env_state_dim), dtype=np.float32),
        "action": rng.standard_normal((EPISODE_STEPS, t.action_dim), dtype=np.float32),
        **({} if image_size is None else {"img": rng.integers(0, 256, (EPISODE_STEPS, *image_size, 3), dtype=np.uint8)}),
    } for _ in range(EPISODES)]
    return EpisodeStore.from_episodes(episodes, attrs={"stats": identity_stats(task)})


def training_setup(task: str, policy: str, recipe: str, obs: str, compiled: bool,
                   overrides: dict[str, str] | None = None):
    """(run, camera size, runner in training mode, sampler, optimizer, the loss function to step)."""
    run = plan_run(task, policy, obs, None if recipe == "paper" else recipe, overrides=overrides)
    size = camera_size(task, run.config) if obs == "image" else None
    store = random_store(task, size)
    runner = build_runner(policy, task, obs, store.attrs["stats"], config=run.config)
    sampler = WindowSampler(store, obs, runner.spec.horizon, runner.spec.n_action_steps)
    runner.train()
    loss_of = torch.compile(runner.policy.compute_loss) if compiled else runner.policy.compute_loss
    return run, size, runner, sampler, make_optimizer(runner.policy), loss_of


def loss_curve(task: str, policy: str, obs: str, steps: int, rows: int, compiled: bool,
               overrides: dict[str, str] | None = None) -> list[float]:
    """The losses of ``steps`` optimizer steps at batch ``rows`` of the ``cpu`` recipe, from torch seed 0."""
    torch.manual_seed(0)
    _, _, runner, sampler, optimizer, loss_of = training_setup(task, policy, "cpu", obs, compiled, overrides)
    losses = []
    for step in range(steps):
        loss, _ = loss_of(runner.training_batch(sampler.batch_at(step, rows, seed=0)))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    return losses


def time_steps(task: str, policy: str, recipe: str, threads: int, precision: str, steps: int,
               batch: int | None, obs: str = "image", compiled: bool = False,
               overrides: dict[str, str] | None = None) -> dict:
    """One row: ``steps`` timed optimizer steps at the run's batch, or (``batch`` given) at batch 2
    and ``batch``, extrapolated to the run's batch (:func:`vita_bench.recipes.extrapolate`).
    ``overrides``: config settings on top of the recipe (``--set``'s)."""
    run, size, runner, sampler, optimizer, loss_of = training_setup(task, policy, recipe, obs, compiled, overrides)
    autocast = (torch.autocast("cpu", dtype=torch.bfloat16) if precision == "bf16" else contextlib.nullcontext())
    torch.set_num_threads(threads)
    compile_s = 0.0

    def timed(rows: int) -> tuple[float, float]:
        nonlocal compile_s
        data_s, step_s = [], []
        warm = 3 if compiled else 1  # compiling takes the first steps (training and its recompiles)
        for step in range(steps + warm):  # warm-up steps (allocations, oneDNN kernels, compiling) are not counted
            t0 = time.perf_counter()
            tensors = runner.training_batch(sampler.batch_at(step, rows, seed=0))
            t1 = time.perf_counter()
            with autocast:
                loss, _ = loss_of(tensors)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            if step >= warm:
                data_s.append(t1 - t0)
                step_s.append(time.perf_counter() - t0)
            elif compiled:
                compile_s += time.perf_counter() - t0
        return float(np.mean(data_s)), float(np.mean(step_s))

    full = run.spec.batch_size
    if batch is None:
        data_mean, step_mean = timed(full)
    else:
        (d1, s1), (d2, s2) = timed(2), timed(batch)
        data_mean = extrapolate((2, d1), (batch, d2), full)
        step_mean = extrapolate((2, s1), (batch, s2), full)
    return {
        "family": get_task(task).family, "task": task, "policy": policy, "obs": obs, "recipe": recipe,
        "image": "{}x{}".format(*size) if size else "-", "encoder": run.config.vision_backbone if size else "state MLP",
        "settings": "+".join(f"{k}={v}" for k, v in (overrides or {}).items()) or "-",
        "params": sum(p.numel() for p in runner.parameters()), "batch": full,
        "compile": "on" if compiled else "off", "compile s": round(compile_s, 1),
        "timed at": f"2, {batch}" if batch else str(full), "threads": threads, "precision": precision,
        "data ms": round(data_mean * 1000, 1), "step ms": round(step_mean * 1000, 1),
        "steps/s": round(1.0 / step_mean, 3), "data share": f"{data_mean / step_mean:.1%}",
        "budget": run.spec.steps, "budget h": round(step_mean * run.spec.steps / 3600, 2),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--families", default=",".join(FAMILY_TASKS), help="task families: " + ", ".join(FAMILY_TASKS))
    p.add_argument("--policies", default="vita", help="comma-separated policies")
    p.add_argument("--obs", choices=["image", "state"], default="image")
    p.add_argument("--compile", default="off", help="off, on or off,on: torch.compile of compute_loss")
    p.add_argument("--recipes", default="paper,cpu")
    p.add_argument("--threads", default="1,2")
    p.add_argument("--precisions", default="fp32,bf16")
    p.add_argument("--steps", type=int, default=5, help="timed steps per row (after one untimed)")
    p.add_argument("--paper-batch", type=int, default=8, help="rows the paper recipe is timed at")
    p.add_argument("--settings", default="", help="config overrides on top of the recipe, one row each: "
                   "KEY=VALUE joined by '+', sets separated by ',' (an empty set is the recipe itself), "
                   "e.g. ',euler_steps=3'")
    args = p.parse_args()
    try:
        variants = [parse_overrides(text.split("+") if text else []) for text in args.settings.split(",")]
    except UsageError:
        p.error(f"bad --settings {args.settings!r}: expected KEY=VALUE entries joined by '+', sets separated by ','")
    rows = []
    grid = itertools.product(args.families.split(","), args.policies.split(","), args.recipes.split(","),
                             (int(t) for t in args.threads.split(",")), args.precisions.split(","),
                             (c == "on" for c in args.compile.split(",")), variants)
    for family, policy, recipe, threads, precision, compiled, overrides in grid:
        batch = args.paper_batch if recipe == "paper" and args.obs == "image" else None
        steps = min(args.steps, 2) if batch else args.steps
        rows.append(time_steps(FAMILY_TASKS[family], policy, recipe, threads, precision, steps, batch, args.obs, compiled,
                               overrides))
        print(" ".join(f"{k}={v}" for k, v in rows[-1].items()), flush=True)
    print(pd.DataFrame(rows).to_string(index=False))
    print(f"CPU: {cpu_model()}, {os.cpu_count()} CPUs; torch {torch.__version__}")


def cpu_model() -> str:
    """The processor's model name (``/proc/cpuinfo``; the platform's name elsewhere)."""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or "unknown"


if __name__ == "__main__":
    main()
