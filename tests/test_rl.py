"""`vita-bench rl`: SB3 trains on a task's reward, saves the run layout, and the evaluator writes its row."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from helpers.cli import one_error_line

from vita_bench.cli import main
from vita_bench.envs import get_task
from vita_bench.envs.dense_rewards import SuccessHold
from vita_bench.errors import UsageError
from vita_bench.rl.hyperparams import resolve
from vita_bench.rl.train import plan_rl
from vita_bench.training.checkpoint import Checkpoint

QUICK = ["--episodes", "1", "--envs", "1", "--vectorization", "sync", "--quiet"]
TINY_PPO = ["--set", "n_envs=2", "--set", "n_steps=64", "--set", "batch_size=64", "--set", "n_epochs=1",
            "--set", "policy_kwargs={net_arch: [16], activation_fn: tanh}"]


def test_ppo_on_state_and_pixels_trains_saves_and_gets_a_row(workdir, capsys):
    assert main(["rl", "--algo", "ppo", "--task", "PushT", *TINY_PPO, "--set", "n_timesteps=256", *QUICK]) == 0
    assert main(["rl", "--algo", "ppo", "--task", "PushT", "--obs", "image", *TINY_PPO, "--set", "n_timesteps=128",
                 *QUICK]) == 0
    assert capsys.readouterr().out.count("latency per chunk (batch 1, cpu)") == 2  # as eval prints it
    # seed 42 by default, as every command
    state_dir, image_dir = (next(workdir.glob(f"runs/PushT/sb3-ppo-{obs}-seed42-*")) for obs in ("state", "image"))
    for directory in (state_dir, image_dir):
        assert {p.name for p in directory.iterdir()} >= {"model.zip", "vecnormalize.pkl", "progress.csv", "last.pt"}
    ckpt = Checkpoint.load(state_dir / "last.pt")
    assert ckpt.run.rl.source == "trained" and ckpt.run.steps == 256 and ckpt.step >= 256
    assert ckpt.config["net_arch"] == "[16]" and ckpt.config["activation"] == "tanh"
    rows = pd.read_csv(workdir / "results" / "results.csv")
    assert rows.origin.tolist() == ["ppo-trained"] * 2 and rows.obs_mode.tolist() == ["state", "image"]
    assert rows.run_id.tolist() == [ckpt.run.run_id, Checkpoint.load(image_dir / "last.pt").run.run_id]
    capsys.readouterr()
    # the same flags name the same run: found complete, evaluated again, not retrained
    assert main(["rl", "--algo", "ppo", "--task", "PushT", *TINY_PPO, "--set", "n_timesteps=256", *QUICK]) == 0
    assert "training it for" not in capsys.readouterr().out


def test_hyperparameters_come_from_the_yaml_and_set_changes_the_run():
    base = plan_rl("PushT", "sac", "state", 0)
    assert base.hyperparameters.values["buffer_size"] == 300000 and base.spec.steps == 300000
    assert plan_rl("PushT", "sac", "state", 0, {"n_timesteps": "2e5"}).spec == \
        plan_rl("PushT", "sac", "state", 0, {"n_timesteps": "200000"}).spec
    changed = plan_rl("PushT", "sac", "state", 0, {"gamma": "0.98"})
    assert changed.spec.run_id != base.spec.run_id and changed.spec.rl.hyperparameters != base.spec.rl.hyperparameters
    assert resolve("ppo", "CloseBox").reward == "dense" and resolve("ppo", "PushT").reward == "env"
    assert all(resolve(algo, task).hold_success for algo in ("ppo", "sac") for task in ("PushT", "Can", "CloseBox"))
    assert plan_rl("PushT", "sac", "state", 0, {"hold_success": "false"}).spec.run_id != base.spec.run_id
    td3 = [resolve("td3", task) for task in ("PushT", "ThreadNeedle", "Can", "CloseBox")]
    assert [hp.reward for hp in td3] == ["env", "env", "dense", "dense"]
    assert all(hp.hold_success and hp.action_noise == 0.1 and hp.values["policy_delay"] == 2 for hp in td3)


@pytest.mark.parametrize("noise", [0.3, 0.0])
def test_action_noise_is_the_models_gaussian_exploration_noise(workdir, noise):
    from stable_baselines3.common.noise import NormalActionNoise

    from vita_bench.rl.train import build_model, make_training_env

    run = plan_rl("PushT", "td3", "state", 0, {"action_noise": str(noise), "buffer_size": "100"})
    model = build_model(run, make_training_env(run))
    if noise:
        assert isinstance(model.action_noise, NormalActionNoise)
        assert np.array_equal(model.action_noise._sigma, [noise, noise]) and not model.action_noise._mu.any()
    else:
        assert model.action_noise is None  # the actor's own actions
    assert plan_rl("PushT", "td3", "state", 0, {"action_noise": "0.2"}).spec.run_id != run.spec.run_id


class SucceedsAtStep3(gym.Env):
    """Pays 0.5 a step and ends in success at its third step."""

    observation_space = gym.spaces.Box(-1, 1, (1,))
    action_space = gym.spaces.Box(-1, 1, (1,))

    def reset(self, *, seed=None, options=None):
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.zeros(1, np.float32), 0.5, self.t == 3, False, {"is_success": self.t == 3}


def test_success_hold_pays_the_success_steps_reward_over_one_minus_gamma():
    env = SuccessHold(SucceedsAtStep3(), gamma=0.99)
    env.reset()
    rewards = [env.step(np.zeros(1))[1] for _ in range(3)]
    assert rewards[:2] == [0.5, 0.5] and rewards[2] == pytest.approx(50.0)
    with pytest.raises(UsageError, match="gamma in"):
        SuccessHold(SucceedsAtStep3(), gamma=1.0)


@pytest.mark.parametrize("algo, extra, message", [
    ("ppo", ["--set", "gama=0.9"], "unknown ppo hyperparameter gama"),
    ("ppo", ["--set", "reward=shaped"], "valid values: env, dense"),
    ("ppo", ["--set", "policy_kwargs={features_extractor_class: x}"], "bad policy_kwargs"),
    ("ppo", ["--set", "n_timesteps=0"], "expected a number >= 1"),
    ("ppo", ["--set", "hold_success=sometimes"], "expected true or false"),
    ("ppo", ["--set", "action_noise=0.1"], "ppo takes no exploration noise (an off-policy algorithm does: sac, td3)"),
    ("td3", ["--set", "action_noise=-1"], "bad value -1 for action_noise: expected a number >= 0"),
])
def test_bad_rl_input_is_one_line(workdir, capsys, algo, extra, message):
    assert main(["rl", "--algo", algo, "--task", "PushT", *extra, *QUICK]) == 2
    assert message in one_error_line(capsys)


def test_rl_runs_carry_the_environments_revision_and_revision_zero_keeps_old_ids():
    from vita_bench.runspec import RLSpec, RunSpec

    pusht, needle = plan_rl("PushT", "sac", "state", 0).spec, plan_rl("ThreadNeedle", "sac", "state", 0).spec
    assert pusht.rl.env_revision == 0 and "env_revision" not in pusht.to_dict()["rl"]  # the id it had before
    assert needle.rl.env_revision == get_task("ThreadNeedle").env_revision == 1
    assert needle.to_dict()["rl"]["env_revision"] == 1 and "env revision 1" in needle.rl.describe()
    assert RunSpec.from_dict(needle.to_dict()) == needle
    older = dataclasses.replace(needle, rl=dataclasses.replace(needle.rl, env_revision=0))
    assert older.run_id != needle.run_id and RLSpec(**older.to_dict()["rl"]) == older.rl
