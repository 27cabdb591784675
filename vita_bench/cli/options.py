"""The parser's building blocks: argparse classes, flag types, defaults and the flag groups commands share.

Only the standard library and :mod:`vita_bench.errors` are imported at module level, so building
the whole parser (``vita-bench --help``) imports neither torch nor the environments' simulators.
"""

from __future__ import annotations

import argparse
import os
import textwrap
from collections.abc import Callable

from vita_bench.errors import UsageError
from vita_bench.imagesize import parse_hxw
from vita_bench.workspace import DEFAULT_DATA, DEFAULT_RESULTS, DEFAULT_RUNS  # noqa: F401  (re-exported: the flags' defaults)

DEFAULT_DEMO_WORKERS = min(8, os.cpu_count() or 1)
DEFAULT_ENVS = min(25, os.cpu_count() or 1)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions and epilogs as written; every option's help ends with its default.

    A help text that already says its default in words (``default: the task's``) is left alone,
    and so are switches (``store_true``), whose default is always off.
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if ("default" in text or not action.option_strings or action.required or action.default is argparse.SUPPRESS
                or isinstance(action, (argparse._StoreTrueAction, argparse._VersionAction))):
            return text
        return f"{text} (default: {'none' if action.default is None else '%(default)s'})".strip()


class Parser(argparse.ArgumentParser):
    """argparse that reports a bad command line in one line (and where to look), not the usage block.

    ``epilog`` may be a function: it is called only when the help is shown (listing the policies
    loads every plugin, which a normal command should not pay for).
    """

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        kwargs.setdefault("allow_abbrev", False)  # `--episode 5` must not silently mean --episodes
        if "\n" not in (kwargs.get("description") or "\n"):  # one-paragraph descriptions are wrapped here
            kwargs["description"] = textwrap.fill(kwargs["description"], 96)
        super().__init__(*args, **kwargs)

    def format_help(self) -> str:
        if callable(self.epilog):
            self.epilog = self.epilog()
        return super().format_help()

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see `{self._help_prog} --help`)\n")

    _help_prog = property(lambda self: getattr(self, "_command_prog", None) or self.prog)
    """Whose help the error line points to: the subcommand's when one was chosen (see parse_args)."""

    def parse_args(self, args=None, namespace=None):
        """As argparse's, but an unknown flag after a subcommand points to that subcommand's help
        (argparse reports it from the top-level parser, whose help does not list the flag)."""
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            command = getattr(parsed, "command", None)
            nested = getattr(parsed, command, None) if command else None  # `plot curves`: dest is the command
            self._command_prog = (f"{self.prog} {command}" + (f" {nested}" if isinstance(nested, str) else "")
                                  if command else None)
            self.error(f"unrecognized arguments: {' '.join(extras)}")
        return parsed


def whole_number(minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    """A ``type=`` function accepting whole numbers in ``[minimum, maximum]``; argparse exits 2 otherwise."""
    wanted = f">= {minimum}" if maximum is None else f"from {minimum} to {maximum}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"expected a whole number {wanted}, got {text!r}") from None
        if value < minimum or (maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(f"expected a whole number {wanted}, got {value}")
        return value

    parse.__name__ = f"whole number {wanted}"  # what argparse names in its fallback message
    return parse


def image_size(text: str) -> tuple[int, int]:
    """``HxW`` with both sides whole numbers >= 1 (e.g. ``240x320``), as ``(H, W)``."""
    try:
        return parse_hxw(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def camera_list(text: str) -> str | tuple[str, ...]:
    """``all`` or comma-separated camera names (``zed_cam_left,wrist_cam_left``); the task checks the names."""
    if text.strip() == "all":
        return "all"
    names = tuple(n.strip() for n in text.split(","))
    if not all(names):
        raise argparse.ArgumentTypeError(f"expected all or comma-separated camera names, got {text!r}")
    return names


def precision_list(text: str) -> tuple[str, ...]:
    """One precision or a comma-separated list (``fp32,int8``), each named once."""
    from vita_bench.runspec import PRECISIONS

    values = tuple(dict.fromkeys(v.strip() for v in text.split(",") if v.strip()))
    if not values or any(v not in PRECISIONS for v in values):
        raise argparse.ArgumentTypeError(f"expected precisions from {', '.join(PRECISIONS)} (comma-separated), "
                                         f"got {text!r}")
    return values


def name_list(text: str) -> tuple[str, ...]:
    """Comma-separated names, each kept once in order (the command checks them)."""
    return tuple(dict.fromkeys(v.strip() for v in text.split(",") if v.strip()))


def parse_overrides(pairs: list[str] | None) -> dict[str, str]:
    """Repeated ``--set KEY=VALUE`` as a dict (the config checks the keys and values)."""
    out = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise UsageError(f"bad --set {pair!r}: expected key=value")
        out[key.strip()] = value.strip()
    return out


positive_int = whole_number(1)
nonnegative_int = whole_number(0)
seed_int = whole_number(0, 2**32 - 1)


def task_name(text: str) -> str:
    """``--task``: a registered task in any letter case, as its canonical name (an unknown name is
    passed on, and refused with the valid ones where it is used)."""
    from vita_bench.envs import get_task

    try:
        return get_task(text).name
    except UsageError:
        return text


def task_names() -> str:
    from vita_bench.envs import TASKS

    return ", ".join(TASKS)


def policy_epilog() -> str:
    """The registered policies with their variants and presets (from the cached policy cards)."""
    from vita_bench.policies.cards import policy_cards

    lines = ["policies (variants: --set variant=NAME; presets: --preset NAME):"]
    for name, card in policy_cards().items():
        if card.error:
            lines.append(f"  {name:<8} broken: {card.error}")
            continue
        variants = ", ".join(card.variants) or "-"
        presets = ", ".join(card.presets) or "-"
        lines.append(f"  {name:<8} variants: {variants}; presets: {presets}")
    lines.append("`vita-bench policies --show NAME` lists a policy's config fields.")
    return "\n".join(lines)


def add_run_args(p, required: bool = True) -> None:
    """The flags that name a run (its RunSpec), and how its demos are found or made."""
    p.add_argument("--policy", required=required,
                   help="a registered policy (listed below and by `vita-bench policies`)")
    p.add_argument("--task", required=required, type=task_name, metavar="TASK",
                   help=f"one of {task_names()} (any letter case)")
    p.add_argument("--obs", choices=["image", "state"], default=None,
                   help="observation mode: image (+ proprio, the paper's setting; default: image) or state "
                        "(proprio + environment state)")
    p.add_argument("--seed", type=seed_int, default=42, help="training seed")
    p.add_argument("--preset", default=None,
                   help="named config preset of the policy: paper (the config's defaults) or e.g. cpu (the CPU "
                        "recipe; with images, the task family's CPU image recipe). Default: paper, except "
                        "that image training on a machine without CUDA picks cpu and says why")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a field of the policy's config, repeatable, e.g. variant=grid "
                        "(default: none; fields: `vita-bench policies --show POLICY`)")
    p.add_argument("--steps", type=positive_int, default=None,
                   help="total training budget in steps, part of the run's identity (default: the task's, "
                        "see `vita-bench tasks`; the CPU image recipe has its own)")
    p.add_argument("--batch-size", type=positive_int, default=None,
                   help="training batch size (default: 128; 64 under the CPU image recipe)")
    p.add_argument("--demo-episodes", type=positive_int, default=None,
                   help="scripted demos the run trains on (default: the paper's count)")
    p.add_argument("--demo-seed", type=seed_int, default=0, help="seed of the first demo attempt")
    p.add_argument("--demos-path", default=None,
                   help="train on this episode store (default: none, scripted demos under --data)")
    p.add_argument("--data", default=DEFAULT_DATA, help="root of the demo stores")
    p.add_argument("--runs", default=DEFAULT_RUNS, help="root of run directories")
    p.add_argument("--run-dir", default=None, help="run directory (default: RUNS/TASK/<run name and id>)")


def add_rollout_args(p) -> None:
    """How evaluation episodes are seeded and run (eval, train's periodic evaluation, rl)."""
    p.add_argument("--eval-seed", type=seed_int, default=100_000,
                   help="seed of evaluation episode 0; episode k runs seed + k")
    p.add_argument("--envs", type=positive_int, default=DEFAULT_ENVS,
                   help="parallel evaluation environments (default here: %(default)s, the CPUs, at most 25)")
    p.add_argument("--vectorization", choices=["async", "sync"], default="async",
                   help="worker processes (async) or one process (sync)")


def add_execution_args(p) -> None:
    """How the work runs: never part of an identity."""
    p.add_argument("--device", default="auto", help="auto (CUDA, then MPS, then the CPU), cpu, cuda or mps")
    p.add_argument("--demo-workers", type=positive_int, default=DEFAULT_DEMO_WORKERS,
                   help="processes that generate missing demos (default here: %(default)s, the CPUs, at most 8)")
    p.add_argument("--eval-episodes", type=positive_int, default=50, help="episodes per periodic evaluation")
    add_rollout_args(p)
    p.add_argument("--batch-inference", action="store_true",
                   help="batch the episodes that need a chunk at the same step (faster on a GPU; results then "
                        "depend on --envs in the last bits)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--log", choices=["csv", "tensorboard"], default="csv",
                   help="training logs: train_log.csv (default), or that plus TensorBoard events in RUN_DIR/tensorboard")


def add_video_args(p, what: str) -> None:
    from vita_bench.evaluation.video import VIDEO_SELECTIONS

    p.add_argument("--videos", type=positive_int, default=None, metavar="N",
                   help=f"write mp4 videos of N {what} episodes (the task's cameras at viewing size; "
                        "seed, outcome and length in the file name, seed and step drawn on each frame)")
    p.add_argument("--videos-of", choices=VIDEO_SELECTIONS, default="first",
                   help="which episodes --videos shows: the first, or the first failures or successes "
                        "by episode index (default first)")
