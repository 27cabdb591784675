"""Checkpoints: a typed, versioned record of a run's weights, optimizer, RNG and identity.

A checkpoint file is ``torch.save`` of :meth:`Checkpoint.to_payload` (plain dicts, lists and
tensors, so ``torch.load(weights_only=True)`` reads it). It holds the :class:`RunSpec` it was trained
for, the resolved policy config, the normalization statistics of its demo set and the fingerprint
of that set, and, for resuming, the optimizer, schedule, EMA and RNG states.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from vita_bench.errors import UsageError
from vita_bench.fileio import atomic_write
from vita_bench.policies.registry import load_policy_class
from vita_bench.policies.runner import PolicyRunner, make_policy_spec
from vita_bench.runspec import RunSpec
from vita_bench.training.rundir import check_run_directory
from vita_bench.version import __version__

FORMAT_VERSION = 2
"""Bumped whenever the payload changes; other versions are refused, not guessed at."""


@dataclass
class Checkpoint:
    run: RunSpec
    config: dict[str, Any]
    """The resolved policy config (``dataclasses.asdict``)."""
    stats: dict
    """Normalization statistics the policy was trained with."""
    model: dict[str, torch.Tensor]
    step: int
    demo_fingerprint: str | None = None
    ema: dict | None = None
    optimizer: dict | None = None
    scheduler: dict | None = None
    rng: dict[str, Any] = field(default_factory=dict)
    """``torch`` (CPU generator state) and ``cuda`` (one state per device) at ``step``; a
    multi-process run adds ``ranks``, the same of ranks 1, 2, ... in order."""
    best_success: float | None = None
    """Best periodic evaluation success rate so far, with its episode count and step."""
    best_episodes: int = 0
    best_step: int | None = None
    periodic_eval: dict[str, int] | None = None
    """The periodic evaluation protocol: ``every``, ``episodes``, ``eval_seed``."""
    world_size: int = 1
    """Processes that trained the last steps (data-parallel ranks): how it ran, not which run it is."""
    vita_bench_version: str = __version__

    def to_payload(self) -> dict[str, Any]:
        payload = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        payload["run"] = self.run.to_dict()
        return {"format_version": FORMAT_VERSION, **payload}

    @classmethod
    def from_payload(cls, payload: Any, path: Path) -> Checkpoint:
        if not isinstance(payload, dict) or "format_version" not in payload:
            raise UsageError(f"checkpoint {path} is not a vita-bench checkpoint (no format_version)")
        version = payload["format_version"]
        if version != FORMAT_VERSION:
            age = "newer" if isinstance(version, int) and version > FORMAT_VERSION else "older"
            raise UsageError(f"checkpoint {path} has format version {version!r} ({age}); this vita-bench "
                             f"{__version__} reads version {FORMAT_VERSION}: retrain it or use the matching vita-bench")
        names = {f.name for f in dataclasses.fields(cls)}
        required = {f.name for f in dataclasses.fields(cls)
                    if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}
        missing = required - set(payload)
        if missing:
            raise UsageError(f"checkpoint {path} is incomplete (missing {', '.join(sorted(missing))})")
        values = {k: v for k, v in payload.items() if k in names}
        try:
            values["run"] = RunSpec.from_dict(payload["run"]) if isinstance(payload["run"], dict) else payload["run"]
        except UsageError as exc:
            raise UsageError(f"checkpoint {path} holds a {exc}") from exc
        ckpt = cls(**values)
        ckpt._check_types(path)
        ckpt.path = path
        return ckpt

    def _check_types(self, path: Path) -> None:
        expected = {"run": RunSpec, "config": dict, "stats": dict, "model": dict, "step": int, "rng": dict}
        for name, kind in expected.items():
            if not isinstance(getattr(self, name), kind):
                raise UsageError(f"checkpoint {path} is malformed: {name} is a {type(getattr(self, name)).__name__}, "
                                 f"expected {kind.__name__}")
        if self.config.get("variant", "default") != self.run.variant:
            raise UsageError(f"checkpoint {path} is malformed: its config and run identity disagree on the variant")
        self._check_counts(path)

    def _check_counts(self, path: Path) -> None:
        """Refuse counters no training could have written (an edited file): they would be recorded."""
        def whole(value, low: int) -> bool:
            return isinstance(value, int) and not isinstance(value, bool) and value >= low

        problems = []
        if not whole(self.step, 0):
            problems.append(f"step {self.step!r} (a count of training steps, >= 0)")
        if not whole(self.best_episodes, 0):
            problems.append(f"best_episodes {self.best_episodes!r} (>= 0)")
        if self.best_step is not None and not (whole(self.best_step, 0) and self.best_step <= self.step):
            problems.append(f"best_step {self.best_step!r} (between 0 and step {self.step!r})")
        if self.best_success is not None and not (isinstance(self.best_success, (int, float))
                                                  and 0.0 <= self.best_success <= 1.0):
            problems.append(f"best_success {self.best_success!r} (a rate in [0, 1])")
        if not whole(self.world_size, 1):
            problems.append(f"world_size {self.world_size!r} (>= 1)")
        if problems:
            raise UsageError(f"checkpoint {path} is malformed: impossible {'; '.join(problems)}; it was not evaluated")

    def save(self, path: str | Path) -> Path:
        """Written to a temporary file beside ``path``, then renamed over it."""
        def write(tmp: Path) -> None:
            try:
                torch.save(self.to_payload(), tmp)
            except RuntimeError as exc:  # torch reports a full disk as "unexpected pos ..."
                raise OSError(f"torch.save failed ({str(exc).splitlines()[0]}); is the disk full?") from exc

        return atomic_write(path, write)

    @classmethod
    def load(cls, path: str | Path) -> Checkpoint:
        path = Path(path)
        if path.is_dir():
            raise UsageError(f"checkpoint {path} is a directory; give a .pt file (e.g. {path / 'last.pt'})")
        if not path.is_file():
            raise UsageError(f"checkpoint {path} does not exist")
        try:
            payload = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # truncated zip, pickle error, wrong file type...
            raise UsageError(f"checkpoint {path} is corrupt or not a vita-bench checkpoint ({type(exc).__name__})") from exc
        return cls.from_payload(payload, path)

    def weights(self, use_ema: bool = True) -> dict[str, torch.Tensor]:
        if use_ema and self.ema:
            return self.ema["model"]
        return self.model

    def untrained_runner(self) -> PolicyRunner:
        """The checkpoint's policy, config and statistics, with freshly initialized weights."""
        where = f"checkpoint {getattr(self, 'path', '(in memory)')}"
        policy_class = load_policy_class(self.run.policy)
        config = config_from_dict(policy_class.config_class, self.config, where)
        spec = make_policy_spec(self.run.task, self.run.obs_mode, policy_class, config)
        try:
            return PolicyRunner(policy_class(config, spec), self.stats)
        except UsageError as exc:  # e.g. relative chunks without their statistics
            raise UsageError(f"{where}: {exc}") from exc
        except (KeyError, TypeError, ValueError) as exc:
            raise UsageError(f"{where} has malformed normalization stats for task {self.run.task!r} "
                             f"({type(exc).__name__}: {exc})") from exc

    def build_runner(self, use_ema: bool = True) -> PolicyRunner:
        """The checkpoint's policy with its weights (EMA weights when present and ``use_ema``)."""
        where = f"checkpoint {getattr(self, 'path', '(in memory)')}"
        runner = self.untrained_runner()
        try:
            runner.load_state_dict(self.weights(use_ema))
        except (RuntimeError, KeyError, TypeError) as exc:
            raise UsageError(f"{where}: its weights do not fit policy {self.run.policy!r} "
                             f"({str(exc).splitlines()[0]})") from exc
        return runner.eval()


def complete_checkpoint(spec: RunSpec, directory: str | Path, config: Any = None) -> Path | None:
    """``directory/last.pt`` if it holds the run ``spec`` trained to its budget (``spec.steps``), for
    imitation and RL runs alike; ``None`` when there is none yet or it stopped short (it is resumed);
    a checkpoint of another run there, or a directory holding foreign files
    (:func:`~vita_bench.training.rundir.check_run_directory`), is refused in one line. With ``config``
    (an imitation run's resolved policy config), so is a checkpoint trained under another config."""
    last = check_run_directory(directory) / "last.pt"
    if not last.exists():
        return None
    held = Checkpoint.load(last)
    if held.run != spec:
        raise UsageError(spec.mismatch(held.run, str(last)))
    if config is not None:
        check_same_config(held, config, str(last))
    return last if held.step >= spec.steps else None


def check_same_config(ckpt: Checkpoint, config: Any, where: str) -> None:
    """Refuse, with one line naming the fields, a checkpoint of this run trained under another policy
    config. A run's identity names its preset and its overrides, not what the preset sets; this is
    what catches a preset (or a default) changed since the run was trained. The saved config is read
    as evaluation reads it: fields added since take their defaults."""
    then = dataclasses.asdict(config_from_dict(type(config), ckpt.config, where))
    now = dataclasses.asdict(config)
    changed = [f"{k}={then[k]!r} there, {now[k]!r} now" for k in now if then[k] != now[k]]
    if changed:
        more = f" and {len(changed) - 3} more" if len(changed) > 3 else ""
        raise UsageError(f"{where} was trained under this run's name with another policy config "
                         f"({'; '.join(changed[:3])}{more}): a preset or a default changed since; "
                         "train the run afresh in another --run-dir or remove that directory")


def config_from_dict(config_class: type, values: dict, where: str = "checkpoint"):
    """The config dataclass from a checkpoint's dict (tuples were saved as lists)."""
    fields = {f.name for f in dataclasses.fields(config_class)}
    unknown = set(values) - fields
    if unknown:
        raise UsageError(f"{where} has config fields {config_class.__name__} does not know: {', '.join(sorted(unknown))}")
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    try:
        return config_class(**kwargs)
    except (TypeError, UsageError) as exc:
        raise UsageError(f"{where} has a config that does not fit {config_class.__name__}: {exc}") from exc
