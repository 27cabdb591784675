"""The scripted-expert interface shared by every task."""

from __future__ import annotations

from abc import ABC, abstractmethod

import gymnasium as gym
import numpy as np


def expert_rng(seed: int | None) -> np.random.Generator:
    """The expert's generator for the episode ``reset(seed=seed)``.

    A child stream of the seed, so that it is independent of the stream the environment draws
    its layout from (Gymnasium seeds that one from the root of the same seed).
    """
    if seed is None:
        return np.random.default_rng()
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,)))


class Expert(ABC):
    """A scripted demonstrator that solves a task from privileged state.

    An expert is built on the *unwrapped* environment so that it may read simulator internals;
    ``rng`` randomizes its own choices (timing, offsets) so demonstrations differ. Reseeding it
    per episode (:meth:`reseed`) makes every episode a function of its seed alone.
    """

    def __init__(self, env: gym.Env, rng: np.random.Generator):
        self.env = env
        self.rng = rng

    def reseed(self, seed: int | None) -> None:
        """Draw this expert's choices from :func:`expert_rng` of an episode seed."""
        self.rng = expert_rng(seed)

    def reset(self, obs: dict, info: dict) -> None:  # noqa: B027  (optional hook: most experts plan in act)
        """Called after every ``env.reset``; plans from the initial state."""

    @abstractmethod
    def act(self, obs: dict, info: dict) -> np.ndarray:
        """The next action (a point of ``env.action_space``)."""
