"""Third-party policies: the documented example installed as its own package, and broken plugins."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from vita_bench.errors import PluginError
from vita_bench.policies import Policy, PolicyConfig, PolicySpec
from vita_bench.policies.runner import PolicyRunner

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "docs" / "examples" / "vita-bench-mlp-policy"


def cli(*args, env_path: Path, cwd: Path) -> subprocess.CompletedProcess:
    # the plugin's directory first, then whatever the tests run against (a checkout on PYTHONPATH)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(env_path), os.environ.get("PYTHONPATH")]))}
    return subprocess.run([sys.executable, "-m", "vita_bench.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The example plugin pip-installed into its own directory, as a user would install it."""
    target = tmp_path_factory.mktemp("site")
    source = tmp_path_factory.mktemp("src") / EXAMPLE.name
    shutil.copytree(EXAMPLE, source, ignore=shutil.ignore_patterns("build", "*.egg-info"))  # builds stay out of the repo
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                    "--target", str(target), str(source)], check=True, capture_output=True, timeout=300)
    # A second, broken plugin: its module raises on import.
    (target / "broken_plugin.py").write_text("raise RuntimeError('this plugin is broken on purpose')\n")
    dist = target / "broken_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[vita_bench.policies]\nbroken = broken_plugin:Policy\n")
    return target


# xdist_group: one worker pip-installs the example for both tests
@pytest.mark.xdist_group("plugin_site")
def test_policies_lists_the_plugin_and_names_the_broken_one(site, tmp_path):
    out = cli("policies", env_path=site, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    lines = {line.split()[0]: line for line in out.stdout.splitlines()}
    assert "ok" in lines["vita"] and "ok" in lines["mlp_bc"]
    assert "BROKEN" in lines["broken"] and "this plugin is broken on purpose" in lines["broken"]
    failed = cli("eval", "--policy", "broken", "--task", "PushT", env_path=site, cwd=tmp_path)
    assert failed.returncode != 0 and failed.stderr.count("\n") == 1 and "broken on purpose" in failed.stderr


@pytest.mark.xdist_group("plugin_site")
def test_example_plugin_trains_and_evaluates_through_the_entry_point(site, tmp_path, pusht_store_path):
    common = ["--policy", "mlp_bc", "--task", "PushT", "--obs", "state", "--preset", "cpu",
              "--demos-path", str(pusht_store_path), "--steps", "3", "--batch-size", "8", "--quiet"]
    # one process (each start imports every policy): `eval` trains the run it names first
    out = cli("eval", *common, "--episodes", "2", "--envs", "2", "--vectorization", "sync", env_path=site, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "training it for 3 steps" in out.stdout and (tmp_path / "runs" / "PushT").is_dir()
    row = pd.read_csv(tmp_path / "results" / "results.csv").iloc[0]
    assert row.policy == "mlp_bc" and row.episodes == 2


class Misbehaving(Policy):
    """Returns what ``mode`` says: a wrong shape, NaN, or an exception."""

    name = "misbehaving"
    config_class = PolicyConfig

    def __init__(self, config, spec, mode):
        super().__init__(config, spec)
        self.mode = mode
        self.w = torch.nn.Parameter(torch.zeros(1))

    def encode_observation(self, obs):
        return obs["state"]

    def predict_from_features(self, features):
        b = len(features)
        if self.mode == "raise":
            raise ValueError("boom")
        if self.mode == "shape":
            return torch.zeros(b, 3, self.spec.action_dim)
        return torch.full((b, self.spec.horizon, self.spec.action_dim), float("nan"))

    def compute_loss(self, batch):
        return self.w.sum(), {}


@pytest.mark.parametrize("mode, message", [("raise", "raised during inference: ValueError: boom"),
                                           ("shape", r"shape \(2, 3, 2\); expected \(2, 16, 2\)"),
                                           ("nan", "non-finite actions")])
def test_misbehaving_plugins_give_plugin_errors(mode, message):
    stats = {k: {"mean": [0.0] * n, "std": [1.0] * n, "min": [-1.0] * n, "max": [1.0] * n}
             for k, n in (("agent_pos", 2), ("environment_state", 16), ("action", 2))}
    runner = PolicyRunner(Misbehaving(PolicyConfig(), PolicySpec("PushT", "state", 2, 18), mode), stats)
    with pytest.raises(PluginError, match=message):
        runner.predict_actions({"state": np.zeros((2, 18), dtype=np.float32)})
