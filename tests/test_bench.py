"""`vita-bench bench` end to end on tiny sizes: every variant of Table 1 builds, runs and is measured."""

import dataclasses

import pandas as pd
import pytest
from helpers.cli import one_error_line
from helpers.plug_policy import Plug
from torch import nn

from vita_bench.cli import main
from vita_bench.evaluation import bench, efficiency
from vita_bench.policies import Policy
from vita_bench.policies.registry import PolicyEntry

TINY = {
    "vita": (("latent_dim", "32"), ("flow_layers", "1"), ("decoder_blocks", "1"), ("time_sinusoid_dim", "16"),
             ("flow_heads", "4")),
    "fm": (("hidden_dim", "32"), ("num_layers", "1"), ("num_heads", "4"), ("time_sinusoid_dim", "16"),
           ("unet_down_dims", "16,32,64"), ("unet_step_embed_dim", "16")),
    "dp": (("down_dims", "16,32,64"), ("step_embed_dim", "16")),
    "act": (("dim_model", "32"), ("n_heads", "4"), ("dim_feedforward", "64"), ("n_encoder_layers", "1"),
            ("n_vae_encoder_layers", "1")),
}


@pytest.fixture(autouse=True)
def small_copy_buffer(monkeypatch):
    """The bandwidth figure from a 4 MiB copy: a test checks the columns, not the machine."""
    monkeypatch.setattr(efficiency, "COPY_BUFFER_BYTES", 4 * 2**20)
    efficiency.copy_bandwidth.cache_clear()
    yield
    efficiency.copy_bandwidth.cache_clear()


def test_bench_runs_every_variant_on_tiny_sizes(tmp_path, monkeypatch, capsys):
    tiny = tuple(dataclasses.replace(v, overrides=v.overrides + TINY[v.policy]) for v in bench.VARIANTS)
    monkeypatch.setattr(bench, "VARIANTS", tiny)
    out = tmp_path / "bench.csv"
    assert main(["bench", "--image-size", "64x64", "--action-dim", "3", "--state-dim", "4", "--calls", "2",
                 "--train-steps", "1", "--batch-size", "2", "--device", "cpu", "--out", str(out)]) == 0
    table = pd.read_csv(out)
    assert table.variant.tolist() == [v.label for v in bench.VARIANTS]
    assert (table.params_m > table.head_params_m).all() and (table.head_latency_ms > 0).all()
    assert (table.train_step_ms > 0).all() and (table.infer_mem_mib > 0).all()
    assert (table[table.policy == "vita"].cond_params_m == 0).all()
    assert (table[table.policy != "vita"].cond_params_m > 0).all()
    assert table.loc[table.variant == "VITA MLP", "head_latency_x_vita"].iloc[0] == 1.0
    assert (table.latency_threads == 1).all() and (table.precision == "fp32").all()
    assert (table.task == "image 64x64, action 3, state 4").all()  # what the sizes came from
    assert (table.roofline_ms > 0).all() and (table.head_mib_read > 0).all() and (table.head_ops > 0).all()
    # tiny heads fit in the cache or are dispatch-bound: no roofline ratio, and the note says why
    bound = table.roofline_x.notna()
    assert (table.roofline_x[bound] > 0).all() and table.roofline_note[bound].isna().all()
    assert table.roofline_note[~bound].str.match("cache-resident|dispatch-bound").all()
    # VITA's flow net is read once per Euler step: more bytes read per chunk than its head holds.
    vita = table[table.variant == "VITA MLP"].iloc[0]
    assert vita.head_mib_read > vita.infer_mem_mib - vita.infer_act_mib
    assert "FM U-Net+FiLM" in capsys.readouterr().out


def test_bench_takes_any_registered_policy_and_rows_per_precision(tmp_path, monkeypatch):
    entries = {"plug": PolicyEntry("plug", "tests:Plug", "test-plugin", Plug)}
    monkeypatch.setattr(bench, "discover", lambda: entries)
    monkeypatch.setattr(bench, "load_policy_class", lambda name: entries[name].policy_class)
    out = tmp_path / "bench.csv"
    assert main(["bench", "--policies", "plug", "--precision", "fp32,bf16,int8", "--image-size", "8x8", "--action-dim", "3",
                 "--state-dim", "4",
                 "--calls", "2", "--train-steps", "1", "--batch-size", "2", "--device", "cpu", "--out", str(out)]) == 0
    table = pd.read_csv(out)
    assert table.precision.tolist() == ["fp32", "bf16", "int8"] and (table.variant == "plug").all()
    fp32, bf16, int8 = (table.iloc[k] for k in range(3))
    assert fp32.train_step_ms > 0 and pd.isna(int8.train_step_ms)  # training is measured in fp32 only
    weights = (4 * 64 + 64 + 64 * 16 * 3 + 16 * 3)
    assert fp32.head_mib_read * 2**20 == pytest.approx(4 * weights)
    assert bf16.head_mib_read * 2**20 == pytest.approx(2 * weights)
    assert int8.head_mib_read < bf16.head_mib_read
    assert main(["bench", "--policies", "nope", "--device", "cpu"]) == 2


def test_bench_preset_builds_the_cpu_recipe_at_the_tasks_cpu_camera(tmp_path, capsys):
    out = tmp_path / "bench.csv"
    assert main(["bench", "--task", "CloseBox", "--policies", "vita", "--preset", "cpu", "--calls", "2",
                 "--train-steps", "1", "--batch-size", "2", "--device", "cpu", "--out", str(out)]) == 0
    table = pd.read_csv(out)
    # the grid variant refuses the recipe's spatial-softmax pooling: skipped with its reason, not fatal
    assert table.variant.tolist() == ["VITA MLP"] and (table.preset == "cpu").all() and (table.image == "64x64").all()
    assert "skipped VITA grid transformer" in capsys.readouterr().out
    paper = bench.build_variant(bench.VARIANTS[0], bench.bench_spec(bench.BenchOptions(task="CloseBox")), "cpu")
    assert table.params_m.iloc[0] * 1e6 < sum(p.numel() for p in paper.parameters()) / 10  # the small recipe
    assert main(["bench", "--task", "CloseBox", "--policies", "vita", "--preset", "nope", "--device", "cpu"]) == 2
    assert "valid presets: paper, cpu" in one_error_line(capsys)


class Wide(Plug):
    """A plugin whose head is three operators reading 16 MiB of weights: bound by its weights, not its calls."""

    name = "wide"

    def __init__(self, config, spec):
        Policy.__init__(self, config, spec)
        self.net = nn.Sequential(nn.Linear(spec.state_dim, 2048), nn.Linear(2048, 2048),
                                 nn.Linear(2048, spec.horizon * spec.action_dim))


def test_bench_flags_head_slower_than_whole_and_blanks_a_dispatch_bound_roofline(tmp_path, monkeypatch, capsys):
    """A plugin row: a head timed slower than its policy is flagged in a column and one warning line;
    a tiny head's roofline ratio is blank with its reason (cache-resident weights, or dispatch-bound
    where the cache size is unknown; not 38595x), a wide head keeps it; without a VITA row the
    ratios are blank and say why."""
    entries = {name: PolicyEntry(name, f"tests:{cls.__name__}", "test-plugin", cls) for name, cls in
               (("plug", Plug), ("wide", Wide))}
    monkeypatch.setattr(bench, "discover", lambda: entries)
    monkeypatch.setattr(bench, "load_policy_class", lambda name: entries[name].policy_class)
    measured = bench.measure_efficiency

    def busy_machine(policy, *args, **kwargs):  # the head's timing of "plug" lands above the whole policy's,
        eff = measured(policy, *args, **kwargs)  # that of "wide" below (as a quiet machine would time it)
        factor = 2.0 if policy.name == "plug" else 0.5
        return dataclasses.replace(eff, head_latency_ms_median=factor * eff.latency_ms_median)

    monkeypatch.setattr(bench, "measure_efficiency", busy_machine)
    monkeypatch.setattr(bench, "last_level_cache_bytes", lambda device: 2**20)  # "wide" does not fit, "plug" does
    monkeypatch.setattr(bench, "operator_seconds", lambda device: 1e-6)  # a quiet machine's operator call
    out = tmp_path / "bench.csv"
    assert main(["bench", "--policies", "plug,wide", "--state-dim", "4", "--action-dim", "3", "--image-size", "8x8",
                 "--calls", "5", "--train-steps", "1", "--batch-size", "2", "--device", "cpu", "--out", str(out)]) == 0
    printed = capsys.readouterr().out.splitlines()
    table = pd.read_csv(out).set_index("variant")
    assert table.loc["plug", "head_over_whole"] and not table.loc["wide", "head_over_whole"]
    warnings = [line for line in printed if line.startswith("warning: head latency above")]
    assert len(warnings) == 1 and "plug fp32" in warnings[0] and "wide" not in warnings[0]
    assert pd.isna(table.loc["plug", "roofline_x"]) and table.loc["plug", "roofline_note"].startswith("cache-resident")
    assert table.loc["wide", "roofline_x"] > 0 and pd.isna(table.loc["wide", "roofline_note"])
    assert table.head_latency_x_vita.isna().all()
    assert (table.ratio_note == "no VITA MLP row at fp32 in this table (add vita to --policies)").all()
    assert any(line.startswith("roofline_x blank for plug fp32: cache-resident") for line in printed)
    monkeypatch.setattr(bench, "last_level_cache_bytes", lambda device: None)  # unknown cache: the dispatch rule,
    monkeypatch.setattr(bench, "operator_seconds", lambda device: 1e-3)  # with operator calls slower than the weights
    assert main(["bench", "--policies", "plug", "--state-dim", "4", "--action-dim", "3", "--image-size", "8x8",
                 "--calls", "5", "--train-steps", "1", "--batch-size", "2", "--device", "cpu", "--out", str(out)]) == 0
    assert pd.read_csv(out).roofline_note[0].startswith("dispatch-bound")


def test_a_plugin_row_is_compared_with_vitas_mlp_head():
    row = {"precision": "fp32", "runtime": "eager", "infer_mem_mib": 2.0}
    table = pd.DataFrame([{**row, "variant": "VITA MLP", "features": "vector", "head_latency_ms": 0.5},
                          {**row, "variant": "plug", "features": "plugin", "head_latency_ms": 1.5},
                          {**row, "variant": "plug", "features": "plugin", "head_latency_ms": 1.0, "precision": "bf16"}])
    ratios = bench.add_ratios(table)
    assert ratios.head_latency_x_vita.tolist()[:2] == [1.0, 3.0] and pd.isna(ratios.head_latency_x_vita[2])
    assert ratios.ratio_note.tolist() == ["", "", "no VITA MLP row at bf16 in this table (add vita to --policies)"]
