"""Shared fixtures (a tiny PushT episode store, a tiny trained VITA, a fresh working directory) and
the settings every test process runs under.

The suite runs on pytest-xdist workers (README: ``-n 2 --dist loadgroup``): every fixture writes
under pytest's per-worker temporary directories, never the checkout or the home directory.
Session-scoped fixtures are built once per worker.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
# One thread per worker process (and for the processes tests start): two workers on a 2-core machine
# would otherwise each run torch's default of one thread per core and fight for them.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest  # noqa: E402
import torch  # noqa: E402
from helpers.cli import vita_state  # noqa: E402
from helpers.stores import random_walk_store  # noqa: E402

from vita_bench.cli import main  # noqa: E402
from vita_bench.evaluation import evaluate  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(scope="session", autouse=True)
def private_cache_home(tmp_path_factory):
    """The policy-card cache (``$XDG_CACHE_HOME/vita-bench``) of this worker and the processes its tests
    start, not the user's: a listing cached by another checkout or run cannot answer a test."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("XDG_CACHE_HOME", str(tmp_path_factory.mktemp("cache-home")))
        yield


@pytest.fixture(autouse=True)
def few_latency_calls(monkeypatch):
    """Evaluations in a test process time 5 calls per latency figure (after the warm-up), not 100: the
    rows are under test there, not the timings (test_evaluation.py and test_bench.py time for real)."""
    monkeypatch.setattr(evaluate, "LATENCY_CALLS", 5)


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """A fresh working directory: commands write data/, runs/ and results/ here."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.fixture(scope="session")
def pusht_store_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "demos.zarr"
    random_walk_store().save(path)
    return path


@pytest.fixture(scope="session")
def vita_checkpoint(tmp_path_factory, pusht_store_path):
    """``last.pt`` of the tiny state-PushT VITA of ``vita_state``, trained 2 steps on ``pusht_store_path``.

    Shared: tests read it (or copy it) and never write next to it."""
    runs = tmp_path_factory.mktemp("runs")
    assert main(["train", *vita_state(pusht_store_path, 2), "--runs", str(runs), "--eval-every", "0"]) == 0
    (last,) = runs.glob("PushT/vita-*/last.pt")
    return last
