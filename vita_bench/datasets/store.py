"""The episode store: a zarr group in Diffusion Policy's replay-buffer layout.

``data/<key>`` holds every per-step array concatenated over time and ``meta/episode_ends`` the
exclusive end index of each episode. vita-bench writes the keys

=====================  ==========================================================
``img``                camera image of the task's default camera, (N, H, W, 3) uint8
``agent_pos``          proprioceptive state, (N, S) float32
``environment_state``  privileged object state, (N, E) float32
``action``             expert action, (N, D) float32
``reward``             the environment's reward for the step's action, (N,) float32
``img_<camera>``       with ``demos --cameras``: another camera of the task, (N, H, W, 3) uint8
``state``              PushT only: [agent x, y, block x, y, angle], as Diffusion Policy
=====================  ==========================================================

``reward`` and the ``img_<camera>`` keys are optional (older stores have neither); training reads
none of them.

Group attributes hold the task name, the expert's success rate and the normalization stats.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import zarr

from vita_bench.errors import UsageError

if TYPE_CHECKING:
    from vita_bench.envs.spec import TaskSpec

LOWDIM_KEYS = ("agent_pos", "environment_state", "action")
"""The low-dimensional keys every store holds; normalization statistics cover exactly these."""
REQUIRED_KEYS = ("action", "agent_pos", "environment_state")
STATS_FIELDS = ("mean", "std", "min", "max")
_DIM_NAMES = {"action": "action dim", "agent_pos": "state dim", "environment_state": "env state dim"}
_FINITE_ROWS = 4096
"""Rows checked for non-finite values at a time (bounds the temporary mask of a large image array)."""
EXTRA_CAMERA_PREFIX = "img_"
"""``data/img_<camera>``: images of a camera other than the policy's (``vita-bench demos --cameras``)."""


def is_image_key(key: str) -> bool:
    """Whether ``data/<key>`` holds camera images: the policy's ``img`` or another camera's ``img_<camera>``."""
    return key == "img" or key.startswith(EXTRA_CAMERA_PREFIX)


@dataclass
class EpisodeStore:
    """Episodes held in memory as concatenated arrays, with their zarr (de)serialization."""

    data: dict[str, np.ndarray]
    episode_ends: np.ndarray
    attrs: dict = field(default_factory=dict)
    path: Path | None = field(default=None, repr=False, compare=False)
    """Where :meth:`load` read it from (used in messages); ``None`` for a store built in memory."""

    @property
    def n_episodes(self) -> int:
        return len(self.episode_ends)

    @property
    def n_steps(self) -> int:
        return int(self.episode_ends[-1]) if len(self.episode_ends) else 0

    def episode_bounds(self) -> list[tuple[int, int]]:
        starts = np.concatenate([[0], self.episode_ends[:-1]])
        return [(int(s), int(e)) for s, e in zip(starts, self.episode_ends)]

    def episode(self, i: int) -> dict[str, np.ndarray]:
        start, end = self.episode_bounds()[i]
        return {k: v[start:end] for k, v in self.data.items()}

    @classmethod
    def from_episodes(cls, episodes: list[dict[str, np.ndarray]], attrs: dict | None = None) -> EpisodeStore:
        if not episodes:
            raise ValueError("an episode store needs at least one episode")
        keys = episodes[0].keys()
        data = {k: np.concatenate([ep[k] for ep in episodes]) for k in keys}
        ends = np.cumsum([len(ep["action"]) for ep in episodes]).astype(np.int64)
        return cls(data=data, episode_ends=ends, attrs=dict(attrs or {}))

    def save(self, path: str | Path) -> Path:
        """Write atomically: a temporary directory beside ``path`` replaces it (see :mod:`vita_bench.fileio`)."""
        from vita_bench.fileio import atomic_write_dir

        def write(tmp: Path) -> None:
            root = zarr.open_group(str(tmp), mode="w")
            data = root.create_group("data")
            for key, value in self.data.items():
                chunks = (max(1, min(len(value), 1024 if value.ndim <= 2 else 64)),) + value.shape[1:]
                data.array(key, value, chunks=chunks)
            root.create_group("meta").array("episode_ends", self.episode_ends)
            root.attrs.put(json.loads(json.dumps(self.attrs, default=_json_default)))

        return atomic_write_dir(path, write)

    @classmethod
    def load(cls, path: str | Path, extra_cameras: bool = True) -> EpisodeStore:
        """Read and fully validate a store; any defect is one :class:`UsageError` line naming it.

        A Diffusion Policy PushT replay buffer is converted to vita-bench's keys; a store without
        normalization statistics (made by hand) gets them computed over :data:`LOWDIM_KEYS`.
        ``extra_cameras=False`` leaves the ``img_<camera>`` arrays unread (training never uses
        them, and they can be many times the size of the rest).
        """
        path = Path(path)
        if not path.exists():
            raise UsageError(f"episode store {path} does not exist; make one with `vita-bench demos --task <T>`")
        data, raw_ends, attrs = _read(path, extra_cameras)
        _check_finite(path, data, raw_ends)
        from vita_bench.datasets.diffusion_policy import from_diffusion_policy_pusht, is_diffusion_policy_pusht

        if is_diffusion_policy_pusht(data):
            data, attrs = from_diffusion_policy_pusht(data, attrs)
        ends = _check_layout(path, data, raw_ends)
        if "stats" in attrs:
            _check_stats(path, attrs["stats"], data)
        else:
            from vita_bench.datasets.normalization import compute_stats

            attrs["stats"] = compute_stats(data, LOWDIM_KEYS)
        return cls(data=data, episode_ends=ends, attrs=attrs, path=path)

    def validate(self, where: str) -> None:
        """Run :meth:`load`'s checks (finite values, layout, image dtypes, stats) on a store built in memory,
        e.g. by an importer before it reports success; ``where`` names it in the one-line error."""
        _check_finite(where, self.data, self.episode_ends)
        _check_layout(where, self.data, np.asarray(self.episode_ends))
        if "stats" in self.attrs:
            _check_stats(where, self.attrs["stats"], self.data)

    def check_fits(self, task_spec: TaskSpec, with_images: bool, path: str | Path | None = None,
                   image_size: tuple[int, int] | None = None) -> None:
        """Raise :class:`UsageError` unless these demonstrations can train a policy for ``task_spec``.

        They must be of that task (when the store says which), have its action, state and
        environment-state widths, and, ``with_images``, hold ``img`` at ``image_size`` (default: the
        task's).
        """
        where = f"episode store {path or self.path or '(in memory)'}"
        task = task_spec.name
        stored_task = self.attrs.get("task")
        wanted = {"action": task_spec.action_dim, "agent_pos": task_spec.state_dim,
                  "environment_state": task_spec.env_state_dim}
        have = {key: _width(self.data[key]) for key in wanted if key in self.data}
        wrong = [key for key in wanted if key in have and have[key] != wanted[key]]
        missing = [key for key in wanted if key not in have]
        if missing:
            raise UsageError(f"{where} has no {', '.join('data/' + k for k in missing)}; task {task} needs "
                             + ", ".join(f"{_DIM_NAMES[k]} {wanted[k]}" for k in wanted))
        held = f"holds task {stored_task!r} demonstrations" if stored_task else "holds demonstrations"
        if wrong or (stored_task is not None and stored_task != task):
            if wrong:
                got = ", ".join(f"{_DIM_NAMES[k]} {have[k]}" for k in wrong)
                need = ", ".join(f"{_DIM_NAMES[k]} {wanted[k]}" for k in wrong)
                raise UsageError(f"{where} {held} ({got}); task {task} needs {need}")
            raise UsageError(f"{where} {held}; task {task} needs its own, made with `vita-bench demos --task {task}`")
        if with_images:
            if "img" not in self.data:
                raise UsageError(f"{where} has no images (data/img); image training on task {task} needs demos "
                                 "made without --no-images")
            h, w = self.data["img"].shape[1:3]
            th, tw = image_size or task_spec.image_size
            if (h, w) != (th, tw):
                raise UsageError(f"{where} holds {h}x{w} images; this run of task {task} needs {th}x{tw} "
                                 f"(camera {task_spec.camera!r}; a policy's camera size is its image_size field)")

    def extra_cameras(self) -> list[str]:
        """The cameras held besides the policy's ``img`` (``data/img_<camera>``), in key order."""
        return [k[len(EXTRA_CAMERA_PREFIX):] for k in self.data if k.startswith(EXTRA_CAMERA_PREFIX)]

    def fingerprint(self) -> str:
        """16 hex digits identifying the episodes: sha256 over ``episode_ends`` and the low-dimensional arrays.

        Images (large), rewards and the other per-step keys are left out, so recording more of an
        episode keeps its identity; values are hashed as little-endian float64 with their shapes,
        so the same numbers give the same fingerprint whatever dtype stores them.
        """
        h = hashlib.sha256()
        ends = np.ascontiguousarray(self.episode_ends, dtype="<i8")
        h.update(b"episode_ends" + repr(ends.shape).encode() + ends.tobytes())
        for key in LOWDIM_KEYS:
            if key not in self.data:
                h.update(f"{key}:absent".encode())
                continue
            arr = np.ascontiguousarray(self.data[key], dtype="<f8")
            h.update(f"{key}{arr.shape}".encode())
            h.update(arr.tobytes())
        return h.hexdigest()[:16]


# -- reading and validation ------------------------------------------------------------------------
def _read(path: Path, extra_cameras: bool = True) -> tuple[dict[str, np.ndarray], np.ndarray, dict]:
    where = f"episode store {path}"
    try:
        root = zarr.open_group(str(path), mode="r")
        attrs = dict(root.attrs)
    except Exception as exc:  # zarr raises ValueError, KeyError, JSON and OS errors for a broken group
        raise UsageError(f"{where} is unreadable ({type(exc).__name__}: {_one_line(exc)})") from exc
    if "data" not in root or not isinstance(root["data"], zarr.hierarchy.Group):
        raise UsageError(f"{where} is corrupt: it has no data/ group (keys: {', '.join(sorted(root)) or 'none'})")
    if ("meta" not in root or not isinstance(root["meta"], zarr.hierarchy.Group)
            or "episode_ends" not in root["meta"]):
        raise UsageError(f"{where} is corrupt: it has no meta/episode_ends")
    data = {}
    try:
        names = [n for n in root["data"].array_keys() if extra_cameras or not n.startswith(EXTRA_CAMERA_PREFIX)]
    except Exception as exc:
        raise UsageError(f"{where} is unreadable ({type(exc).__name__}: {_one_line(exc)})") from exc
    for name in [*names, None]:
        label = "meta/episode_ends" if name is None else f"data/{name}"
        try:
            arr = root["meta"]["episode_ends"] if name is None else root["data"][name]
            _check_codecs(arr, where, label)
            _check_chunks(arr, where, label)
            value = np.asarray(arr[:])
        except UsageError:
            raise
        except Exception as exc:  # a corrupt chunk fails in the codec: RuntimeError, ValueError, ...
            raise UsageError(f"{where} is corrupt: {label} cannot be decoded ({type(exc).__name__}: "
                             f"{_one_line(exc)}); regenerate it with `vita-bench demos`") from exc
        if name is None:
            return data, value, attrs
        data[name] = value
    raise AssertionError("unreachable")


def _check_codecs(arr, where: str, label: str) -> None:
    """Refuse an array whose decoding would unpickle chunk bytes: the metadata of a store names its codecs."""
    codecs = [codec.codec_id for codec in (arr.filters or [])] + ([arr.compressor.codec_id] if arr.compressor else [])
    if arr.dtype == object or "pickle" in codecs:
        raise UsageError(f"{where} is refused: {label} is stored as {'pickled ' if 'pickle' in codecs else ''}"
                         f"{arr.dtype} chunks, which reading could turn into running code; a store holds numeric arrays")


def _check_chunks(arr, where: str, label: str) -> None:
    """Refuse an array with a chunk file missing: zarr would read the fill value there (zeros) instead."""
    if arr.nchunks_initialized >= arr.nchunks:
        return
    sep = getattr(arr, "_dimension_separator", None) or "."
    present = set(arr.store.listdir(arr.path)) if sep == "." else set()
    grid = [range(-(-size // chunk)) for size, chunk in zip(arr.shape, arr.chunks)]
    names = (sep.join(map(str, index)) for index in itertools.product(*grid))
    first = next((name for name in names if name not in present), None) if present else None
    raise UsageError(f"{where} is incomplete: {label} lacks {arr.nchunks - arr.nchunks_initialized} of its "
                     f"{arr.nchunks} chunk files{f' (first: {label}/{first})' if first else ''}, which would read "
                     "as zeros; regenerate it with `vita-bench demos` or restore the missing files")


def _check_finite(path: Path | str, data: dict[str, np.ndarray], ends: np.ndarray) -> None:
    for key, value in data.items():
        if not np.issubdtype(value.dtype, np.floating) or value.ndim == 0 or value.size == 0:
            continue
        rows = value.reshape(len(value), -1)
        for start in range(0, len(rows), _FINITE_ROWS):
            bad = ~np.isfinite(rows[start:start + _FINITE_ROWS]).all(1)
            if bad.any():
                index = start + int(np.argmax(bad))
                what = rows[index][~np.isfinite(rows[index])][0]
                episode = ""
                if ends.ndim == 1 and np.issubdtype(ends.dtype, np.integer):
                    episode = f", episode {int(np.searchsorted(ends, index, side='right'))}"
                raise UsageError(f"episode store {path} is corrupt: data/{key} has a non-finite value ({what}) "
                                 f"at index {index}{episode}; every value must be finite")


def _check_layout(path: Path | str, data: dict[str, np.ndarray], raw_ends: np.ndarray) -> np.ndarray:
    where = f"episode store {path} is corrupt:"
    missing = [key for key in REQUIRED_KEYS if key not in data]
    if missing:
        raise UsageError(f"{where} it has no {', '.join('data/' + k for k in missing)} (it has: "
                         f"{', '.join(sorted(data)) or 'nothing'}); required keys: {', '.join(REQUIRED_KEYS)}")
    n = len(data["action"]) if data["action"].ndim else 0
    for key in LOWDIM_KEYS:
        value = data[key]
        if value.ndim != 2 or value.shape[1] < 1:
            raise UsageError(f"{where} data/{key} has shape {value.shape}; expected (N, D) with D >= 1")
        if not np.issubdtype(value.dtype, np.number) or np.issubdtype(value.dtype, np.complexfloating):
            raise UsageError(f"{where} data/{key} has dtype {value.dtype}; expected real numbers (float32)")
    for key, value in data.items():
        length = len(value) if value.ndim else None
        if length != n:
            raise UsageError(f"{where} data/{key} has {length} steps but data/action has {n}; every data/ array "
                             "needs one row per step")
    for key in filter(is_image_key, data):
        img = data[key]
        if img.dtype != np.uint8 or img.ndim != 4 or img.shape[-1] != 3:
            raise UsageError(f"{where} data/{key} is {img.dtype} {img.shape}; expected uint8 (N, H, W, 3)")
    if raw_ends.ndim != 1 or not np.issubdtype(raw_ends.dtype, np.integer):
        raise UsageError(f"{where} meta/episode_ends is {raw_ends.dtype} {raw_ends.shape}; expected a 1-D integer "
                         "array of episode end indices")
    ends = raw_ends.astype(np.int64)
    if len(ends) == 0:
        raise UsageError(f"{where} meta/episode_ends is empty; a store holds at least one episode")
    if ends[0] <= 0:
        raise UsageError(f"{where} meta/episode_ends starts at {ends[0]}; the first episode must end after step 0")
    steps = np.diff(ends)
    if (steps <= 0).any():
        i = int(np.argmax(steps <= 0)) + 1
        raise UsageError(f"{where} meta/episode_ends is not strictly increasing (entry {i} is {ends[i]} after "
                         f"{ends[i - 1]})")
    if ends[-1] != n:
        raise UsageError(f"{where} meta/episode_ends ends at {ends[-1]} but data/action has {n} steps; the last "
                         "episode must end at the last step")
    return ends


def _check_stats(path: Path | str, stats, data: dict[str, np.ndarray]) -> None:
    where = f"episode store {path} has malformed normalization stats:"
    if not isinstance(stats, dict):
        raise UsageError(f"{where} attrs['stats'] is {type(stats).__name__}; expected a dict with keys "
                         f"{', '.join(LOWDIM_KEYS)}")
    for key in LOWDIM_KEYS:
        if key not in stats:
            raise UsageError(f"{where} no entry for {key!r} (it has: {', '.join(map(str, stats)) or 'nothing'}); "
                             f"needed: {', '.join(LOWDIM_KEYS)}; delete attrs['stats'] to have them recomputed")
        entry = stats[key]
        if not isinstance(entry, dict) or any(f not in entry for f in STATS_FIELDS):
            raise UsageError(f"{where} stats[{key!r}] needs fields {', '.join(STATS_FIELDS)}")
        width = _width(data[key])
        for f in STATS_FIELDS:
            try:
                values = np.asarray(entry[f], dtype=np.float64)
            except (TypeError, ValueError):
                values = None
            if values is None or values.shape != (width,) or not np.isfinite(values).all():
                raise UsageError(f"{where} stats[{key!r}][{f!r}] must be {width} finite numbers (the width of "
                                 f"data/{key}), got {_one_line(repr(entry[f]))[:80]}")


def _width(value: np.ndarray) -> int:
    return int(np.prod(value.shape[1:])) if value.ndim >= 1 else 0


def _one_line(exc) -> str:
    return " ".join(str(exc).split())


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serializable: {type(value).__name__}")
