"""``vita-bench train``: train the run the flags name, in one process or several (torchrun)."""

from __future__ import annotations

import sys

from vita_bench.cli.context import execution_from_args, plan_from_args, train_options_from_args, workspace_from_args
from vita_bench.cli.options import add_execution_args, add_run_args, nonnegative_int, policy_epilog, positive_int
from vita_bench.errors import UsageError


def _without_nproc(argv: list[str]) -> list[str]:
    """The command line the ranks of ``--nproc`` run: the same, less ``--nproc N``."""
    out, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg == "--nproc":
            skip = True
        elif not arg.startswith("--nproc="):
            out.append(arg)
    return out


def cmd_train(args) -> int:
    from vita_bench.pipeline import prepare_ranks, train
    from vita_bench.policies.config import PAPER_PRESET
    from vita_bench.training.distributed import World, relaunch

    world = World.from_env()
    workspace = workspace_from_args(args)
    execution = execution_from_args(args)
    run = plan_from_args(args, workspace, execution, choose_recipe=not world.distributed)
    if args.nproc > 1:
        if world.distributed:
            raise UsageError("--nproc starts its own processes; under torchrun leave it out (torchrun's "
                             "--nproc_per_node chooses them)")
        prepare_ranks(run, args.nproc, workspace, execution)
        # the ranks train the run planned here, not a recipe each of them would choose again
        chosen = ["--preset", run.spec.preset or PAPER_PRESET]
        code = relaunch(args.nproc, _without_nproc(args.argv) + chosen)
        if code:
            print(f"vita-bench: error: training in {args.nproc} processes failed (torchrun exit code {code}; "
                  "the failing rank's error is above)", file=sys.stderr)
        return code
    if not world.is_main:  # rank 0 speaks for the run
        execution.progress = False
        execution.say = lambda _: None
    result = train(run, workspace, train_options_from_args(args), execution)
    if not world.is_main:
        return 0
    print(f"trained {result.trained} steps in {result.seconds:.0f} s (run at step {result.steps} of "
          f"{run.spec.steps}); checkpoint {result.last}"
          + (f"; best periodic success {result.best_success:.0%}" if result.best_success is not None else ""))
    return 0


def register(sub) -> None:
    """The ``train`` command."""
    p = sub.add_parser("train", help="train a policy; checkpoints in a run directory",
                       description="Train the run the flags name (generating its demos if missing); running "
                                   "it again resumes it or says it is complete.", epilog=policy_epilog)
    add_run_args(p)
    add_execution_args(p)
    p.add_argument("--eval-every", type=nonnegative_int, default=200,
                   help="steps between periodic evaluations (0: off)")
    p.add_argument("--nproc", type=positive_int, default=1,
                   help="data-parallel training processes on this machine (torchrun; NCCL on GPUs, gloo on "
                        "CPUs); --batch-size stays the global batch and must divide by it")
    p.set_defaults(func=cmd_train)
