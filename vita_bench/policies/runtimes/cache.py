"""Where exported graphs are kept: beside the checkpoint, named by what decides their content.

``<checkpoint dir>/exports/<checkpoint stem>.<part>.<key>.onnx`` (and its ``.json`` with the
graph's noise draws and input structure), where ``key`` hashes the checkpoint's SHA-256, the
runtime, the precision, the torch and vita-bench versions and the graph's part. An unchanged
checkpoint finds its graph again; a changed one (another SHA-256) gets a new key, and the graphs
of its earlier contents are removed when the new one is written.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from vita_bench.runspec import short_hash
from vita_bench.version import __version__

EXPORT_DIR = "exports"


@dataclass(frozen=True)
class ExportCache:
    """The export folder of one checkpoint's graphs and the identity their names hash."""

    directory: Path
    stem: str
    checkpoint_sha256: str

    @classmethod
    def beside(cls, checkpoint: str | Path, checkpoint_sha256: str) -> ExportCache:
        checkpoint = Path(checkpoint)
        return cls(checkpoint.parent / EXPORT_DIR, checkpoint.stem, checkpoint_sha256)

    def key(self, runtime: str, precision: str, part: str) -> str:
        return short_hash({"checkpoint_sha256": self.checkpoint_sha256, "runtime": runtime, "precision": precision,
                           "torch": torch.__version__, "vita_bench": __version__, "part": part}, 12)

    def path(self, runtime: str, precision: str, part: str, suffix: str) -> Path:
        return self.directory / f"{self.stem}.{part}.{self.key(runtime, precision, part)}{suffix}"

    def stale(self, keep: Path) -> list[Path]:
        """Other graphs of the same checkpoint stem and part as ``keep`` (earlier contents or versions)."""
        part = keep.name.split(".")[1]
        return [p for p in self.directory.glob(f"{self.stem}.{part}.*") if p.name.split(".")[2] != keep.name.split(".")[2]]
