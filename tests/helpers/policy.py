"""Checks every policy's tests share: tiny batches, a short fit, checkpoint round trip, CLI run."""

from __future__ import annotations

import dataclasses

import torch

from vita_bench.cli import main
from vita_bench.pipeline import plan_run
from vita_bench.policies.base import DEFAULT_HORIZON, PolicySpec
from vita_bench.policies.runner import PolicyRunner, build_runner
from vita_bench.training.checkpoint import Checkpoint
from vita_bench.training.statistics import run_stats

PAPER_SPEC = PolicySpec("ThreadNeedle", "image", 21, 21, image_shape=(3, 240, 320), crop_shape=(224, 308))
"""The paper's ThreadNeedle setting, at which Table 1 counts parameters."""
STATE_SPEC = PolicySpec("PushT", "state", 2, 6)
IMAGE_SPEC = PolicySpec("PushT", "image", 3, 2, image_shape=(3, 40, 40), crop_shape=(32, 32))


def count_params(*modules: torch.nn.Module) -> int:
    return sum(p.numel() for m in modules for p in m.parameters())


def state_batch(b: int = 16, s: int = 6, d: int = 2, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {"state": torch.randn(b, s, generator=g), "action": torch.randn(b, DEFAULT_HORIZON, d, generator=g),
            "action_is_pad": torch.zeros(b, DEFAULT_HORIZON, dtype=torch.bool)}


def fit(policy, batch, steps: int, lr: float, optimizer=torch.optim.AdamW) -> tuple[list[float], dict]:
    """``steps`` optimizer steps on one batch; the losses and the last step's loss terms."""
    opt = optimizer(policy.parameters(), lr=lr)
    losses = []
    for _ in range(steps):
        loss, terms = policy.compute_loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return losses, terms


def checkpoint_round_trip(policy: str, overrides: dict[str, str], store_path, tmp_path) -> tuple[PolicyRunner, PolicyRunner]:
    """A state-PushT runner built from ``overrides`` and the one restored from its saved checkpoint."""
    run = plan_run("PushT", policy, "state", "cpu", overrides, demos_path=store_path)
    stats = run_stats(run.store, run.spec, run.config)  # PushT's CPU state recipe: relative chunks
    runner = build_runner(policy, "PushT", "state", stats, config=run.config).eval()
    ckpt = Checkpoint(run=run.spec, config=dataclasses.asdict(run.config), stats=stats, model=runner.state_dict(),
                      step=0)
    restored = Checkpoint.load(ckpt.save(tmp_path / f"{policy}.pt")).build_runner()
    return runner, restored


def same_actions(runner: PolicyRunner, restored: PolicyRunner, seed: int = 3) -> bool:
    """Both runners give the same (2, n_action_steps, D) actions for one random observation batch."""
    obs = {"state": torch.randn(2, runner.spec.state_dim).numpy()}
    torch.manual_seed(seed)
    a = runner.predict_actions(obs)
    torch.manual_seed(seed)
    b = restored.predict_actions(obs)
    return a.shape == (2, runner.spec.n_action_steps, 2) and bool((a == b).all())


def cli_train_and_eval(policy: str, overrides: dict[str, str], store_path, tmp_path, monkeypatch) -> None:
    """``vita-bench train`` for 3 steps, then ``eval`` on 2 episodes, both exiting 0."""
    monkeypatch.chdir(tmp_path)
    args = ["--policy", policy, "--task", "PushT", "--obs", "state", "--demos-path", str(store_path),
            "--preset", "cpu", *[a for k, v in overrides.items() for a in ("--set", f"{k}={v}")], "--quiet"]
    args += ["--steps", "3", "--batch-size", "8"]  # the same run for both commands
    assert main(["train", *args, "--eval-every", "0"]) == 0
    assert main(["eval", *args, "--episodes", "2", "--envs", "2", "--vectorization", "sync"]) == 0
