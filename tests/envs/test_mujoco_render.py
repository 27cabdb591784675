"""Process-level rendering hazards (see vita_bench/envs/mujoco_render.py), each in a fresh process."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

RENDER_THEN_MEASURE = """
import gymnasium as gym, torch, vita_bench
from vita_bench.evaluation.efficiency import peak_memory_bytes
env = gym.make("vita_bench/{task}-v0", image_size=(48, 64))
obs, _ = env.reset(seed=0)
assert obs["pixels"][next(iter(obs["pixels"]))].std() > 0
net = torch.nn.Linear(4, 4)
print("peak", peak_memory_bytes(lambda: net(torch.zeros(2, 4)), torch.device("cpu")))
{close}
"""


RENDER_THEN_START_WORKERS = """
import gymnasium as gym, vita_bench
from vita_bench.datasets.demos import recorded_episodes
from vita_bench.evaluation.rollout import make_vector_env
env = gym.make("vita_bench/CubeTransfer-v0", image_size=(48, 64))
env.reset(seed=0)
with recorded_episodes("CubeTransfer", [0, 1], with_images=True, workers=2) as episodes:
    print("demo images", [episode["img"].shape[1:] for episode, _ in episodes])
envs = make_vector_env("CubeTransfer", 2, render_pixels=True, vectorization="async")
obs, _ = envs.reset(seed=0)
print("vector images", obs["pixels"]["zed_cam_left"].shape)
envs.close()
"""


def _run(code: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("task", ["CubeTransfer", "CloseBox"])
def test_memory_measurement_after_rendering(task):
    # torch loads triton lazily on the first forward under a dispatch mode; after Mesa's EGL
    # context that used to segfault the process
    out = _run(RENDER_THEN_MEASURE.format(task=task, close="env.close()"))
    assert out.returncode == 0, out.stderr[-2000:]
    assert "peak" in out.stdout


def test_unclosed_renderer_exits_cleanly():
    out = _run(RENDER_THEN_MEASURE.format(task="CubeTransfer", close=""))
    assert out.returncode == 0, out.stderr[-2000:]
    assert "EGLError" not in out.stderr


def test_workers_start_after_the_caller_rendered():
    # a worker forked from a process holding an EGL context used to hang in its first renderer
    try:
        out = _run(RENDER_THEN_START_WORKERS, timeout=240)
    except subprocess.TimeoutExpired:
        pytest.fail("environment workers hung after the calling process had rendered")
    assert out.returncode == 0, out.stderr[-2000:]
    assert "demo images [(240, 320, 3), (240, 320, 3)]" in out.stdout
    assert "vector images (2, 240, 320, 3)" in out.stdout
