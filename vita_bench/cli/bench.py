"""``vita-bench bench``: the efficiency table's flags, and the table printed and written.

The measuring is :mod:`vita_bench.evaluation.bench` (imported when the command runs: it needs torch).
"""

from __future__ import annotations

from vita_bench.cli.options import image_size, name_list, positive_int, precision_list
from vita_bench.errors import UsageError

LATENCY_SECONDS = 3.0
"""Shown in ``--calls``' help; the same budget as :data:`vita_bench.evaluation.bench.LATENCY_SECONDS`."""
COLUMNS = ["variant", "preset", "image", "precision", "runtime", "params_m", "cond_params_m", "latency_ms",
           "head_latency_ms", "head_latency_p90_ms", "head_over_whole", "infer_mem_mib", "head_mib_read", "roofline_ms",
           "roofline_x",
           "train_mem_mib", "train_step_ms", "head_latency_x_vita", "infer_mem_x_vita"]
"""The printed columns (``--out`` writes every column)."""
TABLE_LEAD = ("task", "device")
"""The first columns of every bench table (:func:`vita_bench.evaluation.bench.run_bench`): how a table
``--out`` may replace is recognized."""


def add_arguments(p) -> None:
    p.add_argument("--task", default=None, help="take dimensions and camera from a task (e.g. ThreadNeedle)")
    p.add_argument("--action-dim", type=positive_int, default=21, help="without --task (default 21, AV-ALOHA)")
    p.add_argument("--state-dim", type=positive_int, default=21, help="without --task (default 21)")
    p.add_argument("--image-size", type=image_size, default=(240, 320),
                   help="HxW of the one camera without --task (default 240x320)")
    p.add_argument("--policies", default="all",
                   help="comma-separated policy names: built-ins give their Table 1 variants, any other registered "
                        "policy (plugins too) is built with its default config (default all built-in variants)")
    p.add_argument("--device", default="auto", help="auto (CUDA, then MPS, then the CPU), cpu, cuda or mps")
    p.add_argument("--preset", default=None,
                   help="build each policy from this preset of its config, e.g. cpu (with --task: the CPU image "
                        "recipe's camera size too); default: the paper's sizes")
    p.add_argument("--precision", type=precision_list, default=("fp32",),
                   help="fp32, bf16, int8 or a comma-separated list: one row per variant and precision (default fp32)")
    p.add_argument("--runtime", type=name_list, default=("eager",),
                   help="eager, compile, onnx or a comma-separated list: one row per variant, precision and "
                        "runtime, each runtime's latency and roofline ratio (default eager; see docs/cli.md)")
    p.add_argument("--calls", type=positive_int, default=50,
                   help=f"timed calls per latency figure, at most {LATENCY_SECONDS:g} s of them (default 50)")
    p.add_argument("--train-steps", type=positive_int, default=2, help="timed fp32 training steps (default 2)")
    p.add_argument("--batch-size", type=positive_int, default=32, help="training batch size (default 32)")
    p.add_argument("--out", default=None, help="write the table as CSV")
    p.add_argument("--plot", default=None, help="write a latency / memory bar chart PNG")


def policy_names(text: str) -> tuple[str, ...]:
    """``--policies``: ``all`` (every built-in variant, the empty tuple) or comma-separated names."""
    if text == "all":
        return ()
    names = tuple(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    if not names:
        from vita_bench.policies.registry import discover

        valid = sorted(n for n, e in discover().items() if e.error is None)
        raise UsageError(f"no policy in --policies {text!r}; valid: all, {', '.join(valid)}")
    return names


def options_from_args(args):
    from vita_bench.evaluation.bench import BenchOptions

    return BenchOptions(task=args.task, action_dim=args.action_dim, state_dim=args.state_dim,
                        image_size=args.image_size, policies=policy_names(args.policies), device=args.device,
                        preset=args.preset, precisions=args.precision, runtimes=args.runtime,
                        calls=args.calls, train_steps=args.train_steps, batch_size=args.batch_size)


def cmd_bench(args) -> int:
    from vita_bench.evaluation.bench import plot, run_bench, table_notes
    from vita_bench.fileio import check_writable
    from vita_bench.leaderboard.results import write_table
    from vita_bench.outputs import claim_file, is_figure, table_with_columns

    options = options_from_args(args)
    # refuse an output it may not replace, or cannot write, before minutes of measuring
    if args.out:
        check_writable(claim_file(args.out, "a bench table", table_with_columns("csv", TABLE_LEAD)))
    if args.plot:
        check_writable(claim_file(args.plot, "a figure", is_figure, flag="--plot"))
    table = run_bench(options)
    print(table[[c for c in COLUMNS if c in table]].to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"device {table.device.iloc[0]}; copy bandwidth {table.bandwidth_gbs.iloc[0]:.1f} GB/s"
          + (", latencies with 1 thread" if table.latency_threads.iloc[0] == 1 else ""))
    for note in table_notes(table):
        print(note)
    if args.out:
        write_table(table, args.out)
        print(f"wrote {args.out}")
    if args.plot:
        plot(table, args.plot)
        print(f"wrote {args.plot}")
    return 0


def register(sub) -> None:
    """The ``bench`` command."""
    p = sub.add_parser("bench", help="efficiency table: parameters, latency, peak memory (Table 1)",
                       description="Build every policy variant at the paper's sizes and measure parameters, "
                                   "latency and peak memory on one device.")
    add_arguments(p)
    p.set_defaults(func=cmd_bench)
