"""VecNormalize statistics, read without running code from the file.

Evaluation needs only VecNormalize's observation statistics (mean, var, count per normalized key),
its observation clip and epsilon. SB3 saves the whole VecNormalize object as a pickle, which
``pickle.load`` would rebuild by calling whatever the file names; :func:`read_vecnormalize` reads
such a file through :class:`~vita_bench.rl.sb3.restricted_pickle.RestrictedUnpickler` (numpy arrays
and plain values; SB3's own classes as inert records) and refuses anything else. ``vita-bench rl``
also writes the statistics as JSON (``vecnormalize.json``, :func:`write_vecnormalize_json`), which
is preferred beside a model and needs no pickle at all.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vita_bench.errors import UsageError
from vita_bench.fileio import atomic_write
from vita_bench.rl.sb3.restricted_pickle import Record, RefusedGlobal, restricted_loads

VECNORMALIZE_FILE = "vecnormalize.pkl"
"""SB3's file (``VecNormalize.save``)."""
VECNORMALIZE_JSON = "vecnormalize.json"
"""The same statistics as plain JSON, written by ``vita-bench rl``."""
JSON_FORMAT = "vita-bench VecNormalize statistics"
EPSILON_DEFAULT = 1e-8
"""SB3's default epsilon, for files that predate the attribute."""
VECNORMALIZE_CLASS = "stable_baselines3.common.vec_env.vec_normalize.VecNormalize"
RUNNING_MEAN_STD_CLASS = "stable_baselines3.common.running_mean_std.RunningMeanStd"
SPACE_CLASSES = tuple(f"{package}.spaces.{module}.{name}" for package in ("gymnasium", "gym") for module, name in (
    ("box", "Box"), ("dict", "Dict"), ("discrete", "Discrete"), ("multi_binary", "MultiBinary"),
    ("multi_discrete", "MultiDiscrete"), ("tuple", "Tuple")))
NUMPY_RANDOM_STATE = tuple(f"numpy.random._pickle.{name}" for name in (
    "__generator_ctor", "__bit_generator_ctor", "__randomstate_ctor"))
RECORDS = (VECNORMALIZE_CLASS, RUNNING_MEAN_STD_CLASS, *SPACE_CLASSES, *NUMPY_RANDOM_STATE)
"""What a genuine VecNormalize pickle holds besides arrays and plain values: read as inert records."""


@dataclass(frozen=True)
class RunningStats:
    """One RunningMeanStd: per-value mean and variance over ``count`` observations."""

    mean: np.ndarray
    var: np.ndarray
    count: float

    def to_json(self) -> dict:
        return {"mean": self.mean.tolist(), "var": self.var.tolist(), "count": self.count}


@dataclass(frozen=True)
class VecNormalizeStats:
    """What evaluation reads of a VecNormalize (attribute names as SB3's, so either can be passed on)."""

    norm_obs: bool
    obs_rms: RunningStats | dict[str, RunningStats]
    """One RunningStats, or one per normalized key of a Dict observation."""
    clip_obs: float
    epsilon: float

    @classmethod
    def of(cls, vecnormalize) -> VecNormalizeStats:
        """The statistics of a live SB3 VecNormalize."""
        def running(rms) -> RunningStats:
            return RunningStats(np.array(rms.mean, np.float64), np.array(rms.var, np.float64), float(rms.count))

        rms = vecnormalize.obs_rms
        return cls(bool(vecnormalize.norm_obs),
                   {k: running(v) for k, v in rms.items()} if isinstance(rms, dict) else running(rms),
                   float(vecnormalize.clip_obs), float(getattr(vecnormalize, "epsilon", EPSILON_DEFAULT)))

    def to_json(self) -> dict:
        rms = {"obs_rms_by_key": {k: v.to_json() for k, v in self.obs_rms.items()}} \
            if isinstance(self.obs_rms, dict) else {"obs_rms": self.obs_rms.to_json()}
        return {"format": JSON_FORMAT, "norm_obs": self.norm_obs, "clip_obs": self.clip_obs,
                "epsilon": self.epsilon, **rms}


def write_vecnormalize_json(vecnormalize, path: str | Path) -> Path:
    """A live VecNormalize's statistics as ``path`` (JSON; floats written exactly), atomically."""
    text = json.dumps(VecNormalizeStats.of(vecnormalize).to_json(), indent=1)
    return atomic_write(path, lambda tmp: tmp.write_text(text))


def read_vecnormalize(path: str | Path) -> VecNormalizeStats:
    """The statistics in a VecNormalize file: vita-bench's JSON, or SB3's pickle read with the allow-list.

    Anything else (a pickle that names any other callable, or that is not a VecNormalize) is refused
    in one line, before anything the file names is called.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise UsageError(f"VecNormalize file {path} cannot be read ({exc.strerror or type(exc).__name__})") from exc
    if raw.lstrip()[:1] == b"{":
        return _from_json(raw, path)
    try:
        top = restricted_loads(raw, RECORDS)
    except RefusedGlobal as exc:
        raise UsageError(f"{path} is refused: reading it would call {exc.qualified}; vita-bench reads only numpy "
                         "arrays and plain values from a VecNormalize file (vita-bench rl also writes "
                         f"{VECNORMALIZE_JSON})") from exc
    except Exception as exc:  # a truncated or foreign file: pickle raises many kinds
        raise UsageError(f"{path} is not a readable VecNormalize file ({type(exc).__name__})") from exc
    return _from_record(top, path)


def _from_record(top, path: Path) -> VecNormalizeStats:
    if not (isinstance(top, Record) and top.kind == VECNORMALIZE_CLASS and isinstance(top.state, dict)):
        raise UsageError(f"{path} is not an SB3 VecNormalize file (it holds {_kind(top)})")
    state = top.state
    if "obs_rms" not in state:
        raise UsageError(f"{path} is not an SB3 VecNormalize file (it has no obs_rms)")

    def running(rms, where: str) -> RunningStats:
        if not (isinstance(rms, Record) and rms.kind == RUNNING_MEAN_STD_CLASS and isinstance(rms.state, dict)):
            raise UsageError(f"{path}: {where} is {_kind(rms)}, not a RunningMeanStd")
        return _running(rms.state, path, where)

    rms = state["obs_rms"]
    obs_rms = {str(k): running(v, f"obs_rms[{k!r}]") for k, v in rms.items()} if isinstance(rms, dict) \
        else running(rms, "obs_rms")
    return VecNormalizeStats(_flag(state.get("norm_obs", True), path, "norm_obs"), obs_rms,
                             _number(state.get("clip_obs"), path, "clip_obs"),
                             _number(state.get("epsilon", EPSILON_DEFAULT), path, "epsilon"))


def _from_json(raw: bytes, path: Path) -> VecNormalizeStats:
    try:
        data = json.loads(raw)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UsageError(f"{path} is not a readable VecNormalize file ({type(exc).__name__})") from exc
    if not isinstance(data, dict) or data.get("format") != JSON_FORMAT:
        raise UsageError(f"{path} is JSON but not {VECNORMALIZE_JSON} as vita-bench rl writes it "
                         f"(format {JSON_FORMAT!r})")
    if isinstance(data.get("obs_rms_by_key"), dict):
        obs_rms = {str(k): _running(v, path, f"obs_rms_by_key[{k!r}]") for k, v in data["obs_rms_by_key"].items()}
    else:
        obs_rms = _running(data.get("obs_rms"), path, "obs_rms")
    return VecNormalizeStats(_flag(data.get("norm_obs"), path, "norm_obs"), obs_rms,
                             _number(data.get("clip_obs"), path, "clip_obs"),
                             _number(data.get("epsilon"), path, "epsilon"))


def _running(state, path: Path, where: str) -> RunningStats:
    if not isinstance(state, dict):
        raise UsageError(f"{path}: {where} holds no mean, var and count")
    mean, var = (_vector(state.get(k), path, f"{where}.{k}") for k in ("mean", "var"))
    if mean.shape != var.shape:
        raise UsageError(f"{path}: {where} has {mean.size} means and {var.size} variances")
    return RunningStats(mean, var, _number(state.get("count"), path, f"{where}.count"))


def _vector(value, path: Path, where: str) -> np.ndarray:
    if isinstance(value, np.ndarray) and value.dtype.kind not in "fiu":
        raise UsageError(f"{path}: {where} is a {value.dtype} array, not numbers")
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise UsageError(f"{path}: {where} is not a vector of numbers") from exc
    if array.ndim != 1:
        raise UsageError(f"{path}: {where} has shape {array.shape}; expected a vector")
    return array


def _number(value, path: Path, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer) or \
            math.isnan(float(value)):
        raise UsageError(f"{path}: {where} is {_kind(value)}, not a number")
    return float(value)


def _flag(value, path: Path, where: str) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise UsageError(f"{path}: {where} is {_kind(value)}, not true or false")
    return bool(value)


def _kind(value) -> str:
    return value.kind if isinstance(value, Record) else f"a {type(value).__name__}"

