"""Aggregate result rows over training seeds into the leaderboard.

A leaderboard row is one configuration (``config_id``: every run-identity field but the seed)
under one evaluation protocol (``protocol_id``) on one device; only seeds are averaged. A run
evaluated more than once under the same protocol counts with its newest row.

Which success a row shows is ``select``: ``last`` (the suite's: the evaluated checkpoint's episodes)
or ``best`` (the paper's: each seed's best periodic evaluation during training, from the row's
``best_success_*`` fields; runs trained without periodic evaluation have none and are left out).
Under ``best`` the task metric is that evaluation's too (read from the run's ``train_log.csv``; blank
where the log is gone), not the last checkpoint's.

The 95% interval of a row accounts for the episodes, not only the seed means: the Wilson interval
of the seeds' pooled episodes, their count reduced by the seeds' spread (``success_ci_method``
``wilson-seeds``; ``wilson`` for one seed). With two or three seeds a bootstrap over seed means is
[0, 0] whenever the seeds agree, 0/30 episodes included.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from vita_bench.errors import UsageError
from vita_bench.leaderboard.schema import PROTOCOL_COLUMNS, RUN_COLUMNS
from vita_bench.leaderboard.time_to import column_name, metric_at, run_minutes
from vita_bench.stats import SEEDS_INTERVAL, seeds_wilson_interval

GROUP = ["config_id", "protocol_id", "device"]
MEAN_STD = ["success_rate", "best_success_rate", "metric_mean", "latency_ms_median", "head_latency_ms_median",
            "peak_infer_mem_bytes"]
SELECTIONS = ("last", "best")
TIME_TO_PREFIXES = ("cpu_min_to_", "wall_min_to_")


def seed_interval(successes: list[int], episodes: list[int]) -> tuple[float, float, str]:
    """95% interval of the mean success rate and its method's name: ``wilson`` (one seed's episodes)
    or ``wilson-seeds`` (every seed's episodes pooled, the count reduced by the seeds' spread:
    :func:`vita_bench.stats.seeds_wilson_interval`)."""
    low, high = seeds_wilson_interval(successes, episodes)
    return low, high, "wilson" if len(successes) == 1 else SEEDS_INTERVAL


def _summarize(group: pd.DataFrame) -> pd.Series:
    successes = [int(s) for s in group["successes"]]
    episodes = [int(n) for n in group["episodes"]]
    low, high, method = seed_interval(successes, episodes)
    first = group.iloc[0]
    out = {c: first[c] for c in RUN_COLUMNS + PROTOCOL_COLUMNS + ["metric_name"]}
    out.update(seeds=len(group), seed_list=" ".join(str(s) for s in sorted(group["seed"])),
               success_ci_low=low, success_ci_high=high, success_ci_method=method,
               successes_total=sum(successes), episodes_total=sum(episodes))
    for col in MEAN_STD:
        values = pd.to_numeric(group[col], errors="coerce")
        out[f"{col}_mean"] = values.mean()
        out[f"{col}_std"] = values.std() if len(group) > 1 else np.nan
    out["params_total"] = group["params_total"].max()
    out["run_ids"] = " ".join(group["run_id"])
    for col in [c for c in group.columns if c.startswith(TIME_TO_PREFIXES)]:
        minutes = group[col].dropna()
        out[f"{col}_mean"] = minutes.mean() if len(minutes) else np.nan
        out[f"{col}_seeds"] = f"{len(minutes)}/{len(group)}"
    return pd.Series(out)


def selected_rows(results: pd.DataFrame, select: str = "last") -> pd.DataFrame:
    """The rows seeds contribute: each run's newest row per protocol and device, with the success
    ``select`` names (module docstring) in ``success_rate``, ``successes`` and ``episodes``."""
    if select not in SELECTIONS:
        raise UsageError(f"bad selection {select!r}; valid: {', '.join(SELECTIONS)}")
    frame = results.sort_values("time").drop_duplicates(["run_id", "protocol_id", "device"], keep="last")
    frame = frame.fillna({c: "" for c in ("preset", "overrides", "demo_store", "metric_name")})
    return _best_as_success(frame) if select == "best" else frame


def _best_as_success(frame: pd.DataFrame) -> pd.DataFrame:
    """Rows whose success fields and metric are their run's best periodic evaluation (one row per run)."""
    rate = pd.to_numeric(frame["best_success_rate"], errors="coerce")
    frame = frame[rate.notna()].drop_duplicates(["run_id", "device"], keep="last")
    rate = rate[frame.index].astype(float)
    episodes = pd.to_numeric(frame["best_success_episodes"], errors="coerce").fillna(0).astype(int)
    metric = [metric_at(c, m, s) for c, m, s in zip(frame["checkpoint"], frame["metric_name"],
                                                     pd.to_numeric(frame["best_success_step"], errors="coerce"))]
    return frame.assign(success_rate=rate, successes=(rate * episodes).round().astype(int), episodes=episodes,
                        metric_mean=pd.Series(metric, index=frame.index, dtype=float))


def leaderboard(results: pd.DataFrame, select: str = "last", time_to: float | None = None,
                clock: str = "cpu") -> pd.DataFrame:
    """Mean and std over seeds per configuration, protocol and device, with a 95% interval.

    ``select`` picks the success each seed contributes (module docstring); ``time_to`` (a rate)
    adds the mean training minutes (``clock``: cpu or wall) to the first periodic evaluation at that
    rate, over the seeds that reached it, and how many did (:mod:`vita_bench.leaderboard.time_to`).
    """
    frame = selected_rows(results, select)
    if time_to is not None:
        frame = frame.assign(**{column_name(time_to, clock): run_minutes(frame["checkpoint"], time_to, clock)})
    rows = [(*key, _summarize(group)) for key, group in frame.groupby(GROUP, sort=False, dropna=False)]
    table = pd.DataFrame([{**dict(zip(GROUP, key)), **series} for *key, series in rows])
    if table.empty:
        return table
    table = table.rename(columns={"episodes": "episodes_per_seed"})
    table["select"] = select
    first = ["task", "policy", "variant", "obs_mode", "preset", "overrides", "steps", "seeds", "select",
             "success_rate_mean", "success_rate_std", "success_ci_low", "success_ci_high", "success_ci_method",
             "episodes_per_seed", "successes_total", "episodes_total", "metric_name", "metric_mean_mean"]
    table = table[first + [c for c in table.columns if c not in first]]
    return table.sort_values(["task", "success_rate_mean"], ascending=[True, False]).reset_index(drop=True)


COMPACT = {
    "task": "task", "policy": "policy", "origin": "origin", "variant": "variant", "obs_mode": "obs",
    "preset": "preset",
    "overrides": "overrides", "steps": "steps", "seeds": "seeds", "episodes_per_seed": "episodes", "eval_seed": "eval seed",
    "success_rate_mean": "success", "success_rate_std": "std", "success_ci_low": "ci low",
    "success_ci_high": "ci high", "success_ci_method": "interval", "metric_name": "metric",
    "metric_mean_mean": "metric mean", "latency_ms_median_mean": "latency ms", "device": "device", "precision": "precision",
    "runtime": "runtime", "action_steps": "action steps",
}


def compact(table: pd.DataFrame) -> pd.DataFrame:
    """The columns a paper or README table shows (with the time-to-success and paper columns when present)."""
    extra = {c: c.replace("_", " ").replace(" mean", "").replace("pct", "%")
             for c in table.columns if c.startswith(TIME_TO_PREFIXES)}
    extra.update({c: c.replace("_success_mean", "").replace("_success_std", " std")
                  for c in ("paper_success_mean", "paper_success_std") if c in table})
    names = {**COMPACT, "select": "select", **extra}
    if "action_steps" in table:  # whole numbers; a row from before the column ran the policy's own count
        table = table.assign(action_steps=[str(int(v)) if pd.notna(v) else "default" for v in table["action_steps"]])
    return table[[c for c in names if c in table]].rename(columns=names)
