"""The ``vita-bench`` command line: parses arguments and calls the library, nothing more."""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import os
import sys
import textwrap
from pathlib import Path

from vita_bench.argtypes import camera_list, whole_number
from vita_bench.errors import PluginError, UsageError
from vita_bench.runspec import PRECISIONS
from vita_bench.version import __version__

DESCRIPTION = """\
Benchmark visuomotor imitation-learning policies (VITA, FM, DP, ACT and plugins) on simulated
manipulation tasks: generate scripted demonstrations, train a policy, evaluate its success rate
(with a 95% interval), latency and memory into a results store, and build a leaderboard.

typical use:
  vita-bench tasks                                      the tasks and their training budgets
  vita-bench policies --show vita                       a policy's variants, presets and config
  vita-bench eval --policy vita --task PushT --obs state --preset cpu
                                                        demos, training and 50 episodes, as needed
  vita-bench leaderboard --format md                    the results as a table

`vita-bench COMMAND --help` lists a command's flags with their defaults."""

DEFAULT_DATA = "data"
DEFAULT_RUNS = "runs"
DEFAULT_RESULTS = "results/results.csv"
DEFAULT_LEADERBOARD = "results/leaderboard.csv"
DEFAULT_DEMO_WORKERS = min(8, os.cpu_count() or 1)
DEFAULT_ENVS = min(25, os.cpu_count() or 1)


# -- helpers ---------------------------------------------------------------------------------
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
        if "\n" not in (kwargs.get("description") or "\n"):  # one-paragraph descriptions are wrapped here
            kwargs["description"] = textwrap.fill(kwargs["description"], 96)
        super().__init__(*args, **kwargs)

    def format_help(self) -> str:
        if callable(self.epilog):
            self.epilog = self.epilog()
        return super().format_help()

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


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


def _task_names() -> str:
    from vita_bench.envs import TASKS

    return ", ".join(TASKS)


def _policy_epilog() -> str:
    """The registered policies with their variants and presets (loads every plugin)."""
    from vita_bench.policies.registry import discover

    lines = ["policies (variants: --set variant=NAME; presets: --preset NAME):"]
    for name, entry in discover().items():
        if entry.error:
            lines.append(f"  {name:<8} broken: {entry.error}")
            continue
        config = entry.policy_class.config_class
        variants = ", ".join(getattr(config, "variants", ())) or "-"
        presets = ", ".join(sorted(getattr(config, "presets", {}))) or "-"
        lines.append(f"  {name:<8} variants: {variants}; presets: {presets}")
    lines.append("`vita-bench policies --show NAME` lists a policy's config fields.")
    return "\n".join(lines)


def _execution(args):
    from vita_bench.pipeline import Execution
    from vita_bench.policies.runner import resolve_device

    return Execution(envs=args.envs, vectorization=args.vectorization, batch_inference=args.batch_inference,
                     device=resolve_device(args.device), demo_workers=args.demo_workers, progress=not args.quiet)


def _plan(args, device, choose_recipe: bool = True):
    """The run the flags name; image training without a preset on a CPU-only ``device`` takes the
    CPU image recipe and says so (:func:`vita_bench.recipes.plan_for_device`), unless
    ``choose_recipe`` is off (a torchrun rank: its launcher chose and passed ``--preset``)."""
    from vita_bench import pipeline
    from vita_bench.policies.config import parse_overrides
    from vita_bench.recipes import plan_for_device

    overrides = parse_overrides(args.set)

    def plan(preset):
        return pipeline.plan_run(args.task, args.policy, args.obs or "image", preset, overrides, args.seed,
                                 args.steps, args.batch_size, args.demo_episodes, args.demo_seed, args.demos_path)

    def trained(run) -> bool:
        directory = Path(args.run_dir) if args.run_dir else pipeline.run_dir(run.spec, args.runs)
        try:
            return pipeline.complete_checkpoint(run, directory) is not None
        except UsageError:  # --run-dir holds another run: this one is not trained there
            return False

    if not choose_recipe:
        return plan(args.preset)
    return plan_for_device(plan, args.preset, args.obs or "image", device, trained)


def _train_options(args):
    from vita_bench.training.trainer import TrainOptions

    if args.log == "tensorboard" and importlib.util.find_spec("tensorboard") is None:  # before demos and training
        raise UsageError("--log tensorboard needs the tensorboard package (pip install 'vita-bench[tensorboard]'); "
                         "valid without it: --log csv")
    return TrainOptions(eval_every=args.eval_every, eval_episodes=args.eval_episodes, eval_seed=args.eval_seed,
                        tensorboard=args.log == "tensorboard")


TASK_COLUMNS = ["task", "family", "id", "action", "state", "env state", "fps", "steps", "camera", "image",
                "paper demos", "default budget", "CPU image recipe"]


def task_table() -> list[str]:
    """The registered tasks as a Markdown table (the README's "Tasks" table is this output)."""
    from vita_bench.envs import TASKS

    lines = ["| " + " | ".join(TASK_COLUMNS) + " |", "|" + "---|" * len(TASK_COLUMNS)]
    for spec in TASKS.values():
        h, w = spec.image_size
        cells = [spec.name, spec.family, f"`{spec.gym_id}`", spec.action_dim, spec.state_dim, spec.env_state_dim,
                 f"{round(spec.fps, 2):g}", spec.max_episode_steps, spec.camera, f"{h}x{w}", spec.paper_demos,
                 spec.default_train_steps, "{}x{}, {} steps".format(*spec.camera_size("cpu"),
                                                                    spec.cpu_image_steps or spec.default_train_steps)]
        lines.append("| " + " | ".join(map(str, cells)) + " |")
    return lines


def cmd_tasks(args) -> int:
    print("\n".join(task_table()))
    return 0


def _first_doc_line(policy_class) -> str:
    """The class docstring's first line, else its module's (the built-ins document the module)."""
    import inspect

    doc = policy_class.__doc__ if "__doc__" in vars(policy_class) else None
    doc = doc or getattr(inspect.getmodule(policy_class), "__doc__", None) or ""
    lines = doc.strip().splitlines()
    return lines[0] if lines else ""


def show_policy(name: str) -> list[str]:
    """``policies --show NAME``: a policy's chunking, variants, presets and config fields."""
    import dataclasses
    import typing

    from vita_bench.policies.config import field_docs
    from vita_bench.policies.registry import discover, load_policy_class

    policy_class = load_policy_class(name)
    entry = discover()[name]
    config = policy_class.config_class
    lines = [f"{name}: {entry.target} ({entry.distribution})", f"  {_first_doc_line(policy_class)}",
             f"  chunks: {policy_class.horizon} actions predicted, {policy_class.n_action_steps} executed; "
             f"{policy_class.normalization} normalization"]
    defaults = config()
    variants = getattr(config, "variants", ())
    if variants:
        lines.append("  variants (--set variant=NAME): "
                     + ", ".join(v + (" (default)" if v == defaults.variant else "") for v in variants))
    presets = getattr(config, "presets", {})
    lines.append("  presets (--preset NAME):" + ("" if presets else " none"))
    for preset, values in sorted(presets.items()):
        lines.append(f"    {preset}: " + ", ".join(f"{k}={v}" for k, v in values.items()))
    docs = field_docs(config)
    hints = typing.get_type_hints(config)
    lines.append(f"  config fields ({config.__name__}; --set NAME=VALUE):")
    for f in dataclasses.fields(config):
        hint = hints.get(f.name)
        kind = hint.__name__ if isinstance(hint, type) else str(hint).replace("typing.", "")
        lines.append(f"    {f.name}: {kind} = {getattr(defaults, f.name)!r}")
        if f.name in docs:
            lines.append(f"        {docs[f.name]}")
    return lines


def cmd_policies(args) -> int:
    from vita_bench.policies.registry import discover

    if args.show:
        print("\n".join(show_policy(args.show)))
        return 0
    entries = discover()
    broken = 0
    for name, entry in entries.items():
        if entry.error:
            broken += 1
            print(f"{name:<10} BROKEN  {entry.target} ({entry.distribution}): {entry.error}")
        else:
            doc = _first_doc_line(entry.policy_class)
            print(f"{name:<10} ok      {entry.target} ({entry.distribution})" + (f"  {doc}" if doc else ""))
    if not entries:
        print("no policies registered in the entry-point group vita_bench.policies")
    return 0


def _video_request(args):
    """``--videos N --videos-of WHICH`` as a checked VideoRequest, or None without ``--videos``."""
    if not args.videos:
        return None
    from vita_bench.evaluation.video import VideoRequest

    return VideoRequest(args.videos, args.videos_of).validate()


def _add_video_args(p, what: str) -> None:
    from vita_bench.evaluation.video import VIDEO_SELECTIONS

    p.add_argument("--videos", type=positive_int, default=None, metavar="N",
                   help=f"write mp4 videos of N {what} episodes (the task's cameras at viewing size; "
                        "seed, outcome and length in the file name, seed and step drawn on each frame)")
    p.add_argument("--videos-of", choices=VIDEO_SELECTIONS, default="first",
                   help="which episodes --videos shows: the first, or the first failures or successes "
                        "by episode index (default first)")


def cmd_demos(args) -> int:
    from vita_bench.envs import get_task
    from vita_bench.pipeline import Execution, make_demos
    from vita_bench.runspec import DemoSpec

    demos = DemoSpec(episodes=args.episodes or get_task(args.task).paper_demos, seed=args.seed,
                     images=not args.no_images)
    execution = Execution(demo_workers=args.workers, progress=not args.quiet)
    videos = _video_request(args)
    path = make_demos(args.task, demos, args.data, execution, print, args.out, cameras=args.cameras)
    print(f"wrote {demos.episodes} episodes to {path}")
    if videos is not None:
        from vita_bench.pipeline import demo_videos

        kept = demo_videos(path, videos)
        print(f"wrote {len(kept)} expert videos to {kept[0].parent if kept else 'nowhere (none selected)'}")
    return 0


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
    from vita_bench.pipeline import prepare_ranks, train_run
    from vita_bench.policies.config import PAPER_PRESET
    from vita_bench.training.distributed import World, relaunch

    world = World.from_env()
    execution = _execution(args)
    run = _plan(args, execution.device, choose_recipe=not world.distributed)
    if args.nproc > 1:
        if world.distributed:
            raise UsageError("--nproc starts its own processes; under torchrun leave it out (torchrun's "
                             "--nproc_per_node chooses them)")
        prepare_ranks(run, args.nproc, args.data, args.runs, execution, args.run_dir)
        # the ranks train the run planned here, not a recipe each of them would choose again
        chosen = ["--preset", run.spec.preset or PAPER_PRESET]
        code = relaunch(args.nproc, _without_nproc(args.argv) + chosen)
        if code:
            print(f"vita-bench: error: training in {args.nproc} processes failed (torchrun exit code {code}; "
                  "the failing rank's error is above)", file=sys.stderr)
        return code
    if not world.is_main:  # rank 0 speaks for the run
        execution.progress = False
    say = print if world.is_main else (lambda _: None)
    result = train_run(run, args.data, args.runs, _train_options(args), execution, args.run_dir, say)
    if not world.is_main:
        return 0
    print(f"trained {result.trained} steps in {result.seconds:.0f} s (run at step {result.steps} of "
          f"{run.spec.steps}); checkpoint {result.last}"
          + (f"; best periodic success {result.best_success:.0%}" if result.best_success is not None else ""))
    return 0


def _checkpoint_to_evaluate(args, protocol, execution):
    """``--checkpoint`` (checked against any --policy/--task/--obs given), or the run the flags name:
    the checkpoint path and its RunSpec."""
    from vita_bench import pipeline
    from vita_bench.policies.registry import load_policy_class
    from vita_bench.training.checkpoint import Checkpoint

    if args.checkpoint:
        if args.best:
            raise UsageError("--best evaluates a run's best.pt; give either --best with the run's flags or --checkpoint FILE")
        path = Path(args.checkpoint)
        if path.suffix != ".pt" and args.policy is not None and \
                hasattr(load_policy_class(args.policy), "import_checkpoint"):  # a foreign file, e.g. model.zip
            from vita_bench.policies.config import parse_overrides

            path = pipeline.import_checkpoint(args.policy, path, args.task, args.obs, parse_overrides(args.set),
                                              args.runs, args.run_dir, args.vecnormalize)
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
    run = _plan(args, execution.device)
    directory = Path(args.run_dir) if args.run_dir else pipeline.run_dir(run.spec, args.runs)
    pipeline.ensure_checkpoint(run, args.data, args.runs, _train_options(args), execution, directory)
    path = pipeline.checkpoint_of(directory, protocol)
    print(f"evaluating {path} ({run.spec.describe()})")
    return path, run.spec


def cmd_eval(args) -> int:
    from vita_bench import pipeline
    from vita_bench.evaluation.eval_info import save_eval_outputs, video_staging
    from vita_bench.leaderboard.results import episodes_path
    from vita_bench.policies.precision import check_precision
    from vita_bench.runspec import EvalProtocol

    kind = "file" if args.checkpoint else ("best" if args.best else "last")
    protocol = EvalProtocol(episodes=args.episodes, eval_seed=args.eval_seed, checkpoint=kind, precision=args.precision)
    execution = _execution(args)
    check_precision(args.precision, execution.device)  # before any training or rollout
    pipeline.check_results(args.results)  # refuse before the work if the store can't take the row
    videos = _video_request(args)
    checkpoint, run = _checkpoint_to_evaluate(args, protocol, execution)
    with contextlib.ExitStack() as stack:
        recorder = None
        if videos is not None:
            from vita_bench.evaluation.video import EpisodeVideos

            recorder = EpisodeVideos(run.task, videos, stack.enter_context(video_staging(args.results)))
        result = pipeline.evaluate(checkpoint, protocol, execution, recorder)
        path = pipeline.record(result, args.results)
        outputs = save_eval_outputs(result, args.results, recorder.finish() if recorder else [])
    row = result.row
    _print_row(row)
    print(f"latency per chunk (batch 1, {row.device}): {row.latency_ms_median:.2f} ms median, "
          f"{row.latency_ms_p90:.2f} ms p90; head only {row.head_latency_ms_median:.2f} / "
          f"{row.head_latency_ms_p90:.2f} ms")
    print(f"peak inference memory (head): {row.peak_infer_mem_bytes / 2**20:.2f} MiB "
          f"[{row.memory_method}]; parameters {row.params_total / 1e6:.2f} M "
          f"({row.params_head / 1e6:.2f} M without the observation encoder)")
    print(f"appended to {path} (episodes in {episodes_path(path)}); eval_info.json"
          + (" and videos" if videos else "") + f" in {outputs}")
    return 0


def _print_row(row) -> None:
    metric = f", mean {row.metric_name} {row.metric_mean:.3f}" if row.metric_name else ""
    print(f"{row.task} / {row.policy} ({row.obs_mode} obs, run {row.run_id}, seed {row.seed}, "
          f"{row.checkpoint_step} steps): success {row.success_rate:.0%} over {row.episodes} episodes "
          f"(95% CI {row.success_ci_low:.0%}-{row.success_ci_high:.0%}){metric}")


def cmd_rl(args) -> int:
    from vita_bench import pipeline
    from vita_bench.policies.config import parse_overrides
    from vita_bench.policies.runner import resolve_device
    from vita_bench.rl.train import plan_rl, train_rl
    from vita_bench.runspec import EvalProtocol

    protocol = EvalProtocol(episodes=args.episodes, eval_seed=args.eval_seed, checkpoint="last")
    run = plan_rl(args.task, args.algo, args.obs, args.seed, parse_overrides(args.set), args.residual_over)
    pipeline.check_results(args.results)
    directory = Path(args.run_dir) if args.run_dir else pipeline.run_dir(run.spec, args.runs)
    device = resolve_device(args.device)
    result = train_rl(run, directory, device, progress=not args.quiet)
    if result.trained:
        print(f"trained {run.spec.steps} steps in {result.seconds:.0f} s; checkpoint {result.checkpoint}")
    execution = pipeline.Execution(envs=args.envs, vectorization=args.vectorization, device=device,
                                   progress=not args.quiet)
    evaluated = pipeline.evaluate(result.checkpoint, protocol, execution)
    path = pipeline.record(evaluated, args.results)
    _print_row(evaluated.row)
    print(f"appended to {path}")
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


def cmd_plot_curves(args) -> int:
    from vita_bench.plots import plot_curves

    paths = plot_curves(args.runs, args.out)
    print(f"wrote {' and '.join(map(str, paths))}")
    return 0


def cmd_plot_leaderboard(args) -> int:
    from vita_bench.leaderboard.aggregate import leaderboard
    from vita_bench.leaderboard.results import read_results
    from vita_bench.plots import plot_leaderboard

    paths = plot_leaderboard(leaderboard(read_results(args.results)), args.out)
    print(f"wrote {' and '.join(map(str, paths))}")
    return 0


IMPORT_FORMATS = ("robomimic", "lerobot")
FORMAT_HELP = "robomimic: an HDF5 file (data/demo_k/...); lerobot: a LeRobotDataset v3.0 directory"


def cmd_import(args) -> int:
    from vita_bench.fileio import check_writable

    source = Path(args.file)
    out = check_writable(args.out or Path(args.data) / args.task / f"{args.format}-{source.stem}.zarr")
    if args.format == "robomimic":
        from vita_bench.datasets.robomimic_hdf5 import import_robomimic

        store = import_robomimic(source, args.task, flip_images=not args.upright_images, images=not args.no_images)
    else:
        from vita_bench.datasets.lerobot_v3 import import_lerobot

        store = import_lerobot(source, args.task, images=not args.no_images)
    for key, used in store.attrs["import"].get("substituted", {}).items():
        print(f"note: {source} has no obs/{key}; used obs/{used} in its place (recorded in the store's attrs)")
    store.save(out)
    print(f"imported {store.n_episodes} episodes ({store.n_steps} steps; keys {', '.join(sorted(store.data))}) "
          f"to {out}; train on it with --demos-path {out}")
    return 0


def cmd_export(args) -> int:
    from vita_bench.datasets.store import EpisodeStore

    store = EpisodeStore.load(args.store)
    if args.format == "robomimic":
        from vita_bench.datasets.robomimic_hdf5 import export_robomimic

        path = export_robomimic(store, args.out, flip_images=not args.upright_images)
    else:
        from vita_bench.datasets.lerobot_v3 import export_lerobot

        path = export_lerobot(store, args.out)
    print(f"exported {store.n_episodes} episodes of {args.store} to {path}")
    return 0


def cmd_sweep(args) -> int:
    from vita_bench.policies.config import parse_overrides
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
        "episodes": args.episodes, "eval_seed": args.eval_seed,
    }
    values.update({k: v for k, v in given.items() if v is not None})  # flags override the file
    if "tasks" not in values or "policies" not in values:
        raise UsageError("sweep needs --tasks and --policies, or a --file that names them")
    jobs = expand(SweepSpec(**values))
    options = SweepOptions(results=Path(args.results), runs=Path(args.runs), data=Path(args.data),
                           cpus_per_job=args.cpus_per_job, gpus_per_job=args.gpus_per_job, retries=args.retries,
                           address=args.address, device=args.device, progress=not args.quiet)
    report = run_sweep(jobs, options)
    print(f"sweep done: {report.count('done')} run, {report.count('skipped')} skipped (had results), "
          f"{report.count('failed')} failed; status in {report.status_path}")
    table, path = write_sweep_leaderboard(jobs, options.results, report.status_path)
    if table is not None:
        print(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
        print(f"wrote the sweep's leaderboard to {path}")
    return 1 if report.count("failed") else 0


# -- parser ----------------------------------------------------------------------------------
def _add_run_args(p, required: bool = True) -> None:
    """The flags that name a run (its RunSpec), and how its demos are found or made."""
    p.add_argument("--policy", required=required,
                   help="a registered policy (listed below and by `vita-bench policies`)")
    p.add_argument("--task", required=required, type=task_name, metavar="TASK",
                   help=f"one of {_task_names()} (any letter case)")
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


def _add_rollout_args(p) -> None:
    """How evaluation episodes are seeded and run (eval, train's periodic evaluation, rl)."""
    p.add_argument("--eval-seed", type=seed_int, default=100_000,
                   help="seed of evaluation episode 0; episode k runs seed + k")
    p.add_argument("--envs", type=positive_int, default=DEFAULT_ENVS,
                   help="parallel evaluation environments (default here: %(default)s, the CPUs, at most 25)")
    p.add_argument("--vectorization", choices=["async", "sync"], default="async",
                   help="worker processes (async) or one process (sync)")


def _add_execution_args(p) -> None:
    """How the work runs: never part of an identity."""
    p.add_argument("--device", default="auto", help="auto (CUDA, then MPS, then the CPU), cpu, cuda or mps")
    p.add_argument("--demo-workers", type=positive_int, default=DEFAULT_DEMO_WORKERS,
                   help="processes that generate missing demos (default here: %(default)s, the CPUs, at most 8)")
    p.add_argument("--eval-episodes", type=positive_int, default=50, help="episodes per periodic evaluation")
    _add_rollout_args(p)
    p.add_argument("--batch-inference", action="store_true",
                   help="batch the episodes that need a chunk at the same step (faster on a GPU; results then "
                        "depend on --envs in the last bits)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--log", choices=["csv", "tensorboard"], default="csv",
                   help="training logs: train_log.csv (default), or that plus TensorBoard events in RUN_DIR/tensorboard")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="vita-bench", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"vita-bench {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)

    p = sub.add_parser("tasks", help="list the registered tasks (dimensions, camera, default training budget)",
                       description="The registered tasks as a Markdown table.")
    p.set_defaults(func=cmd_tasks)
    p = sub.add_parser("policies", help="list the registered policies (and broken plugins), or show one",
                       description="The registered policies and plugins (broken ones with why), or one "
                                   "policy's variants, presets and config fields.")
    p.add_argument("--show", metavar="NAME", default=None,
                   help="show this policy's chunking, variants, presets and config fields with defaults "
                        "(default: none, list all)")
    p.set_defaults(func=cmd_policies)

    p = sub.add_parser("demos", help="scripted demonstrations -> episode store",
                       description="Run a task's scripted expert and save its successful episodes.")
    p.add_argument("--task", required=True, type=task_name, metavar="TASK",
                   help=f"one of {_task_names()} (any letter case)")
    p.add_argument("--episodes", type=positive_int, default=None,
                   help="successful episodes (default: the paper's count, see `vita-bench tasks`)")
    p.add_argument("--seed", type=seed_int, default=0, help="first episode seed")
    p.add_argument("--no-images", action="store_true", help="skip camera images (state-only training)")
    p.add_argument("--cameras", type=camera_list, default=None, metavar="all|NAME,...",
                   help="also store these cameras' images as data/img_<camera> at the task's image size "
                        "(`all`: every camera of the task, listed in the README's Demonstration store section; "
                        "default: none, only the policy's camera, as data/img)")
    p.add_argument("--workers", type=positive_int, default=DEFAULT_DEMO_WORKERS,
                   help="expert processes; the store does not depend on it "
                        "(default here: %(default)s, the CPUs, at most 8)")
    p.add_argument("--data", default=DEFAULT_DATA, help="root of the demo stores")
    p.add_argument("--out", default=None,
                   help="store path (default: DATA/TASK/demos-<N>ep-seed<S>[-state].zarr, where train and "
                        "eval look)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_video_args(p, "expert")
    p.set_defaults(func=cmd_demos)

    p = sub.add_parser("train", help="train a policy; checkpoints in a run directory",
                       description="Train the run the flags name (generating its demos if missing); running "
                                   "it again resumes it or says it is complete.", epilog=_policy_epilog)
    _add_run_args(p)
    _add_execution_args(p)
    p.add_argument("--eval-every", type=nonnegative_int, default=200,
                   help="steps between periodic evaluations (0: off)")
    p.add_argument("--nproc", type=positive_int, default=1,
                   help="data-parallel training processes on this machine (torchrun; NCCL on GPUs, gloo on "
                        "CPUs); --batch-size stays the global batch and must divide by it")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("eval", help="evaluate (success, latency, memory) -> results store",
                       description="Evaluate the run the flags name (training it first if it has no complete "
                                   "checkpoint) or a --checkpoint file, and append a row to the results store.",
                       epilog=_policy_epilog)
    _add_run_args(p, required=False)
    _add_execution_args(p)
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
    _add_video_args(p, "evaluation")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("rl", help="train a Stable-Baselines3 agent on a task's reward, then evaluate it")
    from vita_bench.rl import RL_ALGOS

    p.add_argument("--algo", required=True, choices=RL_ALGOS, help="SB3 algorithm")
    p.add_argument("--task", required=True, type=task_name, metavar="TASK", help="a task name from `vita-bench tasks`")
    p.add_argument("--obs", choices=["state", "image"], default="state",
                   help="observation mode: state (default) or image (agent_pos + the task's camera)")
    p.add_argument("--seed", type=seed_int, default=0, help="training seed (default 0)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a hyperparameter of vita_bench/rl/hyperparams/ALGO.yml (value read as YAML), "
                        "e.g. n_timesteps=1e5")
    p.add_argument("--residual-over", default=None, metavar="CHECKPOINT",
                   help="learn a bounded residual over this frozen imitation checkpoint (state obs; "
                        "applied action clip(base + residual_scale * residual), --set residual_scale=0.1)")
    p.add_argument("--runs", default=DEFAULT_RUNS, help="root of run directories (default ./runs)")
    p.add_argument("--run-dir", default=None, help="run directory (default RUNS/TASK/<run name and id>)")
    p.add_argument("--device", default="cpu", help="cpu (default; SB3's MLP agents are fastest there), cuda or auto")
    p.add_argument("--episodes", type=positive_int, default=50, help="evaluation episodes after training (default 50)")
    _add_rollout_args(p)
    p.add_argument("--results", default=DEFAULT_RESULTS, help=f"results store (default {DEFAULT_RESULTS})")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_rl)

    p = sub.add_parser("bench", help="efficiency table: parameters, latency, peak memory (Table 1)",
                       description="Build every policy variant at the paper's sizes and measure parameters, "
                                   "latency and peak memory on one device.")
    from vita_bench.evaluation import bench

    bench.add_arguments(p)
    p.set_defaults(func=bench.cmd_bench)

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

    p = sub.add_parser("leaderboard", help="results store -> leaderboard table",
                       description="Average the results store's rows over seeds into a leaderboard.")
    p.add_argument("--results", default=DEFAULT_RESULTS, help=f"results store (default {DEFAULT_RESULTS})")
    p.add_argument("--format", choices=["csv", "md", "tex"], default="csv",
                   help="csv (every column), md or tex (the compact table papers and READMEs show)")
    p.add_argument("--out", default=None, help="output file (default: results/leaderboard.<format>)")
    p.set_defaults(func=cmd_leaderboard)

    p = sub.add_parser("import", help="a dataset in another format -> episode store (for --demos-path)")
    p.add_argument("format", choices=IMPORT_FORMATS, help=FORMAT_HELP)
    p.add_argument("file", metavar="SOURCE", help="the file (robomimic) or directory (lerobot)")
    p.add_argument("--task", required=True, type=task_name, metavar="TASK",
                   help="the task the demos are of (robomimic: Can or Square)")
    p.add_argument("--out", default=None, help="store path (default DATA/TASK/<format>-<file name>.zarr)")
    p.add_argument("--data", default=DEFAULT_DATA, help="root of the demo stores (default ./data)")
    p.add_argument("--no-images", action="store_true", help="leave the camera images out")
    p.add_argument("--upright-images", action="store_true",
                   help="robomimic: the file's images are upright (default: robosuite's OpenGL convention, "
                        "flipped on import)")
    p.set_defaults(func=cmd_import)

    p = sub.add_parser("export", help="episode store -> a dataset in another format")
    p.add_argument("format", choices=IMPORT_FORMATS, help=FORMAT_HELP)
    p.add_argument("store", metavar="STORE", help="an episode store (.zarr)")
    p.add_argument("--out", required=True, help="output file (robomimic) or directory (lerobot)")
    p.add_argument("--upright-images", action="store_true",
                   help="write upright images (default: robosuite's OpenGL convention, as robomimic's files)")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("plot", help="figures (PNG and SVG): training curves, leaderboard success")
    plots = p.add_subparsers(dest="plot", required=True, metavar="FIGURE", parser_class=Parser)
    q = plots.add_parser("curves", help="loss, loss terms and periodic success over steps, runs overlaid")
    q.add_argument("runs", nargs="+", metavar="RUN", help="run directories (or their train_log.csv)")
    q.add_argument("--out", default="plots/curves", help="output path without extension (default plots/curves)")
    q.set_defaults(func=cmd_plot_curves)
    q = plots.add_parser("leaderboard", help="success with 95%% intervals per task and configuration")
    q.add_argument("--results", default=DEFAULT_RESULTS, help=f"results store (default {DEFAULT_RESULTS})")
    q.add_argument("--out", default="plots/leaderboard", help="output path without extension (default plots/leaderboard)")
    q.set_defaults(func=cmd_plot_leaderboard)
    return parser


def _rank() -> str | None:
    """This process's rank when torchrun started it as one of several, else ``None``."""
    if os.environ.get("WORLD_SIZE", "1") not in ("", "1") and "RANK" in os.environ:
        return os.environ["RANK"]
    return None


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    rank = _rank()
    who = "vita-bench" if rank is None else f"vita-bench (rank {rank})"  # who prints an error line
    try:
        if rank is not None and args.command != "train":  # N ranks would each evaluate and append a row
            raise UsageError(f"`vita-bench {args.command}` runs in one process; only `train` runs in several "
                             "under torchrun")
        return args.func(args)
    except PluginError as exc:
        print(f"{who}: plugin error: {exc}", file=sys.stderr)
        return 3
    except UsageError as exc:
        print(f"{who}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a disk that filled up or a path that vanished mid-run: still one line
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"{who}: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{who}: interrupted; checkpoints and results written so far are kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
