"""Config values: non-finite numbers (``--set lr=inf``, ``nan``) are refused before any work; a
diverging VITA (``lr=1e30``) stops with the same one-line non-finite-loss exit 3 as fm/dp/act (it
ended in torch.multinomial inside the OT pairing); and a Hypothesis property test: random ``--set``
strings either plan a run or are one UsageError, never another exception."""

from __future__ import annotations

import pytest
import torch
from helpers.cli import one_error_line, vita_state
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vita_bench.cli import main
from vita_bench.cli.options import parse_overrides
from vita_bench.errors import UsageError
from vita_bench.pipeline import plan_run
from vita_bench.policies.common.flow import ot_pair_indices
from vita_bench.policies.vita.configuration import VITAConfig


@pytest.mark.parametrize("value", ["inf", "-inf", "nan", "1e400", "Infinity"])
def test_non_finite_numbers_are_refused_before_any_work(workdir, pusht_store_path, value, capsys):
    assert main(["train", *vita_state(pusht_store_path, 2), "--set", f"lr={value}"]) == 2
    assert f"bad value '{value}' for lr: expected a finite number" in one_error_line(capsys)
    assert not (workdir / "runs").exists()
    with pytest.raises(UsageError, match="expected a finite number"):
        plan_run("PushT", "vita", "state", "cpu", {"betas": f"0.9,{value}"})


def test_a_config_built_in_python_refuses_non_finite_numbers_too():
    with pytest.raises(UsageError, match="bad value nan for fm_weight: expected a finite number"):
        VITAConfig(fm_weight=float("nan"))


def test_a_diverging_vita_is_the_clean_non_finite_loss_exit(workdir, pusht_store_path, capsys):
    assert main(["train", *vita_state(pusht_store_path, 6), "--eval-every", "0", "--set", "lr=1e30"]) == 3
    assert "produced a non-finite loss" in one_error_line(capsys)


def test_ot_pairing_of_non_finite_latents_keeps_the_pairs():
    z = torch.full((4, 3), float("nan"))
    i, j = ot_pair_indices(z, torch.zeros(4, 3))
    assert i.tolist() == j.tolist() == [0, 1, 2, 3]


FIELDS = ["lr", "latent_dim", "betas", "image_size", "variant", "ema", "eps", "conv_channels", "sigma", "nope", ""]
VALUES = st.one_of(
    st.text(max_size=12),
    st.sampled_from(["inf", "nan", "-1", "0", "1e30", "1e-400", "1,2", "(3,", "true", "none", "32x32", "9x", "grid"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10**6, 10**6).map(str),
)


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.one_of(st.sampled_from(FIELDS), st.text(max_size=8)), value=VALUES,
       sep=st.sampled_from(["=", "", "==", " = "]), policy=st.sampled_from(["vita", "fm", "dp", "act"]))
def test_random_set_strings_plan_a_run_or_are_one_usage_error(key, value, sep, policy):
    try:
        run = plan_run("PushT", policy, "state", "cpu", parse_overrides([f"{key}{sep}{value}"]))
    except UsageError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    for name, text in run.spec.overrides:  # what was accepted is part of the run's identity, and finite
        assert name and text not in ("inf", "nan", "-inf")
