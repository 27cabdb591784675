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


def _run(code: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)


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
