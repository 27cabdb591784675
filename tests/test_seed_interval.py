"""The leaderboard's 95% interval over seeds (vita_bench.stats.seeds_wilson_interval): it accounts
for the episodes, so 0/30 over three seeds is not [0, 0]; it widens when seeds disagree; the table
names the method and shows the task metric (coverage, stage)."""

import pandas as pd
import pytest

from vita_bench.leaderboard.aggregate import compact, leaderboard
from vita_bench.stats import design_effect, seeds_wilson_interval, wilson_interval


def rows(successes, episodes=10, metric=("coverage", 0.25)) -> pd.DataFrame:
    n = len(successes)
    return pd.DataFrame({
        "time": [f"t{k}" for k in range(n)], "run_id": [f"r{k}" for k in range(n)], "config_id": ["k"] * n,
        "protocol_id": ["p"] * n, "device": ["cpu"] * n, "task": ["PushT"] * n, "policy": ["vita"] * n,
        "variant": ["mlp"] * n, "obs_mode": ["state"] * n, "preset": ["cpu"] * n, "overrides": [""] * n,
        "steps": [300] * n, "batch_size": [8] * n, "demo_episodes": [10] * n, "demo_seed": [0] * n,
        "demo_store": [""] * n, "origin": ["imitation"] * n, "eval_checkpoint": ["last"] * n,
        "episodes": [episodes] * n, "eval_seed": [0] * n, "precision": ["fp32"] * n, "runtime": ["eager"] * n,
        "action_steps": [8] * n,
        "seed": list(range(n)),
        "successes": list(successes), "success_rate": [s / episodes for s in successes],
        "best_success_rate": [None] * n, "best_success_episodes": [None] * n, "best_success_step": [None] * n,
        "metric_name": [metric[0]] * n,
        "metric_mean": [metric[1]] * n, "latency_ms_median": [1.0] * n, "head_latency_ms_median": [0.5] * n,
        "peak_infer_mem_bytes": [1] * n, "params_total": [1] * n, "checkpoint": [""] * n})


def test_zero_of_thirty_over_three_seeds_has_a_real_upper_bound():
    row = leaderboard(rows([0, 0, 0])).iloc[0]
    assert row.success_rate_mean == 0 and row.success_ci_low == 0
    assert row.success_ci_high == pytest.approx(wilson_interval(0, 30)[1]) and row.success_ci_high > 0.1
    assert row.success_ci_method == "wilson-seeds" and (row.successes_total, row.episodes_total) == (0, 30)


def test_one_seed_is_its_wilson_interval():
    row = leaderboard(rows([3])).iloc[0]
    assert (row.success_ci_low, row.success_ci_high) == pytest.approx(wilson_interval(3, 10))
    assert row.success_ci_method == "wilson"


def test_seeds_that_disagree_widen_the_interval():
    agree, disagree = seeds_wilson_interval([5, 5, 5], [10] * 3), seeds_wilson_interval([0, 5, 10], [10] * 3)
    assert agree == pytest.approx(wilson_interval(15, 30))  # binomial spread: no widening
    assert design_effect([0, 5, 10], [10] * 3) == pytest.approx(10.0)  # variance 0.25 over 0.25 / 10
    assert disagree == pytest.approx(wilson_interval(1.5, 3.0))  # 30 episodes count as 3
    assert disagree[1] - disagree[0] > 2 * (agree[1] - agree[0])


def test_the_compact_table_shows_the_method_and_the_task_metric():
    table = compact(leaderboard(rows([0, 0, 0], metric=("coverage", 0.31))))
    assert {"interval", "metric", "metric mean"} <= set(table.columns)
    row = table.iloc[0]
    assert (row["interval"], row["metric"], row["metric mean"]) == ("wilson-seeds", "coverage", pytest.approx(0.31))
    assert "coverage" in table.to_markdown(index=False)
