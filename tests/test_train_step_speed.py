"""benchmarks/train_step_speed.py times a row per config variant given by ``--settings``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).parents[1] / "benchmarks" / "train_step_speed.py"


def test_each_settings_set_is_a_row_of_its_own():
    out = subprocess.run([sys.executable, str(SCRIPT), "--obs", "state", "--families", "pusht", "--recipes", "cpu",
                          "--policies", "vita", "--threads", "1", "--precisions", "fp32", "--steps", "1",
                          "--settings", ",euler_steps=2+ot_pairing=false"],
                         capture_output=True, text=True, check=True, timeout=300).stdout
    rows = [line for line in out.splitlines() if line.startswith("family=pusht")]
    assert len(rows) == 2, out
    assert "settings=- " in rows[0] and "settings=euler_steps=2+ot_pairing=false " in rows[1], out


def test_a_malformed_settings_entry_is_one_error_line():
    done = subprocess.run([sys.executable, str(SCRIPT), "--settings", "euler_steps"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2 and "bad --settings 'euler_steps': expected KEY=VALUE" in done.stderr
