"""The contract of every registered policy, plugins included: it builds on a tiny spec, returns
finite chunks of the declared shape, trains, survives a checkpoint round trip unchanged, and (for
the built-ins) still computes the saved reference outputs.

A failing reference check after a deliberate numerical change: regenerate the references with
``tests/make_policy_references.py`` and commit them with the change.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers.policy_contract import OBS_MODES, REFERENCES, actions, build, loss, observations, round_trip

from vita_bench.policies.registry import discover

ENTRIES = {name: entry for name, entry in discover().items() if entry.error is None}
CASES = [(name, obs_mode) for name in ENTRIES for obs_mode in OBS_MODES]
RTOL, ATOL = 1e-4, 1e-5
"""On one thread the outputs repeat bit for bit here; the slack covers other CPUs' rounding only."""


@pytest.fixture(scope="module")
def references():
    with np.load(REFERENCES) as saved:
        return {key: saved[key] for key in saved.files}


@pytest.mark.parametrize("name, obs_mode", CASES)
def test_policy_contract(name, obs_mode, tmp_path, references):
    runner = build(name, obs_mode)
    policy, spec = runner.policy, runner.spec
    acted = actions(runner)  # first, as the references were made: build, act, loss
    assert acted.shape == (2, spec.n_action_steps, spec.action_dim) and np.isfinite(acted).all()
    fresh = {f"{name}-{obs_mode}-actions": acted}
    learns = type(policy).learns_from_demos
    if learns:
        total, terms = loss(runner)
        assert total.dim() == 0 and torch.isfinite(total) and all(isinstance(v, float) for v in terms.values())
        fresh[f"{name}-{obs_mode}-loss"] = float(total.detach())

    assert spec.horizon == type(policy).horizon and spec.n_action_steps == type(policy).n_action_steps
    encoder = policy.encoder_modules()
    assert all(any(m is sub for sub in policy.modules()) for m in encoder)  # may be empty (no shared encoder)
    if learns and obs_mode == "state":  # image mode (a ResNet-18 a step) leaves these to the runner and test_<policy>.py
        total.backward()
        assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in policy.parameters())
        with torch.no_grad():
            chunk = policy.eval().predict_chunk(runner.observation(observations(obs_mode)))
        assert chunk.shape == (2, spec.horizon, spec.action_dim) and torch.isfinite(chunk).all()

    restored = round_trip(runner, name, tmp_path / f"{name}-{obs_mode}.pt")
    assert restored.policy.config == policy.config
    assert np.array_equal(actions(restored), acted)

    if not all(key in references for key in fresh):
        assert not ENTRIES[name].builtin, (
            f"no reference outputs for the built-in {name!r}: run tests/make_policy_references.py")
        return  # a plugin: the contract holds, there is nothing saved to compare with
    for key, value in fresh.items():
        np.testing.assert_allclose(value, references[key], rtol=RTOL, atol=ATOL, err_msg=key)


def test_reference_check_catches_a_change(references):
    """The tolerance is far below what a real change moves: one weight nudged by 1e-3 shows."""
    runner = build("vita", "state")
    with torch.no_grad():
        next(runner.policy.action_decoder.parameters()).view(-1)[0] += 1e-3
    with pytest.raises(AssertionError):
        np.testing.assert_allclose(actions(runner), references["vita-state-actions"], rtol=RTOL, atol=ATOL)
