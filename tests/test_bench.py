"""`vita-bench bench` end to end on tiny sizes: every variant of Table 1 builds, runs and is measured."""

import dataclasses

import pandas as pd

from vita_bench.cli import main
from vita_bench.evaluation import bench

TINY = {
    "vita": (("latent_dim", "32"), ("flow_layers", "1"), ("decoder_blocks", "1"), ("time_sinusoid_dim", "16"),
             ("flow_heads", "4")),
    "fm": (("hidden_dim", "32"), ("num_layers", "1"), ("num_heads", "4"), ("time_sinusoid_dim", "16"),
           ("unet_down_dims", "16,32,64"), ("unet_step_embed_dim", "16")),
    "dp": (("down_dims", "16,32,64"), ("step_embed_dim", "16")),
    "act": (("dim_model", "32"), ("n_heads", "4"), ("dim_feedforward", "64"), ("n_encoder_layers", "1"),
            ("n_vae_encoder_layers", "1")),
}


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
    vita = table[table.policy == "vita"]
    assert (vita.cond_params_m == 0).all()
    assert (table[table.policy != "vita"].cond_params_m > 0).all()
    assert table.loc[table.variant == "VITA MLP", "head_latency_x_vita"].iloc[0] == 1.0
    assert (table.latency_threads == 1).all()
    assert "FM U-Net+FiLM" in capsys.readouterr().out
