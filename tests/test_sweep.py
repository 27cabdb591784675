"""Sweeps: the grid and its files (no Ray), then real local Ray sweeps of tiny jobs."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import pandas as pd
import pytest
from helpers.cli import TINY, one_error_line
from helpers.results import sweep_status_path

from vita_bench.cli import main
from vita_bench.errors import UsageError
from vita_bench.leaderboard.results import read_results
from vita_bench.sweep import SweepSpec, expand, load_sweep_file, parse_grid, parse_seeds
from vita_bench.sweep.cluster import RAY_TOKEN_SETTINGS, local_instance_token
from vita_bench.sweep.grid import sweep_id

TINY_SET = [TINY[i + 1] for i, flag in enumerate(TINY) if flag == "--set"]


def test_seeds_and_grid_parse():
    assert parse_seeds("0-2,5,1") == [0, 1, 2, 5]
    assert parse_grid(["lr=1e-3,3e-4", "latent_dim=32"]) == {"lr": ["1e-3", "3e-4"], "latent_dim": ["32"]}
    for bad in ("2-0", "a", "0,,1", "-1"):
        with pytest.raises(UsageError, match="seed"):
            parse_seeds(bad)
    with pytest.raises(UsageError, match="twice"):
        parse_grid(["lr=1", "lr=2"])
    with pytest.raises(UsageError, match="key=v1"):
        parse_grid(["lr"])


def _spec(store, **changes) -> SweepSpec:
    values = dict(tasks=["PushT"], policies=["vita"], seeds=[0, 1], obs="state", preset="cpu",
                  overrides=dict(pair.split("=") for pair in TINY_SET), steps=2, batch_size=8,
                  demos_path=str(store), episodes=1)
    return SweepSpec(**{**values, **changes})


def test_expand_plans_every_cell_and_merges_equal_runs(pusht_store_path):
    jobs = expand(_spec(pusht_store_path, grid={"lr": ["1e-3", "0.001", "3e-4"]}))
    # lr=1e-3 and lr=0.001 name one run: 2 distinct values x 2 seeds
    assert len(jobs) == 4 and len({job.run.run_id for job in jobs}) == 4
    assert {job.run.seed for job in jobs} == {0, 1}
    assert {job.run.config_id for job in jobs} == {jobs[0].run.config_id, jobs[2].run.config_id}
    with pytest.raises(UsageError, match="policy"):  # a bad cell is refused before anything runs
        expand(_spec(pusht_store_path, policies=["vita", "nope"]))
    with pytest.raises(UsageError):
        expand(_spec(pusht_store_path, grid={"lr": ["1e-3", "-1"]}))


def test_periodic_evaluation_reaches_each_job_and_leaves_its_run_alone(pusht_store_path):
    plain, periodic = (expand(_spec(pusht_store_path, **extra)) for extra in ({}, {"eval_every": 5, "eval_episodes": 3}))
    assert [job.key for job in plain] == [job.key for job in periodic]  # not part of the run or the protocol
    assert "--eval-every" not in plain[0].argv
    flags = periodic[0].argv
    assert flags[flags.index("--eval-every") + 1] == "5" and flags[flags.index("--eval-episodes") + 1] == "3"
    with pytest.raises(UsageError, match="eval_every must be >= 0"):
        _spec(pusht_store_path, eval_every=-1)


def test_yaml_and_toml_files_name_the_same_sweep(tmp_path, pusht_store_path):
    fixed = "\n".join(f"  {pair.split('=')[0]}: {pair.split('=')[1]}" for pair in TINY_SET)
    (tmp_path / "s.yaml").write_text(
        f"tasks: [PushT]\npolicies: vita\nseeds: 0-1\nobs: state\npreset: cpu\nsteps: 2\nbatch_size: 8\n"
        f"episodes: 1\ndemos_path: {pusht_store_path}\ngrid:\n  lr: [1e-3, 3e-4]\noverrides:\n{fixed}\n")
    fixed_toml = "\n".join(f'{pair.split("=")[0]} = "{pair.split("=")[1]}"' for pair in TINY_SET)
    (tmp_path / "s.toml").write_text(
        f'tasks = ["PushT"]\npolicies = ["vita"]\nseeds = [0, 1]\nobs = "state"\npreset = "cpu"\nsteps = 2\n'
        f'batch_size = 8\nepisodes = 1\ndemos_path = "{pusht_store_path}"\n[grid]\nlr = ["1e-3", "3e-4"]\n'
        f"[overrides]\n{fixed_toml}\n")
    ids = {sweep_id(expand(SweepSpec(**load_sweep_file(tmp_path / name)))) for name in ("s.yaml", "s.toml")}
    assert len(ids) == 1
    (tmp_path / "bad.yaml").write_text("tasks: [PushT]\npolicies: [vita]\nstep: 3\n")
    with pytest.raises(UsageError, match="unknown keys step"):
        load_sweep_file(tmp_path / "bad.yaml")
    (tmp_path / "bad2.yaml").write_text("tasks: [PushT]\npolicies: [vita]\nsteps: many\n")
    with pytest.raises(UsageError, match="whole number"):
        load_sweep_file(tmp_path / "bad2.yaml")


def test_sweep_without_tasks_is_one_error_line(workdir, capsys):
    assert main(["sweep", "--policies", "vita"]) == 2
    assert "--tasks" in one_error_line(capsys)


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory):
    """A local Ray instance for this module's Ray tests (marked ``xdist_group("local_ray")``, so one
    worker starts it once), started as a sweep starts one, under a home folder of its own; Ray picks
    its own free ports and session directory besides. Its token stays in the environment while it
    runs, for the tests' sweep processes that connect to it. Yields that home folder."""
    ray = pytest.importorskip("ray")
    from vita_bench.sweep.driver import _start_ray

    home = tmp_path_factory.mktemp("home")
    with local_instance_token():
        with pytest.MonkeyPatch.context() as patch:
            patch.setenv("HOME", str(home))
            assert _start_ray(None, cpus=2)
        yield home
        ray.shutdown()


@pytest.mark.xdist_group("local_ray")
def test_a_local_instance_writes_no_token_file_in_home(local_ray, monkeypatch):
    import ray

    assert ray.get(ray.remote(lambda: 1 + 1).remote()) == 2  # its workers authenticate without the file
    assert not (local_ray / ".ray").exists()
    for name in RAY_TOKEN_SETTINGS:  # as for a sweep that starts its own instance
        monkeypatch.delenv(name, raising=False)
    with local_instance_token():
        token = os.environ["RAY_AUTH_TOKEN"]
        assert len(token) == 64
    assert "RAY_AUTH_TOKEN" not in os.environ
    monkeypatch.setenv("RAY_AUTH_MODE", "disabled")  # a user's own choice is kept
    with local_instance_token():
        assert "RAY_AUTH_TOKEN" not in os.environ


def _sweep_flags(store, *extra: str) -> list[str]:
    flags = ["sweep", "--tasks", "PushT", "--policies", "vita", "--obs", "state", "--preset", "cpu",
             "--demos-path", str(store), "--steps", "2", "--batch-size", "8", "--episodes", "1", "--quiet"]
    for pair in TINY_SET:
        flags += ["--set", pair]
    return flags + list(extra)


@pytest.mark.xdist_group("local_ray")  # the tests of the module's one Ray instance share a worker
def test_local_ray_sweep_records_skips_and_survives_a_failing_job(local_ray, workdir, pusht_store_path, capsys):
    # lr=1e30 diverges (a non-finite loss or non-finite actions): that job fails, the other finishes.
    assert main(_sweep_flags(pusht_store_path, "--seeds", "0", "--set-grid", "lr=3e-4,1e30", "--retries", "0")) == 1
    assert "1 run, 0 skipped (had results), 1 failed" in capsys.readouterr().out
    assert len(read_results("results/results.csv")) == 1
    status = pd.read_csv(sweep_status_path(workdir))
    assert list(status.status) == ["done", "failed"] and "non-finite" in status.error.iloc[1]

    # A wider sweep reuses the finished job and runs only the new seed; its leaderboard averages both.
    grown = _sweep_flags(pusht_store_path, "--seeds", "0-1", "--set-grid", "lr=3e-4")
    assert main(grown) == 0
    out = capsys.readouterr().out
    assert "1 run, 1 skipped (had results), 0 failed" in out
    results = read_results("results/results.csv")
    assert len(results) == 2 and set(results.seed) == {0, 1}
    assert all("lr=0.0003" in text for text in results.overrides)
    newest = max((workdir / "results" / "sweeps").glob("*-leaderboard.csv"), key=lambda path: path.stat().st_mtime)
    assert pd.read_csv(newest).seeds.tolist() == [2]

    # Rerunning it finds every job done: nothing is submitted.
    assert main(grown) == 0
    assert "0 run, 2 skipped" in capsys.readouterr().out
    assert len(read_results("results/results.csv")) == 2


def test_done_keys_read_ids_as_text(tmp_path):
    from helpers.results import dummy_row

    from vita_bench.leaderboard.results import append_result, done_keys

    path = tmp_path / "results.csv"
    append_result(path, dummy_row(0, run_id="0123456789", protocol_id="12e45678"))  # digits only; around one 'e'
    assert done_keys(path) == {("0123456789", "12e45678")}


def _sweep_in_a_process(workdir, flags: list[str]) -> subprocess.CompletedProcess:
    """``vita-bench sweep`` in its own process, bounded in time: a hang fails the test instead of the suite."""
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    return subprocess.run([sys.executable, "-m", "vita_bench", *flags], cwd=workdir, env=env, capture_output=True,
                          text=True, timeout=300)


def _one_line(proc: subprocess.CompletedProcess) -> str:
    """The one error line (exit 2, no traceback; Ray's own INFO lines about connecting may come before it)."""
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    ours = [line for line in lines if line.startswith("vita-bench:")]
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and ours == lines[-1:], proc.stderr
    assert ours[0].startswith("vita-bench: error:")
    return ours[0]


def test_an_address_where_nothing_listens_is_one_line_not_endless_retries(workdir, pusht_store_path):
    with socket.socket() as probe:  # a port nothing listens on once it is closed again
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    proc = _sweep_in_a_process(workdir, _sweep_flags(pusht_store_path, "--seeds", "0", "--address", f"127.0.0.1:{port}"))
    assert f"cannot reach Ray at 127.0.0.1:{port}: nothing accepts a connection there" in _one_line(proc)


def test_an_address_that_accepts_but_is_not_ray_is_one_line_not_a_hang():
    from vita_bench.sweep.cluster import check_reachable

    with socket.socket() as silent:  # accepts connections (the kernel's backlog) and never answers
        silent.bind(("127.0.0.1", 0))
        silent.listen(4)
        port = silent.getsockname()[1]
        with pytest.raises(UsageError, match="accepts connections there but does not answer as Ray"):
            check_reachable(f"127.0.0.1:{port}", timeout=0.5)


@pytest.mark.xdist_group("local_ray")
def test_a_ray_gcs_answers_the_probe(local_ray):
    import ray

    from vita_bench.sweep.cluster import check_reachable

    check_reachable(ray.get_runtime_context().gcs_address, timeout=5.0)


def test_ray_addresses_are_checked():
    from vita_bench.sweep.cluster import host_and_port

    assert host_and_port("10.0.0.1:6379") == ("10.0.0.1", 6379)
    assert host_and_port("ray://head:10001") == ("head", 10001) and host_and_port("auto") is None
    for bad in ("localhost", "head:port", ":6379", "head:0"):
        with pytest.raises(UsageError, match="expected HOST:PORT"):
            host_and_port(bad)


@pytest.mark.xdist_group("local_ray")
def test_a_job_no_node_can_run_is_one_line_not_an_endless_wait(local_ray, workdir, pusht_store_path):
    import ray

    address = ray.get_runtime_context().gcs_address
    proc = _sweep_in_a_process(workdir, _sweep_flags(pusht_store_path, "--seeds", "0", "--address", address,
                                                     "--gpus-per-job", "1000"))
    line = _one_line(proc)
    assert "each job asks for 1 CPUs and 1000 GPUs" in line and "no job could start" in line
    assert not list(workdir.glob("runs/*/*/sweep-job.log"))  # nothing was submitted


def test_a_non_utf8_sweep_file_is_one_line(workdir, capsys):
    (workdir / "sweep.yaml").write_bytes(b"tasks: [PushT]\npolicies: [vita]\n# \xff\xfe\n")
    assert main(["sweep", "--file", "sweep.yaml"]) == 2
    assert "sweep.yaml is not UTF-8 text" in one_error_line(capsys)
