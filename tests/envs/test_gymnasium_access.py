"""Reaching the tasks through Gymnasium: the module:id form, and the render modes offered."""

import importlib
import importlib.util
import subprocess
import sys

import gymnasium as gym
import pytest


def test_module_id_form_works_in_a_fresh_interpreter():
    code = ("import gymnasium as gym; e = gym.make('vita_bench:vita_bench/PushT-v0', render_pixels=False); "
            "o, _ = e.reset(seed=0); print(e.spec.id, sorted(o)); e.close()")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "vita_bench/PushT-v0 ['agent_pos', 'environment_state']" in out.stdout


@pytest.mark.parametrize("task", ["PushT", "CubeTransfer", "CloseBox", "Can"])
def test_human_rendering_goes_through_gymnasiums_wrapper(task):
    from gymnasium.error import DependencyNotInstalled
    from gymnasium.wrappers import HumanRendering

    env = gym.make(f"vita_bench/{task}-v0", render_pixels=False, render_mode="human")
    try:
        assert isinstance(env, HumanRendering)  # a pygame window over the rgb_array frames
        if importlib.util.find_spec("pygame") is None:
            with pytest.raises(DependencyNotInstalled, match="pygame is not installed"):
                env.reset(seed=0)
    finally:
        env.close()


@pytest.mark.parametrize("entry", ["vita_bench.envs.pusht.env:PushTEnv", "vita_bench.envs.closebox.env:CloseBoxEnv"])
def test_the_env_classes_themselves_refuse_human_mode_in_one_line(entry):
    module, name = entry.split(":")
    cls = getattr(importlib.import_module(module), name)
    with pytest.raises(ValueError, match="render_mode must be None or 'rgb_array'") as exc:
        cls(render_pixels=False, render_mode="human")
    assert "\n" not in str(exc.value)
