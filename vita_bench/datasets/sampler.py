"""Training windows over an episode store: one observation, the next ``horizon`` actions.

Indices past an episode's end are clamped to its last frame (the last action repeats) and marked in
``action_is_pad``. The last ``horizon - n_action_steps - n_obs_steps + 1`` frames of an episode are
never window starts, as in the reference code.

Given ``features`` (a frozen trunk's map of every frame, :mod:`vita_bench.training.feature_cache`),
a window carries its frame's map as ``features`` instead of the frame.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from vita_bench.datasets.observation import check_obs_mode, state_keys
from vita_bench.datasets.store import EpisodeStore


class WindowSampler:
    def __init__(
        self,
        store: EpisodeStore,
        obs_mode: str,
        horizon: int,
        n_action_steps: int,
        n_obs_steps: int = 1,
        image_key: str = "img",
        features: np.ndarray | None = None,
    ):
        self.obs_mode = check_obs_mode(obs_mode)
        self.horizon = horizon
        self.image_key = image_key
        self.state = np.concatenate(
            [np.asarray(store.data[k], dtype=np.float32) for k in state_keys(obs_mode)], axis=-1
        )
        self.action = np.asarray(store.data["action"], dtype=np.float32)
        # EpisodeStore.check_fits has refused an image run on a store without images.
        self.images = store.data[image_key] if obs_mode == "image" and features is None else None
        self.features = features if obs_mode == "image" else None
        drop = max(horizon - n_action_steps - n_obs_steps + 1, 0)
        starts, last = [], []
        for start, end in store.episode_bounds():
            stop = max(end - drop, start + 1)
            starts.append(np.arange(start, stop))
            last.append(np.full(stop - start, end - 1))
        self.starts = np.concatenate(starts)
        self.episode_last = np.concatenate(last)

    def __len__(self) -> int:
        return len(self.starts)

    def frames(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Of the windows at ``positions``: their start frames, the frames of their actions (past an
        episode's end, its last frame) and which of those steps are padding."""
        t0 = self.starts[positions]
        steps = t0[:, None] + np.arange(self.horizon)[None, :]
        last = self.episode_last[positions][:, None]
        return t0, np.minimum(steps, last), steps > last

    def batch(self, positions: np.ndarray) -> dict[str, np.ndarray]:
        """The windows starting at ``self.starts[positions]``."""
        t0, action_frames, pad = self.frames(positions)
        out = {"state": self.state[t0], "action": self.action[action_frames], "action_is_pad": pad}
        if self.images is not None:
            out["image"] = np.asarray(self.images[t0])
        if self.features is not None:
            out["features"] = np.asarray(self.features[t0])
        return out

    def batch_at(self, step: int, batch_size: int, seed: int, rank: int = 0, world: int = 1) -> dict[str, np.ndarray]:
        """The batch of training step ``step``: epochs are permutations seeded by ``(seed, epoch)``.

        A function of its arguments alone, so a resumed run draws exactly the batches the
        uninterrupted run would have (a store smaller than a batch gives the whole store). In a
        ``world``-process run, rank ``rank`` loads rows ``rank::world`` of the step's global batch.
        """
        per_epoch = max(len(self) // batch_size, 1)
        epoch, index = divmod(step, per_epoch)
        order = np.random.default_rng([seed, epoch]).permutation(len(self))
        return self.batch(order[index * batch_size : (index + 1) * batch_size][rank::world])

    def iterate(self, batch_size: int, seed: int, start: int = 0, rank: int = 0,
                world: int = 1) -> Iterator[dict[str, np.ndarray]]:
        """Endless batches (rank ``rank``'s rows of them) from step ``start`` on."""
        step = start
        while True:
            yield self.batch_at(step, batch_size, seed, rank, world)
            step += 1
