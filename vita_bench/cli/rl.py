"""``vita-bench rl``: a Stable-Baselines3 agent (or a residual over an imitation policy) trained and evaluated."""

from __future__ import annotations

from vita_bench.cli.context import print_measurements, print_result, workspace_from_args
from vita_bench.cli.options import (
    DEFAULT_DATA,
    DEFAULT_RESULTS,
    DEFAULT_RUNS,
    add_rollout_args,
    parse_overrides,
    positive_int,
    seed_int,
    task_name,
)


def cmd_rl(args) -> int:
    from vita_bench import pipeline
    from vita_bench.policies.runner import resolve_device
    from vita_bench.rl.train import plan_rl
    from vita_bench.runspec import EvalProtocol
    from vita_bench.training.trainer import TrainOptions

    protocol = EvalProtocol(episodes=args.episodes, eval_seed=args.eval_seed, checkpoint="last")
    run = plan_rl(args.task, args.algo, args.obs, args.seed, parse_overrides(args.set), args.residual_over,
                  args.data, args.demos_path)
    workspace = workspace_from_args(args)
    pipeline.check_results(workspace.results)
    execution = pipeline.Execution(envs=args.envs, vectorization=args.vectorization,
                                   device=resolve_device(args.device), progress=not args.quiet)
    checkpoint = pipeline.ensure_checkpoint(run, workspace, TrainOptions(), execution)
    evaluated = pipeline.evaluate(checkpoint, protocol, execution)
    path, outputs = pipeline.record(evaluated, workspace.results)
    print_result(evaluated)
    print_measurements(evaluated.row)
    print(f"appended to {path}; eval_info.json in {outputs}")
    return 0


def register(sub) -> None:
    """The ``rl`` command."""
    p = sub.add_parser("rl", help="train a Stable-Baselines3 agent on a task's reward, then evaluate it",
                       description="Train a Stable-Baselines3 agent (PPO, SAC, ...) on a task's dense reward with the "
                                   "hyperparameters of vita_bench/rl/hyperparams/ALGO.yml, or a bounded residual over a "
                                   "frozen imitation checkpoint (--residual-over), then evaluate it like `eval` and "
                                   "append its row to the results store; running it again evaluates the trained run.")
    from vita_bench.rl import RL_ALGOS

    p.add_argument("--algo", required=True, choices=RL_ALGOS, help="SB3 algorithm")
    p.add_argument("--task", required=True, type=task_name, metavar="TASK", help="a task name from `vita-bench tasks`")
    p.add_argument("--obs", choices=["state", "image"], default="state",
                   help="observation mode: state (default) or image (agent_pos + the task's camera)")
    p.add_argument("--seed", type=seed_int, default=42, help="training seed (default 42, as every command)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a hyperparameter of vita_bench/rl/hyperparams/ALGO.yml (value read as YAML), "
                        "e.g. n_timesteps=1e5")
    p.add_argument("--residual-over", default=None, metavar="CHECKPOINT",
                   help="learn a bounded residual over this frozen imitation checkpoint (state obs; "
                        "applied action clip(base + residual_scale * residual), --set residual_scale=0.1)")
    p.add_argument("--data", default=DEFAULT_DATA, help="root of the demo stores: where a residual's "
                                                       "--set demo_episodes=N finds or makes the task's scripted demos")
    p.add_argument("--demos-path", default=None, metavar="STORE",
                   help="seed a residual's replay buffer with the first demo_episodes episodes of this store instead")
    p.add_argument("--runs", default=DEFAULT_RUNS, help="root of run directories (default ./runs)")
    p.add_argument("--run-dir", default=None, help="run directory (default RUNS/TASK/<run name and id>)")
    p.add_argument("--device", default="cpu", help="cpu (default; SB3's MLP agents are fastest there), cuda or auto")
    p.add_argument("--episodes", type=positive_int, default=50, help="evaluation episodes after training (default 50)")
    add_rollout_args(p)
    p.add_argument("--results", default=DEFAULT_RESULTS, help=f"results store (default {DEFAULT_RESULTS})")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_rl)
