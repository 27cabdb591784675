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

from vita_bench.datasets.normalization import compute_stats
from vita_bench.datasets.store import EXTRA_CAMERA_PREFIX, LOWDIM_KEYS, EpisodeStore
from vita_bench.envs import get_task
from vita_bench.errors import UsageError
from vita_bench.fileio import atomic_write_dir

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
    """``store`` as a LeRobotDataset v3.0 directory at ``root`` (written atomically)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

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

    def write(tmp: Path) -> None:
        columns, features, stats = {}, {}, {}
        for key, value in store.data.items():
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

    return atomic_write_dir(root, write)


def import_lerobot(root: str | Path, task: str, images: bool = True) -> EpisodeStore:
    """A LeRobotDataset v3.0 directory as an episode store for ``task`` (checked to fit the task).

    Features without a store key (see the module docstring) are left out; the task's camera
    becomes ``img``, every other camera ``img_<camera>``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    spec = get_task(task)
    root = Path(root)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise UsageError(f"{root} has no meta/info.json; is it a LeRobotDataset directory?")
    info = json.loads(info_path.read_text())
    if info.get("codebase_version") != CODEBASE_VERSION:
        raise UsageError(f"{root} is LeRobotDataset {info.get('codebase_version')!r}; only {CODEBASE_VERSION} is read")
    files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    if not files:
        raise UsageError(f"{root} has no data/chunk-*/file-*.parquet")
    table = pa.concat_tables([pq.read_table(f) for f in files]).sort_by("index")
    features = info["features"]
    data = {}
    for name, feature in features.items():
        key = _store_key(name)
        if key is None or name not in table.column_names:
            continue
        column = table.column(name).combine_chunks()
        if pa.types.is_fixed_size_list(column.type) or pa.types.is_list(column.type):
            values = column.flatten().to_numpy(zero_copy_only=False).reshape(len(table), *feature["shape"])
        else:  # a scalar per frame
            values = column.to_numpy(zero_copy_only=False)
        data[key] = values.astype(np.float32 if feature["dtype"] == "bool" else feature["dtype"])
    episode_index = table.column("episode_index").to_numpy()
    ends = (np.flatnonzero(np.diff(episode_index)) + 1).tolist() + [len(episode_index)]
    video_keys = [name for name, f in features.items() if name.startswith(IMAGE_PREFIX) and f.get("dtype") == "video"]
    for video_key in video_keys if images else ():
        camera = video_key[len(IMAGE_PREFIX):]
        key = "img" if camera == spec.camera else EXTRA_CAMERA_PREFIX + camera
        videos = sorted((root / "videos" / video_key).glob("chunk-*/file-*.mp4"))
        data[key] = np.concatenate([_read_video(v) for v in videos])
        if len(data[key]) != len(table):
            raise UsageError(f"{root} videos/{video_key} hold {len(data[key])} frames for {len(table)} rows")
    store = EpisodeStore(data=data, episode_ends=np.asarray(ends, np.int64))
    store.attrs.update(task=task, seed=0, camera=spec.camera if "img" in data else None,
                       stats=compute_stats(data, LOWDIM_KEYS),
                       **{"import": {"source": str(root), "format": "lerobot-v3.0"}})
    store.check_fits(spec, "img" in data, root)
    return store
