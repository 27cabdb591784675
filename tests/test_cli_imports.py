"""`vita-bench --help` and `vita-bench tasks` start without importing torch (a fresh interpreter each)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROBE = """
import contextlib, io, sys
from vita_bench.cli import main
argv = sys.argv[1:]
with contextlib.redirect_stdout(io.StringIO()) as out:
    try:
        code = main(argv)
    except SystemExit as exc:  # --help exits through argparse
        code = exc.code
heavy = sorted(m for m in ("torch", "pandas", "pymunk", "mujoco", "robosuite") if m in sys.modules)
print(code, len(out.getvalue()) > 0, ",".join(heavy) or "-")
"""


@pytest.mark.parametrize("argv", [["--help"], ["tasks"], ["bench", "--help"], ["demos", "--help"],
                                  ["leaderboard", "--help"], ["sweep", "--help"]])
def test_command_line_starts_without_torch(argv):
    done = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert done.returncode == 0, done.stderr
    code, printed, heavy = done.stdout.split()
    assert (code, printed) == ("0", "True")
    assert heavy == "-", f"`vita-bench {' '.join(argv)}` imported {heavy}"


def test_load_policy_is_still_reached_from_the_package():
    import vita_bench
    from vita_bench.predictor import load_policy

    assert vita_bench.load_policy is load_policy
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        vita_bench.nope  # noqa: B018
