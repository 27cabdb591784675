"""What commands build from their parsed flags: the workspace, the execution, the planned run,
training options, video requests, and the one-line result they print."""

from __future__ import annotations

import importlib.util

from vita_bench.cli.options import parse_overrides
from vita_bench.errors import UsageError
from vita_bench.workspace import DEFAULT_DATA, DEFAULT_RESULTS, DEFAULT_RUNS, Workspace


def workspace_from_args(args) -> Workspace:
    """Where the command's files live: ``--data``, ``--runs``, ``--run-dir`` and ``--results``, as far
    as the command has them."""
    return Workspace(data=getattr(args, "data", DEFAULT_DATA), runs=getattr(args, "runs", DEFAULT_RUNS),
                     results=getattr(args, "results", DEFAULT_RESULTS), run_dir=getattr(args, "run_dir", None) or None)


def execution_from_args(args):
    from vita_bench.pipeline import Execution
    from vita_bench.policies.runner import resolve_device

    return Execution(envs=args.envs, vectorization=args.vectorization, batch_inference=args.batch_inference,
                     device=resolve_device(args.device), demo_workers=args.demo_workers, progress=not args.quiet)


OBS_DEFAULT_LINE = ("observation: image (the default, the paper's setting; --obs state trains on proprio + "
                    "environment state, as the CPU examples do)")


def plan_from_args(args, workspace: Workspace, execution, choose_recipe: bool = True):
    """The run the flags name on this machine (:func:`vita_bench.pipeline.plan`: it may take the CPU
    image recipe), or exactly as named when ``choose_recipe`` is off (a torchrun rank)."""
    from vita_bench import pipeline

    if args.obs is None and choose_recipe:  # the default is easy to miss: every CPU example says --obs state
        execution.say(OBS_DEFAULT_LINE)
    request = pipeline.RunRequest(args.task, args.policy, args.obs or "image", args.preset, parse_overrides(args.set),
                                  args.seed, args.steps, args.batch_size, args.demo_episodes, args.demo_seed,
                                  args.demos_path)
    return pipeline.plan(request, workspace, execution, choose_recipe)


def train_options_from_args(args):
    from vita_bench.training.trainer import TrainOptions

    if args.log == "tensorboard" and importlib.util.find_spec("tensorboard") is None:  # before demos and training
        raise UsageError("--log tensorboard needs the tensorboard package (pip install 'vita-bench[tensorboard]'); "
                         "valid without it: --log csv")
    return TrainOptions(eval_every=args.eval_every, eval_episodes=args.eval_episodes, eval_seed=args.eval_seed,
                        tensorboard=args.log == "tensorboard")


def video_request_from_args(args):
    """``--videos N --videos-of WHICH`` as a checked VideoRequest, or None without ``--videos``."""
    if not args.videos:
        return None
    from vita_bench.evaluation.video import VideoRequest

    return VideoRequest(args.videos, args.videos_of).validate()


def print_measurements(row) -> None:
    """The latency and memory lines of an evaluated row (eval and rl print the same)."""
    print(f"latency per chunk (batch 1, {row.device}): {row.latency_ms_median:.2f} ms median, "
          f"{row.latency_ms_p90:.2f} ms p90; head only {row.head_latency_ms_median:.2f} / "
          f"{row.head_latency_ms_p90:.2f} ms")
    print(f"peak inference memory (head): {row.peak_infer_mem_bytes / 2**20:.2f} MiB "
          f"[{row.memory_method}]; parameters {row.params_total / 1e6:.2f} M "
          f"({row.params_head / 1e6:.2f} M without the observation encoder)")


def print_result(result) -> None:
    """An evaluation's summary line, and how many of its episodes the physics cut short."""
    row = result.row
    metric = f", mean {row.metric_name} {row.metric_mean:.3f}" if row.metric_name else ""
    print(f"{row.task} / {row.policy} ({row.obs_mode} obs, run {row.run_id}, seed {row.seed}, "
          f"{row.checkpoint_step} steps): success {row.success_rate:.0%} over {row.episodes} episodes "
          f"(95% CI {row.success_ci_low:.0%}-{row.success_ci_high:.0%}){metric}")
    if result.unstable_episodes:
        seeds = [result.episodes[k].seed for k in result.unstable_episodes]
        shown = ", ".join(map(str, seeds[:10])) + (", ..." if len(seeds) > 10 else "")
        print(f"{len(result.unstable_episodes)} of {row.episodes} episodes ended early: MuJoCo found the physics "
              f"unstable and reset it (seeds {shown}); they count as they stood")
