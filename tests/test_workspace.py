"""Workspace: where demo stores, run directories and the results store live; the one run-directory rule."""

from pathlib import Path

from vita_bench.pipeline import plan_run
from vita_bench.workspace import Workspace


def test_a_run_lives_under_runs_unless_its_directory_is_given(tmp_path):
    spec = plan_run("PushT", "vita", "state", "cpu").spec
    named = Workspace(data=tmp_path / "d", runs=tmp_path / "r", results=str(tmp_path / "res.csv"))
    assert named.run_directory(spec) == tmp_path / "r" / "PushT" / spec.name
    assert spec.name.endswith(spec.run_id) and isinstance(named.results, Path)
    given = Workspace(runs=tmp_path / "r", run_dir=str(tmp_path / "mine"))
    assert given.run_directory(spec) == tmp_path / "mine"
    assert Workspace().run_directory(spec) == Path("runs") / "PushT" / spec.name
    assert (Workspace().data, Workspace().results) == (Path("data"), Path("results/results.csv"))
