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
``obs/<camera>_image``). Sim ``states`` (robosuite playback) are neither read nor written.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vita_bench.datasets.normalization import compute_stats
from vita_bench.datasets.store import (
    EXTRA_CAMERA_PREFIX,
    LOWDIM_KEYS,
    EpisodeStore,
    is_image_key,
)
from vita_bench.envs import get_task
from vita_bench.errors import UsageError
from vita_bench.fileio import atomic_write

ROBOSUITE_ENV_NAMES = {"Can": "PickPlaceCan", "Square": "NutAssemblySquare"}
"""The robosuite environment (``env_args["env_name"]``) of each Robomimic task."""
AGENT_POS_PARTS = (("robot0_joint_pos", 7), ("robot0_joint_pos_cos", 7), ("robot0_joint_pos_sin", 7),
                   ("robot0_joint_vel", 7), ("robot0_eef_pos", 3), ("robot0_eef_quat", 4),
                   ("robot0_eef_quat_site", 4), ("robot0_gripper_qpos", 2), ("robot0_gripper_qvel", 2))
"""``agent_pos`` as robomimic obs keys and widths, in order (the Robomimic env's AGENT_POS_KEYS)."""
SUBSTITUTES = {"robot0_eef_quat_site": "robot0_eef_quat"}
SIGNALS = (("reward", "rewards"), ("done", "dones"))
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


def _episode(demo, task: str, flip: bool, substituted: set[str], where: str) -> dict[str, np.ndarray]:
    obs = demo["obs"] if "obs" in demo else {}
    missing = [k for k in ("actions", "rewards", "dones") if k not in demo]
    if missing:
        raise UsageError(f"{where} has no {', '.join(missing)}; a robomimic demo holds actions, rewards, dones, obs/")
    episode = {"action": np.asarray(demo["actions"], dtype=np.float32)}
    for key, name in SIGNALS:
        episode[key] = np.asarray(demo[name], dtype=np.float32)
    names = _obs_names(task)
    if get_task(task).family == "robomimic":
        parts = []
        for name, _ in AGENT_POS_PARTS:
            source = name if name in obs else SUBSTITUTES.get(name)
            if source not in obs:
                raise UsageError(f"{where} has no obs/{name}; agent_pos needs "
                                 + ", ".join(n for n, _ in AGENT_POS_PARTS))
            if source != name:
                substituted.add(name)
            parts.append(np.asarray(obs[source], dtype=np.float32).reshape(len(episode["action"]), -1))
        episode["agent_pos"] = np.concatenate(parts, axis=1)
    for name in obs:  # the other cameras
        if name.endswith(IMAGE_SUFFIX) and name != names["img"]:
            names[EXTRA_CAMERA_PREFIX + name[:-len(IMAGE_SUFFIX)]] = name
    for key, name in names.items():
        if name in obs:
            value = np.asarray(obs[name])
            episode[key] = (value[:, ::-1] if flip else value).copy() if is_image_key(key) else value.astype(np.float32)
        elif not is_image_key(key):
            raise UsageError(f"{where} has no obs/{name} (the store's {key})")
    return episode


def import_robomimic(path: str | Path, task: str, flip_images: bool = True, images: bool = True) -> EpisodeStore:
    """A robomimic HDF5 file as an episode store for ``task`` (checked to fit the task)."""
    h5py = _h5py()
    spec = get_task(task)
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"robomimic file {path} does not exist")
    try:
        handle = h5py.File(path, "r")
    except OSError as exc:
        raise UsageError(f"{path} is not an HDF5 file ({exc})") from exc
    with handle as f:
        if "data" not in f or not _demo_names(f["data"]):
            raise UsageError(f"{path} has no data/demo_<k> groups; is it a robomimic dataset?")
        data = f["data"]
        env_args = json.loads(data.attrs["env_args"]) if "env_args" in data.attrs else {}
        wanted = ROBOSUITE_ENV_NAMES.get(task)
        if wanted and env_args.get("env_name") not in (None, wanted):
            raise UsageError(f"{path} holds {env_args['env_name']!r} demos; task {task} is robosuite's {wanted!r} "
                             f"(valid: {', '.join(f'{t} <- {n}' for t, n in ROBOSUITE_ENV_NAMES.items())})")
        substituted: set[str] = set()
        names = _demo_names(data)
        episodes = [_episode(data[n], task, flip_images, substituted, f"{path} data/{n}") for n in names]
    if not images:
        for episode in episodes:
            for key in [k for k in episode if is_image_key(k)]:
                del episode[key]
    store = EpisodeStore.from_episodes(episodes)
    store.attrs.update(task=task, seed=0, camera=spec.camera if "img" in store.data else None,
                       stats=compute_stats(store.data, LOWDIM_KEYS),
                       env_args=env_args, demo_names=names,
                       **{"import": {"source": str(path), "format": "robomimic",
                                     "substituted": {k: SUBSTITUTES[k] for k in sorted(substituted)}}})
    store.check_fits(spec, "img" in store.data, path)
    return store


def export_robomimic(store: EpisodeStore, path: str | Path, flip_images: bool = True) -> Path:
    """``store`` as a robomimic HDF5 file at ``path`` (written atomically)."""
    h5py = _h5py()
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
    demo_names = store.attrs.get("demo_names") or [f"demo_{k}" for k in range(store.n_episodes)]

    def write(tmp: Path) -> None:
        with h5py.File(tmp, "w") as f:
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
