"""How a task's scripted expert copes with errors in the actions it commands, and (``--save``) demos
recorded under such errors (DART, Laskey et al. 2017: the executed action is perturbed, the
expert's own action is the label).

A learned policy executes the expert's actions with an error; the expert's success and episode
length under a similar error say how much correcting its demos show. The error is Gaussian, in
the task's action units (PushT: workspace pixels), drawn anew every ``--hold`` steps (``--hold 8``:
one error per executed chunk of 8 actions, as a chunked policy's errors are correlated). Episode
``k`` is ``reset(seed=seed + k)`` with the expert reseeded from the same number and the error drawn
from a stream of its own, so every figure is a function of its seeds.

    python benchmarks/expert_noise.py --task PushT --sigma 0,5,10 --hold 1,8 --episodes 40
    python benchmarks/expert_noise.py --task PushT --sigma 10 --hold 1 --episodes 1000 \\
        --save data/PushT/demos-1000ep-dart10.zarr    # then: vita-bench eval --demos-path ...

Prints one line per (sigma, hold): successes, the mean episode length and the episodes per
minute. ``--save`` takes exactly one (sigma, hold) and keeps the first ``--episodes`` successful
episodes.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np


class ExecutionError(gym.ActionWrapper):
    """Adds a held Gaussian error to every action the environment executes."""

    def __init__(self, env: gym.Env, sigma: float, hold: int):
        super().__init__(env)
        self.sigma, self.hold = sigma, hold
        self.low, self.high = env.action_space.low, env.action_space.high
        self._rng, self._t, self._error = np.random.default_rng(0), 0, np.zeros(self.low.shape)

    def reset(self, *, seed=None, options=None):
        # a stream apart from the layout's and the expert's (their spawn keys are () and (1,))
        self._rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2,)))
        self._t = 0
        return self.env.reset(seed=seed, options=options)

    def action(self, action):
        if self._t % self.hold == 0:
            self._error = self._rng.normal(0.0, self.sigma, self.low.shape)
        self._t += 1
        return np.clip(action + self._error, self.low, self.high).astype(np.float32)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="PushT")
    p.add_argument("--sigma", default="0,5,10", help="error std in action units, comma-separated")
    p.add_argument("--hold", default="1,8", help="steps each error is held, comma-separated")
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--save", default=None, metavar="STORE", help="record the successful episodes into this store")
    args = p.parse_args()

    from vita_bench.datasets.demos import record_episode
    from vita_bench.datasets.normalization import compute_stats
    from vita_bench.datasets.store import LOWDIM_KEYS, EpisodeStore
    from vita_bench.envs import get_task, make_env, make_expert

    spec = get_task(args.task)
    grid = [(float(s), int(h)) for s in args.sigma.split(",") for h in args.hold.split(",")]
    if args.save and len(grid) != 1:
        p.error("--save records one setting: give one --sigma and one --hold")
    for sigma, hold in grid:
        env = ExecutionError(make_env(spec.name, render_pixels=False), sigma, hold)
        expert = make_expert(spec.name, env)
        kept, lengths, attempts, t0 = [], [], 0, time.perf_counter()
        while (len(kept) if args.save else attempts) < args.episodes:
            episode, success = record_episode(env, expert, args.seed + attempts, None, spec.store_info_keys)
            attempts += 1
            lengths.append(len(episode["action"]))
            if success:
                kept.append(episode)
        minutes = (time.perf_counter() - t0) / 60
        print(f"{spec.name} sigma {sigma:g} hold {hold}: success {len(kept)}/{attempts}, mean length "
              f"{np.mean(lengths):.0f} steps, {attempts / minutes:.0f} episodes/min", flush=True)
        env.close()
    if args.save:
        store = EpisodeStore.from_episodes(kept)
        store.attrs.update(task=spec.name, seed=args.seed, attempts=attempts, camera=None, extra_cameras=[],
                           execution_error={"sigma": sigma, "hold": hold},
                           expert_success_rate=len(kept) / attempts, stats=compute_stats(store.data, LOWDIM_KEYS))
        print(f"wrote {len(kept)} episodes to {store.save(args.save)}")


if __name__ == "__main__":
    main()
