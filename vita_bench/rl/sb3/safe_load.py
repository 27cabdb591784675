"""A Stable-Baselines3 model file, read without running code from it.

SB3's ``load`` unpickles every value of the zip's ``data`` that is not plain JSON (the policy class,
the spaces, schedules, buffers: base64 cloudpickle under ``":serialized:"``), so a file can run any
code while it is read. :func:`read_sb3_model` reads ``data`` as JSON only and never decodes a
serialized value: the policy class comes from the algorithm, the spaces and ``policy_kwargs`` are
rebuilt from the JSON SB3 writes beside each serialized value, and the weights come from
``policy.pth`` with ``torch.load(weights_only=True)``. A file that needs anything else to act is
refused in one line. The result has the attributes of an SB3 model that
:mod:`vita_bench.rl.sb3.importing` reads.
"""

from __future__ import annotations

import json
import math
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from gymnasium import spaces

from vita_bench.errors import UsageError
from vita_bench.rl.sb3.modeling import ACTIVATION_MODULES, algorithm_class

SERIALIZED = ":serialized:"
POLICY_WEIGHTS = "policy.pth"
ON_POLICY = ("ppo", "a2c")
"""Algorithms whose policy SB3 builds with ``use_sde`` given apart from ``policy_kwargs``."""
OPTIMIZER_KWARGS = ("optimizer_class", "optimizer_kwargs")
"""policy_kwargs of the optimizer only: acting needs none (the optimizer's state is not read)."""
ACTIVATION_BY_REPR = {str(cls): cls for cls in ACTIVATION_MODULES.values()}
"""SB3 writes a class in policy_kwargs as its ``str`` (``<class 'torch.nn.modules.activation.Tanh'>``)."""
BOX_REPR = re.compile(r"'([^']+)': Box\(([^()]+?), ([^()]+?), \(([\d, ]*)\), (\w+)\)")
"""One item of a Dict space's ``str``, which SB3 writes beside the serialized space."""


@dataclass
class SB3File:
    """What an SB3 model file holds for acting, under the names SB3's model has."""

    path: Path
    algo: str
    observation_space: spaces.Space
    action_space: spaces.Box
    policy_kwargs: dict
    policy_state: dict[str, torch.Tensor] = field(repr=False)
    seed: int | None
    num_timesteps: int
    batch_size: int | None
    _policy: object = field(default=None, repr=False)

    @property
    def policy(self):
        """The SB3 policy SB3's ``load`` would build, holding the file's weights (exact key match)."""
        if self._policy is None:
            alias = "MultiInputPolicy" if isinstance(self.observation_space, spaces.Dict) else "MlpPolicy"
            kwargs = {k: v for k, v in self.policy_kwargs.items() if k not in OPTIMIZER_KWARGS}
            if self.algo in ON_POLICY:
                kwargs["use_sde"] = False
            policy_class = algorithm_class(self.algo).policy_aliases[alias]
            try:
                with torch.random.fork_rng(devices=[]):  # the initial weights are replaced: draw nothing globally
                    policy = policy_class(self.observation_space, self.action_space, lambda _: 0.0, **kwargs)
                policy.load_state_dict(self.policy_state)
            except (RuntimeError, TypeError, ValueError, KeyError, AssertionError) as exc:  # SB3 asserts too
                raise _not_a_model(self.path, self.algo, exc) from exc
            self._policy = policy
        return self._policy


def read_sb3_model(path: str | Path, algo: str) -> SB3File:
    """The SB3 ``algo`` model in ``path``; a file of another algorithm or format is refused in one line."""
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"SB3 model {path} does not exist")
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            if "data" not in names or POLICY_WEIGHTS not in names:
                raise UsageError(f"{path} is not a Stable-Baselines3 model (it has no "
                                 f"{'data' if 'data' not in names else POLICY_WEIGHTS})")
            data = json.loads(archive.read("data").decode())
            with archive.open(POLICY_WEIGHTS) as f:
                state = torch.load(f, map_location="cpu", weights_only=True)
    except UsageError:
        raise
    except Exception as exc:  # not a zip, not JSON, not a torch file of tensors: each raises its own kind
        raise _not_a_model(path, algo, exc) from exc
    if not isinstance(data, dict):
        raise _not_a_model(path, algo, "its data is not a JSON object")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise _not_a_model(path, algo, f"its {POLICY_WEIGHTS} is not a state dict")
    observation_space = _space(data.get("observation_space"), path, "observation_space")
    action_space = _space(data.get("action_space"), path, "action_space")
    if not isinstance(action_space, spaces.Box):
        raise UsageError(f"{path} acts in {action_space}; vita-bench's tasks have continuous (Box) actions")
    _check_policy_class(data.get("policy_class"), path, algo, observation_space)
    _check_algorithm(data, path, algo)
    if data.get("use_sde"):
        raise UsageError(f"{path}: SB3 models trained with use_sde are not supported")
    return SB3File(path, algo, observation_space, action_space, _policy_kwargs(data.get("policy_kwargs"), path),
                   state, _integer(data, "seed", path), _integer(data, "num_timesteps", path) or 0,
                   _integer(data, "batch_size", path))


def _not_a_model(path: Path, algo: str, cause) -> UsageError:
    if isinstance(cause, AssertionError):  # SB3's own argument asserts: their text is SB3-internal
        cause = f"its spaces and network do not build {algo}'s policy"
    reason = f"{type(cause).__name__}: {str(cause).splitlines()[0] if str(cause) else ''}" \
        if isinstance(cause, BaseException) else cause
    return UsageError(f"{path} is not a Stable-Baselines3 {algo} model ({reason}); give --set algo=ALGO of the model")


def _check_policy_class(entry, path: Path, algo: str, observation_space) -> None:
    """The policy class is never unpickled; the module SB3 writes beside it must be the algorithm's."""
    alias = "MultiInputPolicy" if isinstance(observation_space, spaces.Dict) else "MlpPolicy"
    expected = algorithm_class(algo).policy_aliases[alias].__module__
    module = entry.get("__module__") if isinstance(entry, dict) else None
    if module is not None and module != expected:
        raise _not_a_model(path, algo, f"its policy class is from {module}, {algo}'s {alias} from {expected}")


def saved_algorithm(data: dict) -> str | None:
    """The algorithm of a model whose policy class two algorithms share (PPO and A2C; TD3 and DDPG),
    told by the attributes SB3 saves: PPO's ``n_epochs``; DDPG is TD3 with ``policy_delay`` 1 and no
    target-noise clip. ``None`` for the other algorithms (their policy class names them)."""
    if "n_steps" in data and "normalize_advantage" in data:  # on-policy
        return "ppo" if "n_epochs" in data else "a2c"
    if "policy_delay" in data:
        return "ddpg" if data.get("policy_delay") == 1 and data.get("target_noise_clip") == 0.0 else "td3"
    return None


def _check_algorithm(data: dict, path: Path, algo: str) -> None:
    """A PPO file is not imported as A2C (nor TD3 as DDPG): the row would name the wrong algorithm."""
    found = saved_algorithm(data)
    if found is not None and found != algo and not (algo == "td3" and found == "ddpg"):  # DDPG's settings are TD3's too
        raise UsageError(f"{path} is a Stable-Baselines3 {found} model, not {algo} (told by its saved settings); "
                         f"give --set algo={found}")


def _integer(data: dict, key: str, path: Path) -> int | None:
    value = data.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int):
        raise UsageError(f"{path}: its {key} is not an integer")
    return value


def _policy_kwargs(entry, path: Path) -> dict:
    """policy_kwargs from their JSON form: the values as JSON holds them, an activation by its class name."""
    if entry is None:
        return {}
    if not isinstance(entry, dict):
        raise UsageError(f"{path}: its policy_kwargs are not a JSON object")
    kwargs = {k: v for k, v in entry.items() if not k.startswith(":") and k != "device"}
    activation = kwargs.get("activation_fn")
    if activation is not None:
        if activation not in ACTIVATION_BY_REPR:
            raise UsageError(f"{path}: activation {activation!r} cannot be read without running code from the file; "
                             f"supported: {', '.join(ACTIVATION_MODULES)}")
        kwargs["activation_fn"] = ACTIVATION_BY_REPR[activation]
    if SERIALIZED in entry:  # SB3 wrote other non-JSON values as their str: no policy_kwarg is a string
        opaque = sorted(k for k, v in kwargs.items() if isinstance(v, str) and k not in OPTIMIZER_KWARGS)
        if opaque:
            raise UsageError(f"{path}: policy_kwargs {', '.join(opaque)} cannot be read without running code "
                             "from the file")
    net_arch = kwargs.get("net_arch")  # SB3 < 1.8 wrote [dict(pi=..., vf=...)]; SB3's load takes the dict
    if isinstance(net_arch, list) and net_arch and isinstance(net_arch[0], dict):
        kwargs["net_arch"] = net_arch[0]
    return kwargs


def _space(entry, path: Path, what: str) -> spaces.Space:
    """A Box or Dict of Boxes rebuilt from the JSON SB3 writes beside the serialized space."""
    kind = str(entry.get(":type:", "")) if isinstance(entry, dict) else ""
    try:
        if kind.endswith(".Box'>"):
            shape, dtype = tuple(int(n) for n in entry["_shape"]), np.dtype(entry["dtype"])
            return spaces.Box(_bound(entry["low"], shape, dtype), _bound(entry["high"], shape, dtype), shape, dtype)
        if kind.endswith(".Dict'>"):
            return _dict_space(entry["spaces"])
    except (KeyError, TypeError, ValueError) as exc:
        raise UsageError(f"{path}: its {what} cannot be rebuilt from the file's JSON ({type(exc).__name__}: "
                         f"{exc}); vita-bench does not unpickle it") from exc
    raise UsageError(f"{path}: its {what} is {kind or 'missing'}; vita-bench reads Box and Dict spaces")


def _bound(text: str, shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    """A bound from numpy's ``str`` of it (all values: numpy elides long arrays with '...')."""
    if not isinstance(text, str) or "..." in text:
        raise ValueError("its bounds are not written out in full")
    values = [float(v) for v in text.replace("[", " ").replace("]", " ").split()]
    if len(values) != math.prod(shape):
        raise ValueError(f"{len(values)} bounds for shape {shape}")
    return np.array(values, dtype).reshape(shape)


def _dict_space(text: str) -> spaces.Dict:
    """A Dict space from its ``str``: ``{'key': Box(low, high, (shape), dtype), ...}`` (order kept)."""
    if not isinstance(text, str) or text != "{" + ", ".join(m.group(0) for m in BOX_REPR.finditer(text)) + "}":
        raise ValueError("a Dict space that is not of Box spaces")
    boxes = []
    for key, low, high, shape_text, dtype in BOX_REPR.findall(text):
        shape, dtype = tuple(int(n) for n in shape_text.replace(",", " ").split()), np.dtype(dtype)
        bounds = [np.full(shape, float(b), dtype) if "[" not in b else _bound(b, shape, dtype) for b in (low, high)]
        boxes.append((key, spaces.Box(bounds[0], bounds[1], shape, dtype)))
    return spaces.Dict(boxes)
