"""A sweep's grid: tasks x policies x seeds x hyperparameter values, each cell one run identity.

A sweep is given on the command line (``--tasks PushT,CloseBox --policies vita,dp --seeds 0-2
--set-grid lr=1e-3,3e-4``) or in a YAML/TOML file with the same keys (see :data:`FILE_KEYS`).
Expanding it plans every job with :func:`vita_bench.pipeline.plan_run` in the driver, so a bad
name or value anywhere in the grid is refused before any job starts.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from vita_bench.errors import UsageError
from vita_bench.policies.config import PAPER_PRESET
from vita_bench.runspec import EvalProtocol, RunSpec, short_hash


def parse_list(text: str, what: str) -> list[str]:
    """``"a,b"`` -> ``["a", "b"]`` (no empty items)."""
    items = [item.strip() for item in str(text).split(",")]
    if not items or any(not item for item in items):
        raise UsageError(f"bad {what} {text!r}: expected a comma-separated list such as a,b")
    return items


def parse_seeds(text: str) -> list[int]:
    """``"0-2,5"`` -> ``[0, 1, 2, 5]``: ranges are inclusive, order kept, repeats dropped."""
    seeds: list[int] = []
    for item in parse_list(text, "--seeds"):
        low, sep, high = item.partition("-")
        try:
            span = range(int(low), int(high) + 1) if sep else [int(item)]
        except ValueError:
            raise UsageError(f"bad --seeds item {item!r}: expected N or N-M, e.g. 0-2,5") from None
        if sep and int(high) < int(low):
            raise UsageError(f"bad --seeds range {item!r}: the end is below the start")
        for seed in span:
            if not 0 <= seed < 2**32:
                raise UsageError(f"bad seed {seed} in --seeds: seeds are in [0, 2**32)")
            if seed not in seeds:
                seeds.append(seed)
    return seeds


def parse_grid(pairs: list[str] | None) -> dict[str, list[str]]:
    """``["lr=1e-3,3e-4", "latent_dim=64,128"]`` -> ``{"lr": [...], "latent_dim": [...]}``."""
    grid: dict[str, list[str]] = {}
    for pair in pairs or []:
        key, sep, values = pair.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"bad --set-grid {pair!r}: expected key=v1,v2,...")
        if key.strip() in grid:
            raise UsageError(f"--set-grid names {key.strip()!r} twice; give its values in one list")
        grid[key.strip()] = parse_list(values, f"--set-grid {key.strip()}")
    return grid


@dataclass(frozen=True)
class SweepSpec:
    """Everything that names a sweep's jobs. Fields other than the four axes apply to every job."""

    tasks: list[str]
    policies: list[str]
    seeds: list[int] = field(default_factory=lambda: [42])
    grid: dict[str, list[str]] = field(default_factory=dict)
    """Config fields swept over (the Cartesian product of their values)."""
    obs: str = "image"
    preset: str | None = None
    overrides: dict[str, str] = field(default_factory=dict)
    """``--set`` values every job shares."""
    steps: int | None = None
    batch_size: int | None = None
    demo_episodes: int | None = None
    demo_seed: int = 0
    demos_path: str | None = None
    episodes: int = 50
    eval_seed: int = 100_000
    eval_every: int = 0
    """Periodic evaluation during each job's training, every this many steps (0: none). It gives
    the rows' best periodic success (``leaderboard --select best``) and the logs' time to success."""
    eval_episodes: int = 50
    """Episodes of each periodic evaluation."""

    def __post_init__(self) -> None:
        if self.eval_every < 0 or self.eval_episodes < 1:
            raise UsageError(f"eval_every must be >= 0 and eval_episodes >= 1, got {self.eval_every} and "
                             f"{self.eval_episodes}")
        if not self.tasks or not self.policies or not self.seeds:
            raise UsageError("a sweep needs at least one task, one policy and one seed")
        clash = sorted(set(self.grid) & set(self.overrides))
        if clash:
            raise UsageError(f"{', '.join(clash)} given both as a fixed --set and in --set-grid; keep one")


FILE_KEYS = tuple(f.name for f in fields(SweepSpec))
"""Keys a sweep file may hold (``grid`` maps a field to a list; ``overrides`` to one value)."""


def load_sweep_file(path: str | Path) -> dict[str, Any]:
    """A YAML (``.yaml``/``.yml``) or TOML (``.toml``) sweep file -> SweepSpec keyword arguments."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"cannot read sweep file {path}: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise UsageError(f"sweep file {path} is not UTF-8 text (byte {exc.start}); YAML and TOML sweep files are") from None
    try:
        if path.suffix in (".yaml", ".yml"):
            import yaml

            values = yaml.safe_load(text)
        elif path.suffix == ".toml":
            try:
                import tomllib
            except ModuleNotFoundError:  # Python 3.10
                import tomli as tomllib

            values = tomllib.loads(text)
        else:
            raise UsageError(f"sweep file {path} must end in .yaml, .yml or .toml")
    except UsageError:
        raise
    except Exception as exc:  # each parser has its own error classes
        raise UsageError(f"sweep file {path} does not parse ({type(exc).__name__}: {str(exc).splitlines()[0]})") from exc
    if not isinstance(values, dict):
        raise UsageError(f"sweep file {path} must hold a mapping of {', '.join(FILE_KEYS)}")
    unknown = sorted(set(values) - set(FILE_KEYS))
    if unknown:
        raise UsageError(f"sweep file {path}: unknown keys {', '.join(unknown)}; valid: {', '.join(FILE_KEYS)}")
    return _normalize_file_values(values, path)


def _normalize_file_values(values: dict[str, Any], path: Path) -> dict[str, Any]:
    """File values as the CLI would give them: lists may be lists or comma strings, seeds may be ranges."""
    out = dict(values)
    for key in ("tasks", "policies"):
        if key in out:
            out[key] = parse_list(",".join(map(str, out[key])) if isinstance(out[key], list) else out[key], key)
    if "seeds" in out:
        seeds = out["seeds"]
        out["seeds"] = parse_seeds(",".join(map(str, seeds)) if isinstance(seeds, list) else str(seeds))
    for key in ("grid", "overrides"):
        if key in out and not isinstance(out[key], dict):
            raise UsageError(f"sweep file {path}: {key} must be a mapping of config fields")
    if "grid" in out:
        out["grid"] = {k: [str(v) for v in (vs if isinstance(vs, list) else parse_list(vs, f"grid {k}"))]
                       for k, vs in out["grid"].items()}
    if "overrides" in out:
        out["overrides"] = {k: str(v) for k, v in out["overrides"].items()}
    for key, kind in FILE_TYPES.items():
        value = out.get(key)
        if value is not None and (not isinstance(value, kind) or isinstance(value, bool)):
            raise UsageError(f"sweep file {path}: {key} must be {'a whole number' if kind is int else 'text'}, "
                             f"got {value!r}")
    return out


FILE_TYPES = {"obs": str, "preset": str, "demos_path": str, "steps": int, "batch_size": int, "demo_episodes": int,
              "demo_seed": int, "episodes": int, "eval_seed": int, "eval_every": int, "eval_episodes": int}


@dataclass(frozen=True)
class Job:
    """One cell of the grid: a run identity and the protocol its evaluation uses."""

    run: RunSpec
    protocol: EvalProtocol
    argv: tuple[str, ...]
    """The ``vita-bench eval`` flags that name this run (without execution flags)."""
    overrides: dict[str, str]
    """The ``--set`` values of the job (fixed and grid), as given."""

    @property
    def key(self) -> tuple[str, str]:
        return self.run.run_id, self.protocol.protocol_id

    def label(self) -> str:
        extra = " ".join(f"{k}={v}" for k, v in self.overrides.items())
        return f"{self.run.task}/{self.run.policy} seed {self.run.seed}" + (f" {extra}" if extra else "")


def _run_flags(spec: SweepSpec, task: str, policy: str, seed: int, overrides: dict[str, str]) -> list[str]:
    # --preset always: without one, `eval` on a CPU worker would pick the CPU image recipe, another run
    flags = ["--task", task, "--policy", policy, "--obs", spec.obs, "--seed", str(seed),
             "--preset", spec.preset or PAPER_PRESET, "--demo-seed", str(spec.demo_seed),
             "--episodes", str(spec.episodes), "--eval-seed", str(spec.eval_seed)]
    if spec.eval_every:
        flags += ["--eval-every", str(spec.eval_every), "--eval-episodes", str(spec.eval_episodes)]
    for flag, value in (("--steps", spec.steps), ("--batch-size", spec.batch_size),
                        ("--demo-episodes", spec.demo_episodes), ("--demos-path", spec.demos_path)):
        if value is not None:
            flags += [flag, str(value)]
    for key, value in overrides.items():
        flags += ["--set", f"{key}={value}"]
    return flags


def expand(spec: SweepSpec) -> list[Job]:
    """Every job of the sweep, planned (validated and named) in grid order; duplicates dropped."""
    from vita_bench.pipeline import plan_run

    protocol = EvalProtocol(episodes=spec.episodes, eval_seed=spec.eval_seed)
    keys = list(spec.grid)
    jobs: dict[tuple[str, str], Job] = {}
    for task, policy, values, seed in itertools.product(spec.tasks, spec.policies,
                                                        itertools.product(*spec.grid.values()), spec.seeds):
        overrides = {**spec.overrides, **dict(zip(keys, values))}
        run = plan_run(task, policy, spec.obs, spec.preset, overrides, seed, spec.steps, spec.batch_size,
                       spec.demo_episodes, spec.demo_seed, spec.demos_path).spec
        job = Job(run, protocol, tuple(_run_flags(spec, run.task, policy, seed, overrides)), overrides)
        jobs.setdefault(job.key, job)  # e.g. lr=1e-3 and lr=0.001 are one run
    return list(jobs.values())


def sweep_id(jobs: list[Job]) -> str:
    """Names the sweep by its set of jobs: rerunning the same grid finds the same status file."""
    return short_hash(sorted(job.key for job in jobs))
