"""AV-ALOHA simulation speed and scripted-expert success.

Env speed: environment steps per second at the task's 25/3 Hz (3 control ticks x 20 physics
steps per env step), replaying the actions of one recorded expert episode (so the arms and
objects do what they do in demonstrations), once without any camera and once rendering
``zed_cam_left`` at the given size (default 240x320).  Expert: success rate and episodes per
minute over ``--episodes`` seeded episodes, state only, exactly as `vita-bench demos` records them.

    MUJOCO_GL=egl python benchmarks/av_aloha_env_speed.py --episodes 100
    python benchmarks/av_aloha_env_speed.py --tasks CubeTransfer --episodes 0 --cam-steps 60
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
from vita_bench.datasets.demos import expert_trial, recorded_episodes  # noqa: E402
from vita_bench.envs import get_task  # noqa: E402


def expert_actions(name: str, seed: int) -> np.ndarray:
    """The actions of one recorded expert episode (state only)."""
    with recorded_episodes(name, [seed], with_images=False) as results:
        episode, _ = next(results)
    return episode["action"]


def env_speed(name: str, actions: list[np.ndarray], n_steps: int, **kwargs) -> tuple[float, float]:
    """(steps per wall-clock second, steps per CPU second of this process)."""
    env = gym.make(get_task(name).gym_id, **kwargs)
    env.reset(seed=0)
    done, i = 0, 0
    t0, c0 = time.perf_counter(), time.process_time()
    while done < n_steps:
        if i == len(actions):
            env.reset(seed=0)
            i = 0
        _, _, term, trunc, _ = env.step(actions[i])
        i += 1
        done += 1
        if term or trunc:
            env.reset(seed=0)
            i = 0
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    env.close()
    return n_steps / dt, n_steps / dc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["CubeTransfer", "ThreadNeedle"])
    ap.add_argument("--episodes", type=int, default=20, help="expert episodes per task (0: skip)")
    ap.add_argument("--steps", type=int, default=300, help="env steps timed without a camera")
    ap.add_argument("--cam-steps", type=int, default=100, help="env steps timed with the camera")
    ap.add_argument("--image-size", type=int, nargs=2, default=(240, 320), metavar=("H", "W"))
    ap.add_argument("--camera", default="zed_cam_left")
    ap.add_argument("--seed", type=int, default=0, help="first expert seed")
    ap.add_argument("--workers", type=int, default=1, help="expert processes (episodes/min is per run)")
    ap.add_argument("--json", help="write the results here as JSON")
    args = ap.parse_args(argv)

    results = []
    for name in args.tasks:
        spec = get_task(name)
        actions = expert_actions(name, 0)
        row: dict = {"task": name, "fps": spec.fps}
        row["steps_per_s_no_camera"], row["steps_per_cpu_s_no_camera"] = env_speed(
            name, actions, args.steps, render_pixels=False
        )
        row["steps_per_s_camera"], row["steps_per_cpu_s_camera"] = (
            env_speed(
                name, actions, args.cam_steps, render_pixels=True,
                image_size=tuple(args.image_size), cameras=(args.camera,),
            )
            if args.cam_steps > 0 else (None, None)
        )
        row["camera"] = f"{args.camera} {args.image_size[0]}x{args.image_size[1]}"
        if args.episodes > 0:
            trial = expert_trial(name, args.episodes, args.seed, workers=args.workers)
            row.update(
                expert_episodes=trial["episodes"], expert_successes=trial["successes"],
                expert_success_rate=trial["success_rate"], expert_wilson95=tuple(trial["wilson95"]),
                episodes_per_min=trial["episodes_per_min"], mean_episode_steps=trial["mean_length"],
                expert_failed_seeds=trial["failed_seeds"],
            )
        results.append(row)

    print("steps/s: wall clock (per CPU-second of this process in brackets; the latter does not")
    print("depend on other load on the machine)")
    print(f"{'task':14s} {'steps/s no cam':>17s} {'steps/s cam':>17s} {'expert SR':>22s} {'ep/min':>7s}")
    for r in results:
        nocam = f"{r['steps_per_s_no_camera']:.1f} ({r['steps_per_cpu_s_no_camera']:.0f})"
        cam = (f"{r['steps_per_s_camera']:.1f} ({r['steps_per_cpu_s_camera']:.0f})"
               if r["steps_per_s_camera"] else "-")
        if "expert_episodes" in r:
            sr = (f"{r['expert_successes']}/{r['expert_episodes']} "
                  f"[{r['expert_wilson95'][0]:.2f},{r['expert_wilson95'][1]:.2f}]")
            epm = f"{r['episodes_per_min']:.1f}"
        else:
            sr, epm = "-", "-"
        print(f"{r['task']:14s} {nocam:>17s} {cam:>17s} {sr:>22s} {epm:>7s}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
