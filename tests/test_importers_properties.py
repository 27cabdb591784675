"""Property-based tests (Hypothesis) of `vita-bench import robomimic|lerobot` on random and mutated
inputs (issue 28, "What to build"): whatever the file holds, the command ends in success or in one
`vita-bench: error:` line, never a traceback; it never changes a file that was there before; a refused
import leaves no output; and a reported success is a store the store's own loader accepts.

Bounded for CI: few examples, derandomized (the same examples on every run), no example database.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import tempfile
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from helpers.files import tree
from helpers.interchange import can_file, import_command
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.configuration import set_hypothesis_home_dir

from vita_bench.cli import main
from vita_bench.datasets.store import EpisodeStore


@pytest.fixture(scope="module", autouse=True)
def hypothesis_home_in_tmp(tmp_path_factory):
    """Hypothesis keeps caches in .hypothesis/ of the working directory; here, in pytest's temporary one."""
    set_hypothesis_home_dir(tmp_path_factory.mktemp("hypothesis"))
    yield
    set_hypothesis_home_dir(None)


BOUNDED = settings(max_examples=30, deadline=None, derandomize=True, database=None,
                   suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

JSON = st.recursive(st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats() | st.text(max_size=8),
                    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
                    max_leaves=6)
DTYPES = st.sampled_from(["float64", "float32", "int64", "uint8", "bool"])
SPECIAL = st.sampled_from([0.0, np.nan, np.inf, -np.inf, 1e300, -1.0, 255000.0])


@st.composite
def small_arrays(draw):
    """A small array of any of the dtypes a file may hold, special values included."""
    shape = tuple(draw(st.lists(st.integers(0, 5), max_size=4)))
    values = np.full(shape, draw(SPECIAL)) if draw(st.booleans()) else \
        np.random.default_rng(draw(st.integers(0, 2**16))).normal(0, 100, shape)
    with np.errstate(invalid="ignore", over="ignore"):
        return values.astype(draw(DTYPES))


def run_import(workdir: Path, fmt: str, source: Path, task: str) -> tuple[int, str]:
    out = workdir / "out" / "store.zarr"
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(import_command(fmt, source, task, out))
    return rc, err.getvalue()


def check_outcome(workdir: Path, before: dict, rc: int, err: str) -> None:
    """The properties every import, of any input, must have."""
    out = workdir / "out" / "store.zarr"
    after = tree(workdir)
    assert {k: v for k, v in after.items() if k in before} == before, "a file that was there changed"
    if rc == 0:
        EpisodeStore.load(out)  # what was reported as imported passes the store's own validator
    else:
        lines = err.strip().splitlines()
        assert rc == 2 and len(lines) == 1 and lines[0].startswith("vita-bench: error: "), err
        assert set(after) == set(before), f"a refused import left {sorted(set(after) - set(before))}"


# -- robomimic ---------------------------------------------------------------------------------
def _paths(f) -> list[str]:
    found = []
    f.visit(found.append)
    return found


@st.composite
def robomimic_mutations(draw):
    """0-3 edits of a valid Can file: a dataset replaced by a random array or a group, an item deleted,
    an attribute set to random JSON or text, the file's bytes cut or overwritten."""
    kinds = st.sampled_from(["array", "group", "delete", "attr", "cut", "bytes"])
    return [(draw(kinds), draw(st.integers(0, 10**6)), draw(small_arrays()), draw(JSON), draw(st.text(max_size=20)))
            for _ in range(draw(st.integers(0, 3)))]


def mutate_robomimic(path: Path, edits) -> None:
    for kind, pick, array, value, text in edits:
        if kind in ("cut", "bytes"):
            data = bytearray(path.read_bytes())
            if kind == "cut":
                data = data[:pick % len(data)]
            else:
                data[pick % len(data)] ^= 0xFF
            path.write_bytes(bytes(data))
            continue
        with contextlib.suppress(Exception):  # h5py refusing an edit of a file an earlier edit broke
            edit_hdf5(path, kind, pick, array, value, text)


def edit_hdf5(path: Path, kind: str, pick: int, array: np.ndarray, value, text: str) -> None:
    with h5py.File(path, "a") as f:
        names = _paths(f)
        name = names[pick % len(names)]
        if kind == "attr":
            target = f["data"] if "data" in f and pick % 2 else f[name]
            key = ["env_args", "total", "num_samples"][pick % 3]
            target.attrs[key] = json.dumps(value) if pick % 3 == 0 and pick % 5 else text
        elif kind == "delete":
            del f[name]
        else:
            parent, _, leaf = name.rpartition("/")
            group = f[parent] if parent else f
            del group[leaf]
            if kind == "array":
                group[leaf] = array
            else:
                group.create_group(leaf)


@BOUNDED
@given(edits=robomimic_mutations(), task=st.sampled_from(["Can", "PushT"]))
def test_mutated_robomimic_files_never_traceback_nor_change_files(edits, task):
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        source = can_file(workdir / "can.hdf5")
        mutate_robomimic(source, edits)
        (workdir / "keep.txt").write_text("a file of the user's\n")
        before = tree(workdir)
        rc, err = run_import(workdir, "robomimic", source, task)
        check_outcome(workdir, before, rc, err)


@BOUNDED
@given(content=st.binary(max_size=2048))
def test_random_bytes_as_a_robomimic_file_are_one_line(content):
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        (workdir / "random.hdf5").write_bytes(content)
        before = tree(workdir)
        rc, err = run_import(workdir, "robomimic", workdir / "random.hdf5", "Can")
        assert rc == 2
        check_outcome(workdir, before, rc, err)


# -- LeRobot -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def lerobot_export(tmp_path_factory):
    from helpers.stores import random_walk_store

    from vita_bench.datasets.lerobot_v3 import export_lerobot

    root = tmp_path_factory.mktemp("lerobot") / "pusht"
    export_lerobot(random_walk_store(n_episodes=2, steps=5), root)
    return root


FILES = ["meta/info.json", "meta/tasks.parquet", "data/chunk-000/file-000.parquet",
         "videos/observation.images.top/chunk-000/file-000.mp4", "meta/episodes/chunk-000/file-000.parquet"]


@st.composite
def lerobot_mutations(draw):
    """0-3 edits of a valid export: an info.json field or feature set to random JSON, a data column
    dropped or filled with a random value, a file cut, overwritten with random bytes or deleted."""
    kinds = st.sampled_from(["info", "feature", "drop", "fill", "cut", "bytes", "delete"])
    return [(draw(kinds), draw(st.integers(0, 10**6)), draw(JSON), draw(st.binary(max_size=64)), draw(SPECIAL))
            for _ in range(draw(st.integers(0, 3)))]


def mutate_lerobot(root: Path, edits) -> None:
    for kind, pick, value, content, special in edits:
        info_path, data_path = root / FILES[0], root / FILES[2]
        if kind in ("info", "feature"):
            try:
                info = json.loads(info_path.read_text())
                if kind == "info":
                    info[["fps", "total_frames", "total_episodes", "codebase_version", "features"][pick % 5]] = value
                else:
                    name = sorted(info["features"])[pick % len(info["features"])]
                    info["features"][name][["shape", "dtype"][pick % 2]] = value
            except (OSError, ValueError, TypeError, KeyError, AttributeError, ZeroDivisionError):
                continue  # an earlier edit already broke it
            info_path.write_text(json.dumps(info))
        elif kind in ("drop", "fill"):
            try:
                table = pq.read_table(data_path)
            except (OSError, pa.ArrowException):
                continue
            name = table.column_names[pick % len(table.column_names)]
            if kind == "drop":
                table = table.drop([name])
            else:
                table = table.set_column(table.column_names.index(name), name, pa.array([special] * len(table)))
            pq.write_table(table, data_path)
        else:
            path = root / FILES[pick % len(FILES)]
            if not path.exists():
                continue
            if kind == "delete":
                path.unlink()
            else:
                data = path.read_bytes()
                path.write_bytes(data[:pick % max(len(data), 1)] if kind == "cut" else content)


@BOUNDED
@given(edits=lerobot_mutations(), task=st.sampled_from(["PushT", "Can"]))
def test_mutated_lerobot_datasets_never_traceback_nor_change_files(lerobot_export, edits, task):
    with tempfile.TemporaryDirectory() as tmp:
        workdir = Path(tmp)
        source = workdir / "pusht"
        shutil.copytree(lerobot_export, source)
        mutate_lerobot(source, edits)
        before = tree(workdir)
        rc, err = run_import(workdir, "lerobot", source, task)
        check_outcome(workdir, before, rc, err)
