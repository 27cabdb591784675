"""The training loop: sample windows, step the optimizer, keep EMA weights, evaluate, checkpoint.

A run lives in one directory: ``last.pt`` (written every ``checkpoint_every`` steps and at the
end; a run restarted with the same directory resumes from it), ``best.pt`` (the EMA weights with
the best periodic evaluation) and ``train_log.csv``.
"""

from __future__ import annotations

import csv
import random
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from vita_bench.progress import progress_bar

from vita_bench import __version__
from vita_bench.datasets.sampler import WindowSampler
from vita_bench.datasets.store import EpisodeStore
from vita_bench.errors import PluginError, UsageError
from vita_bench.evaluation.rollout import run_episodes
from vita_bench.policies.runner import PolicyRunner, build_runner
from vita_bench.training.checkpoint import config_to_dict, load_checkpoint, save_checkpoint
from vita_bench.training.ema import EMA
from vita_bench.training.schedule import make_optimizer, warmup_cosine


@dataclass
class TrainConfig:
    steps: int = 3000
    batch_size: int = 128
    eval_every: int = 200
    """Online evaluation period in steps (the paper: 200); 0 turns it off."""
    eval_episodes: int = 50
    eval_envs: int = 25
    eval_seed: int = 100_000
    """Evaluation episode k uses seed eval_seed + k (demos use seeds from 0 up)."""
    seed: int = 42
    checkpoint_every: int = 500
    log_every: int = 50
    vectorization: str = "async"

    def validate(self) -> "TrainConfig":
        for name in ("steps", "batch_size", "eval_episodes", "eval_envs", "checkpoint_every", "log_every"):
            if getattr(self, name) < 1:
                raise UsageError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.eval_every < 0:
            raise UsageError(f"eval_every must be >= 0, got {self.eval_every}")
        return self


@dataclass
class TrainResult:
    run_dir: Path
    last: Path
    best: Path | None
    best_success: float | None
    steps: int
    seconds: float


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def evaluate_runner(runner: PolicyRunner, task: str, cfg: TrainConfig, progress: bool):
    torch.manual_seed(cfg.eval_seed)  # the same crops and noise at every evaluation
    return run_episodes(
        runner.predict_actions, task, runner.spec.obs_mode, cfg.eval_episodes, cfg.eval_seed,
        num_envs=cfg.eval_envs, vectorization=cfg.vectorization, progress=progress,
    )


def train(
    policy_name: str,
    task: str,
    obs_mode: str,
    store: EpisodeStore,
    run_dir: str | Path,
    cfg: TrainConfig,
    preset: str | None = None,
    overrides: dict[str, str] | None = None,
    device: torch.device = torch.device("cpu"),
    progress: bool = True,
) -> TrainResult:
    cfg.validate()
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    last_path, best_path, log_path = run_dir / "last.pt", run_dir / "best.pt", run_dir / "train_log.csv"
    seed_everything(cfg.seed)

    stats = store.attrs["stats"]
    runner = build_runner(policy_name, task, obs_mode, stats, preset, overrides).to(device)
    policy = runner.policy
    pcfg = policy.config
    optimizer = make_optimizer(policy)
    scheduler = warmup_cosine(optimizer, pcfg.warmup_steps, cfg.steps)
    ema = EMA(runner, pcfg.ema_max_decay) if pcfg.ema else None
    start, best_success, best_episodes = 0, None, 0

    if last_path.exists():
        ckpt = load_checkpoint(last_path)
        if ckpt["policy"] != policy_name or ckpt["config"] != config_to_dict(pcfg) or ckpt["obs_mode"] != obs_mode:
            raise UsageError(f"{run_dir} holds a run with another policy or config; pick another --run-dir")
        runner.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        scheduler.load_state_dict(ckpt["scheduler"])
        if ema is not None and ckpt.get("ema"):
            ema.load_state_dict(ckpt["ema"])
        start = int(ckpt["step"])
        best_success, best_episodes = ckpt.get("best_success"), int(ckpt.get("best_episodes", 0))
        print(f"resuming {run_dir} from step {start}")
        if start >= cfg.steps:
            return TrainResult(run_dir, last_path, best_path if best_path.exists() else None, best_success, start, 0.0)
        torch.manual_seed(cfg.seed + start)

    def payload(step: int, weights: PolicyRunner) -> dict:
        return {
            "policy": policy_name,
            "config": config_to_dict(pcfg),
            "preset": preset,
            "overrides": dict(overrides or {}),
            "task": task,
            "obs_mode": obs_mode,
            "stats": stats,
            "model": weights.state_dict(),
            "ema": ema.state_dict() if ema is not None else None,
            "optimizer": optimizer.state_dict(),
            "scheduler": scheduler.state_dict(),
            "step": step,
            "best_success": best_success,
            "best_episodes": best_episodes,
            "train_config": asdict(cfg),
            "demo_episodes": store.n_episodes,
            "vita_bench_version": __version__,
        }

    sampler = WindowSampler(store, obs_mode, policy.spec.horizon, policy.spec.n_action_steps)
    batches = sampler.iterate(cfg.batch_size, np.random.default_rng(cfg.seed + start))
    eval_runner = ema.model if ema is not None else runner
    new_log = not log_path.exists()
    log_file = log_path.open("a", newline="")
    log = csv.writer(log_file)
    if new_log:
        log.writerow(["step", "loss", "lr", "steps_per_s", "eval_success", "terms"])

    runner.train()
    t0 = time.perf_counter()
    window_t, window_loss = time.perf_counter(), []
    bar = progress_bar(range(start, cfg.steps), initial=start, total=cfg.steps, desc=f"train {policy_name} {task}",
               unit="step", disable=not progress)
    try:
        for step in bar:
            batch = runner.training_batch(next(batches))
            loss, terms = policy.compute_loss(batch)
            if not torch.isfinite(loss):
                raise PluginError(f"policy {policy_name!r} produced a non-finite loss at step {step}: {terms}")
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if pcfg.grad_clip_norm:
                torch.nn.utils.clip_grad_norm_(policy.parameters(), pcfg.grad_clip_norm)
            optimizer.step()
            scheduler.step()
            if ema is not None:
                ema.update(runner)
            window_loss.append(float(loss.detach()))
            done = step + 1
            eval_success = None
            if cfg.eval_every and done % cfg.eval_every == 0:
                result = evaluate_runner(eval_runner, task, cfg, progress=False)
                runner.train()
                eval_success = result.success_rate
                if best_success is None or eval_success > best_success:
                    best_success, best_episodes = eval_success, result.n
                    save_checkpoint(best_path, payload(done, eval_runner))
            if done % cfg.log_every == 0 or eval_success is not None or done == cfg.steps:
                rate = len(window_loss) / max(time.perf_counter() - window_t, 1e-9)
                mean_loss = float(np.mean(window_loss)) if window_loss else float("nan")
                log.writerow([done, f"{mean_loss:.6f}", f"{scheduler.get_last_lr()[0]:.3e}", f"{rate:.2f}",
                              "" if eval_success is None else f"{eval_success:.4f}",
                              " ".join(f"{k}={v:.4g}" for k, v in terms.items())])
                log_file.flush()
                bar.set_postfix(loss=f"{mean_loss:.4f}", **({"eval": f"{eval_success:.0%}"} if eval_success is not None else {}))
                window_t, window_loss = time.perf_counter(), []
            if done % cfg.checkpoint_every == 0 or done == cfg.steps:
                save_checkpoint(last_path, payload(done, runner))
    finally:
        bar.close()
        log_file.close()
    return TrainResult(run_dir, last_path, best_path if best_path.exists() else None, best_success,
                       cfg.steps, time.perf_counter() - t0)
