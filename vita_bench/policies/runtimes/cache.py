"""Where exported graphs are kept: beside the checkpoint, named by what decides their content.

``<checkpoint dir>/exports/<checkpoint stem>.<label>.<key>.onnx`` (and its ``.json`` with the
graph's noise draws and input structure), where ``label`` is the graph's part (``whole``,
``head``), followed by ``-int8`` for a quantized graph, and ``key`` hashes the checkpoint's
SHA-256, the runtime, the precision, the torch and vita-bench versions, the graph's part and, for
an int8 graph, its calibration set (:class:`~vita_bench.policies.runtimes.calibration.Calibration`)
and quantization scheme (:data:`~vita_bench.policies.runtimes.int8_graph.SCHEME`).
An unchanged checkpoint finds its graph again; a changed one (another SHA-256) or another
calibration set gets a new key, and the graphs of the same label with other keys are removed when
the new one is written (an fp32 graph and the int8 graph quantized from it live side by side).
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

    def key(self, runtime: str, precision: str, part: str, quantization: dict | None = None) -> str:
        """``quantization``: what else decides a quantized graph (its calibration set and scheme)."""
        identity = {"checkpoint_sha256": self.checkpoint_sha256, "runtime": runtime, "precision": precision,
                    "torch": torch.__version__, "vita_bench": __version__, "part": part}
        if quantization is not None:  # absent for fp32, so the keys of graphs cached before int8 stay valid
            identity["quantization"] = quantization
        return short_hash(identity, 12)

    def path(self, runtime: str, precision: str, part: str, suffix: str, quantization: dict | None = None) -> Path:
        label = part if precision == "fp32" else f"{part}-{precision}"
        return self.directory / f"{self.stem}.{label}.{self.key(runtime, precision, part, quantization)}{suffix}"

    def stale(self, keep: Path) -> list[Path]:
        """Other graphs of the same checkpoint stem and label as ``keep`` (earlier contents, versions or
        calibration sets)."""
        part = keep.name.split(".")[1]
        return [p for p in self.directory.glob(f"{self.stem}.{part}.*") if p.name.split(".")[2] != keep.name.split(".")[2]]
