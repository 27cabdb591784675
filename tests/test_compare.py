"""`vita-bench compare A B` (vita_bench.cli.compare, vita_bench.leaderboard.compare) and its statistics
(vita_bench.significance): exact tests on rows with known outcomes, the test across seeds, the
episodes that would separate two rates, and one error line for an unknown or ambiguous selector."""

import math
import re

import pytest
from helpers.cli import one_error_line
from helpers.results_rows import result_row, write_store

from vita_bench.cli import main
from vita_bench.errors import UsageError
from vita_bench.leaderboard.compare import compare, select_side
from vita_bench.leaderboard.results import read_results
from vita_bench.significance import BARNARD_MAX_EPISODES, episodes_test, episodes_to_separate, seeds_test


def test_45_of_50_against_10_of_50_differs_and_10_against_11_does_not():
    far, near = episodes_test(45, 50, 10, 50), episodes_test(10, 50, 11, 50)
    assert far.p_value < 1e-6 and near.p_value > 0.5
    assert far.method.startswith("Barnard's exact test") and near.method.startswith("Barnard's exact test")


def test_fisher_beyond_barnards_size_and_says_so():
    n = BARNARD_MAX_EPISODES + 1
    result = episodes_test(20, n, 60, n)
    assert result.method.startswith("Fisher's exact test") and f"up to {BARNARD_MAX_EPISODES}" in result.method
    assert result.p_value < 1e-5


def test_episodes_to_separate_is_the_two_proportion_formula():
    # by hand: p = 0.21; (1.959964 sqrt(2 * 0.21 * 0.79) + 0.841621 sqrt(0.2 * 0.8 + 0.22 * 0.78))^2 / 0.02^2
    by_hand = (1.959964 * math.sqrt(0.3318) + 0.841621 * math.sqrt(0.3316)) ** 2 / 0.02**2
    assert by_hand == pytest.approx(6509.5, abs=0.5)
    assert episodes_to_separate(0.2, 0.22) == math.ceil(by_hand) == 6510
    assert episodes_to_separate(0.9, 0.2) == 7  # a large gap needs few
    assert episodes_to_separate(0.0, 0.0) is None  # equal rates: no number does


def test_the_seed_test_is_an_exact_permutation_test():
    separated = seeds_test([0.1, 0.2, 0.3], [0.5, 0.6, 0.7])
    assert separated.p_value == pytest.approx(0.1) and "20 relabellings" in separated.method  # 2 of 20
    assert seeds_test([0.0] * 3, [0.0] * 3).p_value == 1.0
    assert seeds_test([0.1], [0.2, 0.3]) is None


@pytest.fixture
def store(tmp_path):
    rows = [result_row("aaaa0001", 45, config_id="cfa00000", policy="vita"),
            result_row("bbbb0001", 10, config_id="cfb00000", policy="fm")]
    # three seeds of PushT/dp and of PushT/act, 0/10 and 1/10 a seed
    rows += [result_row(f"dddd000{s}", 0, 10, config_id="cfd00000", policy="dp", seed=s) for s in range(3)]
    rows += [result_row(f"eeee000{s}", 1, 10, config_id="cfe00000", policy="act", seed=s) for s in range(3)]
    # PushT/vita again, with another budget: "PushT/vita" is then ambiguous
    rows.append(result_row("aaaa0002", 12, config_id="cfa11111", steps=600))
    return write_store(tmp_path / "results.csv", rows)


def test_compare_two_rows_by_run_id(store, capsys):
    assert main(["compare", "aaaa0001", "bbbb", "--results", str(store)]) == 0
    out = capsys.readouterr().out
    assert "45/50 = 90.0%" in out and "10/50 = 20.0%" in out and "difference A - B: +70.0 points" in out
    p = float(re.search(r"episodes: p = (\S+), Barnard's exact test", out).group(1))
    assert p < 1e-6
    assert "seeds: no test across seeds" in out
    assert "these episodes already do" in out


def test_compare_two_configurations_over_their_seeds(store, capsys):
    assert main(["compare", "PushT/act", "cfd0", "--results", str(store)]) == 0
    out = capsys.readouterr().out
    assert "3/30 = 10.0%" in out and "0/30 = 0.0%" in out
    assert "seeds: p = 0.1, exact permutation test of the seed means, 3 vs 3 seeds" in out
    needed = episodes_to_separate(0.1, 0.0)
    assert f"about {needed} episodes per side" in out and f"{needed - 30} more on A" in out


def test_selectors_name_one_configuration_or_say_why_not(store, capsys):
    results = read_results(store)
    assert len(select_side(results, "cfa1").rows) == 1
    with pytest.raises(UsageError, match="ambiguous: it matches 2 configurations"):
        select_side(results, "PushT/vita")
    assert main(["compare", "PushT/vita", "PushT/fm", "--results", str(store)]) == 2
    line = one_error_line(capsys)
    assert "cfa00000@p0000000" in line and "cfa11111@p0000000" in line
    assert main(["compare", "PushT/nope", "PushT/fm", "--results", str(store)]) == 2
    assert "valid: PushT/act, PushT/dp, PushT/fm, PushT/vita" in one_error_line(capsys)
    assert main(["compare", "zz", "PushT/fm", "--results", str(store)]) == 2
    assert "bad selector 'zz'; valid: TASK/POLICY" in one_error_line(capsys)
    assert main(["compare", "ffff", "PushT/fm", "--results", str(store)]) == 2
    assert "no config_id, run_id or row_id starts with 'ffff'" in one_error_line(capsys)
    with pytest.raises(UsageError, match="name the same rows"):
        compare(results, "PushT/fm", "bbbb0001")
