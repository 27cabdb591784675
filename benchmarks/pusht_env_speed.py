"""Speed of ``vita_bench/PushT-v0`` and of its scripted expert.

Prints env steps/s with random actions for state observations (``render_pixels=False``) and for
96x96 pixel observations, then the expert's success rate and episodes/minute.

    python benchmarks/pusht_env_speed.py [--steps 5000] [--expert-episodes 100] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym

import vita_bench  # noqa: F401  (registers the tasks)
from vita_bench.datasets.demos import expert_trial
from vita_bench.envs.pusht.expert import planning_tables

ENV_ID = "vita_bench/PushT-v0"


def env_steps_per_second(render_pixels: bool, steps: int, seed: int) -> tuple[float, float]:
    """Steps per wall-clock second and per CPU second (the latter is what a shared machine
    does not distort), random actions drawn beforehand, resetting whenever an episode ends."""
    env = gym.make(ENV_ID, render_pixels=render_pixels)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    wall, cpu = time.perf_counter(), time.process_time()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    env.close()
    return steps / wall, steps / cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="env steps per observation mode")
    parser.add_argument("--expert-episodes", type=int, default=100)
    parser.add_argument("--expert-pixels", action="store_true", help="expert with 96x96 images")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    for label, pixels in (("state obs", False), ("96x96 pixel obs", True)):
        wall, cpu = env_steps_per_second(pixels, args.steps, args.seed)
        print(
            f"{label:>16}: {wall:8.0f} steps/s  ({cpu:.0f} per CPU-second; "
            f"{args.steps} random-action steps)"
        )
    if args.expert_episodes > 0:
        n = args.expert_episodes
        planning_tables()  # built once per process; not part of the per-episode cost
        trial = expert_trial("PushT", n, args.seed, with_images=args.expert_pixels)
        obs = "pixels" if args.expert_pixels else "state"
        print(
            f"{'expert':>16}: success {trial['successes']}/{n} ({100.0 * trial['success_rate']:.1f}%), "
            f"mean length {trial['mean_length']:.0f} steps, {trial['episodes_per_min']:.0f} episodes/min "
            f"({obs} obs, seeds {args.seed}..{args.seed + n - 1})"
        )


if __name__ == "__main__":
    main()
