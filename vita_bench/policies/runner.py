"""Shared execution around any policy: normalization, devices, output checks.

A :class:`PolicyRunner` owns a :class:`~vita_bench.policies.base.Policy` and the
:class:`~vita_bench.datasets.normalization.Normalizer` of its task. Policies never see raw data.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from torch import nn

from vita_bench.datasets import action_frame
from vita_bench.datasets.normalization import Normalizer
from vita_bench.datasets.observation import check_obs_mode, state_stats
from vita_bench.envs import get_task
from vita_bench.errors import PluginError, UsageError
from vita_bench.policies import noise
from vita_bench.policies.base import Policy, PolicySpec
from vita_bench.policies.config import build_config, parse_image_size
from vita_bench.policies.registry import load_policy_class


def _mps_available() -> bool:
    return getattr(torch.backends, "mps", None) is not None and torch.backends.mps.is_available()


def resolve_device(device: str) -> torch.device:
    """``auto`` picks CUDA, then Apple's MPS, then the CPU; a named device must exist here."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "mps" if _mps_available() else "cpu")
    if device not in ("cpu", "cuda", "mps") and not device.startswith("cuda:"):
        raise UsageError(f"unknown device {device!r}; valid devices: auto, cpu, cuda, mps")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise UsageError("--device cuda was asked for, but CUDA is not available here; use --device auto or cpu")
    if device == "mps" and not _mps_available():
        raise UsageError("--device mps was asked for, but Apple's MPS backend is not available here; use --device auto or cpu")
    return torch.device(device)


def camera_size(task: str, config=None) -> tuple[int, int]:
    """The camera size a policy config trains and runs at on ``task`` (its ``image_size`` field)."""
    setting = getattr(config, "image_size", "native")
    return get_task(task).camera_size(parse_image_size(setting) or setting)


def make_policy_spec(task: str, obs_mode: str, policy_class: type[Policy] = Policy, config=None) -> PolicySpec:
    """The spec a policy of ``policy_class`` is built with for ``task`` (its chunking from the class,
    its camera size from ``config``)."""
    t = get_task(task)
    check_obs_mode(obs_mode)
    state_dim = t.state_dim + (t.env_state_dim if obs_mode == "state" else 0)
    size = camera_size(task, config)
    image_shape = (3, *size) if obs_mode == "image" else None
    return PolicySpec(
        task=t.name,
        obs_mode=obs_mode,
        action_dim=t.action_dim,
        state_dim=state_dim,
        image_shape=image_shape,
        crop_shape=t.crop_for(size) if obs_mode == "image" else None,
        horizon=policy_class.horizon,
        n_action_steps=policy_class.n_action_steps,
    )


class PolicyRunner(nn.Module):
    def __init__(self, policy: Policy, stats: dict):
        super().__init__()
        self.policy = policy
        self.spec = policy.spec
        self.action_reference = None
        """The ``agent_pos`` indices chunks are relative to (``action_frame="relative"``), else ``None``."""
        action_stats = stats["action"]
        if action_frame.is_relative(policy.config):
            self.action_reference = get_task(self.spec.task).action_reference
            if action_frame.RELATIVE_STATS_KEY not in stats:
                raise UsageError("its policy predicts relative chunks (action_frame=relative), but its statistics have "
                                 "none of relative chunks (not written by vita-bench's trainer?)")
            action_stats = stats[action_frame.RELATIVE_STATS_KEY]
        self.normalizer = Normalizer(
            {"state": state_stats(stats, self.spec.obs_mode), "action": action_stats},
            mode=policy.normalization,
        )
        self.precision = "fp32"
        """Set by :func:`vita_bench.policies.precision.apply_precision`."""
        self.input_dtype = torch.float32
        """The dtype observations are cast to at the policy boundary (bf16 under that precision)."""
        self.runtime = "eager"
        self.engine = None
        """What computes chunks when not the eager policy (set by :func:`vita_bench.policies.runtimes.apply_inference`)."""

    def set_action_steps(self, steps: int) -> None:
        """Execute ``steps`` actions of each predicted chunk (the receding horizon), 1 to the chunk's length."""
        if not 1 <= steps <= self.spec.horizon:
            raise UsageError(f"--action-steps {steps}: policy {self.policy.name!r} predicts chunks of "
                             f"{self.spec.horizon} action(s); valid: 1 to {self.spec.horizon}")
        self.spec = dataclasses.replace(self.spec, n_action_steps=steps)

    @property
    def camera_size(self) -> tuple[int, int] | None:
        """(h, w) the policy's camera renders at (image mode), ``None`` in state mode."""
        return tuple(self.spec.image_shape[1:]) if self.spec.image_shape is not None else None

    @property
    def device(self) -> torch.device:
        return self.normalizer.action_offset.device

    def observation(self, obs: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        """Policy observation (numpy, as from the sampler or env) -> normalized tensors."""
        out = {"state": self.normalizer.normalize("state", torch.as_tensor(obs["state"], device=self.device))}
        if "image" in obs and self.spec.obs_mode == "image":
            image = torch.as_tensor(obs["image"], device=self.device)
            out["image"] = image.permute(0, 3, 1, 2).float().div_(255.0)
        if "features" in obs and self.spec.obs_mode == "image":  # a frozen trunk's cached maps of the frames
            out["features"] = torch.as_tensor(obs["features"], device=self.device).float()
        return self.to_policy_dtype(out)

    def to_policy_dtype(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Floating observation tensors cast to the policy's input dtype (a no-op in fp32)."""
        if self.input_dtype == torch.float32:
            return obs
        return {k: v.to(self.input_dtype) if v.is_floating_point() else v for k, v in obs.items()}

    def training_batch(self, batch: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        out = self.observation(batch)
        action = batch["action"]
        if self.action_reference is not None:
            action = action - action_frame.reference(batch["state"], self.action_reference)
        out["action"] = self.normalizer.normalize("action", torch.as_tensor(action, device=self.device))
        out["action_is_pad"] = torch.as_tensor(batch["action_is_pad"], device=self.device)
        return out

    def check_chunk(self, chunk, batch_size: int) -> torch.Tensor:
        """A plugin's output must be a finite (B, horizon, action_dim) tensor."""
        expected = (batch_size, self.spec.horizon, self.spec.action_dim)
        name = getattr(self.policy, "name", type(self.policy).__name__)
        if not isinstance(chunk, torch.Tensor) or tuple(chunk.shape) != expected:
            got = tuple(chunk.shape) if isinstance(chunk, torch.Tensor) else type(chunk).__name__
            raise PluginError(f"policy {name!r} returned an action chunk of shape {got}; expected {expected}")
        if not torch.isfinite(chunk).all():
            raise PluginError(f"policy {name!r} returned non-finite actions (NaN or inf)")
        return chunk

    @torch.no_grad()
    def predict_actions(self, obs: dict[str, np.ndarray], generators: list[torch.Generator] | None = None) -> np.ndarray:
        """Unnormalized actions to execute, (B, n_action_steps, action_dim).

        ``generators``: one per batch row, the source of that row's inference noise (see
        :mod:`vita_bench.policies.noise`); ``None`` uses torch's global generator.
        """
        tensors = self.observation(obs)
        batch_size = len(tensors["state"])
        try:
            with noise.row_streams(generators):
                chunk = (self.engine or self.policy).predict_chunk(tensors)
        except PluginError:
            raise
        except Exception as exc:
            raise PluginError(f"policy {self.policy.name!r} raised during inference: {type(exc).__name__}: {exc}") from exc
        chunk = self.check_chunk(chunk, batch_size)[:, : self.spec.n_action_steps]
        actions = self.normalizer.unnormalize("action", chunk.float()).cpu().numpy()
        if self.action_reference is not None:
            actions = actions + action_frame.reference(np.asarray(obs["state"], dtype=np.float32), self.action_reference)
        return actions


def build_runner(
    policy_name: str,
    task: str,
    obs_mode: str,
    stats: dict,
    preset: str | None = None,
    overrides: dict[str, str] | None = None,
    config=None,
) -> PolicyRunner:
    """A fresh policy for a task from its registered name, preset and ``--set`` overrides."""
    policy_class = load_policy_class(policy_name)
    if config is None:
        config = build_config(policy_class.config_class, preset, overrides)
    action_frame.check_action_frame(config, get_task(task))
    spec = make_policy_spec(task, obs_mode, policy_class, config)
    try:
        policy = policy_class(config, spec)
    except UsageError:
        raise
    except Exception as exc:
        raise PluginError(f"policy {policy_name!r} failed to build: {type(exc).__name__}: {exc}") from exc
    return PolicyRunner(policy, stats)
