"""Checkpoints: everything needed to rebuild, evaluate or resume a policy, written atomically."""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path

import torch

from vita_bench.errors import UsageError
from vita_bench.policies.registry import load_policy_class
from vita_bench.policies.runner import PolicyRunner, make_policy_spec

FORMAT_VERSION = 1


def save_checkpoint(path: str | Path, payload: dict) -> Path:
    """``torch.save`` to a temporary file beside ``path``, then rename over it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    os.close(fd)
    try:
        torch.save({"format_version": FORMAT_VERSION, **payload}, tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_checkpoint(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated zip, pickle error, wrong file type...
        raise UsageError(f"checkpoint {path} is corrupt or not a vita-bench checkpoint ({type(exc).__name__})") from exc
    missing = {"policy", "config", "task", "obs_mode", "stats", "model"} - set(ckpt if isinstance(ckpt, dict) else ())
    if missing:
        raise UsageError(f"checkpoint {path} is not a vita-bench checkpoint (missing {', '.join(sorted(missing))})")
    return ckpt


def config_to_dict(config) -> dict:
    return dataclasses.asdict(config)


def config_from_dict(config_class: type, values: dict):
    fields = {f.name for f in dataclasses.fields(config_class)}
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items() if k in fields}
    return config_class(**kwargs)


def runner_from_checkpoint(ckpt: dict, use_ema: bool = True) -> PolicyRunner:
    """Rebuild the policy of a checkpoint (EMA weights when present and ``use_ema``)."""
    policy_class = load_policy_class(ckpt["policy"])
    config = config_from_dict(policy_class.config_class, ckpt["config"])
    spec = make_policy_spec(ckpt["task"], ckpt["obs_mode"])
    runner = PolicyRunner(policy_class(config, spec), ckpt["stats"])
    weights = ckpt["ema"]["model"] if use_ema and ckpt.get("ema") else ckpt["model"]
    try:
        runner.load_state_dict(weights)
    except RuntimeError as exc:
        raise UsageError(f"checkpoint weights do not fit policy {ckpt['policy']!r}: {str(exc).splitlines()[0]}") from exc
    return runner.eval()
