"""``vita-bench compare A B``: do two configurations (or two result rows) differ in success?

Selecting and testing is :mod:`vita_bench.leaderboard.compare`; this module parses and prints.
"""

from __future__ import annotations

from vita_bench.cli.options import DEFAULT_RESULTS

SELECTORS = ("TASK/POLICY (e.g. PushT/vita), or a prefix of a config_id (all its seeds), run_id (one seed) or "
             "row_id (one evaluation), each optionally followed by @PROTOCOL_ID_PREFIX")


def _percent(rate: float) -> str:
    return f"{100 * rate:.1f}%"


def report(result) -> list[str]:
    """The printed lines of a :class:`~vita_bench.leaderboard.compare.Comparison`."""
    from vita_bench.significance import ALPHA, POWER

    lines = []
    for name, side in (("A", result.a), ("B", result.b)):
        low, high = side.interval
        lines.append(f"{name}  {side.selector} ({side.describe()}): {side.successes}/{side.episodes} = "
                     f"{_percent(side.rate)}, 95% interval {_percent(low)}-{_percent(high)}, select {result.select}")
    lines.append(f"difference A - B: {100 * result.difference:+.1f} points")
    lines.append(f"episodes: p = {result.episodes.p_value:.3g}, {result.episodes.method}")
    if result.seeds is None:
        lines.append("seeds: no test across seeds (it needs two or more seeds on each side)")
    else:
        lines.append(f"seeds: p = {result.seeds.p_value:.3g}, {result.seeds.method}")
    needed = result.needed_per_side
    target = f"at alpha {ALPHA:g} with power {POWER:g}"
    if needed is None:
        lines.append(f"to separate them: no number of episodes (both rates are {_percent(result.a.rate)})")
    elif result.episodes.p_value < ALPHA:
        lines.append(f"to separate them: these episodes already do (p < {ALPHA:g}); at these rates {needed} per "
                     f"side would detect the difference {target}")
    else:
        more = ", ".join(f"{max(0, needed - side.episodes)} more on {name}" for name, side in
                         (("A", result.a), ("B", result.b)))
        lines.append(f"to separate them: about {needed} episodes per side {target}, if the rates stay as they are "
                     f"({more})")
    return lines


def cmd_compare(args) -> int:
    from vita_bench.leaderboard.compare import compare
    from vita_bench.leaderboard.results import read_results

    result = compare(read_results(args.results), args.a, args.b, select=args.select)
    print("\n".join(report(result)))
    return 0


def register(sub) -> None:
    """The ``compare`` command."""
    p = sub.add_parser("compare", help="do two configurations or rows differ? exact tests and episodes needed",
                       description="Compare the success of two configurations (all their seeds) or two result "
                                   "rows of a results store: the difference, an exact test on the episodes "
                                   "(Barnard's; Fisher's beyond 200 episodes a side), a permutation test across "
                                   "seeds, and the episodes per side that would separate them (alpha 0.05, "
                                   "power 0.8).")
    p.add_argument("a", metavar="A", help=SELECTORS)
    p.add_argument("b", metavar="B", help="the other side, selected the same way")
    p.add_argument("--results", default=DEFAULT_RESULTS, help=f"results store (default {DEFAULT_RESULTS})")
    p.add_argument("--select", choices=["last", "best"], default="last",
                   help="each seed's success: last (the evaluated checkpoint) or best (the best periodic "
                        "evaluation during training), as in vita-bench leaderboard (default last)")
    p.set_defaults(func=cmd_compare)
