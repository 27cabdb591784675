"""One rank of the 2-process runs of ``tests/test_ddp.py`` (started with torchrun's environment).

``python -m helpers.ddp_worker STORE OUT`` (with tests/ on the path) trains, through ``vita_bench.cli.main``, in OUT:

- ``exact``: a tiny state VITA whose loss draws no noise (``EXACT``), 4 steps, a log row per step;
- ``fm``, ``dp``, ``act``: each built-in besides VITA, 2 steps;
- ``whole``: the tiny VITA of ``vita_state``, 4 steps;
- ``split``: the same run, with a checkpoint every 2 steps; rank 0 dies after saving step 2 (the
  process exits 130, and the test resumes the run with ``vita-bench train --nproc 2``).
"""

from __future__ import annotations

import os
import sys

from helpers.cli import vita_state
from vita_bench.cli import main
from vita_bench.training import trainer

EXACT = ["--set", "fm_weight=0", "--set", "enc_contrastive_weight=0"]
"""VITA without its two noisy or batch-coupled terms: flow matching (random flow times) and InfoNCE
(negatives from the rank's rows); what is left (FLC, FLD, AE) is a per-row mean with no noise."""

POLICIES = {"fm": ["--set", "hidden_dim=32", "--set", "num_layers=1", "--set", "state_hidden_dim=32"],
            "dp": ["--set", "down_dims=16,32,64", "--set", "step_embed_dim=16", "--set", "state_hidden_dim=32"],
            "act": ["--set", "dim_model=32", "--set", "dim_feedforward=64", "--set", "state_hidden_dim=32"]}


def with_options(**values):
    """TrainOptions as the CLI builds them, with ``values`` in place of the defaults."""
    init = trainer.TrainOptions.__init__

    def patched(self, *args, **kwargs):
        init(self, *args, **{**kwargs, **values})

    trainer.TrainOptions.__init__ = patched
    return init


def run(args: list[str]) -> None:
    code = main(["train", *args])
    if code:
        sys.exit(code)


def die_after_step_2() -> None:
    save = trainer.Checkpoint.save

    def save_then_die(self, path):
        save(self, path)
        if self.step == 2:
            raise KeyboardInterrupt

    trainer.Checkpoint.save = save_then_die


if __name__ == "__main__":
    store, out = sys.argv[1:3]
    no_eval = ["--eval-every", "0", "--device", "cpu"]
    default = with_options(log_every=1)
    run([*vita_state(store, 4, *EXACT, *no_eval), "--run-dir", f"{out}/exact"])
    trainer.TrainOptions.__init__ = default
    for policy, overrides in POLICIES.items():
        run(["--policy", policy, "--task", "PushT", "--obs", "state", "--demos-path", store, "--preset", "cpu",
             *overrides, "--steps", "2", "--batch-size", "8", "--quiet", *no_eval, "--run-dir", f"{out}/{policy}"])
    run([*vita_state(store, 4, *no_eval), "--run-dir", f"{out}/whole"])
    with_options(checkpoint_every=2)
    if os.environ["RANK"] == "0":
        die_after_step_2()
    run([*vita_state(store, 4, *no_eval), "--run-dir", f"{out}/split"])
