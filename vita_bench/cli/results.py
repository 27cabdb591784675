"""``vita-bench leaderboard`` and ``vita-bench plot``: tables and figures from results and runs."""

from __future__ import annotations

from pathlib import Path

from vita_bench.cli.options import DEFAULT_RESULTS, Parser

LEADERBOARD_LEAD = {"csv": ("task", "policy", "variant", "obs_mode"), "md": ("task", "policy"),
                    "tex": ("task", "policy")}
"""The first columns of a leaderboard table per format: how a table ``--out`` may replace is recognized."""


def success_threshold(text: str) -> float:
    import argparse

    from vita_bench.errors import UsageError
    from vita_bench.leaderboard.time_to import parse_threshold

    try:
        return parse_threshold(text)
    except UsageError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def cmd_leaderboard(args) -> int:
    from vita_bench.fileio import check_apart
    from vita_bench.leaderboard.aggregate import compact, leaderboard
    from vita_bench.leaderboard.paper import with_paper
    from vita_bench.leaderboard.results import read_results, write_table
    from vita_bench.outputs import claim_file, table_with_columns

    results = read_results(args.results)  # a missing or foreign store is refused first, as by every reader
    out = Path(args.out) if args.out else Path(args.results).parent / f"leaderboard.{args.format}"
    check_apart(args.results, out)  # a table over its own results store would lose every row
    claim_file(out, "a leaderboard table", table_with_columns(args.format, LEADERBOARD_LEAD[args.format]))
    table = leaderboard(results, select=args.select, time_to=args.time_to, clock=args.clock)
    if args.paper and not table.empty:
        table = with_paper(table)
    write_table(table if args.format == "csv" else compact(table), out, args.format)
    if not table.empty:
        print(compact(table).to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"wrote {len(table)} rows to {out}")
    return 0


def curves_beside(runs: list[str]) -> Path:
    """``plot curves``' default output: ``curves`` in the one run's directory, or in the runs' common parent."""
    import os

    dirs = [Path(r).parent if Path(r).suffix == ".csv" else Path(r) for r in runs]
    return (dirs[0] if len(dirs) == 1 else Path(os.path.commonpath([d.absolute() for d in dirs]))) / "curves"


def cmd_plot_curves(args) -> int:
    from vita_bench.plots import plot_curves

    paths = plot_curves(args.runs, args.out or curves_beside(args.runs), x=args.x)
    print(f"wrote {' and '.join(map(str, paths))}")
    return 0


def cmd_plot_leaderboard(args) -> int:
    from vita_bench.leaderboard.aggregate import leaderboard
    from vita_bench.leaderboard.results import read_results
    from vita_bench.plots import plot_leaderboard

    out = args.out or Path(args.results).parent / "leaderboard"
    paths = plot_leaderboard(leaderboard(read_results(args.results)), out)
    print(f"wrote {' and '.join(map(str, paths))}")
    return 0


def register(sub) -> None:
    """The ``leaderboard`` and ``plot`` commands."""
    p = sub.add_parser("leaderboard", help="results store -> leaderboard table",
                       description="Average the results store's rows over seeds into a leaderboard.")
    p.add_argument("--results", default=DEFAULT_RESULTS, help=f"results store (default {DEFAULT_RESULTS})")
    p.add_argument("--format", choices=["csv", "md", "tex"], default="csv",
                   help="csv (every column), md or tex (the compact table papers and READMEs show)")
    p.add_argument("--out", default=None,
                   help="output file (default: leaderboard.<format> beside --results); a file there is replaced "
                        "only if it is a leaderboard table, never a results store")
    p.add_argument("--select", choices=["last", "best"], default="last",
                   help="each seed's success: last (the evaluated checkpoint, the suite's) or best (the best "
                        "periodic evaluation during training, the paper's protocol)")
    p.add_argument("--paper", action="store_true", help="add the VITA paper's success rate for the task and policy")
    p.add_argument("--time-to", type=success_threshold, default=None, metavar="RATE",
                   help="add the training minutes until a periodic evaluation first reached RATE (0.5 or 50%%)")
    p.add_argument("--clock", choices=["cpu", "wall"], default="cpu",
                   help="the minutes of --time-to: this process's CPU time (default) or wall clock")
    p.set_defaults(func=cmd_leaderboard)
    p = sub.add_parser("plot", help="figures (PNG and SVG): training curves, leaderboard success")
    plots = p.add_subparsers(dest="plot", required=True, metavar="FIGURE", parser_class=Parser)
    q = plots.add_parser("curves", help="loss, loss terms, periodic success and progress over steps, runs overlaid")
    q.add_argument("runs", nargs="+", metavar="RUN", help="run directories (or their train_log.csv)")
    q.add_argument("--out", default=None,
                   help="output path without extension (default: curves in the run's directory, or in the runs' "
                        "common parent)")
    q.add_argument("--x", choices=["steps", "minutes", "wall-minutes"], default="steps",
                   help="x axis: training steps, CPU minutes or wall minutes of training (periodic evaluations excluded)")
    q.set_defaults(func=cmd_plot_curves)
    q = plots.add_parser("leaderboard", help="success with 95%% intervals per task and configuration")
    q.add_argument("--results", default=DEFAULT_RESULTS, help=f"results store (default {DEFAULT_RESULTS})")
    q.add_argument("--out", default=None,
                   help="output path without extension (default: leaderboard beside --results)")
    q.set_defaults(func=cmd_plot_leaderboard)
