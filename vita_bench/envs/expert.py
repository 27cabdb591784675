"""The scripted-expert interface shared by every task."""

from __future__ import annotations

from abc import ABC, abstractmethod

import gymnasium as gym
import numpy as np


class Expert(ABC):
    """A scripted demonstrator that solves a task from privileged state.

    An expert is built on the *unwrapped* environment so that it may read simulator internals;
    ``rng`` randomizes its own choices (timing, offsets) so demonstrations differ.
    """

    def __init__(self, env: gym.Env, rng: np.random.Generator):
        self.env = env
        self.rng = rng

    def reset(self, obs: dict, info: dict) -> None:
        """Called after every ``env.reset``; plans from the initial state."""

    @abstractmethod
    def act(self, obs: dict, info: dict) -> np.ndarray:
        """The next action (a point of ``env.action_space``)."""
