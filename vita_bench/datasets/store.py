"""The episode store: a zarr group in Diffusion Policy's replay-buffer layout.

``data/<key>`` holds every per-step array concatenated over time and ``meta/episode_ends`` the
exclusive end index of each episode. vita-bench writes the keys

=====================  ==========================================================
``img``                camera image of the task's default camera, (N, H, W, 3) uint8
``agent_pos``          proprioceptive state, (N, S) float32
``environment_state``  privileged object state, (N, E) float32
``action``             expert action, (N, D) float32
``state``              PushT only: [agent x, y, block x, y, angle], as Diffusion Policy
=====================  ==========================================================

Group attributes hold the task name, the expert's success rate and the normalization stats.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zarr

from vita_bench.errors import UsageError


@dataclass
class EpisodeStore:
    """Episodes held in memory as concatenated arrays, with their zarr (de)serialization."""

    data: dict[str, np.ndarray]
    episode_ends: np.ndarray
    attrs: dict = field(default_factory=dict)

    @property
    def n_episodes(self) -> int:
        return len(self.episode_ends)

    @property
    def n_steps(self) -> int:
        return int(self.episode_ends[-1]) if len(self.episode_ends) else 0

    def episode_bounds(self) -> list[tuple[int, int]]:
        starts = np.concatenate([[0], self.episode_ends[:-1]])
        return [(int(s), int(e)) for s, e in zip(starts, self.episode_ends)]

    def episode(self, i: int) -> dict[str, np.ndarray]:
        start, end = self.episode_bounds()[i]
        return {k: v[start:end] for k, v in self.data.items()}

    @classmethod
    def from_episodes(cls, episodes: list[dict[str, np.ndarray]], attrs: dict | None = None) -> "EpisodeStore":
        if not episodes:
            raise ValueError("an episode store needs at least one episode")
        keys = episodes[0].keys()
        data = {k: np.concatenate([ep[k] for ep in episodes]) for k in keys}
        ends = np.cumsum([len(ep["action"]) for ep in episodes]).astype(np.int64)
        return cls(data=data, episode_ends=ends, attrs=dict(attrs or {}))

    def save(self, path: str | Path) -> Path:
        """Write atomically: a temporary directory beside ``path`` replaces it in one rename."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
        try:
            root = zarr.open_group(str(tmp), mode="w")
            data = root.create_group("data")
            for key, value in self.data.items():
                chunks = (min(len(value), 1024 if value.ndim <= 2 else 64),) + value.shape[1:]
                data.array(key, value, chunks=chunks)
            root.create_group("meta").array("episode_ends", self.episode_ends)
            root.attrs.put(json.loads(json.dumps(self.attrs, default=_json_default)))
            old = None
            if path.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old.", dir=path.parent))
                os.replace(path, old / "store")
            os.replace(tmp, path)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return path

    @classmethod
    def load(cls, path: str | Path) -> "EpisodeStore":
        path = Path(path)
        if not path.exists():
            raise UsageError(f"episode store {path} does not exist; make one with `vita-bench demos --task <T>`")
        try:
            root = zarr.open_group(str(path), mode="r")
            data = {key: np.asarray(arr[:]) for key, arr in root["data"].arrays()}
            ends = np.asarray(root["meta"]["episode_ends"][:], dtype=np.int64)
            attrs = dict(root.attrs)
        except (KeyError, ValueError, OSError, TypeError) as exc:  # zarr's own errors are ValueErrors
            raise UsageError(f"episode store {path} is unreadable ({type(exc).__name__}: {exc})") from exc
        from vita_bench.datasets.diffusion_policy import from_diffusion_policy_pusht, is_diffusion_policy_pusht

        if is_diffusion_policy_pusht(data):
            data, attrs = from_diffusion_policy_pusht(data, attrs)
        if "action" not in data or len(ends) == 0 or ends[-1] != len(data["action"]):
            raise UsageError(f"episode store {path} is corrupt: needs data/action and meta/episode_ends that match")
        return cls(data=data, episode_ends=ends, attrs=attrs)


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serializable: {type(value).__name__}")
