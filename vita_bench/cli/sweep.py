"""``vita-bench sweep``: a grid of runs on Ray."""

from __future__ import annotations

from pathlib import Path

from vita_bench.cli.options import (
    DEFAULT_DATA,
    DEFAULT_RESULTS,
    DEFAULT_RUNS,
    nonnegative_int,
    parse_overrides,
    positive_int,
    seed_int,
)
from vita_bench.errors import UsageError


def cmd_sweep(args) -> int:
    from vita_bench.sweep import SweepOptions, SweepSpec, expand, load_sweep_file, parse_grid, parse_seeds, run_sweep
    from vita_bench.sweep.driver import write_sweep_leaderboard
    from vita_bench.sweep.grid import parse_list

    values = load_sweep_file(args.file) if args.file else {}
    given = {
        "tasks": parse_list(args.tasks, "--tasks") if args.tasks else None,
        "policies": parse_list(args.policies, "--policies") if args.policies else None,
        "seeds": parse_seeds(args.seeds) if args.seeds else None,
        "grid": parse_grid(args.set_grid) or None, "overrides": parse_overrides(args.set) or None,
        "obs": args.obs, "preset": args.preset, "steps": args.steps, "batch_size": args.batch_size,
        "demo_episodes": args.demo_episodes, "demo_seed": args.demo_seed, "demos_path": args.demos_path,
        "episodes": args.episodes, "eval_seed": args.eval_seed, "eval_every": args.eval_every,
        "eval_episodes": args.eval_episodes,
    }
    values.update({k: v for k, v in given.items() if v is not None})  # flags override the file
    if "tasks" not in values or "policies" not in values:
        raise UsageError("sweep needs --tasks and --policies, or a --file that names them")
    jobs = expand(SweepSpec(**values))
    options = SweepOptions(results=Path(args.results), runs=Path(args.runs), data=Path(args.data),
                           cpus_per_job=args.cpus_per_job, gpus_per_job=args.gpus_per_job, retries=args.retries,
                           address=args.address, device=args.device, progress=not args.quiet)
    report = run_sweep(jobs, options)
    print(f"sweep done: {report.ran} run, {report.had_results} skipped (had results), "
          f"{report.count('failed')} failed; status in {report.status_path}")
    table, path = write_sweep_leaderboard(jobs, options.results, report.status_path)
    if table is not None:
        print(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
        print(f"wrote the sweep's leaderboard to {path}")
    return 1 if report.count("failed") else 0


def register(sub) -> None:
    """The ``sweep`` command."""
    p = sub.add_parser("sweep", help="train and evaluate a grid of runs on Ray (local or a cluster)")
    p.add_argument("--file", default=None, help="a YAML or TOML sweep file (flags given here override it)")
    p.add_argument("--tasks", default=None, help="comma-separated task names, e.g. PushT,CloseBox")
    p.add_argument("--policies", default=None, help="comma-separated policy names, e.g. vita,dp")
    p.add_argument("--seeds", default=None, help="training seeds: N, N-M (inclusive) or a list, e.g. 0-2,5 (default 42)")
    p.add_argument("--set-grid", action="append", metavar="KEY=V1,V2",
                   help="sweep a policy config field over values (repeatable: the grid is their product)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="a config override every job shares")
    p.add_argument("--obs", choices=["image", "state"], default=None, help="observation mode (default image)")
    p.add_argument("--preset", default=None, help="named config preset, e.g. cpu")
    p.add_argument("--steps", type=positive_int, default=None, help="training budget (default: each task's)")
    p.add_argument("--batch-size", type=positive_int, default=None, help="training batch size (default 128)")
    p.add_argument("--demo-episodes", type=positive_int, default=None, help="demos per run (default: the paper's)")
    p.add_argument("--demo-seed", type=seed_int, default=None, help="seed of the first demo attempt (default 0)")
    p.add_argument("--demos-path", default=None, help="train every job on this episode store")
    p.add_argument("--episodes", type=positive_int, default=None, help="evaluation episodes per job (default 50)")
    p.add_argument("--eval-seed", type=seed_int, default=None, help="seed of evaluation episode 0 (default 100000)")
    p.add_argument("--eval-every", type=nonnegative_int, default=None,
                   help="periodic evaluation during each job's training every N steps (default 0: none)")
    p.add_argument("--eval-episodes", type=positive_int, default=None, help="episodes per periodic evaluation (default 50)")
    p.add_argument("--data", default=DEFAULT_DATA, help="root of the demo stores (default ./data)")
    p.add_argument("--runs", default=DEFAULT_RUNS, help="root of run directories (default ./runs)")
    p.add_argument("--results", default=DEFAULT_RESULTS, help=f"results store (default {DEFAULT_RESULTS})")
    p.add_argument("--address", default=None,
                   help="Ray cluster address (default: RAY_ADDRESS if set, else a local Ray instance)")
    p.add_argument("--cpus-per-job", type=float, default=1.0, help="CPUs Ray reserves per job; also its threads (default 1)")
    p.add_argument("--gpus-per-job", type=float, default=0.0, help="GPUs per job, fractions share one (default 0)")
    p.add_argument("--retries", type=nonnegative_int, default=1, help="retries of a failed job (default 1)")
    p.add_argument("--device", default="auto", help="device of each job: auto, cpu, cuda (default auto)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)
