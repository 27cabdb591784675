"""Scripted demo sets on disk: a store named by what it holds, found for a run, or generated.

A store's name says its demo set (:class:`~vita_bench.runspec.DemoSpec`):
``<data>/<task>/demos-<n>ep-seed<s>[-<h>x<w>|-state].zarr`` (a size only when not the task's camera
size). An image store also holds a state run's demos, so a state-only store never blocks an image
run and an image store serves both.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

from vita_bench.datasets.store import EpisodeStore
from vita_bench.envs import get_task
from vita_bench.runspec import DemoSpec

Say = Callable[[str], None]


def demo_store_path(data_root: str | Path, task: str, demos: DemoSpec) -> Path:
    """Where the scripted store of ``demos`` lives under ``data_root``."""
    kind = ("-{}x{}".format(*demos.image_size) if demos.image_size else "") if demos.images else "-state"
    return Path(data_root) / task / f"demos-{demos.episodes}ep-seed{demos.seed}{kind}.zarr"


def make_demos(task: str, demos: DemoSpec, data_root: str | Path, path: str | Path | None = None, *,
               cameras: str | tuple[str, ...] | None = None, workers: int = 1, progress: bool = True,
               say: Say = print) -> Path:
    """Generate the scripted demo set ``demos`` and save it (by default under its content name); what is
    at ``path`` is replaced only if it is an episode store (:mod:`vita_bench.outputs`).

    ``cameras`` adds other cameras' images (``img_<camera>``); training does not read them, so the
    store still serves the runs that its name says it does."""
    from vita_bench.datasets.demos import check_cameras, generate_demos
    from vita_bench.outputs import claim_writable_dir, is_episode_store

    task = get_task(task).name  # the store's path and attributes use the canonical spelling
    check_cameras(task, cameras, demos.images)  # a bad name fails before anything is written
    path = claim_writable_dir(path or demo_store_path(data_root, task, demos), "an episode store", is_episode_store)
    store, report = generate_demos(task, demos.episodes, seed=demos.seed, with_images=demos.images,
                                   progress=progress, workers=workers, cameras=cameras,
                                   image_size=demos.image_size)
    say(report.summary())
    return store.save(path)


def ensure_demos(data_root: str | Path, task: str, demos: DemoSpec, *, workers: int = 1, progress: bool = True,
                 say: Say = print) -> EpisodeStore:
    """The store holding ``demos``: an existing one (an image store serves a state run), or a newly
    generated one."""
    from vita_bench.fileio import locked

    task_spec = get_task(task)
    # any image store holds a state run's demos; the task's camera size is the one looked for
    with_images = demos if demos.images else dataclasses.replace(demos, images=True)
    candidates = [demo_store_path(data_root, task, with_images)]
    if not demos.images:
        candidates.append(demo_store_path(data_root, task, demos))
    # Under the lock of the store this run would generate: concurrent runs (a sweep's jobs) that need
    # the same missing demos wait for one of them to make it instead of each making it.
    with locked(candidates[-1]):
        for path in candidates:
            if path.exists():
                store = EpisodeStore.load(path, extra_cameras=False)
                store.check_fits(task_spec, demos.images, image_size=demos.image_size)
                return store
        say(f"no demonstrations at {candidates[-1]}: generating {demos.episodes} scripted {task} episodes "
            f"(seeds from {demos.seed}{', with images' if demos.images else ', state only'})")
        path = make_demos(task, demos, data_root, workers=workers, progress=progress, say=say)
        return EpisodeStore.load(path, extra_cameras=False)
