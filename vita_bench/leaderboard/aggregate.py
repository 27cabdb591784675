"""Aggregate result rows over training seeds into the leaderboard."""

from __future__ import annotations

import pandas as pd

GROUP = ["task", "policy", "variant", "preset", "obs_mode"]
MEAN_STD = ["success_rate", "best_success_rate", "latency_ms_median", "head_latency_ms_median", "peak_infer_mem_bytes"]


def leaderboard(results: pd.DataFrame) -> pd.DataFrame:
    """Per task and policy: mean and std over seeds, seeds and episodes counted.

    A seed evaluated more than once counts with its newest row.
    """
    frame = results.copy()
    for col in GROUP:
        frame[col] = frame[col].fillna("default") if col in frame else "default"
    frame = frame.sort_values("time").drop_duplicates(GROUP + ["seed"], keep="last")
    present = [c for c in MEAN_STD if c in frame]
    grouped = frame.groupby(GROUP, dropna=False)
    table = grouped[present].agg(["mean", "std"])
    table.columns = [f"{col}_{stat}" for col, stat in table.columns]
    table["seeds"] = grouped["seed"].nunique()
    table["episodes_per_seed"] = grouped["episodes"].mean()
    if "params_total" in frame:
        table["params_total"] = grouped["params_total"].max()
    table = table.reset_index()
    return table.sort_values(["task", "success_rate_mean"], ascending=[True, False]).reset_index(drop=True)
