"""Fingerprints of the simulated tasks, to check that a refactor changes no behaviour.

For every task it records the reset observations of a few seeds and a short scripted-expert
rollout (observations, rewards, success), plus one rendered frame per family, and stores their
SHA-256 digests in a JSON file.  ``--check FILE`` recomputes them and lists every difference
(exit status 1 when any): a refactor must leave them bit-identical.

    PYTHONPATH=$PWD MUJOCO_GL=egl python scripts/env_fingerprint.py --out fp.json  # before
    PYTHONPATH=$PWD MUJOCO_GL=egl python scripts/env_fingerprint.py --check fp.json  # after
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import vita_bench  # noqa: E402,F401
from vita_bench.envs import get_task, make_expert  # noqa: E402

TASKS = ("CubeTransfer", "ThreadNeedle", "SlotInsertion", "HookPackage", "PourTestTube", "CloseBox", "PushT",
         "Can", "Square")
RENDERED = {"CubeTransfer": (48, 64), "CloseBox": (32, 32), "PushT": (32, 32)}
RESET_SEEDS = (0, 1, 7)


def _digest(h: hashlib._Hash, x) -> None:
    if isinstance(x, dict):
        for k in sorted(x):
            h.update(k.encode())
            _digest(h, x[k])
    else:
        a = np.ascontiguousarray(np.asarray(x))
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())


def _hash(*xs) -> str:
    h = hashlib.sha256()
    for x in xs:
        _digest(h, x)
    return h.hexdigest()


def fingerprint(name: str, steps: int) -> dict[str, str]:
    spec = get_task(name)
    out: dict[str, str] = {}
    env = gym.make(spec.gym_id, render_pixels=False)
    model = getattr(env.unwrapped, "model", None)
    if isinstance(model, mujoco.MjModel):  # the compiled physics model, byte for byte
        buf = np.zeros(mujoco.mj_sizeModel(model), np.uint8)
        mujoco.mj_saveModel(model, None, buf)
        out["model"] = _hash(buf)
    for s in RESET_SEEDS:
        obs, info = env.reset(seed=s)
        out[f"reset{s}"] = _hash(obs, {k: v for k, v in info.items() if np.isscalar(v)})
    expert = make_expert(name, env, seed=3)
    obs, info = env.reset(seed=3)
    expert.reset(obs, info)
    trace, success = [], False
    for _ in range(steps):
        a = expert.act(obs, info)
        obs, r, term, trunc, info = env.step(a)
        success = success or bool(info["is_success"])
        trace.append((a, obs, np.float64(r), np.bool_(term)))
        if term or trunc:
            break
    out["rollout"] = _hash(*[x for t in trace for x in t])
    out["rollout_success"] = str(success)
    env.close()
    if name in RENDERED:
        env = gym.make(spec.gym_id, render_pixels=True, image_size=RENDERED[name])
        obs, _ = env.reset(seed=0)
        out["pixels"] = _hash(obs["pixels"])
        env.close()
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", help="write the fingerprints to this JSON file")
    p.add_argument("--check", help="compare with the fingerprints in this JSON file")
    p.add_argument("--steps", type=int, default=60, help="expert rollout length (default 60)")
    p.add_argument("--tasks", default=",".join(TASKS), help="comma-separated tasks (default all)")
    a = p.parse_args(argv)
    fps = {t: fingerprint(t, a.steps) for t in a.tasks.split(",")}
    if a.out:
        with open(a.out, "w") as f:
            json.dump(fps, f, indent=1, sort_keys=True)
    if a.check:
        with open(a.check) as f:
            ref = json.load(f)
        bad = [f"{t}.{k}" for t in fps for k in fps[t] if ref.get(t, {}).get(k) != fps[t][k]]
        print("identical" if not bad else "DIFFERENT: " + ", ".join(bad))
        return 1 if bad else 0
    print(json.dumps(fps, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
