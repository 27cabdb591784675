"""The VITA paper's simulated success rates (its Table "SRs on simulated tasks"), the reference numbers.

The paper's protocol: the best success rate of the periodic validations during training, mean and
standard deviation over 3 training seeds, image observations, on a GPU budget. A suite row is
comparable with it under ``leaderboard --select best``; ``--select last`` (the suite's default) is
the final checkpoint evaluated afresh.
"""

from __future__ import annotations

import pandas as pd

PAPER_PROTOCOL = "best periodic success during training, mean +- std over 3 seeds, image observations"

PAPER_SUCCESS: dict[str, dict[str, tuple[float, float]]] = {
    # task: policy: (mean %, std %)
    "ThreadNeedle": {"vita": (91.33, 1.15), "fm": (90.0, 2.0), "dp": (59.33, 1.89), "act": (44.67, 14.47)},
    "SlotInsertion": {"vita": (78.0, 2.0), "fm": (82.0, 2.0), "dp": (50.67, 5.03), "act": (47.33, 2.31)},
    "PourTestTube": {"vita": (78.67, 2.31), "fm": (86.0, 2.31), "dp": (46.0, 0.0), "act": (42.0, 7.21)},
    "HookPackage": {"vita": (86.0, 2.0), "fm": (82.0, 2.0), "dp": (37.33, 6.11), "act": (32.0, 2.0)},
    "CubeTransfer": {"vita": (100.0, 0.0), "fm": (100.0, 0.0), "dp": (94.67, 3.06), "act": (99.33, 1.16)},
    "PushT": {"vita": (88.0, 2.0), "fm": (83.33, 1.16), "dp": (74.67, 6.11), "act": (28.0, 5.29)},
    "Square": {"vita": (95.33, 4.16), "fm": (87.33, 3.06), "dp": (84.0, 2.0), "act": (72.0, 2.0)},
    "Can": {"vita": (100.0, 0.0), "fm": (100.0, 0.0), "dp": (95.33, 1.16), "act": (88.67, 2.31)},
    "CloseBox": {"vita": (95.33, 1.16), "fm": (85.33, 2.31), "dp": (85.33, 1.16), "act": (72.0, 5.29)},
}


def paper_success(task: str, policy: str) -> tuple[float, float] | None:
    """(mean, std) of the paper's success rate in [0, 1] for a built-in policy on a task, else ``None``."""
    entry = PAPER_SUCCESS.get(task, {}).get(policy)
    return None if entry is None else (entry[0] / 100.0, entry[1] / 100.0)


def with_paper(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` (a leaderboard) with the paper's ``paper_success_mean`` and ``paper_success_std`` beside each row."""
    numbers = [paper_success(t, p) for t, p in zip(table["task"], table["policy"])]
    out = table.copy()
    out["paper_success_mean"] = [n[0] if n else float("nan") for n in numbers]
    out["paper_success_std"] = [n[1] if n else float("nan") for n in numbers]
    return out
