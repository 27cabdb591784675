"""Figures (PNG and SVG, matplotlib): training curves of runs, and the leaderboard's success rates.

- :func:`plot_curves`: for each run directory, ``train_log.csv``'s total loss, each ``loss_<term>``
  and the periodic success over steps; runs overlaid, one panel per quantity.
- :func:`plot_leaderboard`: the leaderboard's mean success per configuration with its 95%
  interval (:func:`vita_bench.stats.seeds_wilson_interval`), a marker and the numbers on every
  row (a 0% row too), one panel per task.

Figures are drawn on :class:`matplotlib.figure.Figure` (no pyplot, no display) and written
atomically.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from vita_bench.errors import UsageError
from vita_bench.fileio import atomic_write
from vita_bench.training.log import EVAL_PREFIX, TERM_PREFIX, read_log_frame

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
    return label, read_log_frame(log)


X_AXES = {"steps": ("step", "step"), "minutes": ("train_cpu_s", "training CPU minutes"),
          "wall-minutes": ("train_wall_s", "training wall minutes")}
"""``plot curves --x``: the log column each x axis reads, and its label."""


CURVE_LABELS = {
    "loss": ("total training loss", "loss"),
    "loss_fm": ("flow matching (velocity MSE)", "MSE"),
    "loss_flc": ("flow latent consistency (MSE)", "MSE"),
    "loss_fld": ("flow latent decoding (action L1)", "L1"),
    "loss_ae": ("action autoencoder reconstruction (L1)", "L1"),
    "loss_enc_nce": ("encoder InfoNCE (vision vs action latent)", "InfoNCE"),
    "loss_flow_nce": ("flow InfoNCE (vision vs flowed latent)", "InfoNCE"),
    "loss_kl": ("KL divergence of the latent", "KL"),
    "loss_l1": ("action reconstruction (L1)", "L1"),
    "loss_diffusion": ("diffusion denoising (MSE)", "MSE"),
    "eval_success": ("periodic evaluation: success rate", "success rate"),
    "eval_coverage": ("periodic evaluation: coverage (episode max)", "coverage"),
    "eval_stage": ("periodic evaluation: stage reached (episode max)", "stage"),
}
"""``plot curves``: each train_log.csv column's panel title and y label."""


def curve_label(column: str) -> tuple[str, str]:
    """A column's (title, y label): from :data:`CURVE_LABELS`, else named after its prefix."""
    if column in CURVE_LABELS:
        return CURVE_LABELS[column]
    if column.startswith(EVAL_PREFIX):
        name = column.removeprefix(EVAL_PREFIX)
        return f"periodic evaluation: {name} (episode max)", name
    name = column.removeprefix(TERM_PREFIX)
    return f"loss term {name}", name


def plot_curves(runs: list[str | Path], out: str | Path, x: str = "steps") -> list[Path]:
    """Loss, loss terms, periodic success and progress metrics of ``runs`` over training steps (or
    ``x="minutes"``: CPU minutes of training, ``"wall-minutes"``: wall minutes) -> ``out``.png/.svg."""
    return save_figure(curves_figure(runs, x), out)


def curves_figure(runs: list[str | Path], x: str = "steps") -> Figure:
    """The figure of :func:`plot_curves`: one panel per logged quantity, titled and y-labelled by
    :func:`curve_label`. Each run keeps one colour in every panel (the k-th run given is colour
    ``Ck``), also in the panels of columns some runs do not log, and the legend lists every run once."""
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
    colours = [run_colour(k) for k in range(len(logs))]
    for ax, column in zip(axes, panels):
        for (label, log), colour in zip(logs, colours):
            if column in log and log[column].notna().any():
                data = log[["step", column]].dropna()
                ax.plot(data["step"], data[column], marker="o" if len(data) < 20 else None, label=label,
                        color=colour)
        title, y_label = curve_label(column)
        ax.set_title(title, fontsize="medium")
        ax.set_xlabel(x_label)
        ax.set_ylabel(y_label)
        if column == "eval_success":
            ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    handles = [Line2D([], [], color=colour, marker="o") for colour in colours]
    fig.legend(handles, [label for label, _ in logs], loc="outside lower center", fontsize="small", ncols=1)
    return fig


def run_colour(k: int):
    """The k-th run's colour: matplotlib's ten-colour cycle, then the ten lighter shades of tab20."""
    return f"C{k}" if k < 10 else matplotlib.colormaps["tab20"](2 * (k % 10) + 1)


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


TEXT_MARGIN = 0.45
"""Room right of 100% on the leaderboard figure's x axis for each row's numbers."""


def _bar_text(row: pd.Series) -> str:
    """``"0% (0/150 episodes)"``: the mean success and the episodes behind it."""
    text = f"{row['success_rate_mean']:.0%}"
    if pd.notna(row.get("episodes_total")):
        text += f" ({int(row['successes_total'])}/{int(row['episodes_total'])} episodes)"
    return text


def plot_leaderboard(table: pd.DataFrame, out: str | Path) -> list[Path]:
    """Mean success with its 95% interval per configuration, one panel per task -> ``out``.png/.svg."""
    return save_figure(leaderboard_figure(table), out)


def leaderboard_figure(table: pd.DataFrame) -> Figure:
    """The figure of :func:`plot_leaderboard`: per row a bar, a marker at the mean, the interval and
    the text of :func:`_bar_text`."""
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
        high = rows["success_ci_high"].to_numpy(float)
        error = np.stack([mean - rows["success_ci_low"].to_numpy(float), high - mean])
        y = np.arange(len(rows))
        ax.barh(y, mean, xerr=np.clip(error, 0, None), capsize=3, color="tab:blue", alpha=0.8)
        # a marker and the numbers on every row: a 0% bar has no width and would read as "no data"
        ax.plot(mean, y, "o", color="tab:blue", markersize=4)
        for k, (_, row) in enumerate(rows.iterrows()):
            ax.text(max(high[k], mean[k]) + 0.02, k, _bar_text(row), va="center", fontsize="x-small")
        ax.set_yticks(y, [_config_label(r, with_device) for _, r in rows.iterrows()], fontsize="small")
        ax.set_xlim(-0.02, 1 + TEXT_MARGIN)  # a marker at 0 is drawn whole
        ax.set_xticks(np.linspace(0, 1, 6))
        ax.set_title(f"{task}: success (95% interval)", fontsize="medium", loc="left")
        ax.grid(axis="x", alpha=0.3)
    axes[-1].set_xlabel("success rate")
    return fig
