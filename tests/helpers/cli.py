"""Helpers for the command-line tests: a tiny state-PushT VITA run and the one-line error check."""

from __future__ import annotations

TINY = ["--preset", "cpu", "--set", "latent_dim=32", "--set", "flow_layers=1", "--set", "decoder_blocks=1",
        "--set", "state_hidden_dim=32", "--batch-size", "8", "--quiet"]
"""A VITA small enough to train a few steps in well under a second."""


def vita_state(store, steps: int, *extra: str) -> list[str]:
    """Flags of a tiny state-PushT VITA run of ``steps`` steps on ``store`` (then ``extra``)."""
    return ["--policy", "vita", "--task", "PushT", "--obs", "state", "--demos-path", str(store), *TINY,
            "--steps", str(steps), *extra]


def one_error_line(capsys) -> str:
    """The command's stderr, asserted to be one ``vita-bench:`` line."""
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vita-bench:"), err
    return err[0]
