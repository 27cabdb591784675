"""The ``vita-bench`` command line: parses arguments and calls the library, nothing more."""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
from pathlib import Path

from vita_bench.errors import PluginError, UsageError

DEFAULT_DATA = "data"
DEFAULT_RUNS = "runs"
DEFAULT_RESULTS = "results/results.csv"
DEFAULT_LEADERBOARD = "results/leaderboard.csv"
DEFAULT_DEMO_WORKERS = min(8, os.cpu_count() or 1)


# -- helpers ---------------------------------------------------------------------------------
def _whole_number(minimum: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected a number >= {minimum}, got {value}")
        return value

    return parse


positive_int = _whole_number(1)
nonnegative_int = _whole_number(0)


def run_name(policy: str, obs: str, preset: str | None, overrides: dict[str, str], seed: int) -> str:
    name = f"{policy}-{obs}" + (f"-{preset}" if preset else "")
    if overrides:
        digest = hashlib.sha1(" ".join(f"{k}={v}" for k, v in sorted(overrides.items())).encode()).hexdigest()[:8]
        name += f"-{digest}"
    return f"{name}-seed{seed}"


def newest_checkpoint(runs: Path, task: str, pattern: str) -> Path | None:
    found = sorted((runs / task).glob(f"{pattern}/last.pt"), key=lambda p: p.stat().st_mtime)
    return found[-1] if found else None


def load_or_make_demos(args, task: str, with_images: bool, say):
    from vita_bench.datasets.demos import default_store_path, generate_demos
    from vita_bench.datasets.store import EpisodeStore

    explicit = getattr(args, "demos_path", None)  # an explicit store must exist
    path = Path(explicit) if explicit else default_store_path(args.data, task)
    if explicit or path.exists():
        store = EpisodeStore.load(path)
        if with_images and "img" not in store.data:
            raise UsageError(f"{path} has no images; image training needs demos made without --no-images")
        return store
    from vita_bench.envs import get_task

    n = getattr(args, "demo_episodes", None) or get_task(task).paper_demos
    say(f"no demonstrations at {path}: generating {n} scripted {task} episodes")
    store, report = generate_demos(task, n, seed=0, with_images=with_images, progress=not args.quiet,
                                   workers=args.demo_workers)
    say(report.summary())
    store.save(path)
    return store


# -- subcommands -----------------------------------------------------------------------------
def cmd_tasks(args) -> int:
    from vita_bench.envs import TASKS

    print(f"{'task':<14} {'family':<10} {'id':<28} {'act':>4} {'state':>5} {'env':>4} {'fps':>6} {'steps':>5} "
          f"{'camera':<14} {'image':<8} {'demos':>5}")
    for spec in TASKS.values():
        h, w = spec.image_size
        print(f"{spec.name:<14} {spec.family:<10} {spec.gym_id:<28} {spec.action_dim:>4} {spec.state_dim:>5} "
              f"{spec.env_state_dim:>4} {spec.fps:>6.2f} {spec.max_episode_steps:>5} {spec.camera:<14} "
              f"{f'{h}x{w}':<8} {spec.paper_demos:>5}")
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
    from vita_bench.datasets.demos import default_store_path, generate_demos
    from vita_bench.envs import get_task

    spec = get_task(args.task)
    n = args.episodes or spec.paper_demos
    store, report = generate_demos(args.task, n, seed=args.seed, with_images=not args.no_images,
                                   progress=not args.quiet, workers=args.workers)
    path = store.save(Path(args.out) if args.out else default_store_path(args.data, args.task))
    print(report.summary())
    print(f"wrote {store.n_episodes} episodes, {store.n_steps} steps to {path}")
    return 0


def _train_config(args, task_spec):
    from vita_bench.training.trainer import TrainConfig

    return TrainConfig(
        steps=args.steps or task_spec.default_train_steps,
        batch_size=args.batch_size,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        eval_envs=args.envs,
        seed=args.seed,
        vectorization=args.vectorization,
    )


def _train(args, say):
    from vita_bench.envs import get_task
    from vita_bench.policies.config import build_config, parse_overrides
    from vita_bench.policies.registry import load_policy_class
    from vita_bench.policies.runner import resolve_device
    from vita_bench.training.trainer import train

    spec = get_task(args.task)
    overrides = parse_overrides(args.set)
    device = resolve_device(args.device)
    build_config(load_policy_class(args.policy).config_class, args.preset, overrides)  # fail before demos
    cfg = _train_config(args, spec)
    store = load_or_make_demos(args, args.task, args.obs == "image", say)
    run_dir = Path(args.run_dir) if args.run_dir else Path(args.runs) / args.task / run_name(
        args.policy, args.obs, args.preset, overrides, args.seed)
    say(f"training {args.policy} on {args.task} ({args.obs} obs) for {cfg.steps} steps on {device} -> {run_dir}")
    result = train(args.policy, args.task, args.obs, store, run_dir, cfg, args.preset, overrides, device,
                   progress=not args.quiet)
    say(f"trained {result.steps} steps in {result.seconds:.0f} s; checkpoint {result.last}"
        + (f"; best periodic success {result.best_success:.0%}" if result.best_success is not None else ""))
    return result


def cmd_train(args) -> int:
    _train(args, print)
    return 0


def cmd_eval(args) -> int:
    from vita_bench.envs import get_task
    from vita_bench.evaluation.evaluate import evaluate_checkpoint
    from vita_bench.leaderboard.results import append_result, read_results
    from vita_bench.policies.config import parse_overrides
    from vita_bench.policies.registry import load_policy_class
    from vita_bench.policies.runner import resolve_device
    from vita_bench.training.checkpoint import load_checkpoint

    load_policy_class(args.policy)
    get_task(args.task)
    device = resolve_device(args.device)
    if Path(args.results).exists():
        read_results(args.results)  # refuse to start if the store can't take the row
    if args.checkpoint:
        checkpoint = Path(args.checkpoint)
        ckpt = load_checkpoint(checkpoint)
        if (ckpt["task"], ckpt["policy"]) != (args.task, args.policy):
            raise UsageError(f"{checkpoint} holds policy {ckpt['policy']!r} for task {ckpt['task']!r}, "
                             f"not {args.policy!r} for {args.task!r}")
    else:
        overrides = parse_overrides(args.set)
        exact = args.preset or overrides
        pattern = run_name(args.policy, args.obs, args.preset, overrides, args.seed) if exact else f"{args.policy}-{args.obs}-*"
        checkpoint = newest_checkpoint(Path(args.runs), args.task, pattern)
        if checkpoint is None:
            print(f"no {args.policy} checkpoint for {args.task} ({args.obs} obs) under {args.runs}/: "
                  f"training one with the task's default budget")
            checkpoint = _train(args, print).last
        else:
            print(f"evaluating {checkpoint}")
    row = evaluate_checkpoint(checkpoint, episodes=args.episodes, eval_seed=args.eval_seed, num_envs=args.envs,
                              device=device, vectorization=args.vectorization, progress=not args.quiet)
    path = append_result(args.results, row)
    print(f"{row['task']} / {row['policy']} ({row['obs_mode']} obs, {row['train_steps']} steps): "
          f"success {row['success_rate']:.0%} over {row['episodes']} episodes "
          f"(95% CI {row['success_ci_low']:.0%}-{row['success_ci_high']:.0%})"
          + "".join(f", {k} {v:.3f}" for k, v in row.items() if k.startswith("mean_") and k != "mean_episode_length"))
    print(f"latency per chunk (batch 1, {row['device']}): {row['latency_ms_median']:.2f} ms median, "
          f"{row['latency_ms_p90']:.2f} ms p90; head only {row['head_latency_ms_median']:.2f} / "
          f"{row['head_latency_ms_p90']:.2f} ms")
    print(f"peak inference memory (head): {row['peak_infer_mem_bytes'] / 2**20:.2f} MiB "
          f"[{row['memory_method']}]; parameters {row['params_total'] / 1e6:.2f} M "
          f"({row['params_head'] / 1e6:.2f} M without the observation encoder)")
    print(f"appended to {path}")
    return 0


def cmd_leaderboard(args) -> int:
    from vita_bench.leaderboard.aggregate import leaderboard
    from vita_bench.leaderboard.results import read_results, write_csv_atomic

    table = leaderboard(read_results(args.results))
    write_csv_atomic(table, args.out)
    with_cols = ["task", "policy", "variant", "preset", "obs_mode", "seeds", "success_rate_mean", "success_rate_std",
                 "latency_ms_median_mean"]
    print(table[[c for c in with_cols if c in table]].to_string(index=False))
    print(f"wrote {len(table)} rows to {args.out}")
    return 0


# -- parser ----------------------------------------------------------------------------------
def _add_policy_args(p, with_train: bool = True) -> None:
    p.add_argument("--policy", required=True, help="a policy name from `vita-bench policies`")
    p.add_argument("--task", required=True, help="a task name from `vita-bench tasks`")
    p.add_argument("--obs", choices=["image", "state"], default="image", help="observation mode (default image)")
    p.add_argument("--seed", type=nonnegative_int, default=42, help="training seed (default 42)")
    p.add_argument("--device", default="auto", help="auto (CUDA when present), cpu or cuda")
    p.add_argument("--preset", default=None, help="named config preset of the policy, e.g. cpu")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override any policy config field")
    p.add_argument("--data", default=DEFAULT_DATA, help="root of the demo stores (default ./data)")
    p.add_argument("--demos-path", default=None, help="an episode store to train on (default DATA/TASK/demos.zarr)")
    p.add_argument("--demo-episodes", type=positive_int, default=None,
                   help="demos to generate when none exist (default: the paper's count)")
    p.add_argument("--demo-workers", type=positive_int, default=DEFAULT_DEMO_WORKERS,
                   help=f"processes that generate them (default {DEFAULT_DEMO_WORKERS}: the CPUs, at most 8)")
    p.add_argument("--runs", default=DEFAULT_RUNS, help="root of run directories (default ./runs)")
    p.add_argument("--run-dir", default=None, help="run directory (default RUNS/TASK/NAME)")
    p.add_argument("--steps", type=positive_int, default=None, help="training steps (default: the task's budget)")
    p.add_argument("--batch-size", type=positive_int, default=128)
    p.add_argument("--eval-episodes", type=positive_int, default=50, help="episodes per periodic evaluation")
    p.add_argument("--envs", type=positive_int, default=25, help="parallel evaluation environments (default 25)")
    p.add_argument("--vectorization", choices=["async", "sync"], default="async")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vita-bench", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sub.add_parser("tasks", help="list the registered tasks").set_defaults(func=cmd_tasks)
    sub.add_parser("policies", help="list the registered policies (and broken plugins)").set_defaults(func=cmd_policies)

    p = sub.add_parser("demos", help="scripted demonstrations -> episode store")
    p.add_argument("--task", required=True)
    p.add_argument("--episodes", type=positive_int, default=None, help="successful episodes (default: paper count)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="first episode seed (default 0)")
    p.add_argument("--no-images", action="store_true", help="skip camera images (state-only training)")
    p.add_argument("--workers", type=positive_int, default=DEFAULT_DEMO_WORKERS,
                   help=f"expert processes (default {DEFAULT_DEMO_WORKERS}: the CPUs, at most 8); "
                        "the store does not depend on it")
    p.add_argument("--data", default=DEFAULT_DATA)
    p.add_argument("--out", default=None, help="store path (default DATA/TASK/demos.zarr)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_demos)

    p = sub.add_parser("train", help="train a policy; checkpoints in a run directory")
    _add_policy_args(p)
    p.add_argument("--eval-every", type=nonnegative_int, default=200, help="periodic evaluation (0: off)")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("eval", help="evaluate (success, latency, memory) -> results store")
    _add_policy_args(p)
    p.add_argument("--checkpoint", default=None, help="checkpoint file (default: newest for policy and task)")
    p.add_argument("--episodes", type=positive_int, default=50, help="evaluation episodes (default 50)")
    p.add_argument("--eval-seed", type=nonnegative_int, default=100_000, help="seed of episode 0 (default 100000)")
    p.add_argument("--eval-every", type=nonnegative_int, default=0,
                   help="periodic evaluation if eval has to train (default 0: off)")
    p.add_argument("--results", default=DEFAULT_RESULTS)
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("bench", help="efficiency table: parameters, latency, peak memory (Table 1)")
    from vita_bench.evaluation import bench

    bench.add_arguments(p)
    p.set_defaults(func=bench.cmd_bench)

    p = sub.add_parser("leaderboard", help="results store -> leaderboard CSV")
    p.add_argument("--results", default=DEFAULT_RESULTS)
    p.add_argument("--out", default=DEFAULT_LEADERBOARD)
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
    except KeyboardInterrupt:
        print("vita-bench: interrupted; checkpoints and results written so far are kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
