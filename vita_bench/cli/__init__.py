"""The ``vita-bench`` command line: parses arguments and calls the library, nothing more.

``app`` builds the parser and turns failures into one error line and an exit code; ``options``
holds the flag types and the flag groups commands share; ``context`` what commands build from
their flags (the workspace, the execution, the planned run); every other module is one command or
a pair of related ones, each with its ``register(sub)`` (its parser) and its ``cmd_*`` handler.
Modules import torch and the simulators only inside their handlers, so ``vita-bench --help`` and
``vita-bench tasks`` start without them (``tests/test_cli_imports.py``).
"""

from vita_bench.cli.app import build_parser, main
from vita_bench.cli.catalog import show_policy, task_table
from vita_bench.cli.options import HelpFormatter

__all__ = ["HelpFormatter", "build_parser", "main", "show_policy", "task_table"]
