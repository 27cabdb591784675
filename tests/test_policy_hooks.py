"""The declared policy hooks the application layer uses instead of naming policies:
``learns_from_demos`` with ``trained_by``, and ``checkpoint_importer`` for foreign model files."""

import pytest

from vita_bench import pipeline
from vita_bench.errors import UsageError
from vita_bench.policies import Policy
from vita_bench.workspace import Workspace


def test_a_policy_not_trained_on_demos_is_refused_naming_what_trains_it():
    with pytest.raises(UsageError, match=r"policy 'sb3' is not trained on demos: .* or train one with `vita-bench rl`$"):
        pipeline.plan_run("PushT", "sb3", "state")


def test_only_a_policy_with_an_importer_reads_foreign_files(tmp_path):
    assert Policy.checkpoint_importer is None and Policy.trained_by is None
    assert pipeline.imports_checkpoints("sb3") and not pipeline.imports_checkpoints("vita")
    with pytest.raises(UsageError, match=r"^policy 'vita' reads only vita-bench checkpoints \(\.pt files\)"):
        pipeline.import_checkpoint("vita", tmp_path / "model.zip", "PushT", "state", {}, Workspace(runs=tmp_path))
    with pytest.raises(UsageError, match="does not name its task: give --task"):
        pipeline.import_checkpoint("sb3", tmp_path / "model.zip", None, "state", {}, Workspace(runs=tmp_path))


def test_plan_takes_a_request_and_names_the_same_run_as_plan_run(tmp_path):
    request = pipeline.RunRequest("PushT", "vita", "state", "cpu", {"lr": "1e-3"})
    planned = pipeline.plan(request, Workspace(runs=tmp_path), pipeline.Execution())
    assert planned.spec == pipeline.plan_run("PushT", "vita", "state", "cpu", {"lr": "1e-3"}).spec
