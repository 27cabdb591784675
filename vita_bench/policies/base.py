"""The policy interface every vita-bench policy implements, built-in or third-party.

A policy is a :class:`torch.nn.Module` built as ``PolicyClass(config, spec)`` from its
configuration dataclass (``config_class``, a :class:`~vita_bench.policies.config.PolicyConfig`
subclass) and a :class:`PolicySpec`. It works entirely in normalized space: the shared code
(:mod:`vita_bench.policies.runner`) normalizes observations and actions, checks the predicted
chunks, executes ``n_action_steps`` actions of each (receding horizon) and moves tensors between
devices; the training loop owns the optimizer, schedule, EMA and checkpoints.

Observation batches are dicts with
    ``"state"``: float (B, state_dim), normalized: the proprioceptive state in image mode, the
    proprioceptive state followed by the environment state in state mode;
    ``"image"``: float (B, 3, H, W) in [0, 1], image mode only (ImageNet normalization and the
    random crop are the observer's job).
Training batches add ``"action"``: float (B, horizon, action_dim), normalized, and
``"action_is_pad"``: bool (B, horizon), true where the window ran past the episode's end.

The shared observation encoder is ``self.observer`` (set it in ``__init__``): it is what
:meth:`Policy.encode_observation` calls by default, what the "head" latency, memory and parameter
figures leave out, and its ``backbone`` submodule (if any) trains at ``lr * backbone_lr_scale``.

Register a policy through the entry-point group ``vita_bench.policies``; the entry point names the
policy class. The plugin guide is ``docs/plugins.md``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from vita_bench.errors import PluginError

DEFAULT_HORIZON = 16
"""Actions per predicted chunk: the paper's 16 for every policy."""
DEFAULT_ACTION_STEPS = 8
"""Actions of each chunk executed before the next prediction: the paper's 8."""


@dataclass(frozen=True)
class PolicySpec:
    """What a policy needs to know about the task it is built for."""

    task: str
    """The task's canonical name, e.g. ``"PushT"``."""
    obs_mode: str
    """``"image"`` or ``"state"``."""
    action_dim: int
    state_dim: int
    """Dimension of the ``state`` entry the policy observes (proprio, plus the environment state
    in state mode)."""
    image_shape: tuple[int, int, int] | None = None
    """(3, H, W) of the camera image, ``None`` in state mode."""
    crop_shape: tuple[int, int] | None = None
    """(h, w) random-crop size the task suggests for its images, ``None`` in state mode."""
    horizon: int = DEFAULT_HORIZON
    """Actions per predicted chunk (the policy class's ``horizon``)."""
    n_action_steps: int = DEFAULT_ACTION_STEPS
    """Actions of each chunk executed before the next prediction (receding horizon)."""


class Policy(nn.Module, ABC):
    """Base class of all policies.

    Subclasses set ``name`` and ``config_class`` (and ``normalization``, ``horizon`` and
    ``n_action_steps`` when the defaults don't fit), build ``self.observer`` and their head in
    ``__init__`` (after ``super().__init__(config, spec)``), and implement
    :meth:`predict_from_features` and :meth:`compute_loss`.
    """

    name: ClassVar[str]
    """The registered name (the entry point's name)."""
    config_class: ClassVar[type]
    """The policy's :class:`~vita_bench.policies.config.PolicyConfig` subclass."""
    normalization: ClassVar[str] = "mean_std"
    """How state and actions are normalized: ``"mean_std"`` or ``"min_max"`` (to [-1, 1])."""
    horizon: ClassVar[int] = DEFAULT_HORIZON
    """Chunk length this policy is built for; :func:`~vita_bench.policies.runner.make_policy_spec`
    puts it in the spec (a one-step policy, such as an RL actor, sets 1 and 1)."""
    n_action_steps: ClassVar[int] = DEFAULT_ACTION_STEPS
    """Actions of each chunk executed before the next prediction."""
    learns_from_demos: ClassVar[bool] = True
    """False for a policy trained elsewhere (an SB3 agent imported from its file): ``train`` refuses
    it and never calls its :meth:`compute_loss`."""
    trained_by: ClassVar[str | None] = None
    """For a policy not trained on demos: the command that trains one (``vita-bench rl``), named in
    the line that refuses to train it from demos."""
    checkpoint_importer: ClassVar[str | None] = None
    """Hook for model files of another library: ``"module:function"`` of a function
    ``(path, task, obs_mode, overrides, statistics) -> Checkpoint`` that reads such a file (SB3's
    ``model.zip``) as a checkpoint of this policy. ``vita-bench eval --policy NAME --checkpoint FILE``
    calls it for a file that is not a ``.pt``; ``None`` (the default): only vita-bench checkpoints.
    Named as a string, like a task's entry points, so the policy's module need not import the reader."""

    observer: nn.Module | None
    """The shared observation encoder, observation dict -> features; ``None`` until set."""

    def __init__(self, config: Any, spec: PolicySpec):
        super().__init__()
        self.config = config
        self.spec = spec
        self.observer = None

    def encode_observation(self, obs: dict[str, torch.Tensor]) -> Any:
        """The shared observation encoder: observation -> features (``self.observer(obs)``).

        Latency and memory are reported with and without this part, as the paper does. Override
        it when the head needs more than the observer's output (ACT also passes the raw state).
        """
        if self.observer is None:
            raise PluginError(f"policy {self.name!r} sets no self.observer; set one in __init__ "
                              "or override encode_observation")
        return self.observer(obs)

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
        """Optimizer parameter groups: the observer's ``backbone`` (if it has one) at
        ``lr * config.backbone_lr_scale``, everything else at ``lr``."""
        backbone = getattr(self.observer, "backbone", None)
        backbone_ids = {id(p) for p in backbone.parameters()} if backbone is not None else set()
        head = [p for p in self.parameters() if p.requires_grad and id(p) not in backbone_ids]
        groups = [{"params": head, "lr": lr}]
        back = [p for p in backbone.parameters() if p.requires_grad] if backbone is not None else []
        if back:
            groups.append({"params": back, "lr": lr * self.config.backbone_lr_scale})
        return groups

    def conditioning_modules(self) -> list[nn.Module]:
        """Modules that exist only to inject the observation into the head (none for VITA)."""
        return []

    def encoder_modules(self) -> list[nn.Module]:
        """The modules that form the shared observation encoder (excluded from head figures)."""
        return [self.observer] if self.observer is not None else []
