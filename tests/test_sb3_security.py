"""Evaluating a file never runs code from it: SB3 zips and VecNormalize pickles are read without
unpickling anything but numpy arrays and plain values, genuine files evaluate exactly as SB3's own
loader made them evaluate, and an export never overwrites its input."""

from __future__ import annotations

import base64
import hashlib
import json
import os
import pickle
import shlex
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers.cli import one_error_line
from helpers.sb3 import tiny_model
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.save_util import json_to_data
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import vita_bench.rl.sb3.importing as importing
from vita_bench.cli import main
from vita_bench.errors import UsageError
from vita_bench.evaluation.evaluate import evaluate_checkpoint
from vita_bench.predictor import load_policy
from vita_bench.rl.sb3.restricted_pickle import RefusedGlobal, restricted_loads
from vita_bench.rl.sb3.vecnormalize import RECORDS, VecNormalizeStats, read_vecnormalize
from vita_bench.runspec import EvalProtocol
from vita_bench.training.checkpoint import Checkpoint
from vita_bench.wrappers import make_sb3_env

QUICK = ["--episodes", "1", "--envs", "1", "--vectorization", "sync", "--quiet"]
TINY_PPO = ["--set", "n_envs=2", "--set", "n_steps=64", "--set", "batch_size=64", "--set", "n_epochs=1",
            "--set", "policy_kwargs={net_arch: [16], activation_fn: tanh}", "--set", "n_timesteps=128"]
TINY_SAC = ["--set", "n_timesteps=64", "--set", "learning_starts=32", "--set", "batch_size=16",
            "--set", "buffer_size=1000", "--set", "policy_kwargs={net_arch: [16]}"]


class System:
    """Unpickles as ``os.system(command)``: what an adversary puts in a file."""

    def __init__(self, command: str):
        self.command = command

    def __reduce__(self):
        return os.system, (self.command,)


class Eval:
    """Unpickles as ``eval(source)``."""

    def __init__(self, source: str):
        self.source = source

    def __reduce__(self):
        return eval, (self.source,)


class SystemArray(np.ndarray):
    """An array subclass whose reduce runs a command."""

    def __reduce__(self):
        return os.system, (self.command,)


class SystemStats(RunningMeanStd):
    """A subclass of a class VecNormalize pickles legitimately, pickled under its own name."""


def touch(marker: Path) -> str:
    return f"touch {shlex.quote(str(marker))}"


# -- the restricted unpickler ---------------------------------------------------------------------
def test_the_payloads_run_under_pickle_and_are_refused_by_the_restricted_unpickler(tmp_path):
    array = np.arange(3.0).view(SystemArray)
    payloads = {"os.system": System(touch(tmp_path / "a")), "eval": Eval(f"__import__('os').system({touch(tmp_path / 'b')!r})"),
                "subclass": array}
    array.command = touch(tmp_path / "c")
    for marker, (what, payload) in zip("abc", payloads.items()):
        data = pickle.dumps(payload)
        with pytest.raises(RefusedGlobal) as refused:
            restricted_loads(data, RECORDS)
        assert not (tmp_path / marker).exists(), what
        assert refused.value.qualified in ("posix.system", "nt.system", "builtins.eval")
        pickle.loads(data)  # noqa: S301 - proves the payload is live (the test's own file)
        assert (tmp_path / marker).exists(), what
    stats = SystemStats(shape=(2,))
    with pytest.raises(RefusedGlobal, match="test_sb3_security.SystemStats"):
        restricted_loads(pickle.dumps(stats), RECORDS)
    nested = {"mean": np.zeros(2), "hidden": [System(touch(tmp_path / "d"))]}
    with pytest.raises(RefusedGlobal):
        restricted_loads(pickle.dumps(nested), RECORDS)
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("protocol", [2, 3, 4, 5])
def test_the_restricted_unpickler_reads_arrays_and_plain_values_exactly(protocol):
    value = {"a": np.arange(6, dtype=np.float32).reshape(2, 3), "b": np.float64(0.25), "c": [1, "x", None, True],
             "d": (np.array([True, False]), 2.5), "e": np.int64(7)}
    back = restricted_loads(pickle.dumps(value, protocol=protocol))
    assert back.keys() == value.keys() and back["c"] == value["c"] and back["b"] == 0.25 and back["e"] == 7
    np.testing.assert_array_equal(back["a"], value["a"])
    assert back["a"].dtype == np.float32 and back["d"][1] == 2.5
    np.testing.assert_array_equal(back["d"][0], value["d"][0])


# -- VecNormalize files ---------------------------------------------------------------------------
@pytest.mark.parametrize("obs", ["state", "image"])
def test_a_genuine_vecnormalize_pickle_reads_as_sb3_loads_it(tmp_path, obs):
    venv = VecNormalize(DummyVecEnv([lambda: make_sb3_env("PushT", obs)]), clip_obs=5.0, epsilon=1e-6,
                        norm_obs_keys=["agent_pos"] if obs == "image" else None)
    venv.reset()
    for _ in range(5):
        venv.step(np.zeros((1, 2), np.float32))
    venv.save(str(tmp_path / "vn.pkl"))
    theirs = VecNormalize.load(str(tmp_path / "vn.pkl"), DummyVecEnv([lambda: make_sb3_env("PushT", obs)]))
    ours = read_vecnormalize(tmp_path / "vn.pkl")
    assert _same(ours, VecNormalizeStats.of(theirs))
    assert ours.clip_obs == 5.0 and ours.epsilon == 1e-6 and ours.norm_obs
    rms = ours.obs_rms["agent_pos"] if obs == "image" else ours.obs_rms
    theirs_rms = theirs.obs_rms["agent_pos"] if obs == "image" else theirs.obs_rms
    np.testing.assert_array_equal(rms.mean, theirs_rms.mean)
    np.testing.assert_array_equal(rms.var, theirs_rms.var)
    assert rms.count == theirs_rms.count and rms.count > 5
    # the JSON vita-bench rl writes holds the same numbers, exactly
    (tmp_path / "vn.json").write_text(json.dumps(VecNormalizeStats.of(theirs).to_json()))
    assert _same(read_vecnormalize(tmp_path / "vn.json"), ours)


def _same(a: VecNormalizeStats, b: VecNormalizeStats) -> bool:
    def rms_pairs():
        if isinstance(a.obs_rms, dict):
            assert a.obs_rms.keys() == b.obs_rms.keys()
            return [(a.obs_rms[k], b.obs_rms[k]) for k in a.obs_rms]
        return [(a.obs_rms, b.obs_rms)]

    return (a.norm_obs, a.clip_obs, a.epsilon) == (b.norm_obs, b.clip_obs, b.epsilon) and all(
        np.array_equal(x.mean, y.mean) and np.array_equal(x.var, y.var) and x.count == y.count
        for x, y in rms_pairs())


def test_vecnormalize_files_that_are_not_statistics_are_refused_in_one_line(tmp_path):
    (tmp_path / "plain.pkl").write_bytes(pickle.dumps({"obs_rms": 1}))
    (tmp_path / "other.json").write_text('{"mean": [1]}')
    (tmp_path / "junk.pkl").write_bytes(b"\x80\x04junk")
    for name, message in (("plain.pkl", "holds a dict"), ("other.json", "is JSON but not"),
                          ("junk.pkl", "not a readable VecNormalize file")):
        with pytest.raises(UsageError, match=message):
            read_vecnormalize(tmp_path / name)


# -- SB3 model files: genuine ones evaluate exactly as under SB3's own loader -----------------------
def sb3_load_model(path, algo):
    """The loader vita-bench used before (SB3's ``load``): safe for a file the test made itself."""
    return {"ppo": PPO, "sac": SAC}[algo].load(path, device="cpu", custom_objects={
        "learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0})


def sb3_load_vecnormalize(path):
    with Path(path).open("rb") as f:
        return pickle.load(f)  # noqa: S301 - the test's own file


def import_with_sb3(monkeypatch, *args, **kwargs) -> Checkpoint:
    with monkeypatch.context() as patch:
        patch.setattr(importing, "load_model", sb3_load_model)
        patch.setattr(importing, "load_vecnormalize", sb3_load_vecnormalize)
        return importing.import_sb3_model(*args, **kwargs)


def assert_same_checkpoint(ours: Checkpoint, theirs: Checkpoint) -> None:
    assert ours.run == theirs.run and ours.config == theirs.config and ours.stats == theirs.stats
    assert ours.step == theirs.step and ours.model.keys() == theirs.model.keys()
    for key in ours.model:
        assert torch.equal(ours.model[key], theirs.model[key]), key


def per_episode(path: Path) -> list[tuple]:
    result = evaluate_checkpoint(path, EvalProtocol(episodes=2), num_envs=1, vectorization="sync",
                                 latency_calls=2, progress=False)
    return [(e.seed, e.success, e.length, e.metric) for e in result.episodes]


@pytest.fixture(scope="module")
def rl_runs(tmp_path_factory):
    """Tiny PPO and SAC runs of ``vita-bench rl`` (with VecNormalize): their directories."""
    root = tmp_path_factory.mktemp("rl")
    for algo, flags in (("ppo", TINY_PPO), ("sac", TINY_SAC)):
        assert main(["rl", "--algo", algo, "--task", "PushT", *flags, "--runs", str(root / "runs"),
                     "--results", str(root / "results.csv"), *QUICK]) == 0
    return {algo: next((root / "runs").glob(f"PushT/sb3-{algo}-state-seed42-*")) for algo in ("ppo", "sac")}


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_rl_runs_evaluate_exactly_as_under_sb3s_loader(rl_runs, tmp_path, monkeypatch, algo):
    directory = rl_runs[algo]
    assert {"model.zip", "vecnormalize.pkl", "vecnormalize.json"} <= {p.name for p in directory.iterdir()}
    assert _same(read_vecnormalize(directory / "vecnormalize.json"), read_vecnormalize(directory / "vecnormalize.pkl"))
    ours = Checkpoint.load(directory / "last.pt")  # rl made it with the safe loader, from vecnormalize.json
    theirs = import_with_sb3(monkeypatch, directory / "model.zip", "PushT", algo, "state",
                             directory / "vecnormalize.pkl", run=ours.run)
    assert_same_checkpoint(ours, theirs)
    theirs_path = theirs.save(tmp_path / "theirs.pt")
    assert per_episode(directory / "last.pt") == per_episode(theirs_path)


@pytest.mark.parametrize("algo, obs, kwargs", [
    ("ppo", "image", None),
    ("sac", "state", None),
    ("ppo", "state", {"net_arch": {"pi": [8], "vf": [12]}, "activation_fn": torch.nn.ReLU, "ortho_init": False,
                      "optimizer_class": torch.optim.RMSprop, "optimizer_kwargs": {"alpha": 0.9}}),
])
def test_sb3_saved_models_import_exactly_as_under_sb3s_loader(tmp_path, monkeypatch, algo, obs, kwargs):
    if kwargs is None:
        tiny_model(tmp_path, algo, obs, steps=32)
    else:  # policy_kwargs that SB3 can only pickle: rebuilt from the JSON it writes beside them
        PPO("MlpPolicy", DummyVecEnv([lambda: make_sb3_env("PushT", obs)]), seed=3, policy_kwargs=kwargs).save(
            tmp_path / "model.zip")
    ours = importing.import_sb3_model(tmp_path / "model.zip", "PushT", algo)
    assert_same_checkpoint(ours, import_with_sb3(monkeypatch, tmp_path / "model.zip", "PushT", algo))


# -- adversarial files, through the command line ----------------------------------------------------
@pytest.fixture(scope="module")
def genuine(tmp_path_factory):
    directory = tmp_path_factory.mktemp("genuine")
    tiny_model(directory, "ppo", "state", steps=32)
    return directory


def serialized(payload, kind: str = "<class 'abc.ABCMeta'>") -> dict:
    """A value as SB3 writes one it cannot write as JSON (base64 of a pickle), without the JSON beside it."""
    return {":type:": kind, ":serialized:": base64.b64encode(pickle.dumps(payload)).decode()}


def rewrite_zip(source: Path, out: Path, edit) -> Path:
    """``source`` with its ``data`` JSON passed through ``edit``."""
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(out, "w") as zout:
        for name in zin.namelist():
            content = zin.read(name)
            if name == "data":
                content = json.dumps(edit(json.loads(content))).encode()
            zout.writestr(name, content)
    return out


def eval_args(model: Path, *extra: str) -> list[str]:
    return ["eval", "--policy", "sb3", "--set", "algo=ppo", "--checkpoint", str(model), "--task", "PushT", *extra,
            *QUICK]


def test_a_zip_whose_data_needs_unpickling_is_refused_and_runs_nothing(workdir, genuine, capsys):
    marker = workdir / "PWNED_zip"
    payload = serialized(System(touch(marker)))
    evil = rewrite_zip(genuine / "model.zip", workdir / "evil.zip", lambda data: {"policy_class": payload,
                                                                                "observation_space": payload})
    with zipfile.ZipFile(evil) as z:  # the payload is live: SB3's reader runs it
        json_to_data(z.read("data").decode())
    assert marker.exists()
    marker.unlink()
    for args in (eval_args(evil), ["rl", "--algo", "ppo", "--task", "PushT", "--residual-over", str(evil), *QUICK]):
        assert main(args) == 2
        line = one_error_line(capsys)
        assert str(evil) in line and not marker.exists()
    with pytest.raises(UsageError):
        load_policy(evil)
    assert not marker.exists()
    # a genuine model with the payload in its observation space only: refused, as it cannot be rebuilt
    box = serialized(System(touch(marker)), "<class 'gymnasium.spaces.box.Box'>")
    spaced = rewrite_zip(genuine / "model.zip", workdir / "spaced.zip", lambda data: {**data, "observation_space": box})
    assert main(eval_args(spaced)) == 2
    assert "does not unpickle it" in one_error_line(capsys) and not marker.exists()
    # ... or in its weights: policy.pth is read with weights_only=True
    weights = workdir / "policy.pth"
    torch.save({"weight": System(touch(marker))}, weights)
    laced = _replace_member(genuine / "model.zip", workdir / "weights.zip", "policy.pth", weights.read_bytes())
    assert main(eval_args(laced)) == 2
    assert "is not a Stable-Baselines3 ppo model (UnpicklingError" in one_error_line(capsys) and not marker.exists()


def _replace_member(source: Path, out: Path, member: str, content: bytes) -> Path:
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(out, "w") as zout:
        for name in zin.namelist():
            zout.writestr(name, content if name == member else zin.read(name))
    return out


def test_payloads_in_values_evaluation_does_not_need_are_never_decoded(workdir, genuine, capsys):
    marker = workdir / "PWNED_zip"
    payload = serialized(System(touch(marker)))
    laced = rewrite_zip(genuine / "model.zip", genuine / "laced.zip",
                        lambda data: {**data, "lr_schedule": payload, "clip_range": payload, "extra": payload})
    assert main(eval_args(laced)) == 0
    assert not marker.exists()


@pytest.mark.parametrize("edit, message", [
    (lambda data: {**data, "policy_kwargs": {":type:": "<class 'dict'>", ":serialized:": "AA==", "net_arch": [16],
                                              "features_extractor_class": "<class 'evil.Extractor'>"}},
     "features_extractor_class cannot be read without running code"),
    (lambda data: {**data, "policy_kwargs": {":type:": "<class 'dict'>", ":serialized:": "AA==",
                                              "activation_fn": "<class 'evil.Act'>"}},
     "cannot be read without running code from the file; supported: tanh"),
    (lambda data: {**data, "action_space": {":type:": "<class 'gymnasium.spaces.discrete.Discrete'>"}},
     "vita-bench reads Box and Dict spaces"),
])
def test_a_zip_needing_objects_beyond_its_json_is_refused_in_one_line(workdir, genuine, capsys, edit, message):
    model = rewrite_zip(genuine / "model.zip", workdir / "odd.zip", edit)
    assert main(eval_args(model)) == 2
    assert message in one_error_line(capsys)


def test_a_vecnormalize_pickle_that_runs_code_is_refused_and_runs_nothing(workdir, genuine, capsys):
    marker = workdir / "PWNED_vn"
    evil = workdir / "vn_evil.pkl"
    evil.write_bytes(pickle.dumps(System(touch(marker))))
    assert main(eval_args(genuine / "model.zip", "--vecnormalize", str(evil))) == 2
    line = one_error_line(capsys)
    assert "is refused: reading it would call" in line and "system" in line and not marker.exists()
    # a genuine VecNormalize with the payload inside its statistics
    vn = VecNormalize.load(str(genuine / "vecnormalize.pkl"), DummyVecEnv([lambda: make_sb3_env("PushT", "state")]))
    vn.obs_rms.mean = System(touch(marker))
    vn.save(str(workdir / "laced.pkl"))
    assert main(eval_args(genuine / "model.zip", "--vecnormalize", str(workdir / "laced.pkl"))) == 2
    assert "is refused" in one_error_line(capsys) and not marker.exists()


# -- export and import never write over their input -------------------------------------------------
def tree_digest(path: Path) -> str:
    digest = hashlib.sha256()
    for p in sorted(path.rglob("*")):
        digest.update(str(p.relative_to(path)).encode())
        if p.is_file():
            digest.update(p.read_bytes())
    return digest.hexdigest()


@pytest.mark.parametrize("fmt", ["lerobot", "robomimic"])
def test_an_export_onto_its_own_store_is_refused_and_the_store_kept(workdir, pusht_store_path, capsys, fmt):
    store = workdir / "demos" / "store.zarr"
    shutil.copytree(pusht_store_path, store)
    (workdir / "link.zarr").symlink_to(store)
    before = tree_digest(workdir / "demos")
    for out, relation in ((store, "is the input"), (store / "inner", "is inside the input"),
                          (workdir / "demos", "contains the input"), (workdir / "link.zarr", "is the input")):
        assert main(["export", fmt, str(store), "--out", str(out)]) == 2
        assert relation in one_error_line(capsys)
    assert tree_digest(workdir / "demos") == before
    assert main(["import", "lerobot", str(store), "--task", "PushT", "--out", str(store)]) == 2
    assert "is the input" in one_error_line(capsys) and tree_digest(workdir / "demos") == before


def test_a_store_with_pickled_chunks_is_refused_and_runs_nothing(workdir, capsys, monkeypatch):
    import numcodecs
    import numcodecs.pickles
    import zarr

    monkeypatch.setattr(numcodecs.pickles, "ALLOW_UNSAFE_PICKLE_DECODE", True)  # vita-bench's own check refuses
    marker = workdir / "PWNED_store"
    root = zarr.open_group(str(workdir / "evil.zarr"), mode="w")
    root.attrs["task"] = "PushT"
    action = root.create_group("data").create_dataset("action", shape=(2, 2), dtype="f4", compressor=None,
                                                      filters=[numcodecs.Pickle()])
    action[:] = np.zeros((2, 2), np.float32)
    root.create_group("meta").create_dataset("episode_ends", data=np.array([2]))
    (workdir / "evil.zarr" / "data" / "action" / "0.0").write_bytes(pickle.dumps(System(touch(marker))))
    assert main(["export", "lerobot", str(workdir / "evil.zarr"), "--out", str(workdir / "out")]) == 2
    assert "stored as pickled float32 chunks" in one_error_line(capsys) and not marker.exists()
