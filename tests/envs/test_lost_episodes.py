"""Episodes that are lost end there: an AV-ALOHA object fallen off the table, and physics that blew up.

The AV-ALOHA scene has no floor, so a dropped object falls for ever (and its spinning fall ends in a
diverging integrator). MuJoCo resets the whole simulation when a velocity or acceleration becomes
huge and then steps on from the rest pose, so without the check an episode would silently continue
as another one; the evaluator counts those.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from types import SimpleNamespace  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("mujoco")

from vita_bench.cli.context import print_result  # noqa: E402
from vita_bench.envs.av_aloha.env import FALLEN_Z, PourTestTubeEnv, ThreadNeedleEnv  # noqa: E402
from vita_bench.envs.closebox.env import CloseBoxEnv  # noqa: E402
from vita_bench.envs.mujoco_env import MujocoEnv  # noqa: E402
from vita_bench.envs.mujoco_log import MujocoWarning  # noqa: E402
from vita_bench.evaluation.eval_info import eval_info  # noqa: E402
from vita_bench.evaluation.rollout import run_episodes  # noqa: E402


def _hold(env) -> np.ndarray:
    return np.clip(np.zeros(env.action_space.shape), env.action_space.low, env.action_space.high)


@pytest.mark.parametrize("cls", [ThreadNeedleEnv, CloseBoxEnv])
def test_blown_up_physics_truncates_the_episode(cls):
    env = cls(render_pixels=False)
    try:
        _, info = env.reset(seed=0)
        assert info["physics_unstable"] is False
        *_, terminated, truncated, info = env.step(_hold(env))
        assert (truncated, info["physics_unstable"]) == (False, False)

        env.set_state(env.data.qpos.copy(), np.full(env.model.nv, 1e12))
        with pytest.warns(MujocoWarning, match="QVEL"):
            *_, truncated, info = env.step(_hold(env))
        assert truncated is True and info["physics_unstable"] is True
        assert np.all(np.abs(env.data.qvel) < 1e3)  # MuJoCo did reset the simulation

        _, info = env.reset(seed=0)  # the next episode starts stable
        assert info["physics_unstable"] is False
        *_, truncated, info = env.step(_hold(env))
        assert (truncated, info["physics_unstable"]) == (False, False)
    finally:
        env.close()


@pytest.mark.parametrize("cls, joint", [(ThreadNeedleEnv, "needle_joint"), (PourTestTubeEnv, "ball_joint")])
def test_an_object_fallen_off_the_table_ends_the_episode(cls, joint):
    env = cls(render_pixels=False)
    try:
        _, info = env.reset(seed=0)
        assert info["object_fell"] is False
        *_, terminated, _, info = env.step(_hold(env))
        assert (terminated, info["object_fell"]) == (False, False)
        env.place_body(joint, 0.8, 0.0, FALLEN_Z - 0.05)  # past the table's edge (x 0.61), below it
        env.set_state(env.data.qpos.copy())
        *_, terminated, truncated, info = env.step(_hold(env))
        assert terminated is True and truncated is False
        assert info["object_fell"] is True and info["is_success"] is False
    finally:
        env.close()


def test_rollouts_record_which_episodes_went_unstable(monkeypatch):
    # Stand-in for a blow-up: every episode of seed 11 "goes unstable" after 0.5 s of simulated time.
    unstable_after = property(lambda self: self._np_random_seed == 11 and self.data.time > 0.5)
    monkeypatch.setattr(MujocoEnv, "physics_unstable", unstable_after)
    hold = CloseBoxEnv(render_pixels=False)
    action = _hold(hold)
    hold.close()

    def predict(obs, generators):
        return np.repeat(action[None, None, :], len(generators), axis=0).repeat(4, axis=1)

    result = run_episodes(predict, "CloseBox", "state", 3, seed=10, num_envs=2, vectorization="sync", progress=False)
    assert result.unstable == [False, True, False]
    assert result.lengths[1] < result.lengths[0] == result.lengths[2] == 200


def test_the_count_reaches_the_printout_and_eval_info(capsys):
    row = SimpleNamespace(task="ThreadNeedle", policy="vita", obs_mode="state", run_id="r", seed=0, checkpoint_step=1,
                          success_rate=0.5, episodes=2, success_ci_low=0.1, success_ci_high=0.9, metric_name="",
                          metric_mean=None, mean_episode_length=10.0, rollout_seconds=1.0, row_id="x",
                          protocol_id="p", checkpoint="c", eval_seed=100, device="cpu")
    episodes = [SimpleNamespace(episode=k, seed=100 + k, success=k == 0, length=10, metric_name="", metric=None)
                for k in range(2)]
    result = SimpleNamespace(row=row, episodes=episodes, unstable_episodes=[1])
    print_result(result)
    assert "1 of 2 episodes ended early: MuJoCo found the physics unstable and reset it (seeds 101)" in capsys.readouterr().out
    info = eval_info(result)
    assert info["aggregated"]["n_physics_unstable"] == 1
    assert [e["physics_unstable"] for e in info["per_episode"]] == [False, True]
