"""benchmarks/expert_noise.py: the execution error is seeded per episode and stays in the action space."""

import importlib.util
from pathlib import Path

import numpy as np

from vita_bench.datasets.demos import record_episode
from vita_bench.envs import make_env, make_expert

_SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "expert_noise.py"
_spec = importlib.util.spec_from_file_location("expert_noise", _SCRIPT)
expert_noise = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(expert_noise)


def _episode(sigma: float, hold: int, seed: int = 3) -> dict:
    env = expert_noise.ExecutionError(make_env("PushT", render_pixels=False), sigma, hold)
    episode, _ = record_episode(env, make_expert("PushT", env), seed, None, ("state",))
    env.close()
    return episode


def test_no_error_records_the_clean_expert_and_an_error_is_a_function_of_the_seed():
    env = make_env("PushT", render_pixels=False)
    clean, _ = record_episode(env, make_expert("PushT", env), 3, None, ("state",))
    assert np.array_equal(_episode(0.0, 1)["action"], clean["action"])
    noisy = _episode(10.0, 8)
    assert np.array_equal(noisy["action"], _episode(10.0, 8)["action"])  # reproducible
    n = min(len(noisy["action"]), len(clean["action"]))
    assert not np.allclose(noisy["agent_pos"][:n], clean["agent_pos"][:n])  # the error moved the agent


def test_the_executed_action_is_perturbed_within_the_action_space():
    env = expert_noise.ExecutionError(make_env("PushT", render_pixels=False), 10.0, 1)
    env.reset(seed=0)
    action = np.array([256.0, 256.0], dtype=np.float32)
    executed = env.action(action)
    assert executed.shape == action.shape and not np.allclose(executed, action)
    assert np.all((executed >= env.action_space.low) & (executed <= env.action_space.high))
