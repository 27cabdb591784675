"""Small, valid inputs for the importers (a robomimic Can file, a LeRobot export of a PushT store) and
the commands that import them, for the malformed-input and property-based tests to mutate."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

from vita_bench.datasets.robomimic_hdf5 import AGENT_POS_PARTS

LENGTHS = (4, 6)
"""Steps of each demo of :func:`can_file`."""


def can_file(path: Path, seed: int = 0, images: bool = True) -> Path:
    """A robomimic-layout Can file as robomimic publishes them (no eef_quat_site, OpenGL images)."""
    rng = np.random.default_rng(seed)
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": "PickPlaceCan", "type": 1, "env_kwargs": {}})
        data.attrs["total"] = sum(LENGTHS)
        for k, n in enumerate(LENGTHS):
            demo = data.create_group(f"demo_{k}")
            demo.attrs["num_samples"] = n
            demo["actions"] = rng.uniform(-1, 1, (n, 7))
            demo["rewards"] = (np.arange(n) == n - 1).astype(float)
            demo["dones"] = (np.arange(n) == n - 1).astype(np.int64)
            for name, width in AGENT_POS_PARTS:
                if name != "robot0_eef_quat_site":
                    demo[f"obs/{name}"] = rng.normal(size=(n, width))
            demo["obs/object"] = rng.normal(size=(n, 14))
            if images:
                demo["obs/agentview_image"] = rng.integers(0, 256, (n, 84, 84, 3), dtype=np.uint8)
    return path


def import_command(fmt: str, source: Path, task: str, out: Path, *extra: str) -> list[str]:
    return ["import", fmt, str(source), "--task", task, "--out", str(out), *extra]
