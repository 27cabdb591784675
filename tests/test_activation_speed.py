"""benchmarks/activation_speed.py prints every activation's forward and forward+backward time."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).parents[1] / "benchmarks" / "activation_speed.py"


def test_the_benchmark_prints_a_row_per_activation_and_thread_count():
    out = subprocess.run([sys.executable, str(SCRIPT), "--shape", "4x8", "--threads", "1,2", "--calls", "2",
                          "--repetitions", "1"], capture_output=True, text=True, check=True, timeout=120).stdout
    for name in ("gelu (erf)", "gelu (tanh)", "silu", "mish"):
        assert out.count(name) == 2, out
    assert "shape 4x8 float32; CPU:" in out
