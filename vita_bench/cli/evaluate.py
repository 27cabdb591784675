"""``vita-bench eval``: evaluate a run (training it first if needed) or a checkpoint file into the results store."""

from __future__ import annotations

import contextlib
from pathlib import Path

from vita_bench.cli.context import (
    execution_from_args,
    plan_from_args,
    print_measurements,
    print_result,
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
        importing = path.suffix != ".pt" and args.policy is not None and pipeline.imports_checkpoints(args.policy)
        _refuse_flags_a_checkpoint_ignores(args, importing)
        if importing:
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
                raise UsageError(f"{path} holds {'an' if run.obs_mode == 'image' else 'a'} {run.obs_mode}-observation "
                                 f"{run.policy!r} policy for task "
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


IGNORED_WITH_CHECKPOINT = ("seed", "preset", "set", "steps", "batch_size", "demo_episodes", "demo_seed", "demos_path",
                           "data", "runs", "run_dir", "eval_every", "eval_episodes", "demo_workers", "log")
"""Flags that name or train a run: a checkpoint file already is one, so with --checkpoint they could only
be ignored (an imported model file still takes --set, --runs and --run-dir: see IMPORT_FLAGS)."""
IMPORT_FLAGS = ("set", "runs", "run_dir")


def _refuse_flags_a_checkpoint_ignores(args, importing: bool) -> None:
    """With --checkpoint, a flag from :data:`IGNORED_WITH_CHECKPOINT` given a value other than its
    default is refused in one line (it used to be ignored silently, e.g. ``--set lr=0.5``)."""
    given = [name for name in IGNORED_WITH_CHECKPOINT
             if getattr(args, name) != args.flag_defaults[name] and not (importing and name in IMPORT_FLAGS)]
    if given:
        flags = ", ".join("--" + name.replace("_", "-") for name in given)
        raise UsageError(f"{flags} cannot apply with --checkpoint FILE: the file holds its run's config and training; "
                         "leave {} out, or evaluate the run the flags name without --checkpoint".format(
                             "it" if len(given) == 1 else "them"))


def cmd_eval(args) -> int:
    from vita_bench import pipeline
    from vita_bench.evaluation.eval_info import video_staging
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
                            runtime=args.runtime, action_steps=args.action_steps)
    pipeline.check_results(workspace.results)  # refuse before the work if the store can't take the row
    videos = video_request_from_args(args)
    if videos is not None and args.task is not None:  # before any training, when the task is named
        from vita_bench.evaluation.video import check_video_space

        check_video_space(args.task, videos, workspace.results.parent, min(execution.envs, args.episodes))
    checkpoint, run = _checkpoint_to_evaluate(args, protocol, workspace, execution)
    with contextlib.ExitStack() as stack:
        recorder = None
        if videos is not None:
            from vita_bench.evaluation.video import EpisodeVideos, check_video_space

            if args.task is None:  # the task of a --checkpoint file is known only now, still before the rollouts
                check_video_space(run.task, videos, workspace.results.parent, min(execution.envs, args.episodes))
            recorder = EpisodeVideos(run.task, videos, stack.enter_context(video_staging(workspace.results)))
        result = pipeline.evaluate(checkpoint, protocol, execution, recorder)
        path, outputs = pipeline.record(result, workspace.results, recorder.finish() if recorder else [])
    row = result.row
    print_result(result)
    print_measurements(row)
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
                        "native bf16) or int8 (CPU: dynamic int8 Linear layers; with --runtime onnx the whole graph "
                        "in int8 by ONNX Runtime, calibrated on the task's expert observations); part of the protocol")
    p.add_argument("--runtime", default="eager",
                   help="inference runtime of rollouts and latency: eager (default), compile (torch.compile with "
                        "inductor freezing) or onnx (ONNX Runtime, CPU, fp32 or int8; the 'onnx' extra; the graph is "
                        "cached beside the checkpoint); part of the protocol")
    p.add_argument("--action-steps", type=positive_int, default=None, metavar="K",
                   help="actions executed of each predicted chunk before the next prediction, 1 to the chunk's "
                        "length (default: the policy's own, 8 for vita, fm, dp and act); part of the protocol. "
                        "Periodic evaluations during training use the policy's own")
    add_video_args(p, "evaluation")
    p.set_defaults(func=cmd_eval, flag_defaults={name: p.get_default(name) for name in IGNORED_WITH_CHECKPOINT})
