"""Two configurations (or two result rows) of a results store, side by side, with the statistics of
:mod:`vita_bench.significance`: ``vita-bench compare A B``.

A selector names the rows of one side:

- ``TASK/POLICY`` (``PushT/vita``): the configuration of that task and policy, all its seeds;
- a prefix (4 hex digits or more) of a ``config_id`` (all its seeds), a ``run_id`` (that seed's
  row) or a ``row_id`` (that one evaluation);
- either followed by ``@PROTOCOL``, a ``protocol_id`` prefix, when the configuration was evaluated
  under several protocols.

The rows are those the leaderboard takes (each run's newest row per protocol and device, the
success ``select`` names: ``last`` or ``best``), and they must be one configuration under one
protocol on one device: anything else is one error line listing the candidates as selectors.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import pandas as pd

from vita_bench.errors import UsageError
from vita_bench.leaderboard.aggregate import GROUP, selected_rows
from vita_bench.significance import (
    ALPHA,
    POWER,
    Significance,
    episodes_test,
    episodes_to_separate,
    seeds_test,
)
from vita_bench.stats import seeds_wilson_interval

MIN_PREFIX = 4
ID_COLUMNS = ("config_id", "run_id", "row_id")
"""What a hex selector may be a prefix of, in this order of reach (a configuration, a run, a row)."""


@dataclass(frozen=True)
class Side:
    """One side of a comparison: the rows of one configuration under one protocol on one device."""

    selector: str
    rows: pd.DataFrame

    @property
    def successes(self) -> int:
        return int(self.rows["successes"].sum())

    @property
    def episodes(self) -> int:
        return int(self.rows["episodes"].sum())

    @property
    def rate(self) -> float:
        return self.successes / self.episodes if self.episodes else 0.0

    @property
    def seed_rates(self) -> list[float]:
        return [float(r) for r in self.rows["success_rate"]]

    @property
    def interval(self) -> tuple[float, float]:
        return seeds_wilson_interval([int(s) for s in self.rows["successes"]], [int(n) for n in self.rows["episodes"]])

    def describe(self) -> str:
        """What the rows are: the configuration (its task and policy unless the selector named them) and seeds."""
        first = self.rows.iloc[0]
        seeds = " ".join(str(s) for s in sorted(self.rows["seed"]))
        what = [str(first[c]) for c in ("obs_mode", "preset") if str(first[c])]
        if "/" not in self.selector:
            what.insert(0, f"{first['task']}/{first['policy']}")
        return (f"{', '.join(what)}, {first['steps']} steps; config {first['config_id'][:8]}, "
                f"seed{'s' if len(self.rows) > 1 else ''} {seeds}")


@dataclass(frozen=True)
class Comparison:
    a: Side
    b: Side
    select: str
    episodes: Significance
    seeds: Significance | None
    """``None`` unless each side has at least two seeds."""
    needed_per_side: int | None
    """Episodes per side to separate the observed rates at :data:`ALPHA` with :data:`POWER`; ``None``: equal rates."""

    @property
    def difference(self) -> float:
        return self.a.rate - self.b.rate


def _candidate(rows: pd.DataFrame) -> str:
    """A group of rows as the selector that names exactly it, and what it is."""
    first = rows.iloc[0]
    return (f"{first['config_id'][:8]}@{first['protocol_id'][:8]} ({first['task']}/{first['policy']}, "
            f"{first['obs_mode']}, {first['steps']} steps, {first['episodes']} episodes, {len(rows)} "
            f"seed{'s' if len(rows) > 1 else ''}, {first['device']})")


def select_side(results: pd.DataFrame, selector: str, select: str = "last") -> Side:
    """The rows ``selector`` names (module docstring), or a :class:`UsageError` naming why not."""
    frame = selected_rows(results, select)
    name, _, protocol = selector.partition("@")
    if "/" in name:
        task, _, policy = name.partition("/")
        chosen = frame[(frame["task"] == task) & (frame["policy"] == policy)]
        if chosen.empty:
            pairs = sorted({f"{t}/{p}" for t, p in zip(frame["task"], frame["policy"])})
            raise UsageError(f"no rows for {name!r} (select {select}) in the results store; valid: {', '.join(pairs)}")
    elif re.fullmatch(r"[0-9a-f]+", name) and len(name) >= MIN_PREFIX:
        kinds = {c: frame[frame[c].astype(str).str.startswith(name)] for c in ID_COLUMNS}
        found = [c for c in ID_COLUMNS if not kinds[c].empty]
        if not found:
            raise UsageError(f"no config_id, run_id or row_id starts with {name!r} (select {select}); valid: "
                             "TASK/POLICY or such a prefix (vita-bench leaderboard prints config and run ids)")
        chosen = kinds[found[0]]
    else:
        raise UsageError(f"bad selector {selector!r}; valid: TASK/POLICY (e.g. PushT/vita) or a config_id, run_id or "
                         f"row_id prefix of at least {MIN_PREFIX} hex digits, either optionally @PROTOCOL_ID_PREFIX")
    if protocol:
        chosen = chosen[chosen["protocol_id"].astype(str).str.startswith(protocol)]
        if chosen.empty:
            raise UsageError(f"no rows of {name!r} were evaluated under a protocol_id starting with {protocol!r}")
    groups = [rows for _, rows in chosen.groupby(GROUP, sort=False, dropna=False)]
    if len(groups) > 1:
        listed = "; ".join(_candidate(rows) for rows in groups[:6]) + (" ..." if len(groups) > 6 else "")
        raise UsageError(f"{selector!r} is ambiguous: it matches {len(groups)} configurations, protocols or devices: "
                         f"{listed}; name one by its CONFIG@PROTOCOL selector")
    return Side(selector, groups[0])


def compare(results: pd.DataFrame, a: str, b: str, select: str = "last") -> Comparison:
    """Side A against side B: the exact test on their episodes, the permutation test on their
    seeds (where each has two or more) and the episodes per side that would separate their rates."""
    side_a, side_b = select_side(results, a, select), select_side(results, b, select)
    if set(side_a.rows["row_id"]) & set(side_b.rows["row_id"]):
        raise UsageError(f"{a!r} and {b!r} name the same rows; compare two different configurations or rows")
    return Comparison(side_a, side_b, select,
                      episodes_test(side_a.successes, side_a.episodes, side_b.successes, side_b.episodes),
                      seeds_test(side_a.seed_rates, side_b.seed_rates),
                      episodes_to_separate(side_a.rate, side_b.rate, ALPHA, POWER))
