"""The paper's efficiency table (Table 1 and its training-cost companion) as a library: typed
:class:`BenchOptions` in, a table out (``vita-bench bench`` in :mod:`vita_bench.cli.bench` parses
the flags and prints).

Every variant is built with the paper's sizes for the task's dimensions and measured in one run on
one device, at each asked precision and runtime: parameters (total and conditioning-only), latency per chunk at
batch size 1 (whole policy and head without the shared observation encoder), peak inference memory
of the head (the shared encoder excluded, as the paper does), the head's roofline, and in fp32 the
training-step memory and time.

Roofline of the head: ``head_mib_read`` is the weight bytes one chunk reads (every operator's
weight inputs, so a flow net's weights count once per Euler step; see
:func:`~vita_bench.evaluation.efficiency.weight_bytes_read`), ``bandwidth_gbs`` the device's
measured copy bandwidth (:func:`~vita_bench.evaluation.efficiency.copy_bandwidth`),
``roofline_ms`` their quotient (the least time a chunk can take if reading the weights once from
memory is the limit) and ``roofline_x`` the measured head latency over it. A small head is not
limited by streaming its weights from memory: where they fit in the last-level cache
(:func:`~vita_bench.evaluation.efficiency.last_level_cache_bytes`), or where ``dispatch_ms`` (its
``head_ops`` operator calls times the cost of one tiny operator,
:func:`~vita_bench.evaluation.efficiency.operator_seconds`) is the larger bound, ``roofline_x`` is
blank and ``roofline_note`` says which.

Ratios to VITA (``head_latency_x_vita``, ``infer_mem_x_vita``) compare with the VITA row of the
same kind of features, precision and compilation (a plugin with VITA's MLP head); without one in the
table they are blank and ``ratio_note`` says why. ``head_over_whole`` flags a head timed slower than
its whole policy (noise: a busy machine); :func:`table_notes` turns these into one line each.

On the CPU the batch-1 latencies and the bandwidth are measured with one intra-op thread (see
:mod:`vita_bench.evaluation.efficiency`); training steps use :func:`vita_bench.threads.compute_threads`.

``preset`` builds every variant from that preset of its policy's config instead of the
paper's sizes (``cpu``: the CPU presets; with a ``task`` their image recipe's camera size too). A
variant the preset cannot build (the grid variants take no spatial-softmax pooling) is skipped with
its reason; the ``preset`` column says which sizes a row measured.

``runtimes`` (:mod:`vita_bench.policies.runtimes`) measures the whole chunk and the head as
``compile`` or ``onnx`` graphs beside eager; the roofline ratio is then that runtime's head latency
over the roofline of the row's precision. A precision a runtime does not take is skipped with its
reason. At onnx int8 the graph is ONNX Runtime's int8, its convolutions calibrated on observations drawn
like the timed one (fresh weights have no task to observe), and the weight bytes are those of the
eager int8 form beside it: ``nn.Linear`` weights at one byte each, as the quantized graph holds
them (biases and norms at four), the same bytes as the eager int8 row's.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import pandas as pd
import torch
from torch.utils._pytree import tree_map

from vita_bench.errors import PluginError, UsageError
from vita_bench.evaluation.efficiency import (
    copy_bandwidth,
    count_parameters,
    device_name,
    last_level_cache_bytes,
    measure_efficiency,
    operator_seconds,
    peak_memory_bytes,
    resident_bytes,
)
from vita_bench.fileio import atomic_write
from vita_bench.outputs import FIGURE_METADATA
from vita_bench.policies.base import PolicySpec
from vita_bench.policies.config import PAPER_PRESET, build_config, canonical_preset
from vita_bench.policies.precision import DTYPES, check_precision
from vita_bench.policies.registry import discover, load_policy_class
from vita_bench.policies.runtimes import ExportError, check_runtime, inference_form
from vita_bench.progress import progress_bar
from vita_bench.runspec import PRECISIONS, RUNTIMES
from vita_bench.threads import compute_threads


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
BENCH_TASK = "bench"
"""The spec's task name when the sizes come from ``--image-size/--action-dim/--state-dim``."""
LATENCY_SECONDS = 3.0
"""Time budget of one latency figure: keeps the default bench to a few minutes on a small CPU."""


@dataclass(frozen=True)
class BenchOptions:
    """What to measure and how; checked on construction (a bad value is one :class:`UsageError` line)."""

    task: str | None = None
    """Take the dimensions and camera from this task; ``None``: ``action_dim``, ``state_dim``, ``image_size``."""
    action_dim: int = 21
    state_dim: int = 21
    image_size: tuple[int, int] = (240, 320)
    policies: tuple[str, ...] = ()
    """Policy names: built-ins give their Table 1 variants, any other registered policy one variant
    with its default config; empty: every built-in variant."""
    device: str = "auto"
    preset: str | None = None
    precisions: tuple[str, ...] = ("fp32",)
    runtimes: tuple[str, ...] = ("eager",)
    calls: int = 50
    """Timed calls per latency figure (at most :data:`LATENCY_SECONDS` of them)."""
    train_steps: int = 2
    batch_size: int = 32

    def __post_init__(self):
        counts = {"action_dim": self.action_dim, "state_dim": self.state_dim, "calls": self.calls,
                  "train_steps": self.train_steps, "batch_size": self.batch_size,
                  "image height": self.image_size[0], "image width": self.image_size[1]}
        bad = [f"{name} {value}" for name, value in counts.items() if value < 1]
        if bad:
            raise UsageError(f"bad bench sizes: {', '.join(bad)}; each must be >= 1")
        unknown = [p for p in self.precisions if p not in PRECISIONS]
        if unknown or not self.precisions:
            raise UsageError(f"bad precisions {self.precisions!r}; valid: {', '.join(PRECISIONS)}")
        if not self.runtimes:
            raise UsageError(f"no runtime given; valid: {', '.join(RUNTIMES)}")


def bench_spec(options: BenchOptions) -> PolicySpec:
    if options.task:
        from vita_bench.policies.runner import make_policy_spec

        return make_policy_spec(options.task, "image")
    h, w = options.image_size
    crop = (round(h * 0.9333), round(w * 0.9625)) if (h, w) == (240, 320) else (round(0.875 * h), round(0.875 * w))
    return PolicySpec(BENCH_TASK, "image", options.action_dim, options.state_dim, image_shape=(3, h, w),
                      crop_shape=crop)


def random_batch(spec: PolicySpec, batch_size: int, device: torch.device, with_actions: bool,
                 dtype: torch.dtype = torch.float32) -> dict:
    g = torch.Generator().manual_seed(0)
    batch = {"state": torch.randn(batch_size, spec.state_dim, generator=g).to(dtype),
             "image": torch.rand(batch_size, *spec.image_shape, generator=g).to(dtype)}
    if with_actions:
        batch["action"] = torch.randn(batch_size, spec.horizon, spec.action_dim, generator=g)
        batch["action_is_pad"] = torch.zeros(batch_size, spec.horizon, dtype=torch.bool)
    return {k: v.to(device) for k, v in batch.items()}


def build_variant(variant: Variant, spec: PolicySpec, device: torch.device, preset: str | None = None):
    """The variant's policy from ``preset`` of its config; a task's spec takes the config's camera size."""
    policy_class = load_policy_class(variant.policy)
    config = build_config(policy_class.config_class, preset, dict(variant.overrides))
    if spec.task != BENCH_TASK:
        from vita_bench.policies.runner import make_policy_spec

        spec = make_policy_spec(spec.task, "image", policy_class, config)
    else:
        spec = dataclasses.replace(spec, horizon=policy_class.horizon, n_action_steps=policy_class.n_action_steps)
    return policy_class(config, spec).to(device)


def measure_inference(variant: Variant, spec: PolicySpec, device: torch.device, precision: str,
                      calls: int, preset: str | None = None, runtime: str = "eager") -> dict:
    """One row's inference figures: parameters, latency, memory and the head's roofline."""
    policy, engine = inference_form(build_variant(variant, spec, device, preset), precision, runtime,
                                    allow_emulated=True)
    obs = random_batch(policy.spec, 1, device, with_actions=False, dtype=DTYPES[precision])
    eff = measure_efficiency(policy, obs, device, calls, warmup=3, max_seconds=LATENCY_SECONDS, engine=engine)
    bandwidth = copy_bandwidth(device)
    bound_ms = 1e3 * eff.head_bytes_read / bandwidth
    dispatch_ms = 1e3 * eff.head_ops * operator_seconds(device)
    cache = last_level_cache_bytes(device)
    roofline_x, roofline_note = eff.head_latency_ms_median / bound_ms, ""
    if cache is not None and eff.head_weight_bytes <= cache:  # read from cache, not memory: no memory bound
        roofline_note = (f"cache-resident: the head's {eff.head_weight_bytes / 2**20:.2f} MiB of weights fit in the "
                         f"{cache / 2**20:.0f} MiB last-level cache, so memory bandwidth does not bound it")
    elif dispatch_ms >= bound_ms:  # the head's operator calls, not its weights, set the pace
        roofline_note = (f"dispatch-bound: {eff.head_ops} operator calls take at least {dispatch_ms:.3f} ms, more "
                         f"than reading the weights ({bound_ms:.3f} ms)")
    if roofline_note:
        roofline_x = float("nan")
    return {"variant": variant.label, "policy": variant.policy, "preset": canonical_preset(preset) or PAPER_PRESET,
            "image": "x".join(map(str, policy.spec.image_shape[1:])), "precision": precision, "runtime": runtime,
            "features": variant.features, "params_m": eff.params_total / 1e6, "head_params_m": eff.params_head / 1e6,
            "cond_params_m": count_parameters(policy.conditioning_modules()) / 1e6,
            "latency_threads": eff.latency_threads, "latency_ms": eff.latency_ms_median,
            "latency_p90_ms": eff.latency_ms_p90, "head_latency_ms": eff.head_latency_ms_median,
            "head_latency_p90_ms": eff.head_latency_ms_p90, "infer_act_mib": eff.infer_activation_bytes / 2**20,
            "infer_mem_mib": eff.peak_infer_mem_bytes / 2**20, "head_mib_read": eff.head_bytes_read / 2**20,
            "bandwidth_gbs": bandwidth / 1e9, "roofline_ms": bound_ms, "head_ops": eff.head_ops,
            "dispatch_ms": dispatch_ms, "roofline_x": roofline_x, "roofline_note": roofline_note,
            "head_over_whole": eff.head_latency_ms_median > eff.latency_ms_median,
            "paper_params_m": variant.paper_params_m, "paper_latency_ms": variant.paper_latency_ms,
            "paper_memory_mib": variant.paper_memory_mib}


FEATURE_ROWS = 8
"""Observations the encoder runs on for a training-step figure: the head's cost does not depend on
the feature values, and encoding a whole batch of 240x320 images takes a CPU minutes."""


def measure_training(variant: Variant, spec: PolicySpec, device: torch.device, train_steps: int,
                     batch_size: int, preset: str | None = None) -> dict:
    """Peak memory and time of an fp32 training step of the head (the encoder's output held fixed)."""
    policy = build_variant(variant, spec, device, preset).train()
    head_weights = resident_bytes(policy) - resident_bytes(policy.encoder_modules())
    batch = random_batch(policy.spec, batch_size, device, with_actions=True)
    with torch.no_grad():  # the encoder's output for a few observations, tiled to the batch
        few = {k: v[:FEATURE_ROWS] for k, v in batch.items()}
        fixed = tree_map(lambda t: t.repeat_interleave(-(-batch_size // len(t)), 0)[:batch_size],
                         policy.encode_observation(few))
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
    train_mem = (head_weights + optimizer_state + peak_memory_bytes(step, device)) / 2**20
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    t0 = time.perf_counter()
    for _ in range(train_steps):
        step()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return {"train_mem_mib": train_mem, "train_step_ms": 1e3 * (time.perf_counter() - t0) / train_steps}


def selected_variants(policies: tuple[str, ...]) -> list[Variant]:
    """Built-in names give their Table 1 variants, other registered names one default variant; none: all built-ins."""
    if not policies:
        return list(VARIANTS)
    entries = discover()
    valid = sorted(n for n, e in entries.items() if e.error is None)
    out = []
    for name in dict.fromkeys(policies):
        if name not in valid:
            raise UsageError(f"unknown policy {name!r} in --policies; valid: all, {', '.join(valid)}")
        out += [v for v in VARIANTS if v.policy == name] or [Variant(name, name, (), "plugin")]
    return out


RATIO_REFERENCES = {"vector": "VITA MLP", "grid": "VITA grid transformer", "tokens": "VITA MLP", "plugin": "VITA MLP"}
"""The VITA row each kind of features is compared with (a plugin's head: VITA's MLP head)."""


def _runtime_label(runtime: str) -> str:
    return "" if runtime == "eager" else f" {runtime}"


def add_ratios(table: pd.DataFrame) -> pd.DataFrame:
    """Latency and memory relative to VITA with the same kind of features, precision and runtime;
    where the table has no such VITA row the ratios are blank and ``ratio_note`` says why."""
    table = table.copy()
    table["head_latency_x_vita"] = float("nan")
    table["infer_mem_x_vita"] = float("nan")
    table["ratio_note"] = ""
    for index, row in table.iterrows():
        ref_label = RATIO_REFERENCES[row.features]
        ref = table[(table.variant == ref_label) & (table.precision == row.precision)
                    & (table.runtime == row.runtime)]
        if ref.empty:
            table.loc[index, "ratio_note"] = (f"no {ref_label} row at {row.precision}{_runtime_label(row.runtime)} in this table "
                                              "(add vita to --policies)")
            continue
        table.loc[index, "head_latency_x_vita"] = row.head_latency_ms / ref.head_latency_ms.iloc[0]
        table.loc[index, "infer_mem_x_vita"] = row.infer_mem_mib / ref.infer_mem_mib.iloc[0]
    return table


def table_notes(table: pd.DataFrame) -> list[str]:
    """One line per kind of blank or doubtful figure in a bench table: a head slower than its whole
    policy (``head_over_whole``: the machine was busy, a latency is noise), blank ratios and rooflines."""
    def name(row) -> str:
        return f"{row.variant} {row.precision}{_runtime_label(row.runtime)}"

    notes = []
    slow = table[table.head_over_whole]
    if not slow.empty:
        pairs = ", ".join(f"{name(r)} ({r.head_latency_ms:.3f} > {r.latency_ms:.3f} ms)" for r in slow.itertuples())
        notes.append(f"warning: head latency above the whole policy's for {pairs}: the two timings are noise (a busy "
                     "machine, or a head too small to time); rerun with fewer processes running (column head_over_whole)")
    for column, note in (("head_latency_x_vita", "ratio_note"), ("roofline_x", "roofline_note")):
        for r in table[table[note] != ""].itertuples():
            notes.append(f"{column} blank for {name(r)}: {getattr(r, note)}")
    return notes


def measure_row(options: BenchOptions, variant: Variant, spec: PolicySpec, device: torch.device, precision: str,
                preset: str | None, runtime: str = "eager") -> dict:
    """One row: inference figures, and in fp32 eager the training step's too."""
    try:
        row = measure_inference(variant, spec, device, precision, options.calls, preset, runtime)
        if precision == "fp32" and runtime == "eager":
            with compute_threads(device):
                row.update(measure_training(variant, spec, device, options.train_steps, options.batch_size, preset))
        return row
    except (UsageError, PluginError):
        raise
    except Exception as exc:  # a plugin can fail in any way while it is built or trained
        raise PluginError(f"policy {variant.policy!r} raised in the bench ({variant.label}, {precision}, {runtime}): "
                          f"{type(exc).__name__}: {exc}") from exc


def run_bench(options: BenchOptions, say=print, progress: bool = True) -> pd.DataFrame:
    """Every selected variant measured at every precision and runtime: one row each."""
    from vita_bench.policies.runner import resolve_device

    device = resolve_device(options.device)
    for precision in options.precisions:
        check_precision(precision, device, allow_emulated=True)
    for runtime in options.runtimes:  # unknown, not installed or not for this device: refused before measuring
        check_runtime(runtime, device)
    combos, unfit = [], []
    for precision in options.precisions:
        for runtime in options.runtimes:
            try:
                check_runtime(runtime, device, precision)
                combos.append((precision, runtime))
            except UsageError as exc:
                unfit.append(f"skipped {precision} with --runtime {runtime}: {str(exc).split('; ')[0]}")
    if not combos:
        raise UsageError(unfit[0])
    spec = bench_spec(options)
    variants = selected_variants(options.policies)
    jobs = [(v, p, r) for v in variants for p, r in combos]
    preset = canonical_preset(options.preset)
    for variant in variants:  # a preset a policy does not have is refused before any measuring
        build_config(load_policy_class(variant.policy).config_class, preset, dict(variant.overrides))
    rows, skipped = [], {}
    with progress_bar(total=len(jobs), desc="bench", unit="row", disable=not progress) as bar:
        for variant, precision, runtime in jobs:
            bar.set_postfix_str(f"{variant.label} {precision} {runtime}")
            if variant.label not in skipped:
                try:
                    rows.append(measure_row(options, variant, spec, device, precision, preset, runtime))
                except ExportError as exc:  # this runtime's row only; the variant's other rows are measured
                    unfit.append(f"skipped {variant.label} {precision} with --runtime {runtime}: {exc}")
                except UsageError as exc:
                    if preset is None:
                        raise
                    skipped[variant.label] = str(exc)  # e.g. a grid variant under a spatial-softmax preset
            bar.update()
    for label, reason in skipped.items():
        say(f"skipped {label}: it cannot be built with --preset {preset} ({reason})")
    for line in unfit:
        say(line)
    if not rows and unfit:
        raise UsageError(unfit[-1])
    if not rows:
        raise UsageError(f"no variant in --policies {','.join(options.policies) or 'all'} can be built with "
                         f"--preset {preset}")
    table = add_ratios(pd.DataFrame(rows))
    table.insert(0, "device", device_name(device))
    # what the sizes came from: a task, or the --image-size/--action-dim/--state-dim given
    table.insert(0, "task", spec.task if spec.task != BENCH_TASK else
                 f"image {spec.image_shape[1]}x{spec.image_shape[2]}, action {spec.action_dim}, state {spec.state_dim}")
    return table


def plot(table: pd.DataFrame, path: str) -> None:
    """A latency / memory bar chart of a bench table, written atomically as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    labels = table.variant + " " + table.precision + table.runtime.map(lambda r: "" if r == "eager" else f" {r}")
    for ax, col, label in ((axes[0], "head_latency_ms", "head latency (ms / chunk, batch 1)"),
                           (axes[1], "infer_mem_mib", "peak inference memory of the head (MiB)")):
        ax.barh(labels, table[col], color=["tab:green" if p == "vita" else "tab:gray" for p in table.policy])
        ax.set_xlabel(label)
        ax.invert_yaxis()
    fig.suptitle(f"vita-bench bench: {table.task.iloc[0]} on {table.device.iloc[0]} (batch 1)")
    fig.tight_layout()
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png", metadata=FIGURE_METADATA["png"]))
    finally:
        plt.close(fig)
