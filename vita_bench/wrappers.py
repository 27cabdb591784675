"""Gymnasium wrappers that make vita-bench tasks fit Stable-Baselines3 (and other RL libraries).

vita-bench observations are dicts with a nested ``pixels`` dict and actions in each task's own units
(PushT: workspace pixels; AV-ALOHA: joint targets). RL libraries want flat dict spaces and actions in
[-1, 1]:

- :class:`FlattenPixels`: ``pixels = {camera: image}`` becomes one-level keys ``pixels_<camera>``
  (SB3 builds one sub-network per key and refuses nested dicts);
- :class:`PolicyState`: a Box observation that is exactly the state vector a vita-bench policy sees
  in state mode (``agent_pos`` followed by ``environment_state``);
- :func:`unit_actions`: Gymnasium's ``RescaleAction`` to [-1, 1];
- :func:`make_sb3_env`: a task with all of these, for ``obs="state"`` or ``obs="image"``
  (:func:`sb3_view` applies them to an environment you made).

Example::

    from stable_baselines3 import PPO
    from vita_bench.wrappers import make_sb3_env

    model = PPO("MlpPolicy", make_sb3_env("PushT", obs="state")).learn(10_000)
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import FilterObservation, RescaleAction

from vita_bench.datasets.observation import check_obs_mode, policy_observation, state_keys
from vita_bench.envs import get_task, make_env

__all__ = ["FlattenPixels", "PolicyState", "unit_actions", "make_sb3_env", "sb3_view", "pixels_key", "image_keys"]


def pixels_key(camera: str) -> str:
    """The flat observation key of a camera: ``pixels_<camera>``."""
    return f"pixels_{camera}"


def image_keys(camera: str) -> tuple[str, str]:
    """The keys of the image view (:func:`make_sb3_env` with ``obs="image"``): proprioception and camera."""
    return ("agent_pos", pixels_key(camera))


class FlattenPixels(gym.ObservationWrapper):
    """``obs["pixels"][camera]`` -> ``obs["pixels_<camera>"]``; every other key is kept as it is."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, spaces.Dict):
            raise TypeError(f"FlattenPixels needs a Dict observation space, got {type(space).__name__}")
        entries = {k: v for k, v in space.spaces.items() if k != "pixels"}
        if "pixels" in space.spaces:
            entries.update({pixels_key(c): s for c, s in space["pixels"].spaces.items()})
        self.observation_space = spaces.Dict(entries)

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        out = {k: v for k, v in observation.items() if k != "pixels"}
        out.update({pixels_key(c): image for c, image in observation.get("pixels", {}).items()})
        return out


class PolicyState(gym.ObservationWrapper):
    """A Box observation: the state vector of vita-bench's state mode (``agent_pos | environment_state``).

    It is :func:`vita_bench.datasets.observation.policy_observation` ``(obs, "state", ...)["state"]``,
    so a model trained on this view sees what vita-bench policies see in state mode.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        space = env.observation_space
        parts = [space[k] for k in state_keys("state")]
        self.observation_space = spaces.Box(
            np.concatenate([p.low for p in parts]).astype(np.float32),
            np.concatenate([p.high for p in parts]).astype(np.float32),
            dtype=np.float32,
        )

    def observation(self, observation: dict[str, Any]) -> np.ndarray:
        return policy_observation(observation, "state", None)["state"]


def unit_actions(env: gym.Env) -> gym.Env:
    """Actions in [-1, 1], mapped linearly onto the task's action bounds (Gymnasium's ``RescaleAction``);
    a task whose actions already are in [-1, 1] (robomimic's OSC deltas) is returned unwrapped."""
    space = env.action_space
    if np.all(space.low == -1.0) and np.all(space.high == 1.0):
        return env
    return RescaleAction(env, np.float32(-1.0), np.float32(1.0))


def make_sb3_env(task: str, obs: str = "state", image_size: tuple[int, int] | None = None,
                 rescale_actions: bool = True, reward: str = "env", **env_kwargs: Any) -> gym.Env:
    """A task as Stable-Baselines3 wants it.

    ``obs="state"``: a Box of the state-mode vector (no rendering); ``obs="image"``: a Dict of
    ``agent_pos`` and ``pixels_<camera>`` (the task's default camera, HxWx3 uint8; what vita-bench
    policies see in image mode). ``image_size`` defaults to the task's; the evaluator renders the
    task's default size, so a model meant for ``vita-bench eval`` keeps it. Actions are in [-1, 1]
    unless ``rescale_actions=False``. ``reward``: ``env`` (the task's own) or ``dense`` (a shaping for
    the tasks whose own reward is sparse, :mod:`vita_bench.rl.rewards`). Other keyword arguments go
    to the environment.
    """
    from vita_bench.rl.rewards import shape_reward

    spec = get_task(task)
    check_obs_mode(obs)
    kwargs = {"render_pixels": False} if obs == "state" else {
        "render_pixels": True, "image_size": tuple(image_size or spec.image_size)}
    env = shape_reward(make_env(task, **kwargs, **env_kwargs), task, reward)
    return sb3_view(env, task, obs, rescale_actions)


def sb3_view(env: gym.Env, task: str, obs: str = "state", rescale_actions: bool = True) -> gym.Env:
    """A task environment seen as :func:`make_sb3_env` shows it (the state view ignores any pixels)."""
    if check_obs_mode(obs) == "state":
        view: gym.Env = PolicyState(env)
    else:
        view = FilterObservation(FlattenPixels(env), list(image_keys(get_task(task).camera)))
    return unit_actions(view) if rescale_actions else view
