"""Stable-Baselines3 model file (+ VecNormalize statistics) -> vita-bench checkpoint of the ``sb3`` policy.

The checkpoint holds the model's acting network and, as normalization statistics, VecNormalize's
observation mean and standard deviation (identity without VecNormalize: the model saw raw
observations) and the task's action bounds (SB3 acts in [-1, 1], :func:`vita_bench.wrappers.unit_actions`).
Its run identity names the file: algorithm, the SHA-256 of model and statistics, task, obs mode.
Neither file is unpickled: :mod:`~vita_bench.rl.sb3.safe_load` and :mod:`~vita_bench.rl.sb3.vecnormalize`
read them without running code from them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from vita_bench.datasets.normalization import EPS
from vita_bench.datasets.observation import state_keys
from vita_bench.envs import get_task
from vita_bench.errors import UsageError
from vita_bench.policies.config import canonical_overrides
from vita_bench.policies.runner import PolicyRunner, make_policy_spec
from vita_bench.rl.sb3.configuration import SB3Config
from vita_bench.rl.sb3.modeling import ACTIVATION_MODULES, SB3Policy, observation_space
from vita_bench.rl.sb3.safe_load import read_sb3_model
from vita_bench.rl.sb3.vecnormalize import (
    EPSILON_DEFAULT,
    VECNORMALIZE_FILE,
    VECNORMALIZE_JSON,
    VecNormalizeStats,
    read_vecnormalize,
)
from vita_bench.runspec import RLSpec, RunSpec
from vita_bench.training.checkpoint import Checkpoint

ACTOR_KWARGS = ("net_arch", "activation_fn")
"""policy_kwargs that shape the acting network (carried into the config)."""
TRAINING_KWARGS = ("log_std_init", "ortho_init", "n_critics", "share_features_extractor", "optimizer_class",
                   "optimizer_kwargs", "full_std", "use_expln", "clip_mean")
"""policy_kwargs that do not change the deterministic actor's weights or forward pass."""


def _sha256(paths: list[Path]) -> str:
    digest = hashlib.sha256()
    for path in paths:
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def load_model(path: Path, algo: str):
    """The SB3 model in ``path``, read without running code from it (:mod:`vita_bench.rl.sb3.safe_load`)."""
    return read_sb3_model(path, algo)


def load_vecnormalize(path: Path) -> VecNormalizeStats:
    """A VecNormalize file's statistics, read without running code from it (:mod:`vita_bench.rl.sb3.vecnormalize`)."""
    return read_vecnormalize(path)


def _architecture(model, algo: str, path: Path) -> dict[str, str]:
    kwargs = dict(model.policy_kwargs or {})
    if kwargs.get("use_sde"):
        raise UsageError(f"{path}: SB3 models trained with use_sde are not supported")
    unknown = sorted(set(kwargs) - set(ACTOR_KWARGS) - set(TRAINING_KWARGS) - {"use_sde"})
    if unknown:
        raise UsageError(f"{path}: SB3 policy_kwargs {', '.join(unknown)} are not supported; supported: "
                         f"{', '.join(ACTOR_KWARGS + TRAINING_KWARGS)}")
    out = {"algo": algo}
    if "net_arch" in kwargs:
        out["net_arch"] = json.dumps(kwargs["net_arch"])
    if "activation_fn" in kwargs:
        names = {cls: name for name, cls in ACTIVATION_MODULES.items()}
        if kwargs["activation_fn"] not in names:
            raise UsageError(f"{path}: activation {kwargs['activation_fn']!r} is not supported; supported: "
                             f"{', '.join(ACTIVATION_MODULES)}")
        out["activation"] = names[kwargs["activation_fn"]]
    return out


def _check_spaces(model, spec, path: Path, residual: bool = False) -> None:
    expected = observation_space(spec, residual)
    got = model.observation_space
    if type(got) is not type(expected) or (
            got.shape != expected.shape if spec.obs_mode == "state"
            else {k: s.shape for k, s in got.spaces.items()} != {k: s.shape for k, s in expected.spaces.items()}):
        raise UsageError(f"{path} observes {got}, not task {spec.task!r}'s {spec.obs_mode} view {expected}: train it "
                         f"on vita_bench.wrappers.make_sb3_env({spec.task!r}, obs={spec.obs_mode!r})")
    actions = model.action_space
    if getattr(actions, "shape", None) != (spec.action_dim,) or not (
            np.all(actions.low == -1.0) and np.all(actions.high == 1.0)):
        raise UsageError(f"{path} acts in {actions}, not in [-1, 1]^{spec.action_dim}: train it on "
                         f"vita_bench.wrappers.make_sb3_env({spec.task!r}) (actions rescaled to [-1, 1])")


def _stats(task: str, obs_mode: str, vecnormalize, path: Path) -> tuple[dict, float | None]:
    """Normalization statistics as min/max pairs (the ``min_max`` normalizer maps mean +- std to +-1)."""
    t = get_task(task)
    dims = {"agent_pos": t.state_dim, "environment_state": t.env_state_dim}
    keys = state_keys(obs_mode)
    size = sum(dims[k] for k in keys)
    mean, std, clip = np.zeros(size), np.ones(size), None
    if vecnormalize is not None and vecnormalize.norm_obs:
        rms = vecnormalize.obs_rms
        if isinstance(rms, dict):
            if set(rms) != {"agent_pos"}:
                raise UsageError(f"{path} normalizes {', '.join(sorted(rms))}; an image model may normalize "
                                 "only agent_pos (norm_obs_keys=['agent_pos'])")
            rms = rms["agent_pos"]
        if rms.mean.shape != (size,):
            raise UsageError(f"{path} holds statistics of {rms.mean.shape[0]} values; task {task!r} in {obs_mode} "
                             f"mode has {size}")
        epsilon = getattr(vecnormalize, "epsilon", EPSILON_DEFAULT)
        mean = np.asarray(rms.mean, dtype=np.float64)
        std = np.sqrt(np.asarray(rms.var, dtype=np.float64) + epsilon)
        clip = float(vecnormalize.clip_obs)
    half = std - EPS / 2  # the normalizer divides by the half range + EPS / 2
    stats, start = {}, 0
    for key in keys:
        m, h = mean[start:start + dims[key]], half[start:start + dims[key]]
        stats[key] = {"mean": m.tolist(), "std": h.tolist(), "min": (m - h).tolist(), "max": (m + h).tolist()}
        start += dims[key]
    low, high = task_action_bounds(task)
    stats["action"] = {"mean": ((low + high) / 2).tolist(), "std": ((high - low) / 2).tolist(),
                       "min": low.tolist(), "max": high.tolist()}
    return stats, clip


def task_action_bounds(task: str) -> tuple[np.ndarray, np.ndarray]:
    """The task's action bounds, read from its environment (built without rendering)."""
    from vita_bench.envs import make_env

    env = make_env(task, render_pixels=False)
    try:
        return np.asarray(env.action_space.low, np.float64), np.asarray(env.action_space.high, np.float64)
    finally:
        env.close()


def find_vecnormalize(model_path: Path, named: str | Path | None) -> Path | None:
    """The VecNormalize file named, else ``vecnormalize.json`` or else ``vecnormalize.pkl`` beside the model
    (the plain file first: it needs no unpickling), else none."""
    if named is not None:
        named = Path(named)
        if not named.is_file():
            raise UsageError(f"VecNormalize file {named} does not exist")
        return named
    for name in (VECNORMALIZE_JSON, VECNORMALIZE_FILE):
        beside = model_path.with_name(name)
        if beside.is_file():
            return beside
    return None


def identity_stats(size: int) -> dict[str, list[float]]:
    """Statistics under which the ``min_max`` normalizer leaves values exactly as they are."""
    half = [1.0 - EPS / 2] * size  # the normalizer divides by the half range + EPS / 2, which is then 1
    return {"mean": [0.0] * size, "std": half, "min": [-h for h in half], "max": half}


def _residual_stats(task: str) -> dict:
    """A residual acts on raw states and returns raw actions: its base normalizes for itself."""
    t = get_task(task)
    return {"agent_pos": identity_stats(t.state_dim), "environment_state": identity_stats(t.env_state_dim),
            "action": identity_stats(t.action_dim)}


def import_sb3_model(model_path: str | Path, task: str, algo: str, obs_mode: str | None = None,
                     vecnormalize: str | Path | None = None, run: RunSpec | None = None,
                     residual: tuple | None = None) -> Checkpoint:
    """An SB3 model file as a checkpoint of the ``sb3`` policy (for ``task``; obs mode read from the model).

    ``run``: the identity of the run that trained the model (``vita-bench rl``); by default the model
    counts as imported, named by the SHA-256 of its file(s). ``residual``: ``(base runner, base
    description, scale)`` when the model is a residual over a frozen base
    (:mod:`vita_bench.rl.sb3.residual`); the checkpoint then holds the base's weights too.
    """
    model_path = Path(model_path)
    get_task(task)
    SB3Config(algo=algo)  # refuses an unknown algorithm before loading anything
    model = load_model(model_path, algo)
    held = "image" if hasattr(model.observation_space, "spaces") else "state"
    if obs_mode is not None and obs_mode != held:
        raise UsageError(f"{model_path} is {'an' if held == 'image' else 'a'} {held}-observation model; "
                         f"--obs {obs_mode} contradicts it")
    spec = make_policy_spec(task, held, SB3Policy)
    _check_spaces(model, spec, model_path, residual is not None)
    if residual is None:
        vn_path = find_vecnormalize(model_path, vecnormalize)
        stats, clip = _stats(task, held, load_vecnormalize(vn_path) if vn_path else None, vn_path)
        config = SB3Config(**_architecture(model, algo, model_path), clip_obs=clip)
    else:
        base_runner, description, scale = residual
        vn_path, stats = None, _residual_stats(task)
        config = SB3Config(**_architecture(model, algo, model_path), residual_scale=scale, base=description)
    policy = SB3Policy(config, spec)
    policy.copy_from(model.policy)
    if residual is not None:
        policy.base.runner.load_state_dict(base_runner.state_dict())
    runner = PolicyRunner(policy, stats)
    overrides = canonical_overrides(SB3Config, None, config.identity())
    if run is None:
        files = [model_path] + ([vn_path] if vn_path else [])
        run = RunSpec(task=task, policy="sb3", variant="default", obs_mode=held, preset=None, overrides=overrides,
                      seed=int(model.seed or 0), steps=max(1, int(model.num_timesteps)),
                      batch_size=int(getattr(model, "batch_size", None) or 1), demos=None,
                      rl=RLSpec(algo=algo, source="imported", model_sha256=_sha256(files)))
    elif (run.task, run.obs_mode, run.overrides) != (task, held, overrides):
        raise UsageError(f"{model_path} is not the model of run {run.run_id} (its task, obs mode or network differ)")
    state = {k: v.detach().clone() for k, v in runner.state_dict().items()}
    return Checkpoint(run=run, config=dataclasses.asdict(config), stats=stats, model=state,
                      step=max(1, int(model.num_timesteps)))


def import_checkpoint(path, task: str, obs_mode: str | None, overrides: dict[str, str],
                      statistics=None) -> Checkpoint:
    """The ``sb3`` policy's :attr:`~vita_bench.policies.base.Policy.checkpoint_importer`:
    ``vita-bench eval --policy sb3 --checkpoint model.zip``, the model file as a checkpoint.

    ``--set algo=...`` names the algorithm (the rest of the config is read from the file);
    ``statistics``: a VecNormalize file (default ``vecnormalize.pkl`` beside the model).
    """
    unknown = sorted(set(overrides) - {"algo"})
    if unknown:
        raise UsageError(f"--set {', '.join(unknown)}: an SB3 model's architecture is read from its file; "
                         "only --set algo=ALGO is taken")
    return import_sb3_model(path, task, overrides.get("algo", SB3Config.algo), obs_mode, statistics)
