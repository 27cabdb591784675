"""Load a checkpoint and act: ``vita_bench.load_policy(path).predict(obs)``, SB3's predictor shape.

The returned :class:`CheckpointPredictor` runs any vita-bench checkpoint (VITA, FM, DP, ACT, a plugin,
an imported SB3 model) on raw environment observations, executing each predicted chunk for
``n_action_steps`` steps before predicting again (receding horizon, as in evaluation). Its
``predict(obs, state, episode_start, deterministic)`` has the signature of SB3 models, so
``stable_baselines3.common.evaluation.evaluate_policy`` runs vita-bench policies::

    from stable_baselines3.common.evaluation import evaluate_policy
    import vita_bench
    from vita_bench.envs import make_env

    policy = vita_bench.load_policy("runs/PushT/<run>/last.pt")
    env = make_env(policy.task, **policy.env_kwargs)  # the camera (and its size) the policy was trained on
    mean_reward, std_reward = evaluate_policy(policy, env, n_eval_episodes=5)

Actions are in the task's own units (use an environment without :func:`vita_bench.wrappers.unit_actions`).
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from vita_bench.datasets.observation import policy_observation
from vita_bench.envs import get_task
from vita_bench.errors import UsageError
from vita_bench.policies import episode_memory
from vita_bench.wrappers import pixels_key


class CheckpointPredictor:
    """A checkpoint's policy with one action queue per environment (rows of a batched observation)."""

    def __init__(self, runner, task: str, obs_mode: str):
        self.runner = runner
        self.task, self.obs_mode = task, obs_mode
        self.camera = get_task(task).camera
        self._queues: list[deque] = []
        self._memories: list[dict] = []
        """One episode memory per environment (:mod:`vita_bench.policies.episode_memory`), as in evaluation."""

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """``make_env(self.task, **env_kwargs)`` options for the observations this policy was trained
        on: no camera in state mode, else the camera at the policy's size (a CPU image recipe's is
        not the task's)."""
        if self.obs_mode != "image":
            return {"render_pixels": False}
        return {"render_pixels": True, "image_size": self.runner.camera_size}

    def reset(self) -> None:
        """Forget every queued action (call at the start of each episode when not passing ``episode_start``)."""
        self._queues, self._memories = [], []

    def expected(self) -> str:
        """What ``predict`` takes, for its error messages: the keys and their shapes (one observation;
        a batch adds a leading axis)."""
        task = get_task(self.task)
        keys = [f"'agent_pos' ({task.state_dim},)"]
        if self.obs_mode == "state":
            keys.append(f"'environment_state' ({task.env_state_dim},)")
            alternative = f", or the state vector ({task.state_dim + task.env_state_dim},)"
        else:
            h, w = self.runner.camera_size
            keys.append(f"'pixels' {{{self.camera!r}: ({h}, {w}, 3) uint8}}")
            alternative = f" ({pixels_key(self.camera)!r} in place of 'pixels' for flattened observations)"
        return f"a dict with {' and '.join(keys)}{alternative}"

    def _policy_observation(self, obs: Any) -> tuple[dict[str, np.ndarray], bool]:
        """Raw, flattened (:class:`~vita_bench.wrappers.FlattenPixels`) or state-vector observations ->
        the policy's batch, and whether ``obs`` was a single (unbatched) observation. Anything else
        (None, missing keys, wrong shapes, NaN or inf) is one UsageError naming what is expected."""
        try:
            batch, single = self._batch(obs)
        except (KeyError, TypeError, ValueError) as exc:  # None, a list of strings, ragged arrays ...
            raise UsageError(f"predict expects {self.expected()}; got {_describe(obs)} ({type(exc).__name__}: {exc})") from None
        check_policy_batch(batch, self.runner.spec.state_dim, self.runner.camera_size, self.expected())
        return batch, single

    def _batch(self, obs: Any) -> tuple[dict[str, np.ndarray], bool]:
        if not isinstance(obs, dict):  # the state vector of vita_bench.wrappers.PolicyState
            if self.obs_mode != "state":
                raise UsageError(f"an image-mode policy needs dict observations with pixels, got {type(obs).__name__}"
                                 f"; predict expects {self.expected()}")
            if obs is None:
                raise TypeError("no observation")
            state = np.asarray(obs, dtype=np.float32)
            single = state.ndim == 1
            return {"state": state[None] if single else state}, single
        single = np.asarray(obs["agent_pos"]).ndim == 1
        if self.obs_mode == "image" and "pixels" not in obs:
            key = pixels_key(self.camera)
            if key not in obs:
                raise UsageError(f"the policy sees camera {self.camera!r}: give obs['pixels'][{self.camera!r}] "
                                 f"or obs[{key!r}]")
            obs = {**obs, "pixels": {self.camera: obs[key]}}
        batch = policy_observation(obs, self.obs_mode, self.camera)
        if self.obs_mode == "image" and tuple(batch["image"].shape[-3:-1]) != self.runner.camera_size:
            raise UsageError("the policy sees {}x{} images; got {}x{} (make the env with "
                             "`make_env(policy.task, **policy.env_kwargs)`)".format(
                                 *self.runner.camera_size, *batch["image"].shape[-3:-1]))
        return ({k: v[None] for k, v in batch.items()} if single else batch), single


    def predict(self, observation: Any, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Next action per environment, ``(B, action_dim)`` (``(action_dim,)`` for one unbatched
        observation), and ``state`` unchanged (the queues live here).

        ``episode_start[i]`` clears environment i's queue and episode memory (a residual policy's
        base queue lives there). ``deterministic`` has no effect: each policy
        acts as it does in evaluation (a stochastic one draws its inference noise).
        """
        batch, single = self._policy_observation(observation)
        n = len(batch["state"])
        if len(self._queues) != n:
            self._queues, self._memories = [deque() for _ in range(n)], [{} for _ in range(n)]
        if episode_start is not None:
            for i in np.flatnonzero(np.asarray(episode_start, dtype=bool)):
                self._queues[i].clear()
                self._memories[i] = {}
        need = [i for i in range(n) if not self._queues[i]]
        if need:
            with episode_memory.active([self._memories[i] for i in need]):
                chunks = self.runner.predict_actions({k: v[need] for k, v in batch.items()})
            for row, i in enumerate(need):
                self._queues[i].extend(chunks[row])
        actions = np.stack([self._queues[i].popleft() for i in range(n)]).astype(np.float32)
        return (actions[0] if single else actions), state


def load_policy(checkpoint: str | Path, device: str = "cpu", precision: str = "fp32",
                runtime: str = "eager") -> CheckpointPredictor:
    """A vita-bench checkpoint (``last.pt``, ``best.pt``, an imported SB3 model's) ready to act.

    ``precision``: ``fp32``, ``bf16`` or ``int8`` (see :mod:`vita_bench.policies.precision`).
    ``runtime``: ``eager``, ``compile`` or ``onnx`` (see :mod:`vita_bench.policies.runtimes`; an
    ONNX graph is exported at the first prediction and cached beside the checkpoint; at ``int8``
    it is quantized by ONNX Runtime, calibrated on the task's expert observations).
    """
    from vita_bench.evaluation.evaluate import file_sha256
    from vita_bench.policies.precision import check_precision
    from vita_bench.policies.runner import resolve_device
    from vita_bench.policies.runtimes import ExportCache, apply_inference, check_runtime
    from vita_bench.training.checkpoint import Checkpoint

    target = resolve_device(device)
    check_precision(precision, target)
    check_runtime(runtime, target, precision)
    ckpt = Checkpoint.load(checkpoint)
    runner = apply_inference(ckpt.build_runner().to(target), precision, runtime,
                             ExportCache.beside(checkpoint, file_sha256(Path(checkpoint))))
    return CheckpointPredictor(runner, ckpt.run.task, ckpt.run.obs_mode)


def _describe(obs: Any) -> str:
    if isinstance(obs, dict):
        return "a dict with keys " + ", ".join(map(repr, obs)) if obs else "an empty dict"
    return "None" if obs is None else f"a {type(obs).__name__}"


def check_policy_batch(batch: dict[str, np.ndarray], state_dim: int, camera_size: tuple[int, int] | None,
                       expected: str) -> None:
    """The policy's batch must be ``state`` (B, state_dim), finite, and in image mode ``image``
    (B, H, W, 3): otherwise one UsageError that names the observation, not the policy (a NaN used to
    be reported as the policy's non-finite actions, a wrong width as a torch RuntimeError)."""
    state = batch["state"]
    if state.ndim != 2 or state.shape[1] != state_dim:
        got = state.shape[1:] if state.ndim == 2 else state.shape
        raise UsageError(f"predict expects {expected}; got a state of shape {got} where ({state_dim},) was expected")
    bad = ~np.isfinite(state)
    if bad.any():
        raise UsageError(f"the observation is non-finite (NaN or inf) at state indices "
                         f"{sorted(set(np.nonzero(bad)[1].tolist()))}; a policy cannot act on it")
    if camera_size is not None:
        image = batch["image"]
        if image.ndim != 4 or image.shape[0] != len(state) or tuple(image.shape[1:]) != (*camera_size, 3):
            raise UsageError(f"predict expects {expected}; got an image batch of shape {image.shape}")
