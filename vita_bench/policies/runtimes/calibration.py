"""The observations an int8 graph is calibrated on (its static activation ranges come from them).

A checkpoint's graph is calibrated on real observations of its task: the scripted expert's
episodes on fixed seeds (:data:`CALIBRATION_SEED` on), :data:`PER_EPISODE` observations evenly
spaced over each episode, normalized at the runner's boundary as in an evaluation. The expert was
chosen over the run's demo store because every checkpoint can reach it (a store may be gone, or
be an import) and because its episodes are a function of their seeds, so the set is deterministic
and named by a few numbers (:attr:`Calibration.identity`, part of the graph's cache key) without
reading it. The seeds lie apart from the demo seeds (0 on) and the evaluation seeds (100000 on).

A bench's freshly built policy has no task to roll out (its sizes come from flags, its weights
are random): :func:`synthetic_calibration` draws observations from the same distribution the bench
times it on, which is all its latency figure depends on.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

CALIBRATION_OBSERVATIONS = 16
"""Default size of the calibration set: ONNX Runtime's MinMax ranges settle within a few
observations; 16 keep a paper-size calibration to seconds."""
PER_EPISODE = 4
CALIBRATION_SEED = 300_000


@dataclass(frozen=True)
class Calibration:
    """A calibration set: what names it (the cache key's part) and how to make its observations."""

    identity: dict
    make: Callable[[], list[dict[str, torch.Tensor]]] = field(compare=False, repr=False)

    def observations(self) -> list[dict[str, torch.Tensor]]:
        """The batch-1 observations, normalized, at the policy's boundary (made on each call)."""
        return self.make()


def expert_observations(runner, count: int, seed: int) -> list[dict[str, torch.Tensor]]:
    """``count`` observations of the runner's task from its expert's episodes on seeds ``seed, seed + 1, ...``
    (:data:`PER_EPISODE` each, evenly spaced over the episode), as the runner's policy receives them."""
    from vita_bench.datasets.demos import recorded_episodes
    from vita_bench.datasets.observation import policy_observation
    from vita_bench.envs import get_task

    spec = runner.spec
    camera = get_task(spec.task).camera if spec.obs_mode == "image" else None
    seeds = range(seed, seed + -(-count // PER_EPISODE))
    out = []
    with recorded_episodes(spec.task, seeds, with_images=camera is not None, image_size=runner.camera_size) as episodes:
        for episode, _success in episodes:
            for t in np.linspace(0, len(episode["action"]) - 1, PER_EPISODE).round().astype(int):
                env_obs = {key: episode[key][t : t + 1] for key in ("agent_pos", "environment_state")}
                if camera is not None:
                    env_obs["pixels"] = {camera: episode["img"][t : t + 1]}
                out.append(runner.observation(policy_observation(env_obs, spec.obs_mode, camera)))
    return out[:count]


def expert_calibration(runner, count: int = CALIBRATION_OBSERVATIONS, seed: int = CALIBRATION_SEED) -> Calibration:
    """The default calibration set of a checkpoint's runner: its task's expert observations."""
    spec = runner.spec
    identity = {"source": "expert", "task": spec.task, "obs_mode": spec.obs_mode,
                "image_size": list(runner.camera_size) if runner.camera_size else None, "seed": seed, "count": count,
                "per_episode": PER_EPISODE}
    return Calibration(identity, lambda: expert_observations(runner, count, seed))


def synthetic_calibration(spec, device: torch.device, count: int = CALIBRATION_OBSERVATIONS) -> Calibration:
    """Observations drawn like the bench's timed one (normal state, uniform image), for fresh weights."""

    def make():
        out = []
        for k in range(count):
            g = torch.Generator().manual_seed(1000 + k)
            obs = {"state": torch.randn(1, spec.state_dim, generator=g)}
            if spec.image_shape is not None:
                obs["image"] = torch.rand(1, *spec.image_shape, generator=g)
            out.append({key: value.to(device) for key, value in obs.items()})
        return out

    return Calibration({"source": "synthetic", "count": count}, make)
