"""Residual RL (``vita-bench rl --residual-over CHECKPOINT``): learn a bounded correction of a frozen
imitation policy.

:class:`ResidualEnv` is the task as the residual sees it: its observation is the state as the base
normalizes it followed by the base's current action in [-1, 1], its action (in [-1, 1]^D) is the
residual, and it steps the task with ``clip(base + scale * residual * half_range)``. The base runs
as in evaluation (:class:`~vita_bench.rl.sb3.residual.ResidualBase`: a chunk every
``n_action_steps`` steps, actions executed in order, queue cleared at reset, inference noise drawn
from the episode generator of the reset seed), so the trained policy acts in evaluation exactly as it
acted in training.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from vita_bench.datasets.observation import policy_observation
from vita_bench.errors import UsageError
from vita_bench.policies.noise import episode_generator
from vita_bench.rl.sb3.residual import ResidualBase, base_description


@dataclass(frozen=True)
class BaseCheckpoint:
    """The frozen base of a residual run, checked against the run's task."""

    path: Path
    checkpoint: object
    """The loaded :class:`~vita_bench.training.checkpoint.Checkpoint`."""
    sha256: str
    low: np.ndarray
    high: np.ndarray

    def residual_base(self) -> ResidualBase:
        return ResidualBase(self.checkpoint.build_runner(), self.low, self.high)

    def description(self) -> str:
        return base_description(self.checkpoint, self.low, self.high)


def load_base(path: str | Path, task: str, obs_mode: str) -> BaseCheckpoint:
    """The checkpoint ``--residual-over`` names; anything but a state-mode imitation policy of ``task``
    is refused in one line."""
    from vita_bench.evaluation.evaluate import file_sha256
    from vita_bench.rl.sb3.importing import task_action_bounds
    from vita_bench.training.checkpoint import Checkpoint

    path = Path(path)
    try:
        ckpt = Checkpoint.load(path)
    except UsageError as exc:
        raise UsageError(f"--residual-over: {exc}") from exc
    run = ckpt.run
    if run.rl is not None:
        raise UsageError(f"--residual-over {path}: a residual corrects an imitation policy (VITA, FM, DP, ACT or "
                         f"a plugin); this checkpoint is {run.origin}")
    if run.task != task:
        raise UsageError(f"--residual-over {path} is a {run.task} policy; --task is {task}")
    if run.obs_mode != "state" or obs_mode != "state":
        raise UsageError(f"--residual-over needs state observations (--obs state and a state-mode base); "
                         f"got --obs {obs_mode} and a {run.obs_mode}-mode base")
    low, high = task_action_bounds(task)
    return BaseCheckpoint(path, ckpt, file_sha256(path), low, high)


def residual_cost(residual: np.ndarray, penalty: float) -> np.ndarray:
    """What a step's reward loses for its residual (rows in [-1, 1]^D): ``penalty`` times the mean square."""
    return penalty * np.mean(np.square(np.clip(residual, -1.0, 1.0)), axis=-1)


class ResidualEnv(gym.Wrapper):
    """A raw task environment (dict observations, the task's action units) seen by a residual policy;
    each step's reward is the task's less :func:`residual_cost` of the residual."""

    def __init__(self, env: gym.Env, base: ResidualBase, scale: float, penalty: float = 0.0):
        super().__init__(env)
        self.base, self.scale, self.penalty = base, float(scale), float(penalty)
        size = base.runner.spec.state_dim + base.action_dim
        self.observation_space = spaces.Box(-np.inf, np.inf, (size,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (base.action_dim,), np.float32)
        self._memory: dict = {}
        self._generator: torch.Generator | None = None
        self._base_action: torch.Tensor | None = None

    def _observe(self, obs) -> np.ndarray:
        state = torch.as_tensor(policy_observation(obs, "state", None)["state"][None])
        self._base_action = self.base.next_actions(state, [self._memory], [self._generator])
        return self.base.residual_input(state, self._base_action)[0].numpy()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._memory = {}  # the base's queue starts empty, as at evaluation
        if seed is not None or self._generator is None:  # later unseeded resets continue the stream
            self._generator = episode_generator(0 if seed is None else seed)
        return self._observe(obs), info

    def step(self, action):
        residual = torch.as_tensor(np.asarray(action, np.float32)[None])
        applied = self.base.apply(self._base_action, residual, self.scale)[0].numpy()
        obs, reward, terminated, truncated, info = self.env.step(applied)
        if self.penalty:
            reward = float(reward) - float(residual_cost(residual[0].numpy(), self.penalty))
        return self._observe(obs), reward, terminated, truncated, info
