"""``vita-bench eval``: evaluate a run (training it first if needed) or a checkpoint file into the results store."""

from __future__ import annotations

import contextlib
from pathlib import Path

from vita_bench.cli.context import (
    execution_from_args,
    plan_from_args,
    print_row,
    train_options_from_args,
    video_request_from_args,
    workspace_from_args,
)
from vita_bench.cli.options import (
    DEFAULT_RESULTS,
    add_execution_args,
    add_run_args,
    add_video_args,
    nonnegative_int,
    parse_overrides,
    policy_epilog,
    positive_int,
)
from vita_bench.errors import UsageError
from vita_bench.runspec import PRECISIONS


def _checkpoint_to_evaluate(args, protocol, workspace, execution):
    """``--checkpoint`` (checked against any --policy/--task/--obs given), or the run the flags name:
    the checkpoint path and its RunSpec."""
    from vita_bench import pipeline
    from vita_bench.training.checkpoint import Checkpoint

    if args.checkpoint:
        if args.best:
            raise UsageError("--best evaluates a run's best.pt; give either --best with the run's flags or --checkpoint FILE")
        path = Path(args.checkpoint)
        if path.suffix != ".pt" and args.policy is not None and pipeline.imports_checkpoints(args.policy):
            # a foreign file, e.g. model.zip, read by the policy's checkpoint_importer hook
            path = pipeline.import_checkpoint(args.policy, path, args.task, args.obs, parse_overrides(args.set),
                                              workspace, args.vecnormalize)
            print(f"imported {args.checkpoint} as {path}")
        elif args.vecnormalize:
            raise UsageError("--vecnormalize belongs to an SB3 model file: give --policy sb3 --checkpoint model.zip")
        run = Checkpoint.load(path).run
        for flag, given, held in (("--policy", args.policy, run.policy), ("--task", args.task, run.task),
                                  ("--obs", args.obs, run.obs_mode)):
            if given is not None and given != held:
                raise UsageError(f"{path} holds a {run.obs_mode}-observation {run.policy!r} policy for task "
                                 f"{run.task!r}; {flag} {given} contradicts it")
        print(f"evaluating {path} ({run.describe()})")
        return path, run
    if args.policy is None or args.task is None:
        raise UsageError("eval needs --policy and --task, or --checkpoint FILE")
    run = plan_from_args(args, workspace, execution)
    pipeline.ensure_checkpoint(run, workspace, train_options_from_args(args), execution)
    path = pipeline.checkpoint_of(workspace.run_directory(run.spec), protocol)
    print(f"evaluating {path} ({run.spec.describe()})")
    return path, run.spec


def cmd_eval(args) -> int:
    from vita_bench import pipeline
    from vita_bench.evaluation.eval_info import save_eval_outputs, video_staging
    from vita_bench.leaderboard.results import episodes_path
    from vita_bench.policies.precision import check_precision
    from vita_bench.policies.runtimes import check_runtime
    from vita_bench.runspec import EvalProtocol

    kind = "file" if args.checkpoint else ("best" if args.best else "last")
    workspace = workspace_from_args(args)
    execution = execution_from_args(args)
    check_precision(args.precision, execution.device)  # before any training or rollout
    check_runtime(args.runtime, execution.device, args.precision)
    protocol = EvalProtocol(episodes=args.episodes, eval_seed=args.eval_seed, checkpoint=kind, precision=args.precision,
                            runtime=args.runtime)
    pipeline.check_results(workspace.results)  # refuse before the work if the store can't take the row
    videos = video_request_from_args(args)
    checkpoint, run = _checkpoint_to_evaluate(args, protocol, workspace, execution)
    with contextlib.ExitStack() as stack:
        recorder = None
        if videos is not None:
            from vita_bench.evaluation.video import EpisodeVideos

            recorder = EpisodeVideos(run.task, videos, stack.enter_context(video_staging(workspace.results)))
        result = pipeline.evaluate(checkpoint, protocol, execution, recorder)
        path = pipeline.record(result, workspace.results)
        outputs = save_eval_outputs(result, workspace.results, recorder.finish() if recorder else [])
    row = result.row
    print_row(row)
    print(f"latency per chunk (batch 1, {row.device}): {row.latency_ms_median:.2f} ms median, "
          f"{row.latency_ms_p90:.2f} ms p90; head only {row.head_latency_ms_median:.2f} / "
          f"{row.head_latency_ms_p90:.2f} ms")
    print(f"peak inference memory (head): {row.peak_infer_mem_bytes / 2**20:.2f} MiB "
          f"[{row.memory_method}]; parameters {row.params_total / 1e6:.2f} M "
          f"({row.params_head / 1e6:.2f} M without the observation encoder)")
    print(f"appended to {path} (episodes in {episodes_path(path)}); eval_info.json"
          + (" and videos" if videos else "") + f" in {outputs}")
    return 0


def register(sub) -> None:
    """The ``eval`` command."""
    p = sub.add_parser("eval", help="evaluate (success, latency, memory) -> results store",
                       description="Evaluate the run the flags name (training it first if it has no complete "
                                   "checkpoint) or a --checkpoint file, and append a row to the results store.",
                       epilog=policy_epilog)
    add_run_args(p, required=False)
    add_execution_args(p)
    p.add_argument("--checkpoint", default=None,
                   help="evaluate this file (its policy, task and obs mode come from it); default: the run the "
                        "flags name, trained first if it has no complete checkpoint")
    p.add_argument("--best", action="store_true", help="evaluate the run's best.pt instead of last.pt")
    p.add_argument("--vecnormalize", default=None,
                   help="with --policy sb3: the model's VecNormalize statistics (default: vecnormalize.pkl beside "
                        "--checkpoint, if there is one)")
    p.add_argument("--episodes", type=positive_int, default=50, help="evaluation episodes (default 50)")
    p.add_argument("--eval-every", type=nonnegative_int, default=0,
                   help="periodic evaluation if eval has to train (default 0: off)")
    p.add_argument("--results", default=DEFAULT_RESULTS, help=f"results store (default {DEFAULT_RESULTS})")
    p.add_argument("--precision", choices=PRECISIONS, default="fp32",
                   help="inference precision of rollouts and latency: fp32 (default), bf16 (CUDA or a CPU with "
                        "native bf16) or int8 (dynamic int8 Linear layers, CPU); part of the protocol")
    p.add_argument("--runtime", default="eager",
                   help="inference runtime of rollouts and latency: eager (default), compile (torch.compile with "
                        "inductor freezing) or onnx (ONNX Runtime, CPU, fp32; the 'onnx' extra; the graph is cached "
                        "beside the checkpoint); part of the protocol")
    add_video_args(p, "evaluation")
    p.set_defaults(func=cmd_eval)
