"""vita_bench.load_policy: a checkpoint acting on raw observations with its action queue, SB3-style."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

import vita_bench
from vita_bench.envs import make_env
from vita_bench.wrappers import make_sb3_env


def test_queue_executes_each_chunk_for_n_action_steps(vita_checkpoint):
    policy = vita_bench.load_policy(vita_checkpoint)
    calls = []
    predict = policy.runner.predict_actions
    policy.runner.predict_actions = lambda obs: calls.append(len(obs["state"])) or predict(obs)
    env = make_env("PushT", render_pixels=False)
    obs, _ = env.reset(seed=0)
    steps = policy.runner.spec.n_action_steps
    for _ in range(steps + 1):
        action, state = policy.predict(obs)
        assert action.shape == (2,) and state is None
        obs, *_ = env.step(action)
    assert calls == [1, 1]  # one chunk per n_action_steps actions
    policy.predict(obs, episode_start=np.array([True]))  # a new episode drops the rest of the chunk
    assert calls == [1, 1, 1]
    # the state vector of make_sb3_env's state view is accepted too (its actions stay in task units)
    vector, _ = make_sb3_env("PushT", "state").reset(seed=0)
    assert policy.predict(vector)[0].shape == (2,)


def test_sb3_evaluate_policy_runs_a_vita_checkpoint(vita_checkpoint):
    policy = vita_bench.load_policy(vita_checkpoint)
    env = Monitor(make_env("PushT", render_pixels=False, max_episode_steps=40))
    rewards, lengths = evaluate_policy(policy, env, n_eval_episodes=2, return_episode_rewards=True)
    assert lengths == [40, 40] and all(0.0 <= r <= 40.0 for r in rewards)


def test_bad_observations_are_one_error_naming_what_predict_expects(vita_checkpoint):
    """predict(None), a missing key, a wrong-shaped or non-finite observation: one UsageError that names
    the observation and the expected keys and shapes (not the policy, not a raw torch or TypeError)."""
    import re

    import pytest

    from vita_bench.errors import PluginError, UsageError

    policy = vita_bench.load_policy(vita_checkpoint)
    obs, _ = make_env("PushT", render_pixels=False).reset(seed=0)
    expected = "'agent_pos' (2,) and 'environment_state' (16,), or the state vector (18,)"
    for bad in (None, {}, {"agent_pos": obs["agent_pos"]}, {**obs, "agent_pos": np.zeros(3)},
                {**obs, "agent_pos": "xy"}, np.zeros(5), [[1, 2], [3]]):
        with pytest.raises(UsageError, match="predict expects a dict with " + re.escape(expected)) as err:
            policy.predict(bad)
        assert not isinstance(err.value, PluginError)
    for key in ("agent_pos", "environment_state"):
        nan = {**obs, key: np.full_like(obs[key], np.nan)}
        with pytest.raises(UsageError, match=r"the observation is non-finite \(NaN or inf\)") as err:
            policy.predict(nan)
        assert not isinstance(err.value, PluginError)
    assert policy.predict(obs)[0].shape == (2,)  # a good observation still acts
