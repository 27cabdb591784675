"""The policy interface every vita-bench policy implements, built-in or third-party.

A policy is an :class:`torch.nn.Module` built from its configuration dataclass and a
:class:`PolicySpec`. It works entirely in normalized space: the shared code
(:mod:`vita_bench.policies.runner`) normalizes observations and actions, crops nothing, queues
actions for receding-horizon execution and moves tensors between devices.

Observation batches are dicts with
    ``"state"``: float (B, S), normalized;
    ``"image"``: float (B, 3, H, W) in [0, 1] (image mode only; ImageNet normalization is the
    observer's job).
Training batches add ``"action"``: float (B, horizon, action_dim), normalized, and
``"action_is_pad"``: bool (B, horizon).

Register a policy through the entry-point group ``vita_bench.policies``; the entry point names the
policy class. See ``docs/plugins.md``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn


@dataclass(frozen=True)
class PolicySpec:
    """What a policy needs to know about the task it is built for."""

    task: str
    obs_mode: str
    """``"image"`` or ``"state"``."""
    action_dim: int
    state_dim: int
    """Dimension of the ``state`` entry the policy observes."""
    image_shape: tuple[int, int, int] | None = None
    """(3, H, W) of the camera image, ``None`` in state mode."""
    crop_shape: tuple[int, int] | None = None
    """(h, w) random-crop size the task suggests for its images."""
    horizon: int = 16
    """Actions per predicted chunk (the paper's 16 for every policy unless its class says otherwise)."""
    n_action_steps: int = 8
    """Actions of each chunk executed before the next prediction (receding horizon)."""


class Policy(nn.Module, ABC):
    """Base class of all policies.

    Subclasses set ``name``, ``config_class`` and (if not mean/std) ``normalization``, and
    implement :meth:`encode_observation`, :meth:`predict_from_features` and :meth:`compute_loss`.
    """

    name: ClassVar[str]
    config_class: ClassVar[type]
    normalization: ClassVar[str] = "mean_std"
    """How state and actions are normalized: ``"mean_std"`` or ``"min_max"`` (to [-1, 1])."""
    horizon: ClassVar[int] = PolicySpec.horizon
    """Chunk length this policy is built for; :func:`~vita_bench.policies.runner.make_policy_spec`
    puts it in the spec (a one-step policy, such as an RL actor, sets 1 and 1)."""
    n_action_steps: ClassVar[int] = PolicySpec.n_action_steps

    def __init__(self, config: Any, spec: PolicySpec):
        super().__init__()
        self.config = config
        self.spec = spec

    @abstractmethod
    def encode_observation(self, obs: dict[str, torch.Tensor]) -> Any:
        """The shared observation encoder (ResNet-18 or state MLP): observation -> features.

        Latency and memory are reported with and without this part, as the paper does.
        """

    @abstractmethod
    def predict_from_features(self, features: Any) -> torch.Tensor:
        """The policy head: features -> normalized action chunk (B, horizon, action_dim)."""

    @abstractmethod
    def compute_loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """Scalar training loss and named terms to log."""

    def predict_chunk(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Normalized action chunk (B, horizon, action_dim) for an observation batch."""
        return self.predict_from_features(self.encode_observation(obs))

    def parameter_groups(self, lr: float) -> list[dict]:
        """Optimizer parameter groups; override to give the backbone its own learning rate."""
        return [{"params": [p for p in self.parameters() if p.requires_grad], "lr": lr}]

    def conditioning_modules(self) -> list[nn.Module]:
        """Modules that exist only to inject the observation into the head (none for VITA)."""
        return []

    def encoder_modules(self) -> list[nn.Module]:
        """The modules that form the shared observation encoder (excluded from head figures)."""
        return [m for m in (getattr(self, "observer", None),) if m is not None]
