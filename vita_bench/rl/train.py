"""``vita-bench rl``: train an SB3 agent on a task's reward, save it in the run layout, evaluate it.

A run is named like any other (:class:`~vita_bench.runspec.RunSpec` with an
:class:`~vita_bench.runspec.RLSpec` instead of demos: algorithm, hyperparameters' hash, reward) and
lives in ``runs/<task>/<run name>/``: SB3's ``model.zip`` and ``vecnormalize.pkl`` (its statistics also
as ``vecnormalize.json``, which vita-bench reads), SB3's learning
curve ``progress.csv``, and ``last.pt``, the model as a checkpoint of the ``sb3`` policy, which
``vita-bench eval`` and the leaderboard read like any other; with ``checkpoint_every: N`` also
``checkpoints/<steps>/`` every N steps (the same files; ``checkpoint.pt`` for ``eval --checkpoint``).

``residual_over`` (``--residual-over CHECKPOINT``) trains a residual over a frozen imitation policy
instead (:mod:`vita_bench.rl.residual`): the run's RLSpec names the base (policy, run id, file
SHA-256), the residual sees observations its base normalized (so no VecNormalize), and ``last.pt``
holds the base's weights with the residual's. A residual run of an off-policy algorithm may add
an exploration schedule, a demo-seeded replay buffer and a critic warm-up
(:mod:`vita_bench.rl.agent`, :mod:`vita_bench.rl.demo_buffer`); the demos it is seeded with are
part of its identity (their fingerprint, in the hyperparameters' hash).
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import random
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from vita_bench.datasets.observation import check_obs_mode
from vita_bench.datasets.store import EpisodeStore
from vita_bench.envs import get_task, make_env
from vita_bench.envs.dense_rewards import SuccessHold, shape_reward
from vita_bench.errors import UsageError
from vita_bench.fileio import atomic_write
from vita_bench.policies.config import canonical_overrides
from vita_bench.progress import progress_bar
from vita_bench.rl.agent import OFF_POLICY, residual_agent_class, zero_final_layer
from vita_bench.rl.demo_buffer import DemoSeededReplayBuffer, check_demo_seeding, residual_transitions
from vita_bench.rl.hyperparams import Hyperparameters, check_residual_use, resolve
from vita_bench.rl.residual import BaseCheckpoint, ResidualEnv, load_base
from vita_bench.rl.sb3.configuration import SB3Config
from vita_bench.rl.sb3.importing import import_sb3_model
from vita_bench.rl.sb3.modeling import algorithm_class
from vita_bench.rl.sb3.vecnormalize import VECNORMALIZE_FILE, VECNORMALIZE_JSON, write_vecnormalize_json
from vita_bench.runspec import RLSpec, RunSpec
from vita_bench.training.checkpoint import complete_checkpoint
from vita_bench.wrappers import make_sb3_env

MODEL_FILE = "model.zip"
CHECKPOINTS_DIR = "checkpoints"
PERIODIC_FILE = "checkpoint.pt"
"""``checkpoint_every: N`` saves ``checkpoints/<steps>/`` every N steps: SB3's files and this checkpoint."""
Say = Callable[[str], None]


@dataclass(frozen=True)
class RLRun:
    spec: RunSpec
    hyperparameters: Hyperparameters
    config: SB3Config
    """The ``sb3`` policy config the trained model will have (without its base)."""
    base: BaseCheckpoint | None = None
    """A residual run's frozen base."""
    demos: tuple = ()
    """A residual run's demo episodes for its replay buffer (store episodes); empty: none."""

    def train_into(self, workspace, execution, options=None) -> Path:
        """:func:`train_rl` in the run's directory of ``workspace``, as ``execution`` says (device,
        progress, reporter): the :class:`vita_bench.pipeline.RunPlan` protocol. ``options`` (the
        imitation trainer's) do not apply: an RL run's are its hyperparameters."""
        return train_rl(self, workspace.run_directory(self.spec), execution.device, execution.progress,
                        execution.say).checkpoint


@dataclass
class RLResult:
    checkpoint: Path
    trained: bool
    """False when the run directory already held the complete run."""
    seconds: float
    cpu_seconds: float = 0.0
    """This process's CPU time over the training (all its threads)."""


def _default(algo: str, name: str):
    return inspect.signature(algorithm_class(algo).__init__).parameters[name].default


def plan_rl(task: str, algo: str, obs_mode: str = "state", seed: int = 42,
            overrides: dict[str, str] | None = None, residual_over: str | Path | None = None,
            data_root: str | Path = "data", demos_path: str | Path | None = None, say: Say = print) -> RLRun:
    """Validate an RL run (task, algorithm, hyperparameters, the base of a residual, its demos) and name it.

    ``demo_episodes: K`` seeds a residual's replay buffer with the first K episodes of ``demos_path``
    (an episode store), else of the task's scripted state demos under ``data_root`` (K episodes
    from ``demo_seed``, generated if missing)."""
    get_task(task)
    check_obs_mode(obs_mode)
    overrides = dict(overrides or {})
    base = None
    if residual_over is not None:
        base = load_base(residual_over, task, obs_mode)
        overrides.setdefault("normalize", "false")
    hp = resolve(algo, task, overrides)
    check_residual_use(algo, hp.values, base is not None, OFF_POLICY)
    demos: tuple = ()
    if hp.demo_episodes:
        demos = _demo_episodes(task, hp, data_root, demos_path, say)
        hp = dataclasses.replace(hp, demos_fingerprint=EpisodeStore.from_episodes(list(demos)).fingerprint())
    elif demos_path is not None:
        raise UsageError("--demos-path seeds a residual's replay buffer: give --set demo_episodes=N too")
    normalize = hp.normalize
    if base is not None and normalize is not None:
        raise UsageError("a residual sees observations its base normalized: normalize must be false")
    kwargs = hp.values.get("policy_kwargs") or {}
    config = SB3Config(
        algo=algo, net_arch=json.dumps(kwargs["net_arch"]) if "net_arch" in kwargs else "",
        activation=kwargs.get("activation_fn", ""),
        clip_obs=float(normalize.get("clip_obs", 10.0)) if normalize is not None and normalize.get("norm_obs", True)
        else None, residual_scale=float(hp.values.get("residual_scale", SB3Config.residual_scale)))
    trained = dict(algo=algo, hyperparameters=hp.identity, reward=hp.reward, env_revision=get_task(task).env_revision)
    rl = RLSpec(source="trained", **trained) if base is None else \
        RLSpec(source="residual", **trained, base_policy=base.checkpoint.run.policy,
               base_run_id=base.checkpoint.run.run_id, base_sha256=base.sha256)
    spec = RunSpec(task=task, policy="sb3", variant="default", obs_mode=obs_mode, preset=None,
                   overrides=canonical_overrides(SB3Config, None, config), seed=seed, steps=hp.n_timesteps,
                   batch_size=int(hp.values.get("batch_size", _default(algo, "batch_size"))), demos=None, rl=rl)
    return RLRun(spec, hp, config, base, demos)


def _demo_episodes(task: str, hp: Hyperparameters, data_root, demos_path, say: Say) -> tuple:
    """The first ``demo_episodes`` episodes of the named store or of the task's scripted demos."""
    from vita_bench.datasets.scripted import ensure_demos
    from vita_bench.runspec import DemoSpec

    wanted = hp.demo_episodes
    if demos_path is not None:
        store = EpisodeStore.load(demos_path, extra_cameras=False)
        store.check_fits(get_task(task), with_images=False, path=demos_path)
    else:
        store = ensure_demos(data_root, task, DemoSpec(wanted, hp.demo_seed, images=False), say=say)
    if store.n_episodes < wanted:
        raise UsageError(f"demo_episodes {wanted}: the demo store {store.path or ''} holds only {store.n_episodes}")
    check_demo_seeding(float(hp.values.get("residual_scale", SB3Config.residual_scale)), hp.reward,
                       "reward" in store.data, f"the demo store {store.path or ''}")
    keys = ("agent_pos", "environment_state", "action", "reward")
    return tuple({k: v for k, v in store.episode(i).items() if k in keys} for i in range(wanted))


def _progress_callback(total: int, desc: str, enabled: bool):
    from stable_baselines3.common.callbacks import BaseCallback

    class ProgressBar(BaseCallback):
        """A vita-bench progress bar with the recent episodes' success rate and return."""

        def _on_training_start(self) -> None:
            self.bar = progress_bar(total=total, desc=desc, unit="step", disable=not enabled)

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            if self.model.ep_info_buffer:
                success = self.model.ep_success_buffer
                self.bar.set_postfix(refresh=False, ret=f"{np.mean([e['r'] for e in self.model.ep_info_buffer]):.2f}",
                                     **({"success": f"{np.mean(success):.0%}"} if success else {}))
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return ProgressBar()


def make_training_env(run: RLRun):
    """The run's vectorized training environment (monitored; VecNormalize when its entry says so)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    spec, hp = run.spec, run.hyperparameters
    gamma = hp.values.get("gamma", _default(spec.rl.algo, "gamma"))

    def make():
        if run.base is None:
            env = make_sb3_env(spec.task, spec.obs_mode, reward=hp.reward)
        else:
            raw = shape_reward(make_env(spec.task, render_pixels=False), spec.task, hp.reward)
            env = ResidualEnv(raw, run.base.residual_base(), run.config.residual_scale, hp.residual_penalty)
        return SuccessHold(env, gamma) if hp.hold_success else env

    venv = make_vec_env(make, n_envs=hp.n_envs, seed=spec.seed, monitor_kwargs={"info_keywords": ("is_success",)})
    if hp.normalize is None:
        return venv
    kwargs = {"gamma": gamma, **hp.normalize}
    if spec.obs_mode == "image":
        kwargs.setdefault("norm_obs_keys", ["agent_pos"])  # images are scaled by the policy itself
    return VecNormalize(venv, **kwargs)


def build_model(run: RLRun, venv, device: torch.device = torch.device("cpu"), say: Say = print):
    """The run's SB3 model on ``venv``: its hyperparameters, Gaussian action noise when ``action_noise`` is
    set, and for a residual the schedule, warm-up, zeroed last layer and demo-seeded buffer it names."""
    spec, hp = run.spec, run.hyperparameters
    residual_agent = run.base is not None and spec.rl.algo in OFF_POLICY
    agent_class = residual_agent_class(spec.rl.algo) if residual_agent else algorithm_class(spec.rl.algo)
    kwargs = dict(hp.algorithm_kwargs)
    if hp.action_noise:
        from stable_baselines3.common.noise import NormalActionNoise

        dim = venv.action_space.shape[-1]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(dim), np.full(dim, hp.action_noise))
    try:
        model = agent_class(
            "MlpPolicy" if spec.obs_mode == "state" else "MultiInputPolicy", venv, seed=spec.seed, device=device,
            policy_kwargs=hp.policy_kwargs, verbose=0, **kwargs)
    except (TypeError, ValueError, AssertionError) as exc:  # SB3 checks its arguments with asserts
        raise UsageError(f"{spec.rl.algo} cannot run with these hyperparameters ({type(exc).__name__}: {exc})") from exc
    if residual_agent:
        model.configure_residual(hp.exploration, hp.critic_warmup, spec.seed, hp.actor_anchor)
    if run.base is not None and hp.residual_init == "zero":
        zero_final_layer(model, spec.rl.algo)
    if run.demos:
        seed_replay_buffer(run, model, say)
    return model


def train_rl(run: RLRun, directory: str | Path, device: torch.device = torch.device("cpu"),
             progress: bool = True, say: Say = print) -> RLResult:
    """Train the run (or find it complete in ``directory``) and save it as model.zip + last.pt."""
    from stable_baselines3.common.logger import configure

    directory = Path(directory)
    last = complete_checkpoint(run.spec, directory)
    if last is not None:
        say(f"run {run.spec.run_id} is complete in {directory}: not retraining")
        return RLResult(last, False, 0.0)
    spec, hp = run.spec, run.hyperparameters
    directory.mkdir(parents=True, exist_ok=True)
    say(f"training {spec.describe()} on {device} -> {directory}")
    venv = make_training_env(run)
    model = build_model(run, venv, device, say)
    model.set_logger(configure(str(directory), ["csv"]))  # the learning curve: progress.csv
    callbacks = [_progress_callback(hp.n_timesteps, f"{spec.rl.algo} {spec.task}", progress)]
    if hp.checkpoint_every:
        callbacks.append(_periodic_checkpoints(hp.checkpoint_every, lambda: save_checkpoint(
            run, model, venv, directory / CHECKPOINTS_DIR / str(model.num_timesteps), PERIODIC_FILE)))
    t0, cpu0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=hp.n_timesteps, callback=callbacks)
    seconds, cpu_seconds = time.perf_counter() - t0, time.process_time() - cpu0
    last = save_checkpoint(run, model, venv, directory, "last.pt")
    venv.close()
    say(f"trained {spec.steps} steps in {seconds:.0f} s ({cpu_seconds:.0f} CPU s); checkpoint {last}")
    return RLResult(last, True, seconds, cpu_seconds)


def seed_replay_buffer(run: RLRun, model, say: Say = print) -> None:
    """Replace the model's replay buffer by one that also holds the run's demos as residual transitions."""
    hp = run.hyperparameters
    gamma = hp.values.get("gamma", _default(run.spec.rl.algo, "gamma"))
    demos = residual_transitions(list(run.demos), run.base.residual_base(), run.config.residual_scale, hp.reward,
                                 1.0 / (1.0 - gamma) if hp.hold_success else 1.0, hp.residual_penalty)
    say(f"replay buffer seeded with {len(demos)} transitions of {len(run.demos)} demos "
        f"({demos.within_bound:.0%} of their corrections within the residual's bound), {hp.demo_ratio:.0%} of "
        "each batch")
    model.replay_buffer = DemoSeededReplayBuffer(
        model.buffer_size, model.observation_space, model.action_space, device=model.device, n_envs=model.n_envs,
        optimize_memory_usage=model.optimize_memory_usage, **(model.replay_buffer_kwargs or {}), demos=demos,
        demo_ratio=hp.demo_ratio)


def _periodic_checkpoints(every: int, save: Callable[[], Path]):
    from stable_baselines3.common.callbacks import ConvertCallback, EveryNTimesteps

    def on_event(_locals, _globals) -> bool:
        # building the checkpoint's policy draws initial weights from torch's global generator;
        # the training goes on from the states it had
        python_state, numpy_state = random.getstate(), np.random.get_state()
        with torch.random.fork_rng():
            save()
        random.setstate(python_state)
        np.random.set_state(numpy_state)
        return True

    return EveryNTimesteps(every, ConvertCallback(on_event))


def save_checkpoint(run: RLRun, model, venv, directory: Path, name: str) -> Path:
    """The model as SB3's files (``model.zip``, ``vecnormalize.pkl``, with ``vecnormalize.json``) and as the
    checkpoint ``name``, in ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    spec, hp = run.spec, run.hyperparameters

    def save_model(tmp: Path) -> None:
        with tmp.open("wb") as f:
            model.save(f)

    model_path = atomic_write(directory / MODEL_FILE, save_model)
    statistics = None
    if hp.normalize is not None:  # SB3's pickle for SB3, the same statistics as JSON for reading them safely
        atomic_write(directory / VECNORMALIZE_FILE, lambda tmp: venv.save(str(tmp)))
        statistics = write_vecnormalize_json(venv, directory / VECNORMALIZE_JSON)
    residual = None if run.base is None else (
        run.base.checkpoint.build_runner(), run.base.description(), run.config.residual_scale)
    ckpt = import_sb3_model(model_path, spec.task, spec.rl.algo, spec.obs_mode, statistics, run=spec, residual=residual)
    return ckpt.save(directory / name)
