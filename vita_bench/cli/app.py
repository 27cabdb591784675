"""The ``vita-bench`` entry point: the parser of every command, and one error line and exit code per failure."""

from __future__ import annotations

import argparse
import os
import sys

from vita_bench.cli import bench, catalog, compare, datasets, demos, evaluate, results, rl, store, sweep, train
from vita_bench.cli.options import Parser
from vita_bench.errors import PluginError, UsageError
from vita_bench.version import __version__

DESCRIPTION = """\
Benchmark visuomotor imitation-learning policies (VITA, FM, DP, ACT and plugins) on simulated
manipulation tasks: generate scripted demonstrations, train a policy, evaluate its success rate
(with a 95% interval), latency and memory into a results store, and build a leaderboard.

typical use:
  vita-bench tasks                                      the tasks and their training budgets
  vita-bench policies --show vita                       a policy's variants, presets and config
  vita-bench eval --policy vita --task PushT --obs state --preset cpu
                                                        demos, training and 50 episodes, as needed
  vita-bench leaderboard --format md                    the results as a table

`vita-bench COMMAND --help` lists a command's flags with their defaults."""


REGISTRARS = (catalog.register, demos.register, train.register, evaluate.register, bench.register, rl.register,
              results.register, store.register, compare.register, datasets.register, sweep.register)
"""The commands in the order the help lists them; each module adds its commands' parsers."""


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="vita-bench", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"vita-bench {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)
    for register in REGISTRARS:
        register(sub)
    return parser


def _rank() -> str | None:
    """This process's rank when torchrun started it as one of several, else ``None``."""
    if os.environ.get("WORLD_SIZE", "1") not in ("", "1") and "RANK" in os.environ:
        return os.environ["RANK"]
    return None


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    rank = _rank()
    who = "vita-bench" if rank is None else f"vita-bench (rank {rank})"  # who prints an error line
    try:
        if rank is not None and args.command != "train":  # N ranks would each evaluate and append a row
            raise UsageError(f"`vita-bench {args.command}` runs in one process; only `train` runs in several "
                             "under torchrun")
        return args.func(args)
    except PluginError as exc:
        print(f"{who}: plugin error: {exc}", file=sys.stderr)
        return 3
    except UsageError as exc:
        print(f"{who}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader of stdout left (`vita-bench tasks | head`): nothing to report
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
        return 128 + 13  # a shell's status for SIGPIPE
    except OSError as exc:  # a disk that filled up or a path that vanished mid-run: still one line
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"{who}: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{who}: interrupted; checkpoints and results written so far are kept", file=sys.stderr)
        return 130
