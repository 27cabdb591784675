"""A run directory's outputs: one train_log.csv column per loss term, config.json, TensorBoard events."""

from __future__ import annotations

import importlib.util
import json

import pandas as pd
from helpers.cli import one_error_line, vita_state

from vita_bench.cli import main
from vita_bench.training.log import TrainLog

HAVE_TENSORBOARD = importlib.util.find_spec("tensorboard") is not None  # an optional dependency


def test_train_log_columns_config_json_and_tensorboard(workdir, pusht_store_path, capsys):
    args = ["train", *vita_state(pusht_store_path, 2), "--eval-every", "0", "--log", "tensorboard"]
    if not HAVE_TENSORBOARD:
        assert main(args) == 2
        assert "needs the tensorboard package" in one_error_line(capsys)
        args = args[:-2]
    assert main(args) == 0
    (run_dir,) = (workdir / "runs" / "PushT").iterdir()
    log = pd.read_csv(run_dir / "train_log.csv")
    terms = [c for c in log.columns if c.startswith("loss_")]
    assert {"loss_fm", "loss_flc", "loss_fld"} <= set(terms) and log[terms].notna().all().all()
    assert "terms" not in log.columns and log.step.tolist() == [2]

    config = json.loads((run_dir / "config.json").read_text())
    assert run_dir.name.endswith(config["run_id"]) and config["run"]["steps"] == 2 and config["run"]["task"] == "PushT"
    assert config["config"]["latent_dim"] == 32 and config["versions"]["torch"]
    assert config["git"] is None or len(config["git"]["commit"]) == 40
    if not HAVE_TENSORBOARD:
        return

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tensorboard")).Reload()
    assert {"loss", "lr", "loss/fm"} <= set(events.Tags()["scalars"])
    assert [e.step for e in events.Scalars("loss")] == [2]


def test_missing_tensorboard_is_refused_before_demos_and_training(workdir, monkeypatch, capsys):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "tensorboard" else real(name, *a))
    args = ["train", "--policy", "vita", "--task", "PushT", "--obs", "state", "--steps", "2", "--demo-episodes", "2",
            "--log", "tensorboard"]
    assert main(args) == 2
    assert "valid without it: --log csv" in one_error_line(capsys)
    assert not (workdir / "data").exists() and not (workdir / "runs").exists()


def test_resumed_log_is_cut_and_widened_by_a_new_term(tmp_path):
    path = tmp_path / "train_log.csv"
    log = TrainLog(path, 0)
    for step in (1, 2, 3):
        log.write(step, 1.0, 1e-3, 10.0, None, {"a": 0.5})
    log.close()
    log = TrainLog(path, 2)  # resumed from a step-2 checkpoint: step 3 is redone
    log.write(3, 0.9, 1e-3, 10.0, 0.5, {"a": 0.4, "b": 0.1}, {"stage": 3.25})
    log.close()
    table = pd.read_csv(path)
    assert table.step.tolist() == [1, 2, 3] and list(table.columns[-3:]) == ["loss_a", "loss_b", "eval_stage"]
    assert table.loss_b.isna().tolist() == [True, True, False] and table.eval_success.tolist()[2] == 0.5
    assert table.eval_stage.isna().tolist() == [True, True, False] and table.eval_stage.tolist()[2] == 3.25
