"""Per-task RL hyperparameters: ``hyperparams/<algo>.yml`` in the package, keyed by task.

The rl-baselines3-zoo convention: an entry holds ``n_envs``, ``n_timesteps``, ``policy_kwargs``
and ``normalize`` (``true``, ``false`` or VecNormalize's keyword arguments), vita-bench's ``reward``
and ``hold_success`` (:mod:`vita_bench.envs.dense_rewards`; the success step pays its reward over
``1 - gamma``, default false) and ``residual_scale`` (``--residual-over`` runs only: the largest
correction as a fraction of the action half range, default 0.1) and ``checkpoint_every`` (a
checkpoint every N steps, default 0: none; not part of the run's identity) and ``action_noise`` (SAC
and TD3: the standard deviation of Gaussian noise on the action in [-1, 1], SB3's ``NormalActionNoise``;
default 0: none), and every other key is an argument of the SB3 algorithm.

Residual runs of an off-policy algorithm (SAC, TD3, DDPG) also take :data:`RESIDUAL_DEFAULTS`:
``exploration_ramp`` / ``exploration_unit`` (:mod:`vita_bench.rl.exploration`), ``demo_episodes`` /
``demo_seed`` / ``demo_ratio`` (:mod:`vita_bench.rl.demo_buffer`), ``critic_warmup`` and
``residual_init`` (:mod:`vita_bench.rl.agent`; ``residual_init`` also for PPO and A2C), TD3's and DDPG's
``actor_anchor`` (the same module: TD3+BC's actor objective with the base as the behaviour), and every
residual run ``residual_penalty`` (each step's reward less that times the mean square of the residual
in [-1, 1], online and in the demos alike: a correction has to pay for itself). At their defaults
they are no part of the run's identity, so runs named before they existed keep their ids.
``--set KEY=VALUE`` overrides a key (the value is read as YAML: ``--set gamma=0.98``,
``--set "policy_kwargs={net_arch: [64, 64]}"``).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from importlib import resources
from typing import Any

import yaml

from vita_bench.envs.dense_rewards import REWARDS
from vita_bench.errors import UsageError
from vita_bench.rl import RL_ALGOS
from vita_bench.rl.agent import ANCHORED, INITS
from vita_bench.rl.exploration import ExplorationSchedule
from vita_bench.rl.sb3.modeling import ACTIVATION_MODULES, algorithm_class
from vita_bench.runspec import short_hash

RESIDUAL_DEFAULTS = {"exploration_ramp": 0, "exploration_unit": "episode", "demo_episodes": 0, "demo_seed": 0,
                     "demo_ratio": 0.5, "critic_warmup": 0, "residual_init": "sb3", "residual_penalty": 0.0,
                     "actor_anchor": 0.0}
"""The residual-only keys beside ``residual_scale``, with their defaults (all off)."""
RESIDUAL_KEYS = ("residual_scale", *RESIDUAL_DEFAULTS)
META_KEYS = ("n_envs", "n_timesteps", "policy_kwargs", "normalize", "reward", "hold_success", "residual_scale",
             "checkpoint_every", "action_noise", *RESIDUAL_DEFAULTS)
NOT_IDENTITY = ("checkpoint_every", "demo_seed")
"""Keys left out of the run's identity: ``checkpoint_every`` changes what is saved, not the weights;
the demos are named by their content's fingerprint (:attr:`Hyperparameters.demos_fingerprint`)."""
POLICY_KWARGS = ("net_arch", "activation_fn", "log_std_init", "ortho_init", "n_critics")


@dataclass(frozen=True)
class Hyperparameters:
    algo: str
    task: str
    values: dict[str, Any]
    """The resolved entry (YAML file, then ``--set``)."""
    demos_fingerprint: str = ""
    """A residual run seeded with demos: the fingerprint of the demo episodes (part of the identity)."""

    @property
    def n_envs(self) -> int:
        return int(self.values.get("n_envs", 1))

    @property
    def n_timesteps(self) -> int:
        return int(float(self.values["n_timesteps"]))

    @property
    def checkpoint_every(self) -> int:
        """Save a periodic checkpoint every this many steps (0: only at the end)."""
        return int(self.values.get("checkpoint_every", 0))

    @property
    def action_noise(self) -> float:
        """Standard deviation of the Gaussian noise added to an off-policy actor's action in [-1, 1] (0: none)."""
        return float(self.values.get("action_noise", 0.0))

    @property
    def reward(self) -> str:
        return str(self.values.get("reward", "env"))

    @property
    def hold_success(self) -> bool:
        """Whether the success step pays its reward over ``1 - gamma`` (:class:`~vita_bench.envs.dense_rewards.SuccessHold`)."""
        return bool(self.values.get("hold_success", False))

    @property
    def exploration(self) -> ExplorationSchedule:
        return ExplorationSchedule(self._residual("exploration_ramp"), self._residual("exploration_unit"))

    @property
    def demo_episodes(self) -> int:
        return int(self._residual("demo_episodes"))

    @property
    def demo_seed(self) -> int:
        return int(self._residual("demo_seed"))

    @property
    def demo_ratio(self) -> float:
        return float(self._residual("demo_ratio"))

    @property
    def critic_warmup(self) -> int:
        return int(self._residual("critic_warmup"))

    @property
    def residual_init(self) -> str:
        return str(self._residual("residual_init"))

    @property
    def residual_penalty(self) -> float:
        return float(self._residual("residual_penalty"))

    @property
    def actor_anchor(self) -> float:
        return float(self._residual("actor_anchor"))

    def _residual(self, key: str):
        return self.values.get(key, RESIDUAL_DEFAULTS[key])

    @property
    def normalize(self) -> dict[str, Any] | None:
        """VecNormalize's keyword arguments, or ``None`` for no VecNormalize."""
        value = self.values.get("normalize", False)
        if value is True:
            return {}
        return dict(value) if value else None

    @property
    def policy_kwargs(self) -> dict[str, Any]:
        """SB3's ``policy_kwargs`` (the activation by name -> its torch class)."""
        kwargs = dict(self.values.get("policy_kwargs") or {})
        if "activation_fn" in kwargs:
            kwargs["activation_fn"] = ACTIVATION_MODULES[kwargs["activation_fn"]]
        return kwargs

    @property
    def algorithm_kwargs(self) -> dict[str, Any]:
        return {k: v for k, v in self.values.items() if k not in META_KEYS}

    @property
    def identity(self) -> str:
        """A hash of the entry: two runs with equal hyperparameters share it."""
        values = {k: v for k, v in self.values.items()
                  if k not in NOT_IDENTITY and not (k in RESIDUAL_DEFAULTS and v == RESIDUAL_DEFAULTS[k])}
        if self.demos_fingerprint:
            values["demos_fingerprint"] = self.demos_fingerprint
        return short_hash({"algo": self.algo, **values})


def load_table(algo: str) -> dict[str, Any]:
    if algo not in RL_ALGOS:
        raise UsageError(f"unknown RL algorithm {algo!r}; valid: {', '.join(RL_ALGOS)}")
    text = resources.files("vita_bench.rl").joinpath("hyperparams", f"{algo}.yml").read_text()
    return yaml.safe_load(text)


def _parse(key: str, raw: str) -> Any:
    """A ``--set`` value: a number in any spelling (``2e5`` is 200000, one run with ``200000``), else YAML."""
    try:
        number = float(raw)
    except ValueError:
        try:
            return yaml.safe_load(raw)
        except yaml.YAMLError as exc:
            raise UsageError(f"bad value {raw!r} for {key}: not YAML ({str(exc).splitlines()[0]})") from None
    return int(number) if number.is_integer() and "." not in raw else number


def resolve(algo: str, task: str, overrides: dict[str, str] | None = None) -> Hyperparameters:
    """The task's entry with ``--set`` overrides, every key checked against the algorithm."""
    table = load_table(algo)
    if task not in table:
        raise UsageError(f"no {algo} hyperparameters for task {task!r}; tasks with some: {', '.join(table)}")
    values = dict(table[task])
    for key, raw in (overrides or {}).items():
        values[key] = _parse(key, raw)
    check(algo, task, values)
    return Hyperparameters(algo, task, values)


def check(algo: str, task: str, values: dict[str, Any]) -> None:
    accepted = set(inspect.signature(algorithm_class(algo).__init__).parameters) - {"self", "policy", "env"}
    unknown = sorted(set(values) - set(META_KEYS) - accepted)
    if unknown:
        raise UsageError(f"unknown {algo} hyperparameter {', '.join(unknown)}; valid: "
                         f"{', '.join(sorted(set(META_KEYS) | accepted))}")
    if "n_timesteps" not in values:
        raise UsageError(f"the {algo} entry of {task} has no n_timesteps")
    for key in ("n_envs", "n_timesteps"):
        if not isinstance(values.get(key, 1), (int, float)) or float(values.get(key, 1)) < 1:
            raise UsageError(f"bad value {values.get(key)!r} for {key}: expected a number >= 1")
    every = values.get("checkpoint_every", 0)
    if isinstance(every, bool) or not isinstance(every, int) or every < 0:
        raise UsageError(f"bad value {every!r} for checkpoint_every: expected a whole number of steps >= 0 (0: off)")
    scale = values.get("residual_scale", 0.1)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0 <= scale <= 2:
        raise UsageError(f"bad value {scale!r} for residual_scale: expected a number in [0, 2]")
    if not isinstance(values.get("hold_success", False), bool):
        raise UsageError(f"bad value {values['hold_success']!r} for hold_success: expected true or false")
    if values.get("reward", "env") not in REWARDS:
        raise UsageError(f"bad value {values['reward']!r} for reward; valid values: {', '.join(REWARDS)}")
    if values.get("reward") == "sparse" and values.get("hold_success", False):
        raise UsageError("reward sparse pays 1 once, at success: it needs hold_success false "
                         "(--set hold_success=false)")
    if "action_noise" in values and "action_noise" not in accepted:
        raise UsageError(f"action_noise: {algo} takes no exploration noise (an off-policy algorithm does: sac, td3)")
    _nonnegative(values.get("action_noise", 0.0), "action_noise",
                 "the standard deviation of the Gaussian noise on the action in [-1, 1]; 0: none")
    check_residual(values)
    normalize = values.get("normalize", False)
    if not isinstance(normalize, (bool, dict)):
        raise UsageError(f"bad value {normalize!r} for normalize: expected true, false or VecNormalize arguments")
    kwargs = values.get("policy_kwargs") or {}
    if not isinstance(kwargs, dict) or set(kwargs) - set(POLICY_KWARGS):
        raise UsageError(f"bad policy_kwargs {kwargs!r}: expected a mapping of {', '.join(POLICY_KWARGS)}")
    if "activation_fn" in kwargs and kwargs["activation_fn"] not in ACTIVATION_MODULES:
        raise UsageError(f"bad activation_fn {kwargs['activation_fn']!r}; valid: {', '.join(ACTIVATION_MODULES)}")


def _whole(values: dict[str, Any], key: str, meaning: str, upper: int | None = None) -> None:
    value = values.get(key, RESIDUAL_DEFAULTS[key])
    if isinstance(value, bool) or not isinstance(value, int) or value < 0 or (upper is not None and value >= upper):
        bound = f" below {upper}" if upper is not None else ""
        raise UsageError(f"bad value {value!r} for {key}: expected a whole number >= 0{bound} ({meaning})")


def _nonnegative(value: Any, key: str, meaning: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value < float("inf"):
        raise UsageError(f"bad value {value!r} for {key}: expected a number >= 0 ({meaning})")


def check_residual(values: dict[str, Any]) -> None:
    """The residual-only keys' values (whether the run is a residual is :func:`check_residual_use`'s)."""
    ExplorationSchedule(values.get("exploration_ramp", 0), values.get("exploration_unit", "episode"))
    _whole(values, "demo_episodes", "demo episodes in the replay buffer; 0: none")
    _whole(values, "demo_seed", "seed of the scripted demos' first attempt", 2**32)
    _whole(values, "critic_warmup", "gradient steps that train the critic only; 0: none")
    if values.get("residual_init", "sb3") not in INITS:
        raise UsageError(f"bad value {values['residual_init']!r} for residual_init; valid values: {', '.join(INITS)}")
    _nonnegative(values.get("residual_penalty", 0.0), "residual_penalty",
                 "the reward a step loses per unit of the residual's mean square; 0: off")
    _nonnegative(values.get("actor_anchor", 0.0), "actor_anchor",
                 "the actor loss's weight on the residual's mean square, beside Q / mean|Q|; 0: off")
    ratio = values.get("demo_ratio", RESIDUAL_DEFAULTS["demo_ratio"])
    if isinstance(ratio, bool) or not isinstance(ratio, (int, float)) or not 0 < ratio < 1:
        raise UsageError(f"bad value {ratio!r} for demo_ratio: expected a number in (0, 1), the demos' share of "
                         "each batch")


def check_residual_use(algo: str, overrides: dict[str, Any], residual: bool, off_policy: tuple[str, ...]) -> None:
    """Residual-only keys need ``--residual-over``; the schedule, demos and warm-up an off-policy algorithm,
    the actor anchor TD3 or DDPG."""
    given = [k for k in RESIDUAL_KEYS if k in overrides]
    if given and not residual:
        raise UsageError(f"{', '.join(given)}: hyperparameters of residual runs; give --residual-over CHECKPOINT")
    off = [k for k in ("exploration_ramp", "demo_episodes", "critic_warmup") if overrides.get(k)]
    if off and algo not in off_policy:
        raise UsageError(f"{', '.join(off)} need an off-policy algorithm; valid: {_shipped(off_policy)} "
                         f"(got --algo {algo})")
    if overrides.get("actor_anchor") and algo not in ANCHORED:
        raise UsageError(f"actor_anchor reshapes TD3's and DDPG's actor loss; valid: {_shipped(ANCHORED)} "
                         f"(got --algo {algo})")


def _shipped(algos: tuple[str, ...]) -> str:
    """Those of ``algos`` that ``--algo`` takes (DDPG has no hyperparameter table)."""
    return ", ".join(a for a in algos if a in RL_ALGOS)
