"""The ``vita-bench`` command line: parses arguments and calls the library, nothing more."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from vita_bench.argtypes import whole_number
from vita_bench.errors import PluginError, UsageError
from vita_bench.runspec import PRECISIONS

DEFAULT_DATA = "data"
DEFAULT_RUNS = "runs"
DEFAULT_RESULTS = "results/results.csv"
DEFAULT_LEADERBOARD = "results/leaderboard.csv"
DEFAULT_DEMO_WORKERS = min(8, os.cpu_count() or 1)
DEFAULT_ENVS = min(25, os.cpu_count() or 1)


# -- helpers ---------------------------------------------------------------------------------
class Parser(argparse.ArgumentParser):
    """argparse that reports a bad command line in one line (and where to look), not the usage block."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


positive_int = whole_number(1)
nonnegative_int = whole_number(0)
seed_int = whole_number(0, 2**32 - 1)


def _execution(args):
    from vita_bench.pipeline import Execution
    from vita_bench.policies.runner import resolve_device

    return Execution(envs=args.envs, vectorization=args.vectorization, batch_inference=args.batch_inference,
                     device=resolve_device(args.device), demo_workers=args.demo_workers, progress=not args.quiet)


def _plan(args):
    from vita_bench.pipeline import plan_run
    from vita_bench.policies.config import parse_overrides

    return plan_run(args.task, args.policy, args.obs or "image", args.preset, parse_overrides(args.set), args.seed,
                    args.steps, args.batch_size, args.demo_episodes, args.demo_seed, args.demos_path)


def _train_options(args):
    from vita_bench.training.trainer import TrainOptions

    return TrainOptions(eval_every=args.eval_every, eval_episodes=args.eval_episodes, eval_seed=args.eval_seed)


TASK_COLUMNS = ["task", "family", "id", "action", "state", "env state", "fps", "steps", "camera", "image",
                "paper demos", "default budget"]


def task_table() -> list[str]:
    """The registered tasks as a Markdown table (the README's "Tasks" table is this output)."""
    from vita_bench.envs import TASKS

    lines = ["| " + " | ".join(TASK_COLUMNS) + " |", "|" + "---|" * len(TASK_COLUMNS)]
    for spec in TASKS.values():
        h, w = spec.image_size
        cells = [spec.name, spec.family, f"`{spec.gym_id}`", spec.action_dim, spec.state_dim, spec.env_state_dim,
                 f"{round(spec.fps, 2):g}", spec.max_episode_steps, spec.camera, f"{h}x{w}", spec.paper_demos,
                 spec.default_train_steps]
        lines.append("| " + " | ".join(map(str, cells)) + " |")
    return lines


def cmd_tasks(args) -> int:
    print("\n".join(task_table()))
    return 0


def cmd_policies(args) -> int:
    from vita_bench.policies.registry import discover

    entries = discover()
    broken = 0
    for name, entry in entries.items():
        if entry.error:
            broken += 1
            print(f"{name:<10} BROKEN  {entry.target} ({entry.distribution}): {entry.error}")
        else:
            doc = (entry.policy_class.__doc__ or "").strip().splitlines()
            print(f"{name:<10} ok      {entry.target} ({entry.distribution})" + (f"  {doc[0]}" if doc else ""))
    if not entries:
        print("no policies registered in the entry-point group vita_bench.policies")
    return 0


def cmd_demos(args) -> int:
    from vita_bench.envs import get_task
    from vita_bench.pipeline import Execution, make_demos
    from vita_bench.runspec import DemoSpec

    demos = DemoSpec(episodes=args.episodes or get_task(args.task).paper_demos, seed=args.seed,
                     images=not args.no_images)
    execution = Execution(demo_workers=args.workers, progress=not args.quiet)
    path = make_demos(args.task, demos, args.data, execution, print, args.out)
    print(f"wrote {demos.episodes} episodes to {path}")
    return 0


def cmd_train(args) -> int:
    from vita_bench.pipeline import train_run

    run = _plan(args)
    result = train_run(run, args.data, args.runs, _train_options(args), _execution(args), args.run_dir)
    print(f"trained {result.trained} steps in {result.seconds:.0f} s (run at step {result.steps} of "
          f"{run.spec.steps}); checkpoint {result.last}"
          + (f"; best periodic success {result.best_success:.0%}" if result.best_success is not None else ""))
    return 0


def _checkpoint_to_evaluate(args, protocol, execution) -> Path:
    """``--checkpoint`` (checked against any --policy/--task/--obs given), or the run the flags name."""
    from vita_bench import pipeline
    from vita_bench.training.checkpoint import Checkpoint

    if args.checkpoint:
        if args.best:
            raise UsageError("--best evaluates a run's best.pt; give either --best with the run's flags or --checkpoint FILE")
        path = Path(args.checkpoint)
        run = Checkpoint.load(path).run
        for flag, given, held in (("--policy", args.policy, run.policy), ("--task", args.task, run.task),
                                  ("--obs", args.obs, run.obs_mode)):
            if given is not None and given != held:
                raise UsageError(f"{path} holds a {run.obs_mode}-observation {run.policy!r} policy for task "
                                 f"{run.task!r}; {flag} {given} contradicts it")
        print(f"evaluating {path} ({run.describe()})")
        return path
    if args.policy is None or args.task is None:
        raise UsageError("eval needs --policy and --task, or --checkpoint FILE")
    run = _plan(args)
    directory = Path(args.run_dir) if args.run_dir else pipeline.run_dir(run.spec, args.runs)
    pipeline.ensure_checkpoint(run, args.data, args.runs, _train_options(args), execution, directory)
    path = pipeline.checkpoint_of(directory, protocol)
    print(f"evaluating {path} ({run.spec.describe()})")
    return path


def cmd_eval(args) -> int:
    from vita_bench import pipeline
    from vita_bench.leaderboard.results import episodes_path
    from vita_bench.policies.precision import check_precision
    from vita_bench.runspec import EvalProtocol

    kind = "file" if args.checkpoint else ("best" if args.best else "last")
    protocol = EvalProtocol(episodes=args.episodes, eval_seed=args.eval_seed, checkpoint=kind, precision=args.precision)
    execution = _execution(args)
    check_precision(args.precision, execution.device)  # before any training or rollout
    pipeline.check_results(args.results)  # refuse before the work if the store can't take the row
    checkpoint = _checkpoint_to_evaluate(args, protocol, execution)
    result = pipeline.evaluate(checkpoint, protocol, execution)
    path = pipeline.record(result, args.results)
    row = result.row
    metric = f", mean {row.metric_name} {row.metric_mean:.3f}" if row.metric_name else ""
    print(f"{row.task} / {row.policy} ({row.obs_mode} obs, run {row.run_id}, seed {row.seed}, "
          f"{row.checkpoint_step} steps): success {row.success_rate:.0%} over {row.episodes} episodes "
          f"(95% CI {row.success_ci_low:.0%}-{row.success_ci_high:.0%}){metric}")
    print(f"latency per chunk (batch 1, {row.device}): {row.latency_ms_median:.2f} ms median, "
          f"{row.latency_ms_p90:.2f} ms p90; head only {row.head_latency_ms_median:.2f} / "
          f"{row.head_latency_ms_p90:.2f} ms")
    print(f"peak inference memory (head): {row.peak_infer_mem_bytes / 2**20:.2f} MiB "
          f"[{row.memory_method}]; parameters {row.params_total / 1e6:.2f} M "
          f"({row.params_head / 1e6:.2f} M without the observation encoder)")
    print(f"appended to {path} (episodes in {episodes_path(path)})")
    return 0


def cmd_leaderboard(args) -> int:
    from vita_bench.leaderboard.aggregate import compact, leaderboard
    from vita_bench.leaderboard.results import read_results, write_table

    table = leaderboard(read_results(args.results))
    out = args.out or DEFAULT_LEADERBOARD.replace(".csv", f".{args.format}")
    write_table(table if args.format == "csv" else compact(table), out, args.format)
    if not table.empty:
        print(compact(table).to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"wrote {len(table)} rows to {out}")
    return 0


# -- parser ----------------------------------------------------------------------------------
def _add_run_args(p, required: bool = True) -> None:
    """The flags that name a run (its RunSpec), and how its demos are found or made."""
    p.add_argument("--policy", required=required, help="a policy name from `vita-bench policies`")
    p.add_argument("--task", required=required, help="a task name from `vita-bench tasks`")
    p.add_argument("--obs", choices=["image", "state"], default=None,
                   help="observation mode: image (+ proprio, the paper's setting; default) or state")
    p.add_argument("--seed", type=seed_int, default=42, help="training seed (default 42)")
    p.add_argument("--preset", default=None, help="named config preset of the policy, e.g. cpu")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override any policy config field")
    p.add_argument("--steps", type=positive_int, default=None,
                   help="total training budget in steps, part of the run's identity (default: the task's)")
    p.add_argument("--batch-size", type=positive_int, default=128, help="training batch size (default 128)")
    p.add_argument("--demo-episodes", type=positive_int, default=None,
                   help="scripted demos the run trains on (default: the paper's count)")
    p.add_argument("--demo-seed", type=seed_int, default=0, help="seed of the first demo attempt (default 0)")
    p.add_argument("--demos-path", default=None, help="train on this episode store instead of scripted demos")
    p.add_argument("--data", default=DEFAULT_DATA, help="root of the demo stores (default ./data)")
    p.add_argument("--runs", default=DEFAULT_RUNS, help="root of run directories (default ./runs)")
    p.add_argument("--run-dir", default=None, help="run directory (default RUNS/TASK/<run name and id>)")


def _add_execution_args(p) -> None:
    """How the work runs: never part of an identity."""
    p.add_argument("--device", default="auto", help="auto (CUDA when present), cpu or cuda (default auto)")
    p.add_argument("--demo-workers", type=positive_int, default=DEFAULT_DEMO_WORKERS,
                   help=f"processes that generate missing demos (default {DEFAULT_DEMO_WORKERS}: the CPUs, at most 8)")
    p.add_argument("--eval-episodes", type=positive_int, default=50, help="episodes per periodic evaluation (default 50)")
    p.add_argument("--eval-seed", type=seed_int, default=100_000,
                   help="seed of evaluation episode 0; episode k runs seed + k (default 100000)")
    p.add_argument("--envs", type=positive_int, default=DEFAULT_ENVS,
                   help=f"parallel evaluation environments (default {DEFAULT_ENVS}: the CPUs, at most 25)")
    p.add_argument("--vectorization", choices=["async", "sync"], default="async",
                   help="worker processes (async, default) or one process (sync)")
    p.add_argument("--batch-inference", action="store_true",
                   help="batch the episodes that need a chunk at the same step (faster on a GPU; results then "
                        "depend on --envs in the last bits)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="vita-bench", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)

    sub.add_parser("tasks", help="list the registered tasks").set_defaults(func=cmd_tasks)
    sub.add_parser("policies", help="list the registered policies (and broken plugins)").set_defaults(func=cmd_policies)

    p = sub.add_parser("demos", help="scripted demonstrations -> episode store")
    p.add_argument("--task", required=True)
    p.add_argument("--episodes", type=positive_int, default=None, help="successful episodes (default: paper count)")
    p.add_argument("--seed", type=seed_int, default=0, help="first episode seed (default 0)")
    p.add_argument("--no-images", action="store_true", help="skip camera images (state-only training)")
    p.add_argument("--workers", type=positive_int, default=DEFAULT_DEMO_WORKERS,
                   help=f"expert processes (default {DEFAULT_DEMO_WORKERS}: the CPUs, at most 8); "
                        "the store does not depend on it")
    p.add_argument("--data", default=DEFAULT_DATA)
    p.add_argument("--out", default=None,
                   help="store path (default DATA/TASK/demos-<N>ep-seed<S>[-state].zarr, where train and eval look)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_demos)

    p = sub.add_parser("train", help="train a policy; checkpoints in a run directory")
    _add_run_args(p)
    _add_execution_args(p)
    p.add_argument("--eval-every", type=nonnegative_int, default=200, help="periodic evaluation (0: off; default 200)")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("eval", help="evaluate (success, latency, memory) -> results store")
    _add_run_args(p, required=False)
    _add_execution_args(p)
    p.add_argument("--checkpoint", default=None,
                   help="evaluate this file (its policy, task and obs mode come from it); default: the run the "
                        "flags name, trained first if it has no complete checkpoint")
    p.add_argument("--best", action="store_true", help="evaluate the run's best.pt instead of last.pt")
    p.add_argument("--episodes", type=positive_int, default=50, help="evaluation episodes (default 50)")
    p.add_argument("--eval-every", type=nonnegative_int, default=0,
                   help="periodic evaluation if eval has to train (default 0: off)")
    p.add_argument("--results", default=DEFAULT_RESULTS, help=f"results store (default {DEFAULT_RESULTS})")
    p.add_argument("--precision", choices=PRECISIONS, default="fp32",
                   help="inference precision of rollouts and latency: fp32 (default), bf16 (CUDA or a CPU with "
                        "native bf16) or int8 (dynamic int8 Linear layers, CPU); part of the protocol")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("bench", help="efficiency table: parameters, latency, peak memory (Table 1)")
    from vita_bench.evaluation import bench

    bench.add_arguments(p)
    p.set_defaults(func=bench.cmd_bench)

    p = sub.add_parser("leaderboard", help="results store -> leaderboard table")
    p.add_argument("--results", default=DEFAULT_RESULTS, help=f"results store (default {DEFAULT_RESULTS})")
    p.add_argument("--format", choices=["csv", "md", "tex"], default="csv",
                   help="csv (every column, default), md or tex (the compact table papers and READMEs show)")
    p.add_argument("--out", default=None, help="output file (default results/leaderboard.<format>)")
    p.set_defaults(func=cmd_leaderboard)
    return parser


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except PluginError as exc:
        print(f"vita-bench: plugin error: {exc}", file=sys.stderr)
        return 3
    except UsageError as exc:
        print(f"vita-bench: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a disk that filled up or a path that vanished mid-run: still one line
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"vita-bench: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vita-bench: interrupted; checkpoints and results written so far are kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
