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
                         eval_checkpoint="last", episodes=50, eval_seed=0, precision="fp32", runtime="eager",
                         action_steps=8, seed=k,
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


def policy_run(directory, terms, periodic):
    """A run logging its own loss terms (``terms``: names), with periodic evaluations or without."""
    log = TrainLog(directory / "train_log.csv", 0)
    for step in (1, 2, 3):
        ok = 0.1 * step if periodic else None
        log.write(10 * step, 1.0 / step, 1e-4, 5.0, ok, {t: 0.5 / step for t in terms},
                  {"coverage": 0.2 * step} if periodic else None, (30.0 * step, 45.0 * step))
    log.close()
    return directory


def colours_by_label(fig):
    """{panel title: {run label: line colour}} and the legend's {run label: colour}."""
    from matplotlib.colors import to_hex

    panels = {ax.get_title(): {line.get_label(): to_hex(line.get_color()) for line in ax.get_lines()
                               if not line.get_label().startswith("_")}
              for ax in fig.axes if ax.get_visible()}
    legend = fig.legends[0]
    entries = {text.get_text(): to_hex(handle.get_color()) for text, handle in zip(legend.get_texts(), legend.legend_handles)}
    return panels, entries


def test_a_run_keeps_its_colour_in_every_panel_whatever_the_others_log(tmp_path):
    """The colour bug of issue 29: runs of two policies (different loss terms), one with periodic
    evaluation and one without; in both orders every panel's curve has its legend entry's colour."""
    from vita_bench.plots import curves_figure

    vita = policy_run(tmp_path / "vita", ["fm", "flc", "fld", "ae"], periodic=False)
    dp = policy_run(tmp_path / "dp", ["diffusion"], periodic=True)
    for order in ([vita, dp], [dp, vita]):
        panels, legend = colours_by_label(curves_figure(order))
        assert sorted(legend) == ["dp", "vita"] and len(set(legend.values())) == 2
        drawn = 0
        for title, lines in panels.items():
            for label, colour in lines.items():
                assert colour == legend[label], f"{label} in panel {title!r} is not its legend colour"
                drawn += 1
        assert drawn == 2 + 4 + 1 + 2  # loss twice, vita's four terms, dp's term, dp's success and coverage


def test_curve_panels_have_readable_titles_and_y_labels(tmp_path):
    from vita_bench.plots import CURVE_LABELS, curves_figure

    run = policy_run(tmp_path / "vita", ["fm", "flc", "ae", "enc_nce", "my_term"], periodic=True)
    axes = [ax for ax in curves_figure([run]).axes if ax.get_visible()]
    titles = {ax.get_title(): ax.get_ylabel() for ax in axes}
    assert titles["flow latent consistency (MSE)"] == "MSE"
    assert titles["action autoencoder reconstruction (L1)"] == "L1"
    assert titles[CURVE_LABELS["loss_enc_nce"][0]] == "InfoNCE"
    assert titles["periodic evaluation: success rate"] == "success rate"
    assert titles["loss term my_term"] == "my_term"  # a plugin's own term: named after its column
    assert not {"ae", "flc", "enc_nce", "fm"} & set(titles) and all(titles.values())


def test_plot_leaderboard_marks_a_zero_row_with_its_value_and_episodes(tmp_path):
    """A 0% configuration has a zero-width bar: it still gets a marker at 0 and "0% (0/150 episodes)"."""
    from vita_bench.plots import leaderboard_figure

    rows = results_rows(6)
    rows["task"], rows["policy"] = "PushT", ["vita", "fm"] * 3
    rows["config_id"] = rows["task"] + rows["policy"]
    rows.loc[rows.policy == "fm", "successes"] = 0
    rows["success_rate"] = rows["successes"] / rows["episodes"]
    table = leaderboard(rows)
    fig = leaderboard_figure(table)
    (ax,) = fig.axes
    texts = [t.get_text() for t in ax.texts]
    assert "0% (0/150 episodes)" in texts
    markers = [line for line in ax.get_lines() if line.get_marker() == "o"]
    assert markers and 0.0 in markers[0].get_xdata()
