"""The paper's protocol beside the suite's: `leaderboard --select last|best`, the paper's numbers, and
time to success (the training clock in train_log.csv, `leaderboard --time-to`)."""

from __future__ import annotations

import time

import pandas as pd
import pytest
from helpers.cli import vita_state

from vita_bench import pipeline
from vita_bench.cli import main
from vita_bench.errors import UsageError
from vita_bench.leaderboard.aggregate import leaderboard
from vita_bench.leaderboard.paper import paper_success
from vita_bench.leaderboard.time_to import minutes_to, parse_threshold, read_log
from vita_bench.training import trainer
from vita_bench.training.trainer import TrainOptions

OPTIONS = TrainOptions(eval_every=2, eval_episodes=2, checkpoint_every=2, log_every=2)


def _tiny_run(store_path, steps):
    return pipeline.plan_run("PushT", "vita", "state", "cpu", {"latent_dim": "32", "flow_layers": "1",
                             "decoder_blocks": "1", "state_hidden_dim": "32"}, seed=3, steps=steps, batch_size=8,
                             demos_path=store_path)


def scripted_eval(rates, pause_s=0.0):
    """A periodic evaluation that reports ``rates`` in turn and takes ``pause_s`` each time."""
    rates = iter(rates)

    def evaluate(runner):
        time.sleep(pause_s)
        return trainer.PeriodicResult(next(rates), 2, {"coverage": 0.5})

    return evaluate


def test_train_log_clock_leaves_out_periodic_evaluations_and_continues_on_resume(tmp_path, pusht_store_path):
    run = _tiny_run(pusht_store_path, 4)
    started = time.perf_counter()
    trainer.train(run.spec, run.config, run.store, tmp_path / "r", OPTIONS,
                  periodic_eval=scripted_eval([0.0, 0.5], pause_s=0.4), progress=False)
    elapsed = time.perf_counter() - started
    log = read_log(tmp_path / "r")
    assert log.step.tolist() == [2, 4]
    assert (log.train_wall_s.diff().dropna() > 0).all() and (log.train_cpu_s >= 0).all()
    assert log.train_wall_s.iloc[-1] <= elapsed - 2 * 0.4  # both evaluations' sleeps are paused out

    resumed = trainer.TrainLog(tmp_path / "r" / "train_log.csv", 2)  # a run resumed from its step-2 checkpoint
    assert resumed.clock_offset == (pytest.approx(log.train_wall_s[0], abs=0.01), pytest.approx(log.train_cpu_s[0], abs=0.01))
    resumed.close()


def test_minutes_to_is_read_from_the_first_periodic_evaluation_at_the_rate(tmp_path, pusht_store_path):
    run = _tiny_run(pusht_store_path, 6)
    trainer.train(run.spec, run.config, run.store, tmp_path / "r", OPTIONS,
                  periodic_eval=scripted_eval([0.0, 0.5, 1.0]), progress=False)
    log = read_log(tmp_path / "r")
    assert log.eval_success.tolist() == [0.0, 0.5, 1.0]
    assert minutes_to(log, 0.5) == pytest.approx(log.train_cpu_s[1] / 60)
    assert minutes_to(log, 0.5, "wall") == pytest.approx(log.train_wall_s[1] / 60)
    assert minutes_to(log, 0.75) == pytest.approx(log.train_cpu_s[2] / 60)
    assert minutes_to(log.drop(index=2), 0.75) is None  # never reached
    assert minutes_to(log.drop(columns=["train_cpu_s"]), 0.5) is None  # a log of an older vita-bench


@pytest.mark.parametrize("text, value", [("0.5", 0.5), ("50%", 0.5), ("1", 1.0)])
def test_threshold_spellings(text, value):
    assert parse_threshold(text) == value


@pytest.mark.parametrize("text", ["0", "1.5", "-3%", "half", "nan"])
def test_bad_thresholds_are_refused(text):
    with pytest.raises(UsageError, match="expected a rate in"):
        parse_threshold(text)


def _rows(**columns) -> pd.DataFrame:
    base = {"time": ["t1", "t2", "t3"], "run_id": ["a", "b", "c"], "config_id": ["k"] * 3, "protocol_id": ["p"] * 3,
            "device": ["cpu"] * 3, "task": ["PushT"] * 3, "policy": ["vita"] * 3, "variant": ["mlp"] * 3,
            "obs_mode": ["state"] * 3, "preset": ["cpu"] * 3, "overrides": [""] * 3, "steps": [10] * 3,
            "batch_size": [8] * 3, "demo_episodes": [10] * 3, "demo_seed": [0] * 3, "demo_store": [""] * 3,
            "origin": ["imitation"] * 3, "eval_checkpoint": ["last"] * 3, "episodes": [10] * 3,
            "eval_seed": [0] * 3, "precision": ["fp32"] * 3, "runtime": ["eager"] * 3, "action_steps": [8] * 3,
            "seed": [0, 1, 2], "successes": [2, 4, 6],
            "success_rate": [0.2, 0.4, 0.6], "best_success_rate": [0.5, 0.7, 0.9],
            "best_success_episodes": [10, 10, 10], "best_success_step": [4, 4, 4], "metric_name": [""] * 3,
            "metric_mean": [0.5] * 3,
            "latency_ms_median": [1.0] * 3, "head_latency_ms_median": [0.5] * 3, "peak_infer_mem_bytes": [1] * 3,
            "params_total": [1] * 3, "checkpoint": [""] * 3}
    return pd.DataFrame({**base, **columns})


def test_select_best_takes_each_seeds_best_periodic_evaluation():
    last, best = leaderboard(_rows(), "last").iloc[0], leaderboard(_rows(), "best").iloc[0]
    assert last.select == "last" and last.success_rate_mean == pytest.approx(0.4)
    assert best.select == "best" and best.success_rate_mean == pytest.approx(0.7)
    assert best.seeds == 3 and best.success_ci_low < 0.7 < best.success_ci_high
    no_periodic = _rows(best_success_rate=[None, 0.7, None])
    assert leaderboard(no_periodic, "best").iloc[0].seeds == 1  # runs without periodic evaluation have no best
    with pytest.raises(UsageError, match="valid: last, best"):
        leaderboard(_rows(), "first")


def test_select_best_shows_the_best_evaluations_metric_not_the_last_checkpoints(tmp_path):
    # run a's best periodic evaluation (step 4) had coverage 0.9; its last checkpoint scored 0.5
    (tmp_path / "a").mkdir()
    pd.DataFrame({"step": [2, 4, 6], "eval_success": [0.1, 0.5, 0.3], "eval_coverage": [0.6, 0.9, 0.7]}).to_csv(
        tmp_path / "a" / "train_log.csv", index=False)
    rows = _rows(metric_name=["coverage"] * 3, checkpoint=[str(tmp_path / "a" / "last.pt"), "", ""],
                 best_success_step=[4, 4, None])
    assert leaderboard(rows, "last").iloc[0].metric_mean_mean == pytest.approx(0.5)
    best = leaderboard(rows, "best").iloc[0]
    assert best.metric_mean_mean == pytest.approx(0.9)  # runs b and c have no log to read it from: blank, not 0.5


def test_paper_numbers():
    assert paper_success("PushT", "vita") == (0.88, 0.02)
    assert paper_success("ThreadNeedle", "act") == pytest.approx((0.4467, 0.1447))
    assert paper_success("PushT", "myplugin") is None


def test_leaderboard_select_paper_and_time_to_from_the_command_line(workdir, pusht_store_path, capsys):
    args = vita_state(pusht_store_path, 4, "--eval-every", "2", "--eval-episodes", "2", "--envs", "2",
                      "--vectorization", "sync")
    assert main(["eval", *args, "--episodes", "2"]) == 0
    assert main(["leaderboard", "--select", "best", "--paper", "--time-to", "1%",
                 "--format", "md"]) == 0
    header, _, row = ([c.strip() for c in line.strip("|").split("|")]
                      for line in (workdir / "results" / "leaderboard.md").read_text().splitlines())
    shown = dict(zip(header, row))
    assert shown["select"] == "best" and float(shown["paper"]) == 0.88 and shown["cpu min to 1% seeds"] == "0/1"
    with pytest.raises(SystemExit) as exit_:
        main(["leaderboard", "--time-to", "150%"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and len(err) == 1 and "--time-to: bad success threshold" in err[0]
