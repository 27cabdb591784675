"""The application layer: from a run's identity to demos, a checkpoint and a results row.

The command line parses flags into a :class:`RunSpec` (through :func:`plan_run`, which validates
everything before any work starts) and an :class:`EvalProtocol`, then calls

- :func:`ensure_demos`: the run's demo store, generated if missing;
- :func:`ensure_checkpoint`: the run's complete ``last.pt``, trained (or resumed) if missing;
- :func:`evaluate`: a typed :class:`EvalResult` for a checkpoint under a protocol;
- :func:`record`: the result appended to the results store.

Each stage uses exactly the run it is given: a missing checkpoint is trained, never borrowed from
another run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from vita_bench.datasets.observation import check_obs_mode
from vita_bench.datasets.store import EpisodeStore
from vita_bench.envs import get_task
from vita_bench.errors import UsageError
from vita_bench.evaluation.evaluate import EvalResult, evaluate_checkpoint
from vita_bench.evaluation.rollout import run_episodes
from vita_bench.leaderboard.results import append_result, check_store
from vita_bench.policies.config import build_config, canonical_overrides, canonical_preset
from vita_bench.policies.registry import load_policy_class
from vita_bench.policies.runner import camera_size
from vita_bench.runspec import DemoSpec, EvalProtocol, RunSpec
from vita_bench.training.checkpoint import Checkpoint
from vita_bench.training.trainer import PeriodicResult, TrainOptions, TrainResult, train

Say = Callable[[str], None]
CPU_IMAGE_BATCH_SIZE = 64
"""Batch of the CPU image recipe (``--preset cpu`` with images) when none is given."""


@dataclass
class PlannedRun:
    """A validated run: its identity and its policy config."""

    spec: RunSpec
    config: Any
    store: EpisodeStore | None = field(default=None, repr=False)
    """An explicit store (``--demos-path``), loaded and checked while planning; ``None``: scripted
    demos under the data root."""


@dataclass
class Execution:
    """How rollouts run: not part of any identity (results do not depend on it)."""

    envs: int = 1
    vectorization: str = "async"
    batch_inference: bool = False
    device: torch.device = torch.device("cpu")
    demo_workers: int = 1
    progress: bool = True


def plan_run(
    task: str,
    policy: str,
    obs_mode: str = "image",
    preset: str | None = None,
    overrides: dict[str, str] | None = None,
    seed: int = 42,
    steps: int | None = None,
    batch_size: int | None = None,
    demo_episodes: int | None = None,
    demo_seed: int = 0,
    demos_path: str | Path | None = None,
) -> PlannedRun:
    """Validate every part of a run (task, policy, config values, demo set) and name it.

    Without ``steps``, ``batch_size`` and ``demo_episodes``: the task's default budget, batch 128 and
    the paper's demo count, or under the CPU image recipe (``preset="cpu"`` with images) the family's
    ``cpu_image_steps`` and batch :data:`CPU_IMAGE_BATCH_SIZE`, or under the CPU state recipe
    (``preset="cpu"`` with state) the task's ``cpu_state_budget`` where it has one."""
    task_spec = get_task(task)
    check_obs_mode(obs_mode)
    policy_class = load_policy_class(policy)
    if not policy_class.learns_from_demos:
        raise UsageError(f"policy {policy!r} is not trained on demos: evaluate a model file with "
                         f"`vita-bench eval --policy {policy} --checkpoint FILE --task TASK`"
                         + (" or train one with `vita-bench rl`" if policy == "sb3" else ""))
    config_class = policy_class.config_class
    preset = canonical_preset(preset)
    config = build_config(config_class, preset, overrides)
    images = obs_mode == "image"
    size = camera_size(task_spec.name, config) if images else None
    size = size if size != task_spec.image_size else None  # the task's own size keeps older run ids
    cpu_images = images and preset == "cpu"
    budget = task_spec.cpu_state_budget if preset == "cpu" and not images else None
    store = None
    if demos_path is not None:
        store = EpisodeStore.load(demos_path, extra_cameras=False)
        store.check_fits(task_spec, images, image_size=size)
        demos = DemoSpec(episodes=store.n_episodes, seed=int(store.attrs.get("seed", 0)), images=images,
                         store=store.fingerprint(), image_size=size)
    else:
        demos = DemoSpec(episodes=demo_episodes or (budget.demos if budget else task_spec.paper_demos),
                         seed=demo_seed, images=images, image_size=size)
    if budget:
        default_steps, default_batch = budget.steps, budget.batch_size
    elif cpu_images:
        default_steps, default_batch = task_spec.cpu_image_steps or task_spec.default_train_steps, CPU_IMAGE_BATCH_SIZE
    else:
        default_steps, default_batch = task_spec.default_train_steps, 128
    spec = RunSpec(
        task=task_spec.name, policy=policy, variant=str(getattr(config, "variant", "default")), obs_mode=obs_mode,
        preset=preset, overrides=canonical_overrides(config_class, preset, config), seed=seed,
        steps=steps or default_steps, batch_size=batch_size or default_batch, demos=demos,
    )
    return PlannedRun(spec, config, store)


# -- demos -------------------------------------------------------------------------------------
def demo_store_path(data_root: str | Path, task: str, demos: DemoSpec) -> Path:
    """Stores are named by what they hold: ``data/<task>/demos-<n>ep-seed<s>[-<h>x<w>|-state].zarr``
    (a size only when not the task's camera size)."""
    kind = ("-{}x{}".format(*demos.image_size) if demos.image_size else "") if demos.images else "-state"
    return Path(data_root) / task / f"demos-{demos.episodes}ep-seed{demos.seed}{kind}.zarr"


def make_demos(task: str, demos: DemoSpec, data_root: str | Path, execution: Execution, say: Say,
               path: str | Path | None = None, cameras: str | tuple[str, ...] | None = None) -> Path:
    """Generate the scripted demo set ``demos`` and save it (by default under its content name).

    ``cameras`` adds other cameras' images (``img_<camera>``); training does not read them, so the
    store still serves the runs that its name says it does."""
    from vita_bench.datasets.demos import check_cameras, generate_demos
    from vita_bench.fileio import check_writable

    task = get_task(task).name  # the store's path and attributes use the canonical spelling
    check_cameras(task, cameras, demos.images)  # a bad name fails before anything is written
    path = check_writable(path or demo_store_path(data_root, task, demos))
    store, report = generate_demos(task, demos.episodes, seed=demos.seed, with_images=demos.images,
                                   progress=execution.progress, workers=execution.demo_workers, cameras=cameras,
                                   image_size=demos.image_size)
    say(report.summary())
    return store.save(path)


def demo_videos(store_path: str | Path, request) -> list[Path]:
    """Videos of a scripted store's expert attempts (a VideoRequest picks them), written atomically to
    ``<store>_videos/``; returns the kept files."""
    import zarr

    from vita_bench.evaluation.video import EpisodeVideos, expert_videos
    from vita_bench.fileio import atomic_write_dir

    store_path = Path(store_path)
    attrs = dict(zarr.open_group(str(store_path), mode="r").attrs)  # the attributes only, not the arrays
    first, attempts = int(attrs["seed"]), int(attrs["attempts"])
    target = store_path.with_name(f"{store_path.stem}_videos")
    names: list[str] = []

    def write(tmp: Path) -> None:
        names.extend(p.name for p in expert_videos(attrs["task"], range(first, first + attempts),
                                                   EpisodeVideos(attrs["task"], request, tmp)))

    atomic_write_dir(target, write)
    return [target / name for name in names]


def ensure_demos(run: PlannedRun, data_root: str | Path, execution: Execution, say: Say = print) -> EpisodeStore:
    """The run's demo store: the explicit one, an existing store that holds the set (an image store
    serves a state run), or a newly generated one."""
    if run.store is not None:
        return run.store
    spec, task_spec = run.spec, get_task(run.spec.task)
    # any image store holds a state run's demos; the task's camera size is the one looked for
    with_images = spec.demos if spec.demos.images else dataclasses.replace(spec.demos, images=True)
    candidates = [demo_store_path(data_root, spec.task, with_images)]
    if not spec.demos.images:
        candidates.append(demo_store_path(data_root, spec.task, spec.demos))
    # Under the lock of the store this run would generate: concurrent runs (a sweep's jobs) that need
    # the same missing demos wait for one of them to make it instead of each making it.
    from vita_bench.fileio import locked

    with locked(candidates[-1]):
        for path in candidates:
            if path.exists():
                store = EpisodeStore.load(path, extra_cameras=False)
                store.check_fits(task_spec, spec.demos.images, image_size=spec.demos.image_size)
                return store
        say(f"no demonstrations at {candidates[-1]}: generating {spec.demos.episodes} scripted {spec.task} episodes "
            f"(seeds from {spec.demos.seed}{', with images' if spec.demos.images else ', state only'})")
        return EpisodeStore.load(make_demos(spec.task, spec.demos, data_root, execution, say), extra_cameras=False)


# -- training ----------------------------------------------------------------------------------
def run_dir(spec: RunSpec, runs_root: str | Path) -> Path:
    return Path(runs_root) / spec.task / spec.name


def periodic_evaluator(spec: RunSpec, options: TrainOptions, execution: Execution):
    """The periodic evaluation a training run calls on a runner."""

    def evaluate_runner(runner) -> PeriodicResult:
        runner.eval()  # without EMA this is the training model itself (the trainer sets train() again)
        result = run_episodes(runner.predict_actions, spec.task, spec.obs_mode, options.eval_episodes,
                              options.eval_seed, num_envs=execution.envs, vectorization=execution.vectorization,
                              progress=False, batch_inference=execution.batch_inference,
                              image_size=runner.camera_size)
        return PeriodicResult(result.success_rate, result.n, result.metric_means())

    return evaluate_runner


def complete_checkpoint(run: PlannedRun, directory: Path) -> Path | None:
    """``directory/last.pt`` if it holds this run, fully trained; a foreign run there is refused."""
    last = directory / "last.pt"
    if not last.exists():
        return None
    ckpt = Checkpoint.load(last)
    if ckpt.run != run.spec:
        raise UsageError(run.spec.mismatch(ckpt.run, str(last)))
    return last if ckpt.step >= run.spec.steps else None


def train_run(run: PlannedRun, data_root: str | Path, runs_root: str | Path, options: TrainOptions,
              execution: Execution, directory: str | Path | None = None, say: Say = print) -> TrainResult:
    """Train (or resume, or confirm complete) the run, generating its demos if needed."""
    directory = Path(directory) if directory is not None else run_dir(run.spec, runs_root)
    store = ensure_demos(run, data_root, execution, say)
    say(f"training {run.spec.describe()} on {execution.device} -> {directory}")
    return train(run.spec, run.config, store, directory, options, execution.device,
                 periodic_eval=periodic_evaluator(run.spec, options, execution) if options.eval_every else None,
                 progress=execution.progress, say=say)


def prepare_ranks(run: PlannedRun, nproc: int, data_root: str | Path, runs_root: str | Path, execution: Execution,
                  directory: str | Path | None = None, say: Say = print) -> None:
    """What ``nproc`` training processes of the run would each refuse, refused once here (one line),
    and the run's demos made once, before they start."""
    from vita_bench.datasets.sampler import WindowSampler
    from vita_bench.fileio import check_writable, locked
    from vita_bench.training.distributed import check_batch_size, check_full_batches

    check_batch_size(run.spec.batch_size, nproc)
    directory = Path(directory) if directory is not None else run_dir(run.spec, runs_root)
    complete_checkpoint(run, directory)  # another run's last.pt there is refused
    with locked(check_writable(directory / "last.pt"), blocking=False):  # in use by another process: refused
        pass
    store = ensure_demos(run, data_root, execution, say)
    policy_class = load_policy_class(run.spec.policy)
    windows = len(WindowSampler(store, run.spec.obs_mode, policy_class.horizon, policy_class.n_action_steps))
    check_full_batches(windows, run.spec.batch_size, nproc)


def ensure_checkpoint(run: PlannedRun, data_root: str | Path, runs_root: str | Path, options: TrainOptions,
                      execution: Execution, directory: str | Path | None = None, say: Say = print) -> Path:
    """The run's complete ``last.pt``; trains the run (saying so, with its budget) when it has none."""
    directory = Path(directory) if directory is not None else run_dir(run.spec, runs_root)
    last = complete_checkpoint(run, directory)
    if last is not None:
        return last
    say(f"run {run.spec.run_id} has no complete checkpoint under {directory}: training it for "
        f"{run.spec.steps} steps")
    return train_run(run, data_root, runs_root, options, execution, directory, say).last


def import_checkpoint(policy: str, path: str | Path, task: str | None, obs_mode: str | None,
                      overrides: dict[str, str], runs_root: str | Path, directory: str | Path | None = None,
                      statistics: str | Path | None = None) -> Path:
    """A foreign model file (a policy class with ``import_checkpoint``, e.g. ``sb3``) saved as the
    ``last.pt`` of its run directory, which its identity (the file's hash) names."""
    if task is None:
        raise UsageError(f"a {policy} model file does not name its task: give --task")
    ckpt = load_policy_class(policy).import_checkpoint(Path(path), task, obs_mode, overrides, statistics)
    directory = Path(directory) if directory is not None else run_dir(ckpt.run, runs_root)
    last = directory / "last.pt"
    if last.exists() and Checkpoint.load(last).run != ckpt.run:
        raise UsageError(ckpt.run.mismatch(Checkpoint.load(last).run, str(last)))
    directory.mkdir(parents=True, exist_ok=True)
    return ckpt.save(last)


def checkpoint_of(directory: Path, protocol: EvalProtocol) -> Path:
    if protocol.checkpoint == "best":
        best = directory / "best.pt"
        if not best.exists():
            raise UsageError(f"{directory} has no best.pt (it is written by periodic evaluation, --eval-every)")
        return best
    return directory / "last.pt"


# -- evaluation --------------------------------------------------------------------------------
def evaluate(checkpoint: str | Path, protocol: EvalProtocol, execution: Execution, recorder=None) -> EvalResult:
    return evaluate_checkpoint(checkpoint, protocol, num_envs=execution.envs, vectorization=execution.vectorization,
                               batch_inference=execution.batch_inference, device=execution.device,
                               progress=execution.progress, recorder=recorder)


def record(result: EvalResult, results: str | Path) -> Path:
    return append_result(results, result.row, result.episodes)


def check_results(results: str | Path) -> Path:
    """Refuse a results path that cannot take a row, before any work."""
    return check_store(results)
