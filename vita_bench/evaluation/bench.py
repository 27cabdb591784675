"""``vita-bench bench``: the paper's efficiency table (Table 1 and its training-cost companion).

Every variant is built with the paper's sizes for the task's dimensions and measured in one run on
one device: parameters (total and conditioning-only), latency per chunk at batch size 1 (whole
policy and head without the shared observation encoder), peak inference and training-step memory
of the head (the shared encoder excluded, as the paper does) and training time per step.

On the CPU the batch-1 latencies are measured with one intra-op thread (see
:mod:`vita_bench.evaluation.efficiency`); training steps keep the default thread count.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import pandas as pd
import torch

from vita_bench.argtypes import image_size, whole_number
from vita_bench.errors import UsageError
from vita_bench.evaluation.efficiency import (
    count_parameters,
    device_name,
    latency_threads,
    measure_latency,
    peak_memory_bytes,
    resident_bytes,
)
from vita_bench.fileio import atomic_write, check_writable
from vita_bench.leaderboard.results import write_table
from vita_bench.policies.base import PolicySpec
from vita_bench.policies.config import build_config
from vita_bench.policies.registry import load_policy_class


@dataclass(frozen=True)
class Variant:
    label: str
    policy: str
    overrides: tuple[tuple[str, str], ...] = ()
    features: str = "vector"
    paper_params_m: float | None = None
    paper_latency_ms: float | None = None
    paper_memory_mib: float | None = None


# Table 1 of the paper (RTX 4090, D = S = 21, one 240x320 camera).
VARIANTS = (
    Variant("VITA MLP", "vita", (), "vector", 31.09, 0.2215, 333.86),
    Variant("FM transformer+AdaLN", "fm", (), "vector", 31.16, 0.3307, 410.38),
    Variant("FM U-Net+FiLM", "fm", (("variant", "unet"),), "vector", 84.05, 0.3650, 818.79),
    Variant("FM MLP+AdaLN", "fm", (("variant", "mlp"),), "vector", 32.20, 0.2831, 413.95),
    Variant("DDPM U-Net+FiLM", "dp", (), "vector", 81.82, 2.5985, 801.47),
    Variant("VITA grid transformer", "vita", (("variant", "grid"),), "grid", 31.80, 0.2502, 377.55),
    Variant("FM transformer+cross-attn", "fm", (("variant", "cross"),), "grid", 29.06, 0.5102, 529.16),
    Variant("ACT", "act", (), "tokens"),
)


def add_arguments(p) -> None:
    positive = whole_number(1)
    p.add_argument("--task", default=None, help="take dimensions and camera from a task (e.g. ThreadNeedle)")
    p.add_argument("--action-dim", type=positive, default=21, help="without --task (default 21, AV-ALOHA)")
    p.add_argument("--state-dim", type=positive, default=21, help="without --task (default 21)")
    p.add_argument("--image-size", type=image_size, default="240x320", help="HxW of the one camera without --task")
    p.add_argument("--policies", default="all", help="comma-separated policy names to include (default all)")
    p.add_argument("--device", default="auto", help="auto (CUDA, then MPS, then the CPU), cpu, cuda or mps")
    p.add_argument("--calls", type=positive, default=100, help="timed calls per latency figure (default 100)")
    p.add_argument("--train-steps", type=positive, default=5, help="timed training steps (default 5)")
    p.add_argument("--batch-size", type=positive, default=128, help="training batch size (default 128)")
    p.add_argument("--out", default=None, help="write the table as CSV")
    p.add_argument("--plot", default=None, help="write a latency / memory bar chart PNG")


def bench_spec(args) -> PolicySpec:
    if args.task:
        from vita_bench.policies.runner import make_policy_spec

        return make_policy_spec(args.task, "image")
    try:
        h, w = (int(v) for v in args.image_size.lower().split("x"))
    except ValueError:
        raise UsageError(f"bad --image-size {args.image_size!r}: expected HxW, e.g. 240x320") from None
    if h < 1 or w < 1 or args.action_dim < 1 or args.state_dim < 1:  # add_arguments' types refuse these
        raise UsageError(f"bad bench sizes: --image-size {args.image_size}, --action-dim {args.action_dim}, "
                         f"--state-dim {args.state_dim}; each must be >= 1")
    crop = (round(h * 0.9333), round(w * 0.9625)) if (h, w) == (240, 320) else (round(0.875 * h), round(0.875 * w))
    return PolicySpec("bench", "image", args.action_dim, args.state_dim, image_shape=(3, h, w), crop_shape=crop)


def random_batch(spec: PolicySpec, batch_size: int, device: torch.device, with_actions: bool) -> dict:
    g = torch.Generator().manual_seed(0)
    batch = {"state": torch.randn(batch_size, spec.state_dim, generator=g),
             "image": torch.rand(batch_size, *spec.image_shape, generator=g)}
    if with_actions:
        batch["action"] = torch.randn(batch_size, spec.horizon, spec.action_dim, generator=g)
        batch["action_is_pad"] = torch.zeros(batch_size, spec.horizon, dtype=torch.bool)
    return {k: v.to(device) for k, v in batch.items()}


def measure_variant(variant: Variant, spec: PolicySpec, device: torch.device, calls: int, train_steps: int,
                    batch_size: int) -> dict:
    policy_class = load_policy_class(variant.policy)
    config = build_config(policy_class.config_class, None, dict(variant.overrides))
    policy = policy_class(config, spec).to(device)
    total = count_parameters(policy)
    encoder = count_parameters(policy.encoder_modules())
    row = {"variant": variant.label, "policy": variant.policy, "features": variant.features,
           "params_m": total / 1e6, "head_params_m": (total - encoder) / 1e6,
           "cond_params_m": count_parameters(policy.conditioning_modules()) / 1e6}

    policy.eval()
    obs = random_batch(spec, 1, device, with_actions=False)
    with torch.no_grad(), latency_threads(device) as threads:
        features = policy.encode_observation(obs)
        whole = measure_latency(lambda: policy.predict_chunk(obs), device, 10, calls)
        head = measure_latency(lambda: policy.predict_from_features(features), device, 10, calls)
        row.update(latency_threads=threads, latency_ms=whole.median_ms, latency_p90_ms=whole.p90_ms,
                   head_latency_ms=head.median_ms, head_latency_p90_ms=head.p90_ms,
                   infer_act_mib=peak_memory_bytes(lambda: policy.predict_from_features(features), device) / 2**20)
    head_weights = resident_bytes(policy) - resident_bytes(policy.encoder_modules())
    row["infer_mem_mib"] = head_weights / 2**20 + row["infer_act_mib"]

    # Training step of the head: the shared encoder's output is computed first and held fixed.
    policy.train()
    batch = random_batch(spec, batch_size, device, with_actions=True)
    with torch.no_grad():
        fixed = policy.encode_observation(batch)
    policy.encode_observation = lambda _obs: fixed  # instance attribute shadows the method
    optimizer = torch.optim.AdamW(policy.parameters(), lr=1e-4)

    def step():
        loss, _ = policy.compute_loss(batch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    step()  # optimizer state allocated outside the measurement
    # Resident: the head's weights and the optimizer state (only parameters with gradients have
    # any); on top, what the step allocates (activations, gradients).
    optimizer_state = sum(t.numel() * t.element_size() for state in optimizer.state.values()
                          for t in state.values() if isinstance(t, torch.Tensor))
    row["train_mem_mib"] = (head_weights + optimizer_state + peak_memory_bytes(step, device)) / 2**20
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    t0 = time.perf_counter()
    for _ in range(train_steps):
        step()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    row["train_step_ms"] = 1e3 * (time.perf_counter() - t0) / train_steps
    row.update(paper_params_m=variant.paper_params_m, paper_latency_ms=variant.paper_latency_ms,
               paper_memory_mib=variant.paper_memory_mib)
    return row


def add_ratios(table: pd.DataFrame) -> pd.DataFrame:
    """Latency and memory relative to VITA with the same kind of features."""
    table = table.copy()
    for kind, ref_label in (("vector", "VITA MLP"), ("grid", "VITA grid transformer"), ("tokens", "VITA MLP")):
        ref = table[table.variant == ref_label]
        if ref.empty:
            continue
        rows = table.features == kind
        table.loc[rows, "head_latency_x_vita"] = table.loc[rows, "head_latency_ms"] / ref.head_latency_ms.iloc[0]
        table.loc[rows, "infer_mem_x_vita"] = table.loc[rows, "infer_mem_mib"] / ref.infer_mem_mib.iloc[0]
    return table


def run_bench(args) -> pd.DataFrame:
    from vita_bench.policies.runner import resolve_device

    device = resolve_device(args.device)
    spec = bench_spec(args)
    wanted = None if args.policies == "all" else {p.strip() for p in args.policies.split(",")}
    rows = []
    for variant in VARIANTS:
        if wanted is not None and variant.policy not in wanted:
            continue
        print(f"measuring {variant.label} ...", flush=True)
        rows.append(measure_variant(variant, spec, device, args.calls, args.train_steps, args.batch_size))
    if not rows:
        raise UsageError(f"no variant matches --policies {args.policies!r}; policies: vita, fm, dp, act")
    table = add_ratios(pd.DataFrame(rows))
    table.insert(0, "device", device_name(device))
    return table


def plot(table: pd.DataFrame, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for ax, col, label in ((axes[0], "head_latency_ms", "head latency (ms / chunk, batch 1)"),
                           (axes[1], "infer_mem_mib", "peak inference memory of the head (MiB)")):
        ax.barh(table.variant, table[col], color=["tab:green" if p == "vita" else "tab:gray" for p in table.policy])
        ax.set_xlabel(label)
        ax.invert_yaxis()
    fig.suptitle(f"vita-bench bench on {table.device.iloc[0]}")
    fig.tight_layout()
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    finally:
        plt.close(fig)


def cmd_bench(args) -> int:
    for out in (args.out, args.plot):  # refuse an unwritable output before minutes of measuring
        if out:
            check_writable(out)
    table = run_bench(args)
    cols = ["variant", "params_m", "cond_params_m", "latency_ms", "head_latency_ms", "head_latency_p90_ms",
            "infer_mem_mib", "infer_act_mib", "train_mem_mib", "train_step_ms", "head_latency_x_vita", "infer_mem_x_vita"]
    print(table[[c for c in cols if c in table]].to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    if args.out:
        write_table(table, args.out)
        print(f"wrote {args.out}")
    if args.plot:
        plot(table, args.plot)
        print(f"wrote {args.plot}")
    return 0
