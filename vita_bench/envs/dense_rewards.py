"""The rewards RL trains on: each task's own, or a dense shaping where the task's own is sparse.

What the environments return (``reward`` of ``step``):

- PushT: dense, ``clip(coverage / 0.95, 0, 1)`` (coverage of the goal T by the block).
- AV-ALOHA tasks: the current stage, an integer from 0 to the task's last stage (staged: it moves
  only when a sub-goal is reached).
- Can, Square: robosuite's sparse reward (1 on success), as robomimic's datasets were recorded.
- CloseBox: sparse (1 on success, lid below 0.08 rad).

``reward: sparse`` (:class:`SparseSuccess`, any task) trains on 1 at the success step and 0 at
every other; the episode ends there, as it always does.

``reward: dense`` (the default in the YAML files for the sparse ones) trains on:

- Can, Square: robosuite's own shaped reward (``reward_shaping=True``: reaching, grasping, lifting
  and placing terms, 1 on success);
- CloseBox: lid-angle progress, ``clip(1 - lid_angle / 1.9, 0, 1)`` (1.9 rad is the widest start).

Every task ends its episode at success. With a reward paid per step, that end forfeits the reward
the agent would go on collecting, so hovering just short of success pays more than reaching it.
``hold_success: true`` (:class:`SuccessHold`) pays the success step's reward ``r`` as
``r / (1 - gamma)``, the discounted value of holding it forever.

Success and evaluation never use these: the evaluator counts ``info["is_success"]``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from vita_bench.envs import get_task
from vita_bench.errors import UsageError

REWARDS = ("env", "dense", "sparse")
CLOSEBOX_WIDEST_LID = 1.9
"""The widest initial lid angle (radians) of CloseBox's reset range."""


class LidAngleReward(gym.Wrapper):
    """CloseBox: reward = how far the lid has closed, ``clip(1 - lid_angle / 1.9, 0, 1)`` (``environment_state[0]``)."""

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        lid = float(obs["environment_state"][0])
        return obs, float(np.clip(1.0 - lid / CLOSEBOX_WIDEST_LID, 0.0, 1.0)), terminated, truncated, info


class SuccessHold(gym.Wrapper):
    """The step that succeeds (and so ends the episode) pays ``r / (1 - gamma)`` instead of ``r``:
    what holding its reward for the rest of an endless episode is worth at discount ``gamma``."""

    def __init__(self, env: gym.Env, gamma: float):
        super().__init__(env)
        if not 0.0 <= gamma < 1.0:
            raise UsageError(f"hold_success needs a discount gamma in [0, 1), got {gamma}")
        self.gamma = gamma

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated and info.get("is_success"):
            reward = float(reward) / (1.0 - self.gamma)
        return obs, reward, terminated, truncated, info


class SparseSuccess(gym.Wrapper):
    """Reward 1 at the step that succeeds (``info["is_success"]``), 0 at every other step: success,
    which is what evaluation counts, is all it pays for."""

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        return obs, float(bool(info.get("is_success", False))), terminated, truncated, info


def robosuite_shaped(env: gym.Env) -> gym.Env:
    """Can/Square: switch the wrapped robosuite environment to its shaped reward."""
    inner = getattr(env.unwrapped, "robosuite_env", None)
    if inner is None or not hasattr(inner, "reward_shaping"):
        raise UsageError(f"{env.unwrapped.__class__.__name__} holds no robosuite environment; reward=dense "
                         "needs robomimic's robosuite task")
    inner.reward_shaping = True  # robosuite reads it at every step's reward
    return env


def shape_reward(env: gym.Env, task: str, reward: str) -> gym.Env:
    """The raw (unwrapped-observation) task environment with the reward ``reward`` asks for."""
    if reward not in REWARDS:
        raise UsageError(f"unknown reward {reward!r}; valid: {', '.join(REWARDS)}")
    if reward == "env":
        return env
    if reward == "sparse":
        return SparseSuccess(env)
    family = get_task(task).family
    if task == "CloseBox":
        return LidAngleReward(env)
    if family == "robomimic":
        return robosuite_shaped(env)
    raise UsageError(f"task {task!r} has no dense shaping: its own reward is already dense or staged; use reward=env")
