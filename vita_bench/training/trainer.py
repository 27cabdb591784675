"""The training loop: sample windows, step the optimizer, keep EMA weights, evaluate, checkpoint.

A run lives in one directory: ``last.pt`` (written every ``checkpoint_every`` steps and at the
end; a run restarted with the same directory resumes from it), ``best.pt`` (the EMA weights with
the best periodic evaluation), ``train_log.csv`` and ``config.json`` (see :mod:`vita_bench.training.log`).

A resumed run is the run it would have been: batches are a function of (seed, step), the torch
RNG state is saved in every checkpoint, and periodic evaluations run under a forked RNG (their
own per-episode noise streams), so they never touch the training stream.

Under ``torchrun`` the run trains data-parallel (:mod:`vita_bench.training.distributed`): each
rank loads its rows of the step's global batch, rank 0 alone owns the run directory, and every
rank's RNG state is in ``last.pt``, so a resumed multi-process run is the uninterrupted one too.
"""

from __future__ import annotations

import contextlib
import dataclasses
import random
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from vita_bench.datasets.sampler import WindowSampler
from vita_bench.datasets.store import EpisodeStore
from vita_bench.errors import PluginError, UsageError
from vita_bench.fileio import check_writable, locked, remove_stale_temps
from vita_bench.policies.runner import PolicyRunner, build_runner
from vita_bench.progress import progress_bar
from vita_bench.runspec import RunSpec
from vita_bench.threads import compute_threads
from vita_bench.training.checkpoint import Checkpoint, check_same_config
from vita_bench.training.distributed import World, check_batch_size, check_full_batches, data_parallel, join, seed_rank
from vita_bench.training.ema import EMA
from vita_bench.training.feature_cache import training_features
from vita_bench.training.log import TrainLog, write_config
from vita_bench.training.privileged import pretrain_trunk
from vita_bench.training.rundir import check_run_directory
from vita_bench.training.schedule import make_optimizer, warmup_cosine
from vita_bench.training.statistics import run_stats


@dataclass(frozen=True)
class PeriodicResult:
    """One periodic evaluation: its success rate, its episodes and the task's progress metrics
    (each the mean over the episodes of the episode's maximum, e.g. ``stage`` or ``coverage``)."""

    success: float
    episodes: int
    metrics: dict[str, float] = field(default_factory=dict)


PeriodicEval = Callable[[PolicyRunner], PeriodicResult]
"""A policy runner -> its ``PeriodicResult``: the periodic evaluation the caller chose."""


@dataclass
class TrainOptions:
    """How a run is trained and watched; what it trains is its :class:`RunSpec`."""

    eval_every: int = 200
    """Online evaluation period in steps (the paper: 200); 0 turns it off."""
    eval_episodes: int = 50
    eval_seed: int = 100_000
    checkpoint_every: int = 500
    log_every: int = 50
    tensorboard: bool = False
    """Also log the ``train_log.csv`` scalars as TensorBoard events in ``RUN_DIR/tensorboard``."""

    def __post_init__(self) -> None:
        for name in ("eval_episodes", "checkpoint_every", "log_every"):
            if getattr(self, name) < 1:
                raise UsageError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.eval_every < 0:
            raise UsageError(f"eval_every must be >= 0, got {self.eval_every}")


@dataclass
class TrainResult:
    run_dir: Path
    last: Path
    best: Path | None
    best_success: float | None
    steps: int
    """The step the run's weights are at."""
    trained: int
    """Steps this call trained (0 when the run was already complete)."""
    seconds: float


class TrainClock:
    """The run's training time, wall clock and this process's CPU time, from ``offset`` (what a
    resumed run had spent before): the periodic evaluations are measurement, so they are paused out."""

    def __init__(self, offset: tuple[float, float] = (0.0, 0.0)):
        self._start = (time.perf_counter() - offset[0], time.process_time() - offset[1])

    def now(self) -> tuple[float, float]:
        return time.perf_counter() - self._start[0], time.process_time() - self._start[1]

    @contextlib.contextmanager
    def paused(self):
        before = self.now()
        try:
            yield
        finally:
            self._start = (time.perf_counter() - before[0], time.process_time() - before[1])


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def _rng_state(device: torch.device) -> dict:
    state = {"torch": torch.get_rng_state()}
    if device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict, device: torch.device) -> None:
    if "torch" in state:
        torch.set_rng_state(state["torch"])
    if device.type == "cuda" and state.get("cuda"):
        torch.cuda.set_rng_state_all(state["cuda"])


def check_resumable(ckpt: Checkpoint, spec: RunSpec, config, store_fingerprint: str, stats: dict,
                    run_dir: Path) -> None:
    """Refuse, with one line, to continue a checkpoint under another run, config or demo set."""
    if ckpt.run != spec:
        raise UsageError(spec.mismatch(ckpt.run, f"{run_dir}/last.pt"))
    check_same_config(ckpt, config, f"{run_dir}/last.pt")
    if ckpt.demo_fingerprint != store_fingerprint or ckpt.stats != stats:
        raise UsageError(f"{run_dir}/last.pt was trained on another demo set (fingerprint {ckpt.demo_fingerprint}, "
                         f"this store {store_fingerprint}); resuming would mix data and normalization")


def train(
    spec: RunSpec,
    config,
    store: EpisodeStore,
    run_dir: str | Path,
    options: TrainOptions | None = None,
    device: torch.device = torch.device("cpu"),
    periodic_eval: PeriodicEval | None = None,
    progress: bool = True,
    say: Callable[[str], None] = print,
) -> TrainResult:
    """Train (or resume) the run ``spec`` with policy config ``config`` on ``store``.

    The run directory is locked while it trains: a second process training the same directory is
    refused with one line instead of interleaving checkpoints. Launched by ``torchrun``, each rank
    calls this; rank 0 takes the lock, writes, prints and evaluates (``device`` ``cuda`` is then
    each rank's ``cuda:LOCAL_RANK``).
    """
    run_dir = Path(run_dir)
    world = World.from_env()
    check_batch_size(spec.batch_size, world.size)
    if not world.is_main:
        progress, say = False, lambda _: None
    paths = run_dir / "last.pt", run_dir / "best.pt", run_dir / "train_log.csv", run_dir / "config.json"
    if world.is_main:
        check_run_directory(run_dir)  # a user's own files there are never overwritten
        for path in paths:
            check_writable(path)  # before any step, not at the first checkpoint
    device = join(world, device)
    with locked(paths[0], blocking=False) if world.is_main else contextlib.nullcontext():
        if world.is_main:
            for path in paths:  # under the lock any temporary file is a killed writer's
                remove_stale_temps(path, older_than=float("inf"))
        world.barrier()  # the other ranks read last.pt once rank 0 owns the directory
        with compute_threads(device):  # the README's thread rule (vita_bench.threads)
            return _train(spec, config, store, run_dir, options or TrainOptions(), device, periodic_eval,
                          progress, say, world)


def _resume_rng(ckpt: Checkpoint, world: World, seed: int, device: torch.device, say) -> None:
    """This rank's RNG state from ``ckpt``; ranks the checkpoint has no state for (it was trained
    with fewer processes) draw a new stream seeded from (seed, rank, step)."""
    ranks = ckpt.rng.get("ranks") or []
    if world.size != ckpt.world_size:
        say(f"resuming with {world.size} processes; the checkpoint was trained with {ckpt.world_size}")
    if world.is_main:
        _set_rng_state(ckpt.rng, device)
    elif world.rank <= len(ranks):
        _set_rng_state(ranks[world.rank - 1], device)
    else:
        seed_rank(seed, world.rank, ckpt.step)


def _train(spec, config, store, run_dir, options, device, periodic_eval, progress, say, world) -> TrainResult:
    last_path, best_path, log_path = run_dir / "last.pt", run_dir / "best.pt", run_dir / "train_log.csv"
    seed_everything(spec.seed)

    stats = run_stats(store, spec, config)
    fingerprint = store.fingerprint()
    runner = build_runner(spec.policy, spec.task, spec.obs_mode, stats, config=config).to(device)
    seed_rank(spec.seed, world.rank)  # after the weights: the ranks build the same model, then draw their own noise
    policy = runner.policy
    pretrain_steps = getattr(config, "trunk_pretrain_steps", 0) if spec.obs_mode == "image" else 0
    if pretrain_steps and not last_path.exists():  # a resumed run has its pretrained trunk in last.pt
        pretrain_trunk(runner, store, pretrain_steps, spec.batch_size, spec.seed, progress, say)
    config_dict = dataclasses.asdict(config)
    optimizer = make_optimizer(policy)
    scheduler = warmup_cosine(optimizer, config.warmup_steps, spec.steps)
    ema = EMA(runner, config.ema_max_decay) if config.ema and world.is_main else None  # rank 0 evaluates and saves
    start, best = 0, {"best_success": None, "best_episodes": 0, "best_step": None}
    periodic = ({"every": options.eval_every, "episodes": options.eval_episodes, "eval_seed": options.eval_seed}
                if options.eval_every and periodic_eval is not None else None)

    if last_path.exists():
        ckpt = Checkpoint.load(last_path)
        check_resumable(ckpt, spec, config, fingerprint, stats, run_dir)
        runner.load_state_dict(ckpt.model)
        try:
            optimizer.load_state_dict(ckpt.optimizer)
        except (ValueError, KeyError, TypeError) as exc:  # e.g. parameter groups of an older vita-bench
            raise UsageError(f"{last_path}: its optimizer state does not fit this policy's parameter groups "
                             f"({exc}); train the run afresh in another --run-dir") from exc
        scheduler.load_state_dict(ckpt.scheduler)
        if ema is not None and ckpt.ema:
            ema.load_state_dict(ckpt.ema)
        _resume_rng(ckpt, world, spec.seed, device, say)
        start = ckpt.step
        best = {"best_success": ckpt.best_success, "best_episodes": ckpt.best_episodes, "best_step": ckpt.best_step}
        if start >= spec.steps:
            say(f"{run_dir} is complete ({start} of {spec.steps} steps): nothing left to train")
            return TrainResult(run_dir, last_path, best_path if best_path.exists() else None, ckpt.best_success,
                               start, 0, 0.0)
        say(f"resuming {run_dir} from step {start} of {spec.steps}")
    # after the resume: a frozen trunk's cache is of the checkpoint's trunk (a pretrained one)
    features = training_features(runner, store, progress, say)  # None unless the image trunk is frozen
    sampler = WindowSampler(store, spec.obs_mode, policy.spec.horizon, policy.spec.n_action_steps, features=features)
    check_full_batches(len(sampler), spec.batch_size, world.size)
    if world.is_main:
        write_config(run_dir, spec, config_dict, dataclasses.asdict(options), fingerprint, world.size)

    def checkpoint(step: int, weights: PolicyRunner, path: Path, rng: dict) -> None:
        Checkpoint(
            run=spec, config=config_dict, stats=stats, model=weights.state_dict(), step=step,
            demo_fingerprint=fingerprint, ema=ema.state_dict() if ema is not None else None,
            optimizer=optimizer.state_dict(), scheduler=scheduler.state_dict(), rng=rng,
            periodic_eval=periodic, world_size=world.size, **best,
        ).save(path)

    batches = sampler.iterate(spec.batch_size, spec.seed, start, world.rank, world.size)
    loss_of = data_parallel(policy, device) if world.distributed else policy.compute_loss
    eval_runner = ema.model if ema is not None else runner
    train_log = (TrainLog(log_path, start, run_dir / "tensorboard" if options.tensorboard else None, world.size)
                 if world.is_main else None)
    runner.train()
    t0 = time.perf_counter()
    clock = TrainClock(train_log.clock_offset if train_log is not None else (0.0, 0.0))
    window_t, window_loss, window_terms = time.perf_counter(), [], {}
    bar = progress_bar(range(start, spec.steps), initial=start, total=spec.steps,
                       desc=f"train {spec.policy} {spec.task}", unit="step", disable=not progress)
    try:
        for step in bar:
            batch = runner.training_batch(next(batches))
            loss, terms = loss_of(batch)
            if not torch.isfinite(loss):
                raise PluginError(f"policy {spec.policy!r} produced a non-finite loss at step {step}: {terms}")
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if config.grad_clip_norm:
                torch.nn.utils.clip_grad_norm_(policy.parameters(), config.grad_clip_norm)
            optimizer.step()
            scheduler.step()
            if ema is not None:
                ema.update(runner)
            window_loss.append(float(loss.detach()))
            for k, v in terms.items():
                window_terms.setdefault(k, []).append(float(v))
            done = step + 1
            evaluated = None
            evaluating = periodic is not None and done % options.eval_every == 0
            if evaluating and world.is_main:  # the other ranks wait at the next step's gradient all-reduce
                devices = [device.index or 0] if device.type == "cuda" else []
                with torch.random.fork_rng(devices=devices), clock.paused():
                    evaluated = periodic_eval(eval_runner)
                runner.train()
                if best["best_success"] is None or evaluated.success > best["best_success"]:
                    best = {"best_success": evaluated.success, "best_episodes": evaluated.episodes, "best_step": done}
                    checkpoint(done, eval_runner, best_path, _rng_state(device))
            if done % options.log_every == 0 or evaluating or done == spec.steps:
                rate = len(window_loss) / max(time.perf_counter() - window_t, 1e-9)
                # the mean over the ranks' equal shares of the global batch: the global batch's mean
                mean_loss, *term_means = world.mean([float(np.mean(window_loss)),
                                                     *(float(np.mean(v)) for v in window_terms.values())], device)
                if train_log is not None:
                    train_log.write(done, mean_loss, scheduler.get_last_lr()[0], rate,
                                    evaluated.success if evaluated is not None else None,
                                    dict(zip(window_terms, term_means)),
                                    evaluated.metrics if evaluated is not None else None, clock.now())
                shown = {} if evaluated is None else {"eval": f"{evaluated.success:.0%}",
                                                      **{k: f"{v:.2f}" for k, v in evaluated.metrics.items()}}
                bar.set_postfix(loss=f"{mean_loss:.4f}", refresh=False, **shown)
                window_t, window_loss, window_terms = time.perf_counter(), [], {}
            if done % options.checkpoint_every == 0 or done == spec.steps:
                states = world.gather(_rng_state(device))
                if world.is_main:
                    checkpoint(done, runner, last_path, {**states[0], **({"ranks": states[1:]} if world.distributed else {})})
    finally:
        bar.close()
        if train_log is not None:
            train_log.close()
    return TrainResult(run_dir, last_path, best_path if best_path.exists() else None, best["best_success"],
                       spec.steps, spec.steps - start, time.perf_counter() - t0)
