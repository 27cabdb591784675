"""Every environment refuses a NaN/inf or wrongly shaped action or state, and MuJoCo's warnings
become Python warnings instead of a MUJOCO_LOG.TXT in the working directory.

One environment per task is built per module (state only); a refused input must leave the
episode exactly as it was, so that the next valid step gives the same result as without it.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import importlib.util  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import textwrap  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gymnasium import spaces  # noqa: E402

import vita_bench  # noqa: E402,F401
from vita_bench.envs.registry import get_task  # noqa: E402
from vita_bench.envs.validation import check_action, check_scalar, check_vector  # noqa: E402

pytestmark = pytest.mark.xdist_group("env_input_checks")  # one worker builds each task's env once (envs_by_name)

AV_ALOHA = ["CubeTransfer", "ThreadNeedle", "SlotInsertion", "HookPackage", "PourTestTube"]
TASKS = ["PushT", *AV_ALOHA, "Can", "CloseBox"]
MUJOCO_TASKS = ["CubeTransfer", "Can", "CloseBox"]
_NEEDS = {"Can": "robosuite", "CloseBox": "gymnasium_robotics"}


def _make(name: str) -> gym.Env:
    if name in _NEEDS and importlib.util.find_spec(_NEEDS[name]) is None:
        pytest.skip(f"{name} needs {_NEEDS[name]}")
    return gym.make(get_task(name).gym_id, render_pixels=False)


@pytest.fixture(scope="module")
def envs_by_name():
    """``name -> env``: each task's environment, built on first use, once per module."""
    built: dict[str, gym.Env] = {}

    def get(name: str) -> gym.Env:
        if name not in built:
            built[name] = _make(name)
        return built[name]

    yield get
    for env in built.values():
        env.close()


@pytest.fixture(params=TASKS)
def task_env(request, envs_by_name):
    return request.param, envs_by_name(request.param)


def _valid_action(env: gym.Env) -> np.ndarray:
    space = env.action_space
    return ((space.low.astype(np.float64) + space.high) / 2).astype(np.float32)


def _with(action: np.ndarray, index: int, value: float) -> np.ndarray:
    a = action.copy()
    a[index] = value
    return a


def _bad_actions(name: str, valid: np.ndarray) -> list[tuple[object, str]]:
    """(action, expected message regex) pairs, each of which must be refused."""
    d = valid.shape[0]
    shape = rf"{name} action must have shape \({d},\), got "
    bad: list[tuple[object, str]] = [
        (_with(valid, 0, np.nan), rf"{name} action contains NaN or inf at indices \[0\]"),
        (_with(valid, d - 1, np.inf), rf"{name} action contains NaN or inf at indices \[{d - 1}\]"),
        (_with(_with(valid, 0, -np.inf), 1, np.nan), r"at indices \[0, 1\]"),
        ([float("nan")] * d, r"NaN or inf"),
        (np.concatenate([valid, [0.0]]), shape + rf"\({d + 1},\)"),
        (valid[:-1], shape + rf"\({d - 1},\)"),
        (valid.reshape(d, 1), shape + rf"\({d}, 1\)"),
        (valid.reshape(1, d), shape + rf"\(1, {d}\)"),
        (np.float32(1.0), shape + r"\(\)"),
        (["a"] * d, "numeric"),
        (None, "numeric"),
    ]
    if name in AV_ALOHA:  # 3 x 7 = 21 values used to be reshaped into one action
        bad.append((valid.reshape(3, 7), shape + r"\(3, 7\)"))
    return bad


def _obs_arrays(obs: dict) -> tuple[np.ndarray, np.ndarray]:
    return obs["agent_pos"], obs["environment_state"]


# -- the shared checks ---------------------------------------------------------------------------
def test_check_action_contract():
    box = spaces.Box(-1.0, 1.0, (3,), np.float32)
    out = check_action([0.1, 0.2, 5.0], box, "Demo")
    assert out.dtype == np.float32 and out.shape == (3,)
    np.testing.assert_array_equal(out, np.float32([0.1, 0.2, 5.0]))  # not clipped
    exact = np.array([0.1, 0.2, 0.3])
    out64 = check_action(exact, box, "Demo", dtype=np.float64)
    assert out64.dtype == np.float64 and np.array_equal(out64, exact)  # not rounded to float32
    assert check_action(np.array([1, 2, 3]), box, "Demo", dtype=np.float64).dtype == np.float64
    with pytest.raises(ValueError, match=r"^Demo action must have shape \(3,\), got \(4,\)$"):
        check_action([0.0] * 4, box, "Demo")
    with pytest.raises(ValueError, match=r"^Demo action contains NaN or inf at indices \[1, 2\]$"):
        check_action([0.0, np.nan, -np.inf], box, "Demo")
    with pytest.raises(ValueError, match="numeric"):
        check_action([[0.0], [0.0, 1.0], 2.0], box, "Demo")  # ragged
    with pytest.raises(ValueError, match="numeric"):
        check_action(np.zeros(3, complex), box, "Demo")


def test_check_vector_and_scalar_contract():
    state32 = np.float32([1.5, 2.5])
    assert check_vector(state32, 2, "state", "Demo").dtype == np.float64
    assert check_vector(state32, 2, "state", "Demo", dtype=None) is state32  # own dtype kept
    assert check_vector([1, 2], 2, "state", "Demo", dtype=None).dtype == np.float64
    with pytest.raises(ValueError, match=r"^Demo reset_to_state must have shape \(5,\), got \(6,\)$"):
        check_vector(np.zeros(6), 5, "reset_to_state", "Demo")
    with pytest.raises(ValueError, match=r"^Demo state contains NaN or inf at indices \[0\]$"):
        check_vector([np.inf, 0.0], 2, "state", "Demo")
    assert check_scalar(np.float32(0.25), "lid angle", "Demo") == 0.25
    with pytest.raises(ValueError, match="must be finite"):
        check_scalar(float("nan"), "lid angle", "Demo")
    with pytest.raises(ValueError, match="single number"):
        check_scalar([0.1, 0.2], "lid angle", "Demo")


# -- step: every task ------------------------------------------------------------------------
def test_bad_actions_are_refused_and_leave_the_episode_unchanged(task_env):
    name, env = task_env
    valid = _valid_action(env)
    assert env.action_space.contains(valid)

    env.reset(seed=0)
    expected = [_obs_arrays(env.step(valid)[0]) for _ in range(2)]

    env.reset(seed=0)
    for action, message in _bad_actions(name, valid):
        with pytest.raises(ValueError, match=message):
            env.step(action)
    got = [_obs_arrays(env.step(valid)[0])]
    for action, _ in _bad_actions(name, valid)[:3]:  # refused mid-episode too
        with pytest.raises(ValueError):
            env.step(action)
    got.append(_obs_arrays(env.step(list(valid))[0]))  # a list of the right length is fine

    for (pos, state), (pos_ref, state_ref) in zip(got, expected):
        assert np.isfinite(pos).all() and np.isfinite(state).all()
        np.testing.assert_array_equal(pos, pos_ref)
        np.testing.assert_array_equal(state, state_ref)


# -- state-setting entry points --------------------------------------------------------------
def test_pusht_reset_to_state_is_checked(envs_by_name):
    env = envs_by_name("PushT")
    good = [100.0, 400.0, 300.0, 250.0, 0.5]
    bad = [
        ([np.nan, 400.0, 300.0, 250.0, 0.5], r"PushT reset_to_state contains NaN or inf at indices \[0\]"),
        ([100.0, 400.0, 300.0, 250.0, np.inf], r"at indices \[4\]"),
        ([*good, 0.0], r"PushT reset_to_state must have shape \(5,\), got \(6,\)"),
        (good[:4], r"got \(4,\)"),
        (np.reshape(good, (5, 1)), r"got \(5, 1\)"),
        (["x"] * 5, "numeric"),
    ]
    env.reset(seed=0)
    for state, message in bad:
        with pytest.raises(ValueError, match=message):
            env.reset(options={"reset_to_state": state})
    obs, _, _, _, info = env.step(_valid_action(env))  # the episode in progress is intact
    assert np.isfinite(info["state"]).all() and np.isfinite(obs["environment_state"]).all()
    _, info = env.reset(options={"reset_to_state": good})
    np.testing.assert_allclose(info["state"], good, rtol=0, atol=1e-4)


@pytest.mark.parametrize("name", [*AV_ALOHA, "CloseBox"])
def test_mujoco_set_state_is_checked(name, envs_by_name):
    env = envs_by_name(name)
    env.reset(seed=0)
    u = env.unwrapped
    nq, nv = u.model.nq, u.model.nv
    qpos = u.data.qpos.copy()
    with pytest.raises(ValueError, match=rf"{name} qpos contains NaN or inf at indices \[3\]"):
        u.set_state(_with(qpos, 3, np.nan))
    with pytest.raises(ValueError, match=rf"{name} qpos must have shape \({nq},\), got \({nq - 1},\)"):
        u.set_state(qpos[:-1])
    with pytest.raises(ValueError, match=rf"{name} qvel must have shape \({nv},\), got \({nv + 1},\)"):
        u.set_state(qpos, np.zeros(nv + 1))
    with pytest.raises(ValueError, match=rf"{name} qvel contains NaN or inf at indices \[0\]"):
        u.set_state(qpos, _with(np.zeros(nv), 0, np.inf))
    if name in AV_ALOHA:
        with pytest.raises(ValueError, match="position contains NaN or inf"):
            u.place_body(u.task.object_joints[0], np.nan, 0.0)
    np.testing.assert_array_equal(u.data.qpos, qpos)  # nothing was written
    xpos = u.data.xpos.copy()
    moved = qpos.copy()
    moved[0] += 0.1  # the first arm's first joint
    u.set_state(moved.astype(np.float32))  # valid: accepted, and the kinematics follow
    np.testing.assert_array_equal(u.data.qpos, moved.astype(np.float32))
    assert np.abs(u.data.xpos - xpos).max() > 0.01
    assert np.isfinite(env.step(_valid_action(env))[0]["agent_pos"]).all()


def test_closebox_set_lid_angle_is_checked(envs_by_name):
    env = envs_by_name("CloseBox")
    env.reset(seed=0)
    u = env.unwrapped
    angle = u.lid_angle
    refused = ((np.nan, "must be finite"), (np.inf, "must be finite"), ([0.1, 0.2], "must be a single number"))
    for value, message in refused:
        with pytest.raises(ValueError, match=rf"CloseBox lid angle {message}"):
            u.set_lid_angle(value)
    assert u.lid_angle == angle
    u.set_lid_angle(np.float32(1.0))
    assert u.lid_angle == 1.0


# -- MuJoCo warnings -------------------------------------------------------------------------
def _raw_model_data(env: gym.Env):
    u = env.unwrapped
    if hasattr(u, "_model"):  # robosuite tasks: the raw MjModel / MjData under robosuite's wrappers
        return u._model, u._data
    return u.model, u.data


@pytest.mark.parametrize("name", MUJOCO_TASKS)
def test_mujoco_warning_is_a_python_warning_and_writes_no_log(name, envs_by_name, tmp_path, monkeypatch):
    import mujoco

    from vita_bench.envs.mujoco_log import MujocoWarning

    env = envs_by_name(name)
    env.reset(seed=0)
    monkeypatch.chdir(tmp_path)
    model, data = _raw_model_data(env)
    data.ctrl[0] = np.nan  # what a NaN action used to reach: MuJoCo's BADCTRL warning
    with pytest.warns(MujocoWarning, match=r"MuJoCo: Nan, Inf or huge value in CTRL"):
        mujoco.mj_step(model, data)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert list(tmp_path.iterdir()) == []
    env.reset(seed=0)


def test_a_handler_of_the_program_is_kept():
    import mujoco

    from vita_bench.envs import mujoco_log

    before = mujoco.get_mju_user_warning()
    def own_handler(message: str) -> None:
        pass

    try:
        mujoco.set_mju_user_warning(own_handler)
        assert mujoco_log.route_mujoco_warnings() is False
        assert mujoco.get_mju_user_warning() is own_handler
        mujoco.set_mju_user_warning(None)
        assert mujoco_log.route_mujoco_warnings() is True
        assert mujoco_log.route_mujoco_warnings() is True  # idempotent
        assert mujoco.get_mju_user_warning() is mujoco_log._warn
    finally:
        mujoco.set_mju_user_warning(before)


FRESH_PROCESS = textwrap.dedent(
    """
    import importlib, sys
    import mujoco
    from vita_bench.envs import mujoco_log
    for module in ("vita_bench.envs.av_aloha.env", "vita_bench.envs.robomimic.env",
                   "vita_bench.envs.closebox.env"):
        assert module not in sys.modules, module
        mujoco.set_mju_user_warning(None)
        importlib.import_module(module)
        assert mujoco.get_mju_user_warning() is mujoco_log._warn, module
    import gymnasium as gym, numpy as np, vita_bench
    env = gym.make("vita_bench/CubeTransfer-v0", render_pixels=False)
    env.reset(seed=0)
    u = env.unwrapped
    u.data.ctrl[:] = np.nan
    mujoco.mj_step(u.model, u.data)
    print("stepped")
    """
)


def test_fresh_process_writes_no_mujoco_log(tmp_path):
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONWARNINGS": "default"}
    out = subprocess.run(
        [sys.executable, "-c", FRESH_PROCESS], cwd=tmp_path, env=env, capture_output=True, text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "stepped" in out.stdout
    assert "WARNING: Nan" not in out.stdout  # MuJoCo's own handler did not run
    assert "MujocoWarning: MuJoCo: Nan, Inf or huge value in CTRL" in out.stderr
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
