"""The identity of an experiment: which run was trained, and under which protocol it was evaluated.

A :class:`RunSpec` names everything that decides a run's weights: task, policy (with its variant,
preset and canonical overrides), observation mode, seed, step budget, batch size and the demo set.
Its ``run_id`` (a hash of the canonical form) names the run directory and is stored in the
checkpoint and in every results row; ``config_id`` is the same hash without the seed, the key the
leaderboard averages seeds under. A reinforcement-learning run has no demos: its :class:`RLSpec`
(algorithm, reward, hyperparameters or the imported model file) takes their place. An
:class:`EvalProtocol` names what decides an evaluation's outcome distribution (episodes, seeds,
checkpoint, precision, runtime); how the rollouts were executed (worker count, vectorization, batching) is
recorded beside it, since it does not change results.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from typing import Any, ClassVar

from vita_bench.errors import UsageError

CHECKPOINT_KINDS = ("last", "best", "file")
PRECISIONS = ("fp32", "bf16", "int8")
"""Inference precisions (see :mod:`vita_bench.policies.precision`); part of the protocol."""
RUNTIMES = ("eager", "compile", "onnx")
"""Inference runtimes (see :mod:`vita_bench.policies.runtimes`); part of the protocol."""
RL_SOURCES = ("trained", "imported", "residual")


def short_hash(value: Any, length: int = 10) -> str:
    """A stable hex digest of a JSON-serializable value (keys sorted)."""
    text = json.dumps(value, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:length]


@dataclass(frozen=True)
class DemoSpec:
    """The demonstration set a run trains on."""

    episodes: int
    """Successful expert episodes."""
    seed: int = 0
    """Seed of the first expert attempt (attempt k runs ``reset(seed=seed + k)``)."""
    images: bool = True
    """Whether the run needs camera images (an image store also serves state runs)."""
    store: str | None = None
    """Content fingerprint of a store given by path (``--demos-path``); ``None`` for scripted demos
    that vita-bench generates from ``episodes`` and ``seed``."""
    image_size: tuple[int, int] | None = None
    """(h, w) of the images when not the task's camera size (a CPU image recipe's); ``None``: the task's."""

    def __post_init__(self) -> None:
        if self.image_size is not None:
            object.__setattr__(self, "image_size", tuple(int(v) for v in self.image_size))
        if self.episodes < 1:
            raise UsageError(f"a demo set needs at least 1 episode, got {self.episodes}")
        if not 0 <= self.seed < 2**32:
            raise UsageError(f"demo seed must be in [0, 2**32), got {self.seed}")


def without_later_defaults(fields: dict[str, Any], later: dict[str, Any]) -> dict[str, Any]:
    """``fields`` without the ``later`` ones (added to an identity after its first version) that are
    at their default, so that an identity at those defaults keeps the id it had before them."""
    return {name: value for name, value in fields.items() if name not in later or value != later[name]}


@dataclass(frozen=True)
class RLSpec:
    """What a reinforcement-learning run (or an imported RL model) is, in place of a demo set."""

    algo: str
    """The Stable-Baselines3 algorithm (``ppo``, ``sac``, ...)."""
    source: str
    """``trained`` (by ``vita-bench rl``) or ``imported`` (an SB3 model file given to ``eval``)."""
    model_sha256: str = ""
    """First 16 hex digits of an imported model file's SHA-256 (with its VecNormalize file's, if any)."""
    hyperparameters: str = ""
    """Hash of the training hyperparameters (``vita-bench rl``: the YAML entry after ``--set``)."""
    reward: str = "env"
    """The reward trained on: ``env`` (the task's own) or ``dense`` (:mod:`vita_bench.envs.dense_rewards`)."""
    base_policy: str = ""
    """A residual run (source ``residual``): the policy of the frozen base checkpoint it corrects."""
    base_run_id: str = ""
    """A residual run: the base checkpoint's run id."""
    base_sha256: str = ""
    """A residual run: first 16 hex digits of the base checkpoint file's SHA-256."""
    env_revision: int = 0
    """The task's :attr:`~vita_bench.envs.spec.TaskSpec.env_revision` the run trained in."""

    def __post_init__(self) -> None:
        if self.source not in RL_SOURCES:
            raise UsageError(f"unknown RL source {self.source!r}; valid: {', '.join(RL_SOURCES)}")
        if (self.source == "residual") != bool(self.base_run_id):
            raise UsageError("a residual RL run names its base run, and only a residual run does")

    def describe(self) -> str:
        return f"{self.algo} {self.source}" + (f" (file {self.model_sha256})" if self.model_sha256 else "") + \
            (f" over {self.base_policy} run {self.base_run_id} (file {self.base_sha256})" if self.base_run_id else "") + \
            (f", reward {self.reward}" if self.reward != "env" else "") + \
            (f", env revision {self.env_revision}" if self.env_revision else "")

    LATER_FIELDS: ClassVar[dict[str, Any]] = {"env_revision": 0}
    """Fields added after the first version, with their defaults (:func:`without_later_defaults`)."""

    def to_dict(self) -> dict[str, Any]:
        """The identity; a run without a base keeps the identity (and run_id) it had before residual
        runs, and one in an environment at revision 0 the one it had before revisions."""
        out = without_later_defaults(dataclasses.asdict(self), self.LATER_FIELDS)
        if not self.base_run_id:
            for key in ("base_policy", "base_run_id", "base_sha256"):
                del out[key]
        return out


@dataclass(frozen=True)
class RunSpec:
    """One training run, from demos to leaderboard."""

    task: str
    policy: str
    variant: str
    """The config's ``variant`` (``"default"`` for policies without variants); follows from the
    preset and overrides, kept as its own field because tables are read by it."""
    obs_mode: str
    preset: str | None
    overrides: tuple[tuple[str, str], ...]
    """Config fields that differ from the preset's (or the defaults'), sorted, values canonical
    (``--set lr=1e-3`` and ``--set lr=0.001`` are one run; an override equal to the default is none)."""
    seed: int
    steps: int
    """Total training budget."""
    batch_size: int
    demos: DemoSpec | None
    """The demo set (``None`` for an RL run, which has ``rl`` instead)."""
    rl: RLSpec | None = None

    def __post_init__(self) -> None:
        if (self.demos is None) == (self.rl is None):
            raise UsageError("a run trains either on demos or by reinforcement learning: give exactly one")
        if not 0 <= self.seed < 2**32:
            raise UsageError(f"--seed must be in [0, 2**32), got {self.seed}")
        if self.steps < 1 or self.batch_size < 1:
            raise UsageError(f"steps and batch size must be at least 1, got {self.steps} and {self.batch_size}")

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["overrides"] = [list(pair) for pair in self.overrides]
        if self.demos is not None:  # runs at the task's camera size keep the identity they had before sizes
            if self.demos.image_size is None:
                del out["demos"]["image_size"]
            else:
                out["demos"]["image_size"] = list(self.demos.image_size)
        if self.rl is None:  # imitation runs keep the identity (and run_id) they had before RL existed
            del out["rl"]
        else:
            out["rl"] = self.rl.to_dict()
        return out

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> RunSpec:
        try:
            fields = dict(values)
            fields["overrides"] = tuple(tuple(pair) for pair in fields["overrides"])
            fields["demos"] = DemoSpec(**fields["demos"]) if fields["demos"] is not None else None
            fields["rl"] = RLSpec(**fields["rl"]) if fields.get("rl") is not None else None
            return cls(**fields)
        except (KeyError, TypeError, ValueError) as exc:
            raise UsageError(f"malformed run identity ({type(exc).__name__}: {exc})") from exc

    @property
    def run_id(self) -> str:
        return short_hash(self.to_dict())

    @property
    def config_id(self) -> str:
        """The run's identity without its seed: runs that differ only in the seed share it."""
        return short_hash({k: v for k, v in self.to_dict().items() if k != "seed"})

    @property
    def overrides_text(self) -> str:
        return " ".join(f"{k}={v}" for k, v in self.overrides)

    @property
    def origin(self) -> str:
        """What trained the weights: ``imitation``, or the RL algorithm and source (``ppo-trained``;
        a residual run also names its base)."""
        if self.rl is None:
            return "imitation"
        if self.rl.base_run_id:  # a residual names the base it corrects: sac-residual-over-vita-<run id>
            return f"{self.rl.algo}-residual-over-{self.rl.base_policy}-{self.rl.base_run_id}"
        return f"{self.rl.algo}-{self.rl.source}"

    @property
    def name(self) -> str:
        """The run directory's name: readable fields, then the run id."""
        if self.rl is not None:
            kind = self.rl.algo + ("-residual" if self.rl.base_run_id else "")
            return f"{self.policy}-{kind}-{self.obs_mode}-seed{self.seed}-{self.run_id}"
        return f"{self.policy}-{self.obs_mode}-{self.preset or 'paper'}-seed{self.seed}-{self.run_id}"

    def differences(self, other: RunSpec) -> list[str]:
        """The fields in which ``other`` names another run."""
        return [f.name for f in dataclasses.fields(self) if getattr(self, f.name) != getattr(other, f.name)]

    def mismatch(self, other: RunSpec, where: str) -> str:
        """One line saying that ``where`` holds ``other`` rather than this run."""
        return (f"{where} belongs to another run (run {other.run_id}: {other.describe()}; differs in "
                f"{', '.join(self.differences(other))}); pick another --run-dir")

    def describe(self) -> str:
        parts = [f"{self.policy} ({self.variant}) on {self.task}", f"{self.obs_mode} obs",
                 f"preset {self.preset or 'paper'}" if self.demos else f"RL: {self.rl.describe()}",
                 f"seed {self.seed}", f"{self.steps} steps of batch {self.batch_size}"]
        if self.demos:
            parts.append(f"{self.demos.episodes} demos")
            if self.demos.image_size:
                parts.append("images {}x{}".format(*self.demos.image_size))
        if self.overrides:
            parts.append(self.overrides_text)
        return ", ".join(parts) + f" [run {self.run_id}]"


@dataclass(frozen=True)
class EvalProtocol:
    """How a checkpoint is evaluated; rows under different protocols are never merged."""

    episodes: int = 50
    eval_seed: int = 100_000
    """Episode k runs with seed ``eval_seed + k``."""
    checkpoint: str = "last"
    """``last`` (the final weights), ``best`` (the best periodic evaluation) or ``file`` (a path)."""
    precision: str = "fp32"
    runtime: str = "eager"
    """``eager``, ``compile`` or ``onnx``: a graph computes the eager function up to rounding, so a
    runtime's rows are kept apart from eager's until their parity is shown."""
    action_steps: int | None = None
    """Actions executed of each predicted chunk before the next prediction; ``None``: the policy's own
    ``n_action_steps`` (8 for the chunk policies, the paper's)."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise UsageError(f"--episodes must be at least 1, got {self.episodes}")
        if not 0 <= self.eval_seed <= 2**32 - self.episodes:
            raise UsageError(f"--eval-seed must be in [0, 2**32 - episodes], got {self.eval_seed}")
        if self.checkpoint not in CHECKPOINT_KINDS:
            raise UsageError(f"unknown checkpoint kind {self.checkpoint!r}; valid: {', '.join(CHECKPOINT_KINDS)}")
        if self.precision not in PRECISIONS:
            raise UsageError(f"unknown precision {self.precision!r}; valid: {', '.join(PRECISIONS)}")
        if self.runtime not in RUNTIMES:
            raise UsageError(f"unknown runtime {self.runtime!r}; valid: {', '.join(RUNTIMES)}")
        if self.action_steps is not None and (isinstance(self.action_steps, bool) or self.action_steps < 1):
            raise UsageError(f"--action-steps must be at least 1, got {self.action_steps}")

    LATER_FIELDS: ClassVar[dict[str, Any]] = {"runtime": "eager", "action_steps": None}
    """Fields added after the first version, with their defaults: a protocol at a field's default keeps
    the id it had before the field existed."""

    @property
    def protocol_id(self) -> str:
        return short_hash(without_later_defaults(dataclasses.asdict(self), self.LATER_FIELDS), 8)
