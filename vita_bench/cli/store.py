"""``vita-bench results repair``: keep a results store's whole rows after a crash cut its last line."""

from __future__ import annotations

from vita_bench.cli.options import DEFAULT_RESULTS, Parser


def cmd_repair(args) -> int:
    from vita_bench.leaderboard.results import repair

    report = repair(args.store)
    if report.upgraded:
        print(f"rewrote {report.upgraded} file(s) of an earlier version in this version's columns")
    if not report.side_files:
        if not report.upgraded:
            print(f"{args.store} holds whole rows only ({report.kept}); nothing to repair")
        return 0
    print(f"kept {report.kept} whole rows; moved {report.moved} cut or garbage lines, byte for byte, to "
          f"{' and '.join(map(str, report.side_files))}")
    return 0


def register(sub) -> None:
    """The ``results`` command and its ``repair`` action."""
    p = sub.add_parser("results", help="maintain a results store (repair: keep the whole rows)",
                       description="Maintain a results store.")
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION", parser_class=Parser)
    q = actions.add_parser("repair", help="keep the whole rows of a store whose line was cut or garbled",
                           description="Rewrite the results store (and its _episodes.csv) atomically with its "
                                       "whole rows; every cut or garbage line goes, byte for byte, to "
                                       "<file>.rejected-<UTC time> beside it. A store of an earlier version "
                                       "gets this version's columns (their values for older rows). A store "
                                       "without such lines is left as it is.")
    q.add_argument("store", nargs="?", default=DEFAULT_RESULTS, metavar="STORE",
                   help=f"the results store (default {DEFAULT_RESULTS})")
    q.set_defaults(func=cmd_repair)
