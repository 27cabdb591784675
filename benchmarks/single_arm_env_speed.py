"""Single-arm tasks (Can, Square, CloseBox): expert success and environment speed.

For each task:
- the scripted expert's success rate over N seeded episodes (state only, no rendering, recorded
  as `vita-bench demos` records them), with a 95% Wilson interval, mean episode length and
  episodes per minute;
- env steps per second without cameras and with the task's default camera (random actions);
- with ``--robosuite-baseline``, the same two numbers for plain robosuite (its own camera
  observables, default render settings) on the same machine, for comparison.

    MUJOCO_GL=egl python benchmarks/single_arm_env_speed.py --episodes 100
    MUJOCO_GL=egl python benchmarks/single_arm_env_speed.py --tasks Can --episodes 10 --robosuite-baseline
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import vita_bench  # noqa: E402,F401
from vita_bench.datasets.demos import expert_trial  # noqa: E402
from vita_bench.envs.registry import get_task  # noqa: E402


def _steps_per_s(env, steps: int, seed: int = 0) -> float:
    env.reset(seed=seed)
    env.action_space.seed(seed)
    env.step(env.action_space.sample())  # warm-up (renderer creation)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def env_speed(task: str, steps: int, image_size: tuple[int, int] | None) -> dict:
    spec = get_task(task)
    size = tuple(image_size) if image_size else spec.image_size
    out = {}
    for label, kwargs in (("no_camera", {"render_pixels": False}), ("camera", {"image_size": size})):
        env = gym.make(spec.gym_id, **kwargs).unwrapped  # no TimeLimit for raw speed
        out[f"steps_per_s_{label}"] = _steps_per_s(env, steps)
        env.close()
    out["image_size"] = list(size)
    return out


def robosuite_baseline(task: str, steps: int, image_size: tuple[int, int]) -> dict:
    """Plain robosuite (default settings, own camera observables) on this machine."""
    from vita_bench.envs.robomimic._robosuite import import_robosuite

    suite = import_robosuite()
    from robosuite.controllers import load_composite_controller_config

    name = {"Can": "PickPlaceCan", "Square": "NutAssemblySquare"}[task]
    out = {}
    for label, cam in (("no_camera", False), ("camera", True)):
        env = suite.make(
            name,
            robots="Panda",
            controller_configs=load_composite_controller_config(controller="BASIC", robot="Panda"),
            has_renderer=False,
            has_offscreen_renderer=cam,
            use_camera_obs=cam,
            camera_names="agentview",
            camera_heights=image_size[0],
            camera_widths=image_size[1],
            control_freq=20,
            ignore_done=True,
        )
        env.reset()
        rng = np.random.default_rng(0)
        env.step(rng.uniform(-1, 1, 7))
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(rng.uniform(-1, 1, 7))
        out[f"steps_per_s_{label}"] = steps / (time.perf_counter() - t0)
        env.close()
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", nargs="+", default=["Can", "Square", "CloseBox"])
    p.add_argument("--episodes", type=int, default=100, help="expert episodes per task (0: skip)")
    p.add_argument("--speed-steps", type=int, default=200, help="env steps per speed measurement")
    p.add_argument("--image-size", type=int, nargs=2, default=None, help="H W (default: the task's)")
    p.add_argument("--robosuite-baseline", action="store_true")
    p.add_argument("--workers", type=int, default=1, help="expert processes (episodes/min is per run)")
    p.add_argument("--json", default=None, help="write the results here")
    args = p.parse_args()

    results = {}
    for task in args.tasks:
        r: dict = {}
        if args.episodes > 0:
            r["expert"] = expert_trial(task, args.episodes, workers=args.workers)
            e = r["expert"]
            print(
                f"{task:9s} expert {e['successes']}/{e['episodes']} = {e['success_rate']:.0%} "
                f"(95% CI {e['wilson95'][0]:.2f}-{e['wilson95'][1]:.2f}), mean length "
                f"{e['mean_length']:.0f} steps, {e['episodes_per_min']:.1f} episodes/min"
                + (f", failed seeds {e['failed_seeds']}" if e["failed_seeds"] else ""),
                flush=True,
            )
        if args.speed_steps > 0:
            r["speed"] = env_speed(task, args.speed_steps, args.image_size)
            s = r["speed"]
            print(
                f"{task:9s} vita-bench env: {s['steps_per_s_no_camera']:.0f} steps/s without camera, "
                f"{s['steps_per_s_camera']:.1f} with {s['image_size'][0]}x{s['image_size'][1]} camera",
                flush=True,
            )
            if args.robosuite_baseline and task in ("Can", "Square"):
                b = robosuite_baseline(task, args.speed_steps, tuple(s["image_size"]))
                r["robosuite_baseline"] = b
                print(
                    f"{task:9s} plain robosuite: {b['steps_per_s_no_camera']:.0f} steps/s without "
                    f"camera, {b['steps_per_s_camera']:.1f} with camera -> camera speed-up "
                    f"{s['steps_per_s_camera'] / b['steps_per_s_camera']:.2f}x",
                    flush=True,
                )
        results[task] = r
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
