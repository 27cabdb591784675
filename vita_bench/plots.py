"""Figures (PNG and SVG, matplotlib): training curves of runs, and the leaderboard's success rates.

- :func:`plot_curves`: for each run directory, ``train_log.csv``'s total loss, each ``loss_<term>``
  and the periodic success over steps; runs overlaid, one panel per quantity.
- :func:`plot_leaderboard`: the leaderboard's mean success per configuration with its 95%
  interval (bootstrap over seeds, or Wilson for one seed), one panel per task.

Figures are drawn on :class:`matplotlib.figure.Figure` (no pyplot, no display) and written
atomically.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from vita_bench.errors import UsageError
from vita_bench.fileio import atomic_write
from vita_bench.training.log import EVAL_PREFIX, TERM_PREFIX

FORMATS = ("png", "svg")


def save_figure(fig: Figure, out: str | Path) -> list[Path]:
    """``out`` as ``out.png`` and ``out.svg`` (an extension given on ``out`` is replaced); an existing file
    there is replaced only if it is a vita-bench figure (:mod:`vita_bench.outputs`)."""
    stem = Path(out)
    stem = stem.with_suffix("") if stem.suffix.lower().lstrip(".") in FORMATS else stem
    from vita_bench.outputs import FIGURE_METADATA, claim_file, is_figure

    # both claimed before either is written: a refused .svg must not leave a new .png behind
    paths = [claim_file(stem.with_name(f"{stem.name}.{fmt}"), "a figure", is_figure) for fmt in FORMATS]
    for path, fmt in zip(paths, FORMATS):
        atomic_write(path, lambda tmp, fmt=fmt: fig.savefig(tmp, format=fmt, dpi=120, bbox_inches="tight",
                                                            metadata=FIGURE_METADATA[fmt]))
    return paths


# -- training curves ---------------------------------------------------------------------------
def _run_log(run: str | Path) -> tuple[str, pd.DataFrame]:
    """A run's label (its config.json name, else the directory name) and its train_log.csv."""
    run = Path(run)
    directory = run.parent if run.name == "train_log.csv" else run
    log = directory / "train_log.csv"
    if not log.is_file():
        raise UsageError(f"{run} has no train_log.csv; give run directories (RUNS/TASK/<run>) or their train_log.csv")
    label = directory.name
    config = directory / "config.json"
    if config.is_file():
        document = json.loads(config.read_text())
        label = f"{document['run']['task']} {document['name']}"
    return label, pd.read_csv(log)


X_AXES = {"steps": ("step", "step"), "minutes": ("train_cpu_s", "training CPU minutes"),
          "wall-minutes": ("train_wall_s", "training wall minutes")}
"""``plot curves --x``: the log column each x axis reads, and its label."""


def plot_curves(runs: list[str | Path], out: str | Path, x: str = "steps") -> list[Path]:
    """Loss, loss terms, periodic success and progress metrics of ``runs`` over training steps (or
    ``x="minutes"``: CPU minutes of training, ``"wall-minutes"``: wall minutes) -> ``out``.png/.svg."""
    if not runs:
        raise UsageError("plot curves needs at least one run directory")
    if x not in X_AXES:
        raise UsageError(f"bad x axis {x!r}; valid: {', '.join(X_AXES)}")
    x_column, x_label = X_AXES[x]
    logs = [_run_log(run) for run in runs]
    for name, log in logs:
        if x_column not in log or log[x_column].isna().all():
            raise UsageError(f"{name}: its train_log.csv has no {x_column} column (it was written before vita-bench "
                             "recorded the training clock); plot it with --x steps")
    if x != "steps":
        logs = [(name, log.assign(step=log[x_column] / 60.0)) for name, log in logs]
    terms = sorted({c for _, log in logs for c in log.columns if c.startswith(TERM_PREFIX)})
    evals = sorted({c for _, log in logs for c in log.columns if c.startswith(EVAL_PREFIX) and log[c].notna().any()},
                   key=lambda c: (c != "eval_success", c))
    panels = ["loss", *terms, *evals]
    cols = min(3, len(panels))
    rows = -(-len(panels) // cols)
    fig = Figure(figsize=(4.2 * cols, 3.0 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, column in zip(axes, panels):
        for label, log in logs:
            if column in log and log[column].notna().any():
                data = log[["step", column]].dropna()
                ax.plot(data["step"], data[column], marker="o" if len(data) < 20 else None, label=label)
        ax.set_title(f"periodic {column.removeprefix(EVAL_PREFIX)}" if column.startswith(EVAL_PREFIX)
                     else column.removeprefix(TERM_PREFIX))
        ax.set_xlabel(x_label)
        if column == "eval_success":
            ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", fontsize="small", ncols=1)
    return save_figure(fig, out)


# -- leaderboard -------------------------------------------------------------------------------
def _config_label(row: pd.Series, with_device: bool) -> str:
    details = [row["obs_mode"], row["preset"]]
    if row.get("variant") not in (None, "", "default"):
        details.insert(0, row["variant"])
    if row.get("overrides"):
        details.append(row["overrides"])
    if with_device:
        details.append(row["device"])
    seeds = int(row["seeds"])
    return f"{row['policy']} ({', '.join(map(str, details))}; {seeds} seed{'s' if seeds > 1 else ''})"


def plot_leaderboard(table: pd.DataFrame, out: str | Path) -> list[Path]:
    """Mean success with its 95% interval per configuration, one panel per task -> ``out``.png/.svg."""
    if table.empty:
        raise UsageError("the results store has no rows to plot; run `vita-bench eval` first")
    tasks = sorted(table["task"].unique())
    with_device = table["device"].nunique() > 1
    heights = [max(1.2, 0.45 * (table["task"] == t).sum() + 0.6) for t in tasks]
    fig = Figure(figsize=(7.5, sum(heights)), layout="constrained")
    axes = fig.subplots(len(tasks), 1, squeeze=False, gridspec_kw={"height_ratios": heights}).ravel()
    for ax, task in zip(axes, tasks):
        rows = table[table["task"] == task].sort_values("success_rate_mean")
        mean = rows["success_rate_mean"].to_numpy(dtype=float)
        error = np.stack([mean - rows["success_ci_low"].to_numpy(float), rows["success_ci_high"].to_numpy(float) - mean])
        y = np.arange(len(rows))
        ax.barh(y, mean, xerr=np.clip(error, 0, None), capsize=3, color="tab:blue", alpha=0.8)
        ax.set_yticks(y, [_config_label(r, with_device) for _, r in rows.iterrows()], fontsize="small")
        ax.set_xlim(0, 1)
        ax.set_title(f"{task}: success (95% interval)", fontsize="medium", loc="left")
        ax.grid(axis="x", alpha=0.3)
    axes[-1].set_xlabel("success rate")
    return save_figure(fig, out)
