"""The application layer: from a run's identity to demos, a checkpoint and a results row.

The command line turns its flags into a :class:`RunRequest`, an :class:`EvalProtocol`, one
:class:`~vita_bench.workspace.Workspace` (where demo stores, run directories and results live) and
one :class:`Execution` (how the work runs, and where its lines are said), then calls

- :func:`plan`: the run the request names on this machine (:func:`plan_run` validates every part of
  it before any work starts; :mod:`vita_bench.recipes` picks the CPU image recipe where it applies);
- :func:`ensure_demos`: the run's demo store, found or generated (:mod:`vita_bench.datasets.scripted`);
- :func:`ensure_checkpoint`: the run's complete ``last.pt``, trained (or resumed) if missing;
- :func:`evaluate`: a typed :class:`EvalResult` for a checkpoint under a protocol;
- :func:`record`: the result appended to the results store.

Each stage uses exactly the run it is given: a missing checkpoint is trained, never borrowed from
another run.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import torch

from vita_bench import recipes
from vita_bench.datasets import scripted
from vita_bench.datasets.action_frame import check_action_frame
from vita_bench.datasets.observation import check_obs_mode
from vita_bench.datasets.store import EpisodeStore
from vita_bench.envs import get_task
from vita_bench.errors import UsageError
from vita_bench.evaluation.evaluate import EvalResult, evaluate_checkpoint
from vita_bench.evaluation.rollout import run_episodes
from vita_bench.leaderboard.results import append_result, check_store
from vita_bench.policies.config import CPU_PRESET, CPU_RECIPE_PRESETS, build_config, canonical_overrides, canonical_preset
from vita_bench.policies.registry import load_policy_class
from vita_bench.policies.runner import camera_size
from vita_bench.runspec import DemoSpec, EvalProtocol, RunSpec
from vita_bench.training import trainer
from vita_bench.training.checkpoint import Checkpoint, complete_checkpoint
from vita_bench.training.rundir import check_run_directory
from vita_bench.training.trainer import PeriodicResult, TrainOptions, TrainResult
from vita_bench.workspace import Workspace

Say = Callable[[str], None]


class RunPlan(Protocol):
    """A planned run :func:`ensure_checkpoint` completes: an imitation run (:class:`PlannedRun`) or an
    RL run (:class:`vita_bench.rl.train.RLRun`). Its identity names its directory in a workspace."""

    spec: RunSpec

    def train_into(self, workspace: Workspace, execution: Execution, options: TrainOptions) -> Path:
        """Train (or resume) the run in its directory; returns its complete ``last.pt``."""
        ...


@dataclass
class PlannedRun:
    """A validated imitation run: its identity and its policy config."""

    spec: RunSpec
    config: Any
    store: EpisodeStore | None = field(default=None, repr=False)
    """An explicit store (``--demos-path``), loaded and checked while planning; ``None``: scripted
    demos under the data root."""

    def train_into(self, workspace: Workspace, execution: Execution, options: TrainOptions) -> Path:
        return train(self, workspace, options, execution).last


@dataclass
class Execution:
    """How the work runs: not part of any identity (results do not depend on it)."""

    envs: int = 1
    vectorization: str = "async"
    batch_inference: bool = False
    device: torch.device = torch.device("cpu")
    demo_workers: int = 1
    progress: bool = True
    say: Say = field(default=print, repr=False)
    """Where the stages' one-line reports go (a torchrun rank other than 0 says nothing)."""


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
    the paper's demo count, or under a CPU preset (``cpu``, ``cpu-pretrained``, ``cpu-privileged``) the
    budget of the task's CPU recipe for the observation mode (:meth:`TaskSpec.recipe`). That recipe's
    config settings join ``overrides`` (and so the run's identity) under ``cpu``; with state
    observations under the other two as well, whose trunks images alone use."""
    task_spec = get_task(task)
    check_obs_mode(obs_mode)
    policy_class = load_policy_class(policy)
    if not policy_class.learns_from_demos:
        trainer_hint = f" or train one with `{policy_class.trained_by}`" if policy_class.trained_by else ""
        raise UsageError(f"policy {policy!r} is not trained on demos: evaluate a model file with "
                         f"`vita-bench eval --policy {policy} --checkpoint FILE --task TASK`" + trainer_hint)
    config_class = policy_class.config_class
    preset = canonical_preset(preset)
    images = obs_mode == "image"
    recipe = task_spec.recipe(obs_mode) if preset in CPU_RECIPE_PRESETS else None
    if recipe and (preset == CPU_PRESET or not images):  # as --set would give them (the user's own --set wins)
        fields = {f.name for f in dataclasses.fields(config_class)}
        overrides = {**{k: v for k, v in recipe.settings if k in fields}, **(overrides or {})}
    config = build_config(config_class, preset, overrides)
    check_action_frame(config, task_spec)
    size = camera_size(task_spec.name, config) if images else None
    size = size if size != task_spec.image_size else None  # the task's own size keeps older run ids
    store = None
    if demos_path is not None:
        store = EpisodeStore.load(demos_path, extra_cameras=False)
        store.check_fits(task_spec, images, image_size=size)
        demos = DemoSpec(episodes=store.n_episodes, seed=int(store.attrs.get("seed", 0)), images=images,
                         store=store.fingerprint(), image_size=size)
    else:
        demos = DemoSpec(episodes=demo_episodes or (recipe and recipe.demos) or task_spec.paper_demos,
                         seed=demo_seed, images=images, image_size=size)
    default_steps, default_batch = (recipe.steps, recipe.batch_size) if recipe else (task_spec.default_train_steps, 128)
    spec = RunSpec(
        task=task_spec.name, policy=policy, variant=str(getattr(config, "variant", "default")), obs_mode=obs_mode,
        preset=preset, overrides=canonical_overrides(config_class, preset, config), seed=seed,
        steps=steps or default_steps, batch_size=batch_size or default_batch, demos=demos,
    )
    return PlannedRun(spec, config, store)


@dataclass(frozen=True)
class RunRequest:
    """The flags that name a run, before they are checked: :func:`plan_run`'s arguments."""

    task: str
    policy: str
    obs_mode: str = "image"
    preset: str | None = None
    overrides: Mapping[str, str] = field(default_factory=dict)
    seed: int = 42
    steps: int | None = None
    batch_size: int | None = None
    demo_episodes: int | None = None
    demo_seed: int = 0
    demos_path: str | Path | None = None


def plan(request: RunRequest, workspace: Workspace, execution: Execution, choose_recipe: bool = True) -> PlannedRun:
    """The run ``request`` names on this machine: image training without a preset on a CPU-only
    device takes the CPU image recipe, saying why (:func:`vita_bench.recipes.plan_for_device`), unless
    the run is already trained in its directory or ``choose_recipe`` is off (a torchrun rank: its
    launcher chose and passed the preset)."""

    def planned(preset: str | None) -> PlannedRun:
        return plan_run(**{**dataclasses.asdict(request), "overrides": dict(request.overrides), "preset": preset})

    def trained(run: PlannedRun) -> bool:
        try:
            return complete_checkpoint(run.spec, workspace.run_directory(run.spec), run.config) is not None
        except UsageError:  # --run-dir holds another run: this one is not trained there
            return False

    if not choose_recipe:
        return planned(request.preset)
    return recipes.plan_for_device(planned, request.preset, request.obs_mode, execution.device, trained,
                                   execution.say)


# -- demos -------------------------------------------------------------------------------------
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


def ensure_demos(run: PlannedRun, workspace: Workspace, execution: Execution) -> EpisodeStore:
    """The run's demo store: the explicit one, or the scripted set under the data root, found or generated."""
    if run.store is not None:
        return run.store
    return scripted.ensure_demos(workspace.data, run.spec.task, run.spec.demos, workers=execution.demo_workers,
                                 progress=execution.progress, say=execution.say)


# -- training ----------------------------------------------------------------------------------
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


def train(run: PlannedRun, workspace: Workspace, options: TrainOptions, execution: Execution) -> TrainResult:
    """Train (or resume, or confirm complete) the run in its directory, generating its demos if needed."""
    directory = workspace.run_directory(run.spec)
    # before the demos: another run's checkpoint or a foreign directory is refused, and a complete
    # run says so (from the trainer) without first announcing training
    complete = complete_checkpoint(run.spec, directory, run.config) is not None
    store = ensure_demos(run, workspace, execution)
    if not complete:
        execution.say(f"training {run.spec.describe()} on {execution.device} -> {directory}")
    return trainer.train(run.spec, run.config, store, directory, options, execution.device,
                         periodic_eval=periodic_evaluator(run.spec, options, execution) if options.eval_every else None,
                         progress=execution.progress, say=execution.say)


def train_run(run: PlannedRun, data_root: str | Path, runs_root: str | Path, options: TrainOptions,
              execution: Execution, directory: str | Path | None = None, say: Say = print) -> TrainResult:
    """:func:`train` with the workspace given as its parts (the form scripts written before
    :class:`Workspace` call)."""
    return train(run, Workspace(data_root, runs_root, run_dir=directory), options,
                 dataclasses.replace(execution, say=say))


def prepare_ranks(run: PlannedRun, nproc: int, workspace: Workspace, execution: Execution) -> None:
    """What ``nproc`` training processes of the run would each refuse, refused once here (one line),
    and the run's demos made once, before they start."""
    from vita_bench.datasets.sampler import WindowSampler
    from vita_bench.fileio import check_writable, locked
    from vita_bench.training.distributed import check_batch_size, check_full_batches

    check_batch_size(run.spec.batch_size, nproc)
    directory = workspace.run_directory(run.spec)
    complete_checkpoint(run.spec, directory, run.config)  # another run's (or config's) last.pt there is refused
    with locked(check_writable(directory / "last.pt"), blocking=False):  # in use by another process: refused
        pass
    store = ensure_demos(run, workspace, execution)
    policy_class = load_policy_class(run.spec.policy)
    windows = len(WindowSampler(store, run.spec.obs_mode, policy_class.horizon, policy_class.n_action_steps))
    check_full_batches(windows, run.spec.batch_size, nproc)


def ensure_checkpoint(run: RunPlan, workspace: Workspace, options: TrainOptions, execution: Execution) -> Path:
    """The run's complete ``last.pt``, imitation or RL alike; trains the run (saying so, with its
    budget) when it has none. ``options`` are the imitation trainer's (an RL run's own are its
    hyperparameters)."""
    directory = workspace.run_directory(run.spec)
    # an RL run's saved config adds its base's description: its identity names its whole config
    last = complete_checkpoint(run.spec, directory, run.config if isinstance(run, PlannedRun) else None)
    if last is not None:
        return last
    execution.say(f"run {run.spec.run_id} has no complete checkpoint under {directory}: training it for "
                  f"{run.spec.steps} steps")
    return run.train_into(workspace, execution, options)


def imports_checkpoints(policy: str) -> bool:
    """Whether the policy reads model files of another library (its ``checkpoint_importer`` hook)."""
    return load_policy_class(policy).checkpoint_importer is not None


def import_checkpoint(policy: str, path: str | Path, task: str | None, obs_mode: str | None,
                      overrides: dict[str, str], workspace: Workspace, statistics: str | Path | None = None) -> Path:
    """A foreign model file read by the policy's ``checkpoint_importer`` hook, saved
    as the ``last.pt`` of its run directory, which its identity (the file's hash) names."""
    hook = load_policy_class(policy).checkpoint_importer
    if hook is None:
        raise UsageError(f"policy {policy!r} reads only vita-bench checkpoints (.pt files), not {path}")
    if task is None:
        raise UsageError(f"a {policy} model file does not name its task: give --task")
    module, _, function = hook.partition(":")
    ckpt = getattr(importlib.import_module(module), function)(Path(path), task, obs_mode, overrides, statistics)
    directory = workspace.run_directory(ckpt.run)
    last = check_run_directory(directory) / "last.pt"
    saved = Checkpoint.load(last).run if last.exists() else None
    if saved is not None and saved != ckpt.run:
        raise UsageError(ckpt.run.mismatch(saved, str(last)))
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


def record(result: EvalResult, results: str | Path, videos: list[Path] = ()) -> tuple[Path, Path]:
    """The evaluation's record, as one unit: ``eval_info.json`` (and the ``videos``) first, then the
    row. When the outputs cannot be written no row is appended; when the row cannot be, the outputs
    are removed: a rerun records the evaluation once. Returns the store and the outputs' directory."""
    import shutil

    from vita_bench.evaluation.eval_info import save_eval_outputs

    outputs = save_eval_outputs(result, results, videos)
    try:
        append_result(results, result.row, result.episodes)
    except BaseException:
        shutil.rmtree(outputs, ignore_errors=True)
        raise
    return Path(results), outputs


def check_results(results: str | Path) -> Path:
    """Refuse a results path that cannot take a row, before any work."""
    return check_store(results)
