"""LeRobotDataset v3.0 on local disk <-> episode stores (pyarrow and PyAV; no lerobot install needed).

The layout written (one chunk, one file each; LeRobot's ``codebase_version`` "v3.0")::

    meta/info.json                                   features, fps, totals, path templates
    meta/stats.json                                  min/max/mean/std/count per feature
    meta/tasks.parquet                               task strings (index) -> task_index
    meta/episodes/chunk-000/file-000.parquet         per episode: length, data and video ranges
    data/chunk-000/file-000.parquet                  one row per frame
    videos/observation.images.<camera>/chunk-000/file-000.mp4   all episodes' frames, in order

Feature mapping: ``agent_pos`` -> ``observation.state``, ``environment_state`` ->
``observation.environment_state``, ``action`` -> ``action``, ``img`` and each ``img_<camera>`` ->
``observation.images.<camera>`` (video), ``reward`` / ``done`` -> ``next.reward`` / ``next.done``,
any other per-step array ``<key>`` -> ``vita_bench.<key>``; the task name is the LeRobot task.
Low-dimensional arrays round-trip exactly. Images go through H.264 (``yuv444p``, ``qp=0``): the
colour conversion alone changes a pixel by a few levels at most (the tests bound it).
"""

from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

import numpy as np

from vita_bench.datasets.import_checks import READ_ERRORS, cast, finish, finite, malformed, numeric, one_line, shown
from vita_bench.datasets.store import EXTRA_CAMERA_PREFIX, EpisodeStore
from vita_bench.envs import get_task
from vita_bench.errors import UsageError
from vita_bench.fileio import atomic_write_dir
from vita_bench.version import __version__

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
NAMES = {"agent_pos": "observation.state", "environment_state": "observation.environment_state",
         "action": "action", "reward": "next.reward", "done": "next.done"}
EXTRA_PREFIX = "vita_bench."
IMAGE_PREFIX = "observation.images."
FRAME_COLUMNS = ("timestamp", "frame_index", "episode_index", "index", "task_index")


def _feature_name(key: str) -> str:
    return NAMES.get(key, EXTRA_PREFIX + key)


def _store_key(feature: str) -> str | None:
    inverse = {v: k for k, v in NAMES.items()}
    if feature in inverse:
        return inverse[feature]
    return feature[len(EXTRA_PREFIX):] if feature.startswith(EXTRA_PREFIX) else None


def _stats(values: np.ndarray) -> dict:
    flat = values.reshape(len(values), -1).astype(np.float64)
    return {"min": flat.min(0).tolist(), "max": flat.max(0).tolist(), "mean": flat.mean(0).tolist(),
            "std": flat.std(0).tolist(), "count": [len(values)]}


def _write_video(path: Path, frames: np.ndarray, fps: float) -> None:
    import av

    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), mode="w") as container:
        stream = container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1000))
        stream.height, stream.width = frames.shape[1:3]
        stream.pix_fmt = "yuv444p"
        stream.options = {"qp": "0", "preset": "veryfast"}
        for frame in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def _read_video(path: Path) -> np.ndarray:
    import av

    with av.open(str(path)) as container:
        return np.stack([f.to_ndarray(format="rgb24") for f in container.decode(video=0)])


def export_lerobot(store: EpisodeStore, root: str | Path, fps: float | None = None) -> Path:
    """``store`` as a LeRobotDataset v3.0 directory at ``root`` (written atomically; a directory there is
    replaced only if it is empty or vita-bench exported it, see :mod:`vita_bench.outputs`).

    A store without ``done`` gets ``next.done`` true at each episode's last frame, as LeRobot's own
    datasets have it; :data:`MARK_PATH` says so, and :func:`import_lerobot` leaves it out again."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from vita_bench.outputs import claim_writable_dir

    claim_writable_dir(root, "a LeRobot dataset", is_lerobot_export)

    task = store.attrs.get("task")
    if task is None:
        raise UsageError("the store names no task (attrs['task']); LeRobot export needs it for fps and camera")
    spec = get_task(task)
    fps = fps or spec.fps
    camera = store.attrs.get("camera") or spec.camera
    videos = {"img": IMAGE_PREFIX + camera} if "img" in store.data else {}
    videos.update({EXTRA_CAMERA_PREFIX + c: IMAGE_PREFIX + c for c in store.extra_cameras()})
    n, bounds = store.n_steps, store.episode_bounds()
    episode_index = np.concatenate([np.full(e - s, k, np.int64) for k, (s, e) in enumerate(bounds)])
    frame_index = np.concatenate([np.arange(e - s, dtype=np.int64) for s, e in bounds])

    signals = dict(store.data)
    synthesized = []
    if "done" not in signals:  # LeRobot's readers expect next.done
        signals["done"] = np.isin(np.arange(n), store.episode_ends - 1)
        synthesized.append(NAMES["done"])

    def write(tmp: Path) -> None:
        columns, features, stats = {}, {}, {}
        for key, value in signals.items():
            if key in videos:
                continue
            name = _feature_name(key)
            flat = value.reshape(n, -1)
            dtype = "bool" if key == "done" else str(value.dtype)
            arrow = pa.bool_() if key == "done" else pa.from_numpy_dtype(value.dtype)
            if value.ndim == 1:
                columns[name] = pa.array(value.astype(bool) if key == "done" else value, type=arrow)
            else:
                columns[name] = pa.FixedSizeListArray.from_arrays(pa.array(flat.ravel(), type=arrow), flat.shape[1])
            features[name] = {"dtype": dtype, "shape": list(value.shape[1:]) or [1], "names": None}
            stats[name] = _stats(value)
        timestamp = (frame_index / fps).astype(np.float32)
        for name, values in zip(FRAME_COLUMNS, (timestamp, frame_index, episode_index, np.arange(n, dtype=np.int64),
                                                np.zeros(n, np.int64))):
            columns[name] = pa.array(values)
            features[name] = {"dtype": str(values.dtype), "shape": [1], "names": None}
        (tmp / "data" / "chunk-000").mkdir(parents=True)
        pq.write_table(pa.table(columns), tmp / DATA_PATH.format(chunk_index=0, file_index=0))

        episodes = {"episode_index": np.arange(store.n_episodes), "tasks": [[task]] * store.n_episodes,
                    "length": [e - s for s, e in bounds], "data/chunk_index": [0] * store.n_episodes,
                    "data/file_index": [0] * store.n_episodes, "dataset_from_index": [s for s, _ in bounds],
                    "dataset_to_index": [e for _, e in bounds]}
        for key, video_key in videos.items():
            images = store.data[key]
            _write_video(tmp / VIDEO_PATH.format(video_key=video_key, chunk_index=0, file_index=0), images, fps)
            h, w = images.shape[1:3]
            features[video_key] = {"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"],
                                   "info": {"video.height": h, "video.width": w, "video.codec": "h264",
                                            "video.pix_fmt": "yuv444p", "video.is_depth_map": False,
                                            "video.fps": fps, "video.channels": 3, "has_audio": False}}
            per_channel = images.reshape(-1, 3).astype(np.float64) / 255.0
            stats[video_key] = {m: [[[float(v)]] for v in getattr(per_channel, m)(0)] for m in ("min", "max", "mean", "std")}
            stats[video_key]["count"] = [len(images)]
            episodes.update({f"videos/{video_key}/chunk_index": [0] * store.n_episodes,
                             f"videos/{video_key}/file_index": [0] * store.n_episodes,
                             f"videos/{video_key}/from_timestamp": [s / fps for s, _ in bounds],
                             f"videos/{video_key}/to_timestamp": [e / fps for _, e in bounds]})
        episodes.update({"meta/episodes/chunk_index": [0] * store.n_episodes,
                         "meta/episodes/file_index": [0] * store.n_episodes})
        (tmp / EPISODES_PATH).parent.mkdir(parents=True)
        pq.write_table(pa.table(episodes), tmp / EPISODES_PATH)
        pq.write_table(pa.table({"task_index": [0], "task": [task]}), tmp / "meta" / "tasks.parquet")
        info = {"codebase_version": CODEBASE_VERSION, "robot_type": spec.family, "total_episodes": store.n_episodes,
                "total_frames": n, "total_tasks": 1, "chunks_size": 1000, "data_files_size_in_mb": 100,
                "video_files_size_in_mb": 500, "fps": fps, "splits": {"train": f"0:{store.n_episodes}"},
                "data_path": DATA_PATH, "video_path": VIDEO_PATH if videos else None,
                "features": features}
        (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=2) + "\n")
        (tmp / "meta" / "stats.json").write_text(json.dumps(stats, indent=2) + "\n")
        mark = {"written_by": "vita-bench", "version": __version__, "synthesized": synthesized}
        (tmp / MARK_PATH).write_text(json.dumps(mark, indent=2) + "\n")

    return atomic_write_dir(root, write)


MARK_PATH = "meta/vita_bench.json"
"""Written into every export (written_by, version, synthesized): what lets ``export`` replace the
directory and ``import`` leave out the columns the export made up."""
REQUIRED = ("action", "observation.state", "observation.environment_state")
"""The features a store needs (its ``action``, ``agent_pos`` and ``environment_state``)."""


def is_lerobot_export(path: Path) -> bool:
    """Whether the directory ``path`` is a LeRobot dataset vita-bench exported (its :data:`MARK_PATH`)."""
    return bool(_mark(Path(path)))


def _mark(root: Path) -> dict:
    try:
        mark = json.loads((root / MARK_PATH).read_text())
    except (OSError, ValueError):
        return {}
    return mark if isinstance(mark, dict) and mark.get("written_by") == "vita-bench" else {}


def _info(root: Path) -> dict:
    """``meta/info.json``, checked: an object of this codebase version, with features and sane totals."""
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise UsageError(f"{root} has no meta/info.json; is it a LeRobotDataset directory?")
    try:
        info = json.loads(info_path.read_text())
    except (ValueError, UnicodeError) as exc:
        raise UsageError(f"{info_path} is not JSON ({one_line(exc)})") from exc
    if not isinstance(info, dict):
        raise UsageError(f"{info_path} holds a JSON {type(info).__name__}; expected an object with "
                         "codebase_version, fps, total_episodes, total_frames, features")
    if info.get("codebase_version") != CODEBASE_VERSION:
        raise UsageError(f"{root} is LeRobotDataset {shown(info.get('codebase_version'))}; only {CODEBASE_VERSION} is read")
    features = info.get("features")
    if not isinstance(features, dict) or not features or not all(isinstance(f, dict) for f in features.values()):
        raise UsageError(f"{info_path} has no features (an object of feature name -> dtype, shape)")
    fps = info.get("fps")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not np.isfinite(fps) or fps <= 0:
        raise UsageError(f"{info_path} fps is {shown(fps)}; expected a finite number > 0")
    for key in ("total_episodes", "total_frames"):
        if isinstance(info.get(key), bool) or not isinstance(info.get(key), int) or info[key] < 1:
            raise UsageError(f"{info_path} {key} is {shown(info.get(key))}; expected a whole number >= 1")
    missing = [name for name in REQUIRED if name not in features]
    if missing:
        raise UsageError(f"{info_path} lists no {', '.join(missing)} feature; a store needs "
                         f"{', '.join(REQUIRED)}")
    return info


def _table(root: Path, info: dict):
    """The frames of every data file, sorted by ``index``, with the columns a store needs."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    if not files:
        raise UsageError(f"{root} has no data/chunk-*/file-*.parquet")
    tables = []
    for file in files:
        with malformed(f"{file} (a parquet data file)", (*READ_ERRORS, pa.ArrowException)):
            tables.append(pq.read_table(file))
    for file, table in zip(files, tables):
        missing = [c for c in ("index", "episode_index", *REQUIRED) if c not in table.column_names]
        if missing:
            raise UsageError(f"{file} has no column {', '.join(missing)} (meta/info.json lists the features "
                             f"{', '.join(REQUIRED)}; every frame has index and episode_index)")
    with malformed(f"{root}/data (its parquet files do not fit together)", (*READ_ERRORS, pa.ArrowException)):
        table = pa.concat_tables(tables).sort_by("index")
    where = f"{root}/data"
    if len(table) != info["total_frames"]:
        raise UsageError(f"{where} holds {len(table)} frames; meta/info.json total_frames says {info['total_frames']}")
    return table


def _column(table, name: str, feature: dict, where: str) -> np.ndarray:
    """One feature's column as a (frames, *shape) array of its declared dtype, or one line naming it."""
    import pyarrow as pa

    shape, dtype = feature.get("shape"), feature.get("dtype")
    if not isinstance(shape, list) or not all(isinstance(d, int) and not isinstance(d, bool) and d > 0 for d in shape):
        raise UsageError(f"{where}: meta/info.json feature {name} has shape {shown(shape)}; expected a list of sizes")
    try:
        np_dtype = np.dtype(np.float32 if dtype == "bool" else dtype)
    except TypeError:
        np_dtype = None
    if np_dtype is None or not (np.issubdtype(np_dtype, np.number) and not np.issubdtype(np_dtype, np.complexfloating)):
        raise UsageError(f"{where}: meta/info.json feature {name} has dtype {shown(dtype)}; expected a numeric dtype")
    with malformed(f"{where} column {name}", (*READ_ERRORS, pa.ArrowException)):
        column = table.column(name).combine_chunks()
        listed = pa.types.is_fixed_size_list(column.type) or pa.types.is_list(column.type)
        if listed:
            flat = column.flatten()
            if flat.null_count or column.null_count:
                raise UsageError(f"{where} column {name} has empty (null) entries")
            values = numeric(f"{where} column {name}", flat.to_numpy(zero_copy_only=False))
        else:  # a scalar per frame
            if column.null_count:
                raise UsageError(f"{where} column {name} has empty (null) entries")
            values = numeric(f"{where} column {name}", column.to_numpy(zero_copy_only=False))
    per_frame = int(np.prod(shape))
    if values.size != len(table) * per_frame:
        raise UsageError(f"{where} column {name} holds {values.size / max(len(table), 1):g} values per frame; "
                         f"meta/info.json says shape {shape}")
    rows = (len(table), *shape) if listed else (len(table),)  # a scalar column is one value per frame
    label = f"{where} column {name}"
    if np.issubdtype(np_dtype, np.integer) and not (np.issubdtype(values.dtype, np.integer) or values.dtype == bool):
        raise UsageError(f"{label} holds {values.dtype} values; meta/info.json says {dtype}")
    values = finite(label, values.reshape(rows))
    return finite(label, cast(values, np_dtype))  # also after the cast: float64 beyond float32 is inf


def _declared_task(root: Path, task: str) -> None:
    """Refuse a dataset whose own task or robot type names another vita-bench task (an export of that task)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from vita_bench.envs import TASKS

    spec = get_task(task)
    try:
        named = [str(t) for t in pq.read_table(root / "meta" / "tasks.parquet").column("task").to_pylist()]
    except (OSError, KeyError, ValueError, pa.ArrowException):
        named = []  # optional here: a dataset's task is free text for LeRobot
    ours = {t.lower(): t for t in TASKS}
    others = sorted({ours[t.lower()] for t in named if t.lower() in ours} - {spec.name})
    if others and spec.name not in named:
        raise UsageError(f"{root} holds {', '.join(others)} demonstrations (meta/tasks.parquet); task {spec.name} "
                         f"needs its own, e.g. `vita-bench export lerobot` of a {spec.name} store")


def import_lerobot(root: str | Path, task: str, images: bool = True) -> EpisodeStore:
    """A LeRobotDataset v3.0 directory as an episode store for ``task``, refused in one line naming the
    file and the key unless its metadata agrees with its frames and videos, every value is finite, it is
    not another task's export, and the store passes its own validator and fits the task.

    Features without a store key (see the module docstring) are left out; the task's camera
    becomes ``img``, every other camera ``img_<camera>``."""
    import pyarrow as pa

    spec = get_task(task)
    root = Path(root)
    if root.is_file():
        raise UsageError(f"LeRobot source {root} is a file; give the dataset's directory (meta/info.json, data/)")
    if not root.is_dir():
        raise UsageError(f"LeRobot dataset {root} does not exist")
    with malformed(str(root), (*READ_ERRORS, pa.ArrowException)):
        info = _info(root)
        _declared_task(root, spec.name)
        table = _table(root, info)
        where = f"{root}/data"
        features, synthesized = info["features"], set(_mark(root).get("synthesized", []))
        data = {}
        for name, feature in features.items():
            key = _store_key(name)
            if key is None or name in synthesized:
                continue
            if name not in table.column_names:
                if name in REQUIRED:
                    raise UsageError(f"{where} has no column {name} (meta/info.json lists it)")
                continue
            data[key] = _column(table, name, feature, where)
        episode_index = _column(table, "episode_index", {"dtype": "int64", "shape": [1]}, where).reshape(-1)
        if (np.diff(episode_index) < 0).any():
            raise UsageError(f"{where} episode_index goes back in index order; each episode's frames must be together")
        ends = (np.flatnonzero(np.diff(episode_index)) + 1).tolist() + [len(episode_index)]
        if len(ends) != info["total_episodes"]:
            raise UsageError(f"{where} holds {len(ends)} episodes; meta/info.json total_episodes says "
                             f"{info['total_episodes']}")
        video_keys = [n for n, f in features.items() if n.startswith(IMAGE_PREFIX) and f.get("dtype") == "video"]
        for video_key in video_keys if images else ():
            camera = video_key[len(IMAGE_PREFIX):]
            key = "img" if camera == spec.camera else EXTRA_CAMERA_PREFIX + camera
            data[key] = _frames(root, video_key, features[video_key], len(table))
    store = EpisodeStore(data=data, episode_ends=np.asarray(ends, np.int64))
    return finish(store, spec, str(root), {"import": {"source": str(root), "format": "lerobot-v3.0"}})


def _frames(root: Path, video_key: str, feature: dict, frames: int) -> np.ndarray:
    """Every frame of a video feature, in order, checked against the frame count and the declared shape."""
    import av

    where = root / "videos" / video_key
    videos = sorted(where.glob("chunk-*/file-*.mp4"))
    if not videos:
        raise UsageError(f"{where} has no chunk-*/file-*.mp4; meta/info.json lists the video feature {video_key}")
    decoded = []
    for video in videos:
        with malformed(f"{video} (a video)", (*READ_ERRORS, av.FFmpegError)):
            decoded.append(_read_video(video))
    if len({d.shape[1:] for d in decoded}) > 1:
        raise UsageError(f"{where} holds videos of different frame sizes")
    images = np.concatenate(decoded)
    if len(images) != frames:
        raise UsageError(f"{root} videos/{video_key} hold {len(images)} frames for {frames} rows")
    if feature.get("shape") not in (None, list(images.shape[1:])):
        raise UsageError(f"{where} frames are {list(images.shape[1:])}; meta/info.json says {shown(feature.get('shape'))}")
    return images
