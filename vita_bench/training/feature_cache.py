"""The feature cache of a frozen image trunk: its maps of every demo frame, computed once.

A policy whose observer has ``frozen_backbone`` trains on the trunk's feature maps of the demo
frames rather than on the frames, so those maps are computed once per frame and kept beside
the demo store as ``<store>.features/<key>.npy`` (float32, (N, C, h, w)) with ``<key>.json``
saying what was encoded. The key is a digest of the trunk (its class, its input normalization and
every weight), of the store (its fingerprint and its images, shape and bytes) and of the format;
so a changed trunk or store gets a file of its own, and the same trunk on the same store reuses
its file. The maps are those of :meth:`ImageObserver.encode_frames`, the same call evaluation
makes on live frames.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from vita_bench.datasets.store import EpisodeStore
from vita_bench.fileio import atomic_write
from vita_bench.progress import progress_bar

FORMAT = 1
"""Bumped when what a cache file holds changes meaning (it is part of the key)."""
ENCODE_BATCH = 128
"""Frames per trunk call while building a cache (bounds its memory, not its result)."""


def trunk_digest(observer) -> str:
    """16 hex digits over the trunk's class, its input normalization and its state dict."""
    h = hashlib.sha256(type(observer.backbone).__qualname__.encode())
    for name in ("mean", "std"):
        h.update(getattr(observer, name).cpu().numpy().astype("<f8").tobytes())
    for name, tensor in sorted(observer.backbone.state_dict().items()):
        value = tensor.detach().cpu().contiguous()
        h.update(f"{name}{tuple(value.shape)}{value.dtype}".encode())
        h.update(value.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()[:16]


def images_digest(images: np.ndarray) -> str:
    """16 hex digits over the frames' shape and bytes (the store's fingerprint leaves images out)."""
    h = hashlib.blake2b(f"{images.shape}{images.dtype}".encode(), digest_size=8)
    for start in range(0, len(images), 1024):
        h.update(np.ascontiguousarray(images[start : start + 1024]).tobytes())
    return h.hexdigest()


def cache_identity(observer, store: EpisodeStore, image_key: str = "img") -> dict:
    """What a cache file is of; its key is this dict's digest."""
    return {"format": FORMAT, "trunk": trunk_digest(observer), "store": store.fingerprint(),
            "images": images_digest(store.data[image_key]), "image_key": image_key}


def cache_key(identity: dict) -> str:
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:16]


def cache_dir(store_path: Path) -> Path:
    """Where a store's feature caches live: ``<store>.features`` beside it."""
    return store_path.with_name(store_path.name + ".features")


def encode_store(observer, images: np.ndarray, device: torch.device, progress: bool = False) -> np.ndarray:
    """The frozen trunk's maps of every frame (N, H, W, 3) uint8, in batches of :data:`ENCODE_BATCH`."""
    was_training = observer.training
    observer.eval()
    chunks = []
    try:
        for start in progress_bar(range(0, len(images), ENCODE_BATCH), desc="feature cache", unit="batch",
                                  disable=not progress):
            frames = torch.as_tensor(np.asarray(images[start : start + ENCODE_BATCH]), device=device)
            chunks.append(observer.encode_frames(frames.permute(0, 3, 1, 2).float().div_(255.0)).cpu().numpy())
    finally:
        observer.train(was_training)
    return np.concatenate(chunks).astype(np.float32, copy=False)


def training_features(runner, store: EpisodeStore, progress: bool = False,
                      say: Callable[[str], None] = print) -> np.ndarray | None:
    """The cached trunk maps of ``store``'s frames for ``runner``'s policy, built when missing;
    ``None`` when the policy does not train on a frozen image trunk. A store held only in memory
    (no path) is encoded each time."""
    observer = getattr(runner.policy, "observer", None)
    if runner.spec.obs_mode != "image" or not getattr(observer, "frozen", False):
        return None
    identity = cache_identity(observer, store)
    key = cache_key(identity)
    path = cache_dir(store.path) / f"{key}.npy" if store.path is not None else None
    if path is not None and path.is_file():
        say(f"feature cache: reusing {path}")
        return np.load(path, mmap_mode="r")
    start = time.perf_counter()
    features = encode_store(observer, store.data["img"], runner.device, progress)
    seconds = time.perf_counter() - start
    if path is None:
        return features

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.save(f, features)

    atomic_write(path, write)
    meta = {**identity, "shape": list(features.shape), "seconds": round(seconds, 1)}
    atomic_write(path.with_suffix(".json"), lambda tmp: tmp.write_text(json.dumps(meta, indent=1) + "\n"))
    say(f"feature cache: encoded {len(features)} frames into {path} ({features.nbytes / 2**20:.0f} MiB, "
        f"{seconds:.0f} s)")
    return np.load(path, mmap_mode="r")
