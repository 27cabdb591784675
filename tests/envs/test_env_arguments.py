"""Environment constructor arguments and ``reset`` options: refused in one ValueError/TypeError naming
what is valid, never a ZeroDivisionError, a NumPy or cv2 error deep in the renderer, or silently ignored.

Covers AV-ALOHA ``fps`` (0, NaN, negative, above the controller's rate), ``image_size`` / ``render_size``
that are not two whole numbers >= 1, ``reset(options=...)`` that is not a dict or holds unknown keys (in
every family), and a PushT ``reset_to_state`` outside the walls.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import importlib.util  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import vita_bench  # noqa: E402,F401
from vita_bench.envs.registry import get_task  # noqa: E402
from vita_bench.envs.validation import check_image_size, check_rate, check_reset_options  # noqa: E402

_NEEDS = {"Can": "robosuite", "CloseBox": "gymnasium_robotics"}
FAMILIES = ["PushT", "CubeTransfer", "Can", "CloseBox"]


def _make(name: str, **kwargs) -> gym.Env:
    if name in _NEEDS and importlib.util.find_spec(_NEEDS[name]) is None:
        pytest.skip(f"{name} needs {_NEEDS[name]}")
    return gym.make(get_task(name).gym_id, **kwargs)


@pytest.mark.parametrize("fps", [0, 0.0, float("nan"), float("inf"), -3, 26.0, "8", True])
def test_av_aloha_fps_must_be_a_rate_the_controller_can_run(fps):
    with pytest.raises(ValueError, match=r"CubeTransfer fps must be a number of Hz in \(0, 25\]"):
        _make("CubeTransfer", render_pixels=False, fps=fps)


@pytest.mark.parametrize("name", FAMILIES)
@pytest.mark.parametrize("size", [(-5, 10), (0, 0), (64,), (64.5, 64), "96x96", (np.nan, 4)])
def test_image_size_must_be_two_whole_numbers(name, size):
    with pytest.raises(ValueError, match="image_size must be \\(height, width\\), two whole numbers >= 1"):
        _make(name, image_size=size)


def test_pusht_render_size_is_checked_too():
    with pytest.raises(ValueError, match="render_size must be"):
        _make("PushT", render_size=(0, 256))


@pytest.fixture(scope="module")
def envs():
    built = {}
    yield built
    for env in built.values():
        env.close()


@pytest.mark.parametrize("name", FAMILIES)
def test_reset_options_are_refused_unless_understood(name, envs):
    env = envs.get(name) or envs.setdefault(name, _make(name, render_pixels=False))
    with pytest.raises(TypeError, match="reset options must be a dict or None, got str 'bad'; valid keys"):
        env.reset(seed=0, options="bad")
    with pytest.raises(ValueError, match="unknown option\\(s\\) 'resett_to_state'; valid keys"):
        env.reset(seed=0, options={"resett_to_state": [1, 2, 3, 4, 5]})
    first, _ = env.reset(seed=0, options=None)
    again, _ = env.reset(seed=0, options={})  # no options, said either way
    np.testing.assert_array_equal(first["agent_pos"], again["agent_pos"])


def test_pusht_lists_its_options_and_refuses_a_state_outside_the_walls(envs):
    env = envs.get("PushT") or envs.setdefault("PushT", _make("PushT", render_pixels=False))
    with pytest.raises(ValueError, match="valid keys: reset_to_state .*legacy"):
        env.reset(options={"nope": 1})
    for state in ([1e6, 100, 200, 200, 0], [100, 100, -400, 200, 0], [100, 600, 200, 200, 0]):
        with pytest.raises(ValueError, match=r"positions in \[0, 512\] \(inside the walls\)"):
            env.reset(options={"reset_to_state": state})
    _, info = env.reset(options={"reset_to_state": [100, 100, 200, 200, 0.5]})
    np.testing.assert_allclose(info["state"], [100, 100, 200, 200, 0.5], atol=1e-4)


def test_the_checks_return_what_they_accept():
    assert check_image_size((96.0, np.int64(128)), "T") == (96, 128)
    assert check_rate(np.float32(10), "fps", "T", 25) == 10.0
    assert check_reset_options(None, {}, "T") == {}
    assert check_reset_options({"a": 1}, {"a": "does a"}, "T") == {"a": 1}
