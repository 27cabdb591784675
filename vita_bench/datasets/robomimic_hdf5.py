"""Robomimic HDF5 datasets <-> episode stores (h5py).

A robomimic file holds ``data/demo_<k>/`` groups (read in ``k`` order) with ``actions`` (T, 7),
``rewards`` (T,), ``dones`` (T,), ``obs/<key>`` arrays, and the JSON attribute ``data.env_args``
(``env_name``, ``type``, ``env_kwargs``). The key mapping, for the Robomimic tasks (Can, Square):

=================================  ===============================================================
store ``data/<key>``               robomimic ``data/demo_k/...``
=================================  ===============================================================
``action``                         ``actions``
``reward``, ``done``               ``rewards``, ``dones`` (float32 in the store)
``agent_pos`` (43)                 ``obs/`` :data:`~vita_bench.envs.robomimic.env.AGENT_POS_KEYS`
                                   concatenated: ``robot0_joint_pos``, ``_cos``, ``_sin``,
                                   ``robot0_joint_vel``, ``robot0_eef_pos``, ``robot0_eef_quat``,
                                   ``robot0_eef_quat_site``, ``robot0_gripper_qpos``, ``_qvel``
``environment_state`` (14)         ``obs/object``
``img`` (84x84x3 uint8)            ``obs/agentview_image``, flipped upright
``img_<camera>``                   ``obs/<camera>_image``, flipped upright (e.g. ``robot0_eye_in_hand``)
=================================  ===============================================================

Robomimic's published datasets come from robosuite < 1.5, which had no ``robot0_eef_quat_site``:
an import without it uses ``robot0_eef_quat`` in its place and records that in the store's
``import`` attribute. Their images are in robosuite's OpenGL convention (upside down), so import
flips them upright and export flips them back (``flip_images=False`` for upright files). Other
tasks' stores export with the store's own names (``obs/agent_pos``, ``obs/environment_state``,
``obs/<camera>_image``). Any other store key (PushT's ``state``) is exported as ``obs/<key>``, and
``rewards`` / ``dones`` a store lacks are made up for robomimic's readers; the file's root attribute
``vita_bench`` lists both, so import gives the store back as it was. ``data.attrs["env_args"]`` is
required: its ``env_name`` must be the task's (:data:`ROBOSUITE_ENV_NAMES`, else the task's name).
Sim ``states`` (robosuite playback) are neither read nor written.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vita_bench.datasets.import_checks import as_float32, finish, finite, malformed, numeric, one_line, rows, shown
from vita_bench.datasets.import_checks import images as images_of
from vita_bench.datasets.store import (
    EXTRA_CAMERA_PREFIX,
    LOWDIM_KEYS,
    EpisodeStore,
    is_image_key,
)
from vita_bench.envs import get_task
from vita_bench.errors import UsageError
from vita_bench.fileio import atomic_write
from vita_bench.version import __version__

ROBOSUITE_ENV_NAMES = {"Can": "PickPlaceCan", "Square": "NutAssemblySquare"}
"""The robosuite environment (``env_args["env_name"]``) of each Robomimic task."""
AGENT_POS_PARTS = (("robot0_joint_pos", 7), ("robot0_joint_pos_cos", 7), ("robot0_joint_pos_sin", 7),
                   ("robot0_joint_vel", 7), ("robot0_eef_pos", 3), ("robot0_eef_quat", 4),
                   ("robot0_eef_quat_site", 4), ("robot0_gripper_qpos", 2), ("robot0_gripper_qvel", 2))
"""``agent_pos`` as robomimic obs keys and widths, in order (the Robomimic env's AGENT_POS_KEYS)."""
SUBSTITUTES = {"robot0_eef_quat_site": "robot0_eef_quat"}
SIGNALS = (("reward", "rewards"), ("done", "dones"))
MARK_ATTR = "vita_bench"
"""The root attribute of a file vita-bench exported (JSON: written_by, version, obs_keys, synthesized):
what lets ``export`` replace the file and ``import`` give the store back as it was."""
IMAGE_SUFFIX = "_image"
"""robomimic's name of a camera's images: ``obs/<camera>_image``."""


def _h5py():
    try:
        import h5py
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise UsageError("robomimic import/export needs h5py (pip install h5py)") from exc
    return h5py


def _obs_names(task: str) -> dict[str, str]:
    """Store key -> robomimic obs key, for the keys that map one to one."""
    spec = get_task(task)
    if spec.family == "robomimic":
        return {"environment_state": "object", "img": spec.camera + IMAGE_SUFFIX}
    return {"agent_pos": "agent_pos", "environment_state": "environment_state", "img": spec.camera + IMAGE_SUFFIX}


def _demo_names(data) -> list[str]:
    names = [n for n in data if n.startswith("demo_") and n[5:].isdigit()]
    return sorted(names, key=lambda n: int(n[5:]))


def _array(h5py, group, name: str, where: str):
    """``group[name]`` read as an array, or one line naming ``where/name``."""
    if name not in group:
        raise UsageError(f"{where} has no {name}")
    item = group[name]
    if not isinstance(item, h5py.Dataset):
        raise UsageError(f"{where}/{name} is an HDF5 {type(item).__name__.lower()}, not an array")
    with malformed(f"{where}/{name}"):
        return np.asarray(item[()])


def _episode(h5py, demo, task: str, flip: bool, images: bool, substituted: set[str], extra: list[str],
             where: str) -> dict[str, np.ndarray]:
    """One demo as store arrays, each checked (numbers, finite, one row per step, widths) where it is read."""
    spec = get_task(task)
    if not isinstance(demo, h5py.Group):
        raise UsageError(f"{where} is an array, not a demo group (actions, rewards, dones, obs/)")
    obs = demo["obs"] if "obs" in demo else {}
    if not isinstance(obs, (dict, h5py.Group)):
        raise UsageError(f"{where}/obs is an array, not a group of observations")
    missing = [k for k in ("actions", "rewards", "dones") if k not in demo]
    if missing:
        raise UsageError(f"{where} has no {', '.join(missing)}; a robomimic demo holds actions, rewards, dones, obs/")
    action = as_float32(f"{where}/actions", _array(h5py, demo, "actions", where))
    steps = len(action) if action.ndim else 0
    if steps == 0:
        raise UsageError(f"{where}/actions has no steps; every demo needs at least one")
    if "num_samples" in demo.attrs and not np.array_equal(np.asarray(demo.attrs["num_samples"]), steps):
        raise UsageError(f"{where} has the attribute num_samples {shown(demo.attrs['num_samples'])} but {steps} actions")
    episode = {"action": rows(f"{where}/actions", action, steps, spec.action_dim)}
    for key, name in SIGNALS:
        value = as_float32(f"{where}/{name}", _array(h5py, demo, name, where))
        episode[key] = rows(f"{where}/{name}", value.reshape(steps, -1)[:, 0] if value.size == steps else value, steps)
    names = _obs_names(task)
    if spec.family == "robomimic":
        parts = []
        for name, width in AGENT_POS_PARTS:
            source = name if name in obs else SUBSTITUTES.get(name)
            if source is None or source not in obs:
                raise UsageError(f"{where} has no obs/{name}; agent_pos needs "
                                 + ", ".join(n for n, _ in AGENT_POS_PARTS))
            if source != name:
                substituted.add(name)
            label = f"{where}/obs/{source}"
            parts.append(rows(label, as_float32(label, _array(h5py, obs, source, f"{where}/obs")), steps, width))
        episode["agent_pos"] = np.concatenate(parts, axis=1)
    for name in obs:  # the other cameras
        if name.endswith(IMAGE_SUFFIX) and name != names["img"]:
            names[EXTRA_CAMERA_PREFIX + name[:-len(IMAGE_SUFFIX)]] = name
    names.update({key: key for key in extra})  # the store's own keys a vita-bench export wrote by name
    for key, name in names.items():
        label = f"{where}/obs/{name}"
        if is_image_key(key):
            if images and name in obs:
                value = images_of(label, _array(h5py, obs, name, f"{where}/obs"))
                episode[key] = rows(label, value[:, ::-1] if flip else value, steps).copy()
        elif name in obs:
            value = _array(h5py, obs, name, f"{where}/obs")
            value = as_float32(label, value) if key in LOWDIM_KEYS else finite(label, numeric(label, value))
            episode[key] = rows(label, value, steps)
        else:
            raise UsageError(f"{where} has no obs/{name} (the store's {key})")
    return episode


def _env_args(data, path: Path, task: str) -> dict:
    """``data.attrs['env_args']``, required: a JSON object whose ``env_name`` is the task's environment."""
    wanted = ROBOSUITE_ENV_NAMES.get(task, task)
    valid = (f"Can <- {ROBOSUITE_ENV_NAMES['Can']}, Square <- {ROBOSUITE_ENV_NAMES['Square']}, "
             "any other task <- its own name, as `vita-bench export robomimic` writes")
    if "env_args" not in data.attrs:
        raise UsageError(f"{path} has no data.attrs['env_args']; a robomimic file names its environment there "
                         f"(JSON with env_name: {valid})")
    text = data.attrs["env_args"]
    try:
        env_args = json.loads(text.decode() if isinstance(text, bytes) else str(text))
    except (ValueError, UnicodeError) as exc:
        raise UsageError(f"{path} data.attrs['env_args'] is not JSON ({one_line(exc)})") from exc
    if not isinstance(env_args, dict) or not isinstance(env_args.get("env_name"), str):
        raise UsageError(f"{path} data.attrs['env_args'] is not a JSON object with a string env_name")
    if env_args["env_name"] != wanted:
        owner = "robosuite's " if task in ROBOSUITE_ENV_NAMES else ""
        raise UsageError(f"{path} holds {shown(env_args['env_name'])} demos; task {task} is {owner}{wanted!r} "
                         f"(valid: {valid})")
    return env_args


def import_robomimic(path: str | Path, task: str, flip_images: bool = True, images: bool = True) -> EpisodeStore:
    """A robomimic HDF5 file as an episode store for ``task``, refused in one line naming the file and the
    key unless every array is well formed, ``env_args`` names the task's environment and the store passes
    its own validator and fits the task."""
    h5py = _h5py()
    spec = get_task(task)
    task = spec.name
    path = Path(path)
    if path.is_dir():
        raise UsageError(f"robomimic source {path} is a directory; give the HDF5 file (data/demo_k/...)")
    if not path.is_file():
        raise UsageError(f"robomimic file {path} does not exist")
    try:
        handle = h5py.File(path, "r")
    except OSError as exc:
        raise UsageError(f"{path} is not an HDF5 file ({one_line(exc)})") from exc
    with handle as f, malformed(str(path)):
        if "data" not in f or not isinstance(f["data"], h5py.Group) or not _demo_names(f["data"]):
            raise UsageError(f"{path} has no data/demo_<k> groups; is it a robomimic dataset?")
        data = f["data"]
        env_args = _env_args(data, path, task)
        mark = _mark(f)
        substituted: set[str] = set()
        names = _demo_names(data)
        extra = [k for k in mark.get("obs_keys", []) if isinstance(k, str) and k and "/" not in k
                 and k not in ("action", *LOWDIM_KEYS, *(key for key, _ in SIGNALS)) and not is_image_key(k)]
        episodes = [_episode(h5py, data[n], task, flip_images, images, substituted, extra, f"{path}: data/{n}")
                    for n in names]
        if "total" in data.attrs and not np.array_equal(np.asarray(data.attrs["total"]),
                                                        sum(len(e["action"]) for e in episodes)):
            raise UsageError(f"{path} data.attrs['total'] is {shown(data.attrs['total'])} but its demos hold "
                             f"{sum(len(e['action']) for e in episodes)} steps")
    for episode in episodes:
        for key in [k for k in mark.get("synthesized", []) if k in episode]:
            del episode[key]  # made up by the export (a store without rewards or dones): not the store's
    if len({frozenset(e) for e in episodes}) > 1:
        kinds = sorted({", ".join(sorted(e)) for e in episodes})
        raise UsageError(f"{path}: its demos hold different keys ({' vs '.join(kinds)}); every demo needs the same")
    store = EpisodeStore.from_episodes(episodes)
    return finish(store, spec, str(path), {
        "env_args": env_args, "demo_names": names,
        "import": {"source": str(path), "format": "robomimic",
                   "substituted": {k: SUBSTITUTES[k] for k in sorted(substituted)}}})


def _mark(f) -> dict:
    """The ``vita_bench`` attribute of a file vita-bench exported ({} for any other file)."""
    try:
        mark = json.loads(f.attrs[MARK_ATTR]) if MARK_ATTR in f.attrs else {}
    except (ValueError, TypeError, UnicodeError):
        return {}
    return mark if isinstance(mark, dict) and mark.get("written_by") == "vita-bench" else {}


def is_robomimic_export(path: Path) -> bool:
    """Whether ``path`` is an HDF5 file vita-bench exported (its root attribute ``vita_bench``)."""
    h5py = _h5py()
    try:
        with h5py.File(path, "r") as f:
            return bool(_mark(f))
    except (OSError, ValueError):
        return False


def export_robomimic(store: EpisodeStore, path: str | Path, flip_images: bool = True) -> Path:
    """``store`` as a robomimic HDF5 file at ``path`` (written atomically; a file there is replaced only if
    vita-bench exported it, see :mod:`vita_bench.outputs`).

    Store keys without a robomimic name go to ``obs/<key>``, and signals the store lacks (robomimic
    readers need ``rewards`` and ``dones``) are made up; the root attribute ``vita_bench`` lists both,
    so :func:`import_robomimic` gives the store back exactly as it was."""
    from vita_bench.outputs import claim_writable_file

    h5py = _h5py()
    claim_writable_file(path, "a robomimic file", is_robomimic_export)
    task = store.attrs.get("task")
    if task is None:
        raise UsageError("the store names no task (attrs['task']); robomimic export needs it for the key mapping")
    spec = get_task(task)
    names = _obs_names(task)
    names.update({EXTRA_CAMERA_PREFIX + c: c + IMAGE_SUFFIX for c in store.extra_cameras()})
    if spec.family == "robomimic":
        width = sum(w for _, w in AGENT_POS_PARTS)
        if store.data["agent_pos"].shape[1] != width:
            raise UsageError(f"the store's agent_pos is {store.data['agent_pos'].shape[1]}-D; {task} needs {width}")
    env_args = store.attrs.get("env_args") or {"env_name": ROBOSUITE_ENV_NAMES.get(task, task), "type": 1,
                                               "env_kwargs": {}}
    demo_names = store.attrs.get("demo_names") or []
    if len(demo_names) != store.n_episodes or len(set(map(str, demo_names))) != store.n_episodes:
        demo_names = [f"demo_{k}" for k in range(store.n_episodes)]
    mapped = {"action", *(k for k, _ in SIGNALS), *names, *(("agent_pos",) if spec.family == "robomimic" else ())}
    extra = [key for key in store.data if key not in mapped]
    for key in extra:
        names[key] = key
    mark = {"written_by": "vita-bench", "version": __version__, "obs_keys": extra,
            "synthesized": [key for key, _ in SIGNALS if key not in store.data]}

    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as f:
            f.attrs[MARK_ATTR] = json.dumps(mark)
            data = f.create_group("data")
            data.attrs["env_args"] = json.dumps(env_args)
            data.attrs["total"] = store.n_steps
            for name, (start, end) in zip(demo_names, store.episode_bounds()):
                demo = data.create_group(name)
                demo.attrs["num_samples"] = end - start
                demo.create_dataset("actions", data=store.data["action"][start:end])
                for key, h5_name in SIGNALS:
                    if key in store.data:
                        values = store.data[key][start:end]
                    else:  # robomimic readers need them: no reward, done at the last step
                        values = np.zeros(end - start, np.float32) if key == "reward" else \
                            (np.arange(start, end) == end - 1).astype(np.float32)
                    demo.create_dataset(h5_name, data=values)
                obs = demo.create_group("obs")
                if spec.family == "robomimic":
                    offset = 0
                    for part, w in AGENT_POS_PARTS:
                        obs.create_dataset(part, data=store.data["agent_pos"][start:end, offset:offset + w])
                        offset += w
                for key, h5_name in names.items():
                    if key in store.data:
                        value = store.data[key][start:end]
                        flip = flip_images and is_image_key(key)
                        obs.create_dataset(h5_name, data=value[:, ::-1] if flip else value)

    return atomic_write(path, write)
