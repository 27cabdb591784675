"""Figures: training curves of several runs, the leaderboard chart; PNG and SVG, non-empty."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from helpers.cli import one_error_line
from PIL import Image

from vita_bench.cli import main
from vita_bench.leaderboard.aggregate import leaderboard
from vita_bench.plots import plot_leaderboard
from vita_bench.training.log import TrainLog


def fake_run(directory, losses, success, clock=True):
    log = TrainLog(directory / "train_log.csv", 0)
    for step, (loss, ok) in enumerate(zip(losses, success), start=1):
        log.write(10 * step, loss, 1e-4, 5.0, ok, {"fm": loss / 2, "ae": loss / 4},
                  None if ok is None else {"stage": 4 * ok}, (30.0 * step, 45.0 * step) if clock else None)
    log.close()
    return directory


def assert_figures(stem, min_kb=5):
    png, svg = stem.with_name(stem.name + ".png"), stem.with_name(stem.name + ".svg")
    image = np.asarray(Image.open(png).convert("L"))
    assert image.std() > 10 and png.stat().st_size > min_kb * 1000  # drawn, not blank
    assert svg.read_text().count("<path") > 10


def test_plot_curves_overlays_runs(tmp_path, capsys):
    runs = [fake_run(tmp_path / name, losses, success) for name, losses, success in
            (("a", [1.0, 0.6, 0.4], [None, 0.2, 0.5]), ("b", [1.2, 0.9, 0.7], [None, None, 0.1]))]
    assert main(["plot", "curves", *map(str, runs), "--out", str(tmp_path / "fig" / "curves")]) == 0
    assert_figures(tmp_path / "fig" / "curves")
    assert main(["plot", "curves", str(tmp_path / "missing")]) == 2
    assert "has no train_log.csv" in one_error_line(capsys)


def test_plot_curves_over_training_minutes(tmp_path, capsys):
    runs = [fake_run(tmp_path / "a", [1.0, 0.6, 0.4], [None, 0.2, 0.5]),
            fake_run(tmp_path / "b", [1.2, 0.9, 0.7], [0.0, 0.1, 0.3])]
    assert main(["plot", "curves", *map(str, runs), "--x", "minutes", "--out", str(tmp_path / "m")]) == 0
    assert_figures(tmp_path / "m")
    svg = (tmp_path / "m.svg").read_text()
    assert "training CPU minutes" in svg or "training" in svg
    old = fake_run(tmp_path / "old", [1.0, 0.5], [None, 0.5], clock=False)
    assert main(["plot", "curves", str(old), "--x", "wall-minutes", "--out", str(tmp_path / "o")]) == 2
    assert "no train_wall_s column" in one_error_line(capsys)


def results_rows(n):
    rng = np.random.default_rng(0)
    rows = []
    for k in range(n):
        task, policy = ["PushT", "Can"][k % 2], ["vita", "fm", "dp"][k % 3]
        successes = int(rng.integers(0, 51))
        rows.append(dict(time=f"2026-01-01T00:00:{k:02d}", run_id=f"r{k}", config_id=f"{task}{policy}", protocol_id="p",
                         device="cpu", task=task, policy=policy, variant="default", obs_mode="image", preset="paper",
                         overrides="", steps=100, batch_size=8, demo_episodes=10, demo_seed=0, demo_store="",
                         origin="imitation",
                         eval_checkpoint="last", episodes=50, eval_seed=0, precision="fp32", seed=k,
                         successes=successes, success_rate=successes / 50, best_success_rate=np.nan, metric_mean=np.nan,
                         metric_name="", latency_ms_median=1.0, head_latency_ms_median=1.0, peak_infer_mem_bytes=1,
                         params_total=10))
    return pd.DataFrame(rows)


def test_plot_leaderboard_draws_every_configuration(tmp_path, capsys):
    table = leaderboard(results_rows(12))
    assert len(table) == 6
    plot_leaderboard(table, tmp_path / "board.png")  # the extension is replaced, both formats written
    assert_figures(tmp_path / "board")
    svg = (tmp_path / "board.svg").read_text()
    assert svg.count("PushT: success") == 1 and svg.count("Can: success") == 1
    with pytest.raises(Exception, match="no rows to plot"):
        plot_leaderboard(table.iloc[:0], tmp_path / "empty")
