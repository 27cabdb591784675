"""benchmarks/train_step_speed.py times a row per config variant given by ``--settings``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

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


def test_the_compiled_step_trains_the_same_losses_as_the_eager_one(monkeypatch):
    """``--compile on`` times the same computation: compiled and eager losses agree step by step.

    Inductor draws its own random numbers by default (the same distribution, another stream), so
    the test has it fall back to eager's generator, which makes the flow times the same draws."""
    import importlib.util

    import torch._inductor.config as inductor

    spec = importlib.util.spec_from_file_location("train_step_speed", SCRIPT)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    monkeypatch.setattr(inductor, "fallback_random", True)
    tiny = {"latent_dim": "16", "flow_layers": "1", "decoder_blocks": "1", "state_hidden_dim": "16", "euler_steps": "1",
            "encoder_layers": "1"}
    eager = bench.loss_curve("PushT", "vita", "state", 3, 8, compiled=False, overrides=tiny)
    compiled = bench.loss_curve("PushT", "vita", "state", 3, 8, compiled=True, overrides=tiny)
    assert eager[-1] < eager[0]  # it trains
    assert compiled == pytest.approx(eager, rel=1e-5)
