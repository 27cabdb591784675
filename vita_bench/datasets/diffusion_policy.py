"""Reading a Diffusion Policy PushT replay buffer (``pusht_cchi_v7_replay.zarr``) as an episode store.

Its ``data/`` has ``img`` (N, 96, 96, 3) float32 in [0, 255], ``state`` (N, 5) = [agent x, y,
block x, y, angle], ``keypoint`` (N, 9, 2) and ``action`` (N, 2), with ``meta/episode_ends``. The
key mapping to vita-bench's store:

==========================  =================================================================
vita-bench                  from Diffusion Policy
==========================  =================================================================
``img`` (uint8)             ``img``, rounded
``agent_pos``               ``state[:, :2]``
``environment_state``       the block's 8 rectangle vertices computed from ``state[:, 2:5]``
                            (DP's own 9 ``keypoint`` points are a different set and unused)
``state``, ``action``       unchanged
==========================  =================================================================

The block pose means the same in both (the body origin and angle), so states transfer unchanged.
DP's buffer has no normalization statistics; :meth:`EpisodeStore.load` computes them (after it
has validated the converted arrays).
"""

from __future__ import annotations

import numpy as np


def is_diffusion_policy_pusht(data: dict) -> bool:
    return ("agent_pos" not in data and {"state", "action"} <= set(data) and np.ndim(data["state"]) == 2
            and data["state"].shape[-1] == 5)


def block_vertices(poses: np.ndarray) -> np.ndarray:
    """(N, 3) block poses -> (N, 16) world vertices in the env's ``environment_state`` layout."""
    from vita_bench.envs.pusht.env import KEYPOINTS_LOCAL

    x, y, angle = poses[:, 0:1], poses[:, 1:2], poses[:, 2:3]
    c, s = np.cos(angle), np.sin(angle)
    px, py = KEYPOINTS_LOCAL[None, :, 0], KEYPOINTS_LOCAL[None, :, 1]
    world = np.stack([c * px - s * py + x, s * px + c * py + y], axis=-1)
    return world.reshape(len(poses), -1).astype(np.float32)


def from_diffusion_policy_pusht(data: dict, attrs: dict) -> tuple[dict, dict]:
    state = np.asarray(data["state"], dtype=np.float32)
    out = {
        "agent_pos": state[:, :2].copy(),
        "environment_state": block_vertices(state[:, 2:5].astype(np.float64)),
        "action": np.asarray(data["action"], dtype=np.float32),
        "state": state,
    }
    if "img" in data:
        out["img"] = np.clip(np.rint(data["img"]), 0, 255).astype(np.uint8)
    # Normalization stats are left to EpisodeStore.load, which computes them after validating the data.
    return out, {**attrs, "task": "PushT", "source": "diffusion_policy"}
