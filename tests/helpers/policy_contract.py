"""The contract every registered policy keeps, on tiny PushT policies (state and 96x96 image).

Shared by ``tests/test_policy_contract.py`` and ``tests/helpers/make_policy_references.py``: the same
builds, observations and seeds give the reference outputs and the outputs checked against them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch

from vita_bench.envs import get_task
from vita_bench.policies.config import canonical_overrides
from vita_bench.policies.noise import episode_generator
from vita_bench.policies.registry import load_policy_class
from vita_bench.policies.runner import PolicyRunner, build_runner
from vita_bench.runspec import DemoSpec, RunSpec
from vita_bench.training.checkpoint import Checkpoint

TASK = "PushT"
OBS_MODES = ("state", "image")
BATCH = 2
REFERENCES = Path(__file__).parents[1] / "data" / "policy_reference.npz"

TINY = {
    "vita": {"latent_dim": "32", "flow_layers": "1", "decoder_blocks": "1", "encoder_layers": "2",
             "state_hidden_dim": "32"},
    "fm": {"hidden_dim": "32", "num_layers": "1", "num_heads": "2", "time_sinusoid_dim": "16",
           "state_hidden_dim": "32"},
    "dp": {"down_dims": "16,32", "step_embed_dim": "16", "state_hidden_dim": "32"},
    "act": {"dim_model": "32", "n_heads": "2", "dim_feedforward": "64", "n_encoder_layers": "1",
            "n_vae_encoder_layers": "1", "latent_dim": "8", "state_hidden_dim": "32"},
}
"""Overrides (on the ``cpu`` preset) that make each built-in policy tiny; a plugin runs with its
``cpu`` preset (or its defaults) as it is."""
PAPER_VISION = {"vision_backbone": "resnet18", "vision_pool": "avg", "crop_offsets": "batch", "image_size": "native"}
"""The paper's image path (the ``cpu`` preset's image half is the CPU recipe's conv trunk): the
references were made with it, so they also pin the ResNet-18 observer."""
for _overrides in TINY.values():
    _overrides.update(PAPER_VISION)


def _stats() -> dict:
    """Normalization statistics away from identity, so that normalization is part of the check."""
    task = get_task(TASK)
    dims = {"agent_pos": task.state_dim, "environment_state": task.env_state_dim, "action": task.action_dim}
    return {key: {"mean": [0.5] * n, "std": [2.0] * n, "min": [-3.0] * n, "max": [5.0] * n}
            for key, n in dims.items()}


STATS = _stats()


def build(name: str, obs_mode: str, seed: int = 0) -> PolicyRunner:
    """The tiny policy ``name`` for PushT, its weights initialized from ``seed``."""
    config_class = load_policy_class(name).config_class
    preset = "cpu" if "cpu" in getattr(config_class, "presets", {}) else None
    torch.manual_seed(seed)
    return build_runner(name, TASK, obs_mode, STATS, preset, TINY.get(name))


def run_spec(runner: PolicyRunner, name: str) -> RunSpec:
    config = runner.policy.config
    preset = "cpu" if "cpu" in getattr(type(config), "presets", {}) else None
    return RunSpec(task=TASK, policy=name, variant=str(getattr(config, "variant", "default")),
                   obs_mode=runner.spec.obs_mode, preset=preset,
                   overrides=canonical_overrides(type(config), preset, config), seed=0, steps=1,
                   batch_size=BATCH, demos=DemoSpec(episodes=1))


def round_trip(runner: PolicyRunner, name: str, path: Path) -> PolicyRunner:
    """The runner rebuilt from a checkpoint file of its weights."""
    ckpt = Checkpoint(run=run_spec(runner, name), config=dataclasses.asdict(runner.policy.config), stats=STATS,
                      model=runner.state_dict(), step=0)
    return Checkpoint.load(ckpt.save(path)).build_runner()


def observations(obs_mode: str, seed: int = 0) -> dict[str, np.ndarray]:
    """A raw observation batch as the environment gives it (state, and HWC uint8 images)."""
    task, rng = get_task(TASK), np.random.default_rng(seed)
    state_dim = task.state_dim + (task.env_state_dim if obs_mode == "state" else 0)
    obs = {"state": rng.normal(0.5, 2.0, (BATCH, state_dim)).astype(np.float32)}
    if obs_mode == "image":
        obs["image"] = rng.integers(0, 256, (BATCH, *task.image_size, 3), dtype=np.uint8)
    return obs


def training_batch(runner: PolicyRunner, seed: int = 1) -> dict[str, torch.Tensor]:
    """A normalized training batch with one padded tail."""
    rng = np.random.default_rng(seed)
    raw = observations(runner.spec.obs_mode, seed)
    raw["action"] = rng.normal(0.5, 2.0, (BATCH, runner.spec.horizon, runner.spec.action_dim)).astype(np.float32)
    pad = np.zeros((BATCH, runner.spec.horizon), dtype=bool)
    pad[1, -3:] = True
    raw["action_is_pad"] = pad
    return runner.training_batch(raw)


def actions(runner: PolicyRunner) -> np.ndarray:
    """Evaluation actions (B, n_action_steps, D) for the fixed observations, episode noise streams 0 and 1."""
    runner.eval()
    return runner.predict_actions(observations(runner.spec.obs_mode), [episode_generator(s) for s in range(BATCH)])


def loss(runner: PolicyRunner, seed: int = 2) -> tuple[torch.Tensor, dict[str, float]]:
    """The training loss of the fixed batch and its logged terms, its own randomness from ``seed``."""
    runner.train()
    batch = training_batch(runner)
    torch.manual_seed(seed)
    return runner.policy.compute_loss(batch)


def outputs(runner: PolicyRunner, name: str) -> dict[str, np.ndarray]:
    """What the references hold, from a fresh :func:`build`: its actions, then its loss (for a policy
    that learns from demos)."""
    obs_mode = runner.spec.obs_mode
    out = {f"{name}-{obs_mode}-actions": actions(runner)}
    if type(runner.policy).learns_from_demos:
        out[f"{name}-{obs_mode}-loss"] = np.float64(loss(runner)[0].detach())
    return out


def reference_outputs(name: str, obs_mode: str) -> dict[str, np.ndarray]:
    return outputs(build(name, obs_mode), name)
