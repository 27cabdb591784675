"""What a policy observes, for each observation mode, from env observations or stored demos.

A policy sees a dict with ``"state"`` (B, S) and, in image mode, ``"image"`` (B, H, W, 3) uint8 of
the task's default camera:

- ``image`` mode (the paper's setting): ``state`` = ``agent_pos``;
- ``state`` mode: ``state`` = ``agent_pos`` followed by ``environment_state``.
"""

from __future__ import annotations

import numpy as np

from vita_bench.errors import UsageError

OBS_MODES = ("image", "state")


def check_obs_mode(obs_mode: str) -> str:
    if obs_mode not in OBS_MODES:
        raise UsageError(f"unknown observation mode {obs_mode!r}; valid modes: {', '.join(OBS_MODES)}")
    return obs_mode


def state_keys(obs_mode: str) -> tuple[str, ...]:
    return ("agent_pos",) if check_obs_mode(obs_mode) == "image" else ("agent_pos", "environment_state")


def state_stats(stats: dict, obs_mode: str) -> dict[str, list[float]]:
    """Per-dimension statistics of the concatenated ``state`` vector."""
    keys = state_keys(obs_mode)
    return {field: sum((list(stats[k][field]) for k in keys), []) for field in ("mean", "std", "min", "max")}


def policy_observation(obs: dict, obs_mode: str, camera: str | None) -> dict[str, np.ndarray]:
    """Batched env observations (as a vector env returns them) -> the policy's observation."""
    state = np.concatenate([np.asarray(obs[k], dtype=np.float32) for k in state_keys(obs_mode)], axis=-1)
    out = {"state": state}
    if obs_mode == "image":
        out["image"] = np.asarray(obs["pixels"][camera])
    return out
