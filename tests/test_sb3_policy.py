"""SB3 models as vita-bench policies: imported exactly, evaluated by the same evaluator, bad input refused."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from helpers.cli import one_error_line
from helpers.sb3 import tiny_model

from vita_bench.cli import main
from vita_bench.datasets.observation import policy_observation
from vita_bench.envs import make_env
from vita_bench.rl.sb3.importing import import_sb3_model
from vita_bench.wrappers import make_sb3_env

QUICK_EVAL = ["--episodes", "1", "--envs", "1", "--vectorization", "sync", "--quiet"]


@pytest.fixture(scope="module")
def ppo_dir(tmp_path_factory):
    directory = tmp_path_factory.mktemp("sb3") / "ppo"
    tiny_model(directory)
    return directory


@pytest.mark.parametrize("algo, obs", [("ppo", "state"), ("sac", "state"), ("ppo", "image")])
def test_imported_model_acts_exactly_as_sb3_does(tmp_path, algo, obs):
    model, venv = tiny_model(tmp_path, algo, obs)
    venv.training = False
    ckpt = import_sb3_model(tmp_path / "model.zip", "PushT", algo)  # finds vecnormalize.pkl beside it
    assert ckpt.run.obs_mode == obs and ckpt.config["algo"] == algo
    runner = ckpt.build_runner()
    raw, view = make_env("PushT", render_pixels=obs == "image"), make_sb3_env("PushT", obs)
    for seed in range(3):
        raw_obs, _ = raw.reset(seed=seed)
        view_obs, _ = view.reset(seed=seed)
        batch = view_obs[None] if obs == "state" else {k: v[None] for k, v in view_obs.items()}
        theirs, _ = model.predict(venv.normalize_obs(batch), deterministic=True)
        ours = runner.predict_actions(policy_observation(batched(raw_obs), obs, "top"))[0, 0]
        np.testing.assert_allclose(ours, view.action(theirs[0]), rtol=1e-5, atol=1e-3)
    assert ckpt.run.demos is None and ckpt.run.rl.algo == algo and ckpt.run.origin == f"{algo}-imported"
    assert len(ckpt.run.rl.model_sha256) == 16 and ckpt.config["clip_obs"] == 10.0


def batched(obs: dict) -> dict:
    return {k: batched(v) if isinstance(v, dict) else v[None] for k, v in obs.items()}


# xdist_group: one worker trains the PPO of ppo_dir for these tests
@pytest.mark.xdist_group("sb3_ppo_dir")
def test_sb3_model_gets_a_results_row_and_a_leaderboard_row(workdir, ppo_dir, capsys):
    args = ["eval", "--policy", "sb3", "--set", "algo=ppo", "--checkpoint", str(ppo_dir / "model.zip"),
            "--task", "PushT", *QUICK_EVAL]
    assert main(args) == 0
    assert "imported" in capsys.readouterr().out
    row = pd.read_csv(workdir / "results" / "results.csv").iloc[0]
    assert row.policy == "sb3" and row.origin == "ppo-imported" and row.obs_mode == "state"
    assert pd.isna(row.demo_episodes) and row.episodes == 1 and row.latency_ms_median > 0
    assert row.params_total > 0 and row.metric_name == "coverage"
    # the imported checkpoint evaluates like any other, with or without --policy
    imported = next(workdir.glob("runs/PushT/sb3-ppo-state-seed0-*/last.pt"))
    assert main(["eval", "--policy", "sb3", "--checkpoint", str(imported), *QUICK_EVAL]) == 0
    assert main(["leaderboard"]) == 0
    board = pd.read_csv(workdir / "results" / "leaderboard.csv")
    assert board.policy.tolist() == ["sb3"] and board.origin.tolist() == ["ppo-imported"]


@pytest.mark.xdist_group("sb3_ppo_dir")
@pytest.mark.parametrize("extra, message", [
    (["--set", "algo=sac"], "is not a Stable-Baselines3 sac model"),
    (["--set", "algo=a2c"], "is a Stable-Baselines3 ppo model, not a2c (told by its saved settings); give --set algo=ppo"),
    (["--set", "net_arch=[8]"], "only --set algo=ALGO is taken"),
    (["--set", "algo=dqn"], "valid values: ppo"),
    (["--obs", "image"], "is a state-observation model"),
    (["--vecnormalize", "missing.pkl"], "does not exist"),
])
def test_bad_sb3_input_is_one_line(workdir, ppo_dir, capsys, extra, message):
    args = ["eval", "--policy", "sb3", "--checkpoint", str(ppo_dir / "model.zip"), "--task", "PushT", *extra,
            *QUICK_EVAL]
    assert main(args) == 2
    assert message in one_error_line(capsys)


def test_sb3_is_not_trained_on_demos(workdir, capsys):
    assert main(["train", "--policy", "sb3", "--task", "PushT", "--obs", "state", "--quiet"]) == 2
    assert "vita-bench rl" in one_error_line(capsys)
    assert main(["eval", "--policy", "sb3", "--checkpoint", "model.zip", *QUICK_EVAL]) == 2
    assert "give --task" in one_error_line(capsys)
