"""`vita-bench bench`'s flags (vita_bench.cli.bench) refuse counts and dimensions below 1 at parse time
(argparse exit 2); the library's BenchOptions refuses them too."""

from __future__ import annotations

import argparse

import pytest

from vita_bench.cli import bench
from vita_bench.cli.options import whole_number
from vita_bench.errors import UsageError


def parse(*argv):
    parser = argparse.ArgumentParser(prog="vita-bench bench")
    bench.add_arguments(parser)
    return parser.parse_args(list(argv))


@pytest.mark.parametrize("option", ["--calls", "--train-steps", "--batch-size", "--action-dim", "--state-dim"])
@pytest.mark.parametrize("value", ["0", "-3", "two", "1.5"])
def test_counts_and_dimensions_below_one_are_refused(option, value, capsys):
    with pytest.raises(SystemExit) as info:
        parse(option, value)
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    shown = repr(value) if value in ("two", "1.5") else value
    assert err == f"vita-bench bench: error: argument {option}: expected a whole number >= 1, got {shown}"


@pytest.mark.parametrize("value", ["0x64", "64x0", "-1x5", "64", "axb", "64x64x3"])
def test_bad_image_size_is_refused(value, capsys):
    with pytest.raises(SystemExit) as info:
        parse(f"--image-size={value}")  # "=": argparse would read a bare -1x5 as an option
    assert info.value.code == 2
    assert "argument --image-size: expected HxW" in capsys.readouterr().err


def test_good_values_parse():
    args = parse("--calls", "1", "--train-steps", "2", "--batch-size", "3", "--action-dim", "4", "--state-dim", "5",
                 "--image-size", "64X48")
    assert (args.calls, args.train_steps, args.batch_size, args.action_dim, args.state_dim) == (1, 2, 3, 4, 5)
    assert args.image_size == (64, 48)
    defaults = parse()
    assert (defaults.calls, defaults.train_steps, defaults.batch_size, defaults.image_size) == (50, 2, 32, (240, 320))
    assert defaults.precision == ("fp32",) and parse("--precision", "int8, fp32").precision == ("int8", "fp32")


@pytest.mark.parametrize("value", ["fp16", "", "fp32,int4"])
def test_bad_precision_is_refused(value, capsys):
    with pytest.raises(SystemExit) as info:
        parse("--precision", value)
    assert info.value.code == 2
    assert "expected precisions from fp32, bf16, int8" in capsys.readouterr().err


def test_whole_number_with_a_maximum():
    parse_pct = whole_number(0, 100)
    assert parse_pct("0") == 0 and parse_pct("100") == 100
    with pytest.raises(argparse.ArgumentTypeError, match="^expected a whole number from 0 to 100, got 101$"):
        parse_pct("101")


def test_bench_options_refuse_what_the_flags_refuse():
    from vita_bench.evaluation.bench import LATENCY_SECONDS, BenchOptions

    assert bench.LATENCY_SECONDS == LATENCY_SECONDS  # the budget the --calls help names
    with pytest.raises(UsageError, match="^bad bench sizes: calls 0, image width 0; each must be >= 1$"):
        BenchOptions(calls=0, image_size=(64, 0))
    with pytest.raises(UsageError, match="valid: fp32, bf16, int8"):
        BenchOptions(precisions=("fp16",))
    args = parse("--policies", "vita, act", "--precision", "int8", "--image-size", "32x48")
    options = bench.options_from_args(args)
    assert (options.policies, options.precisions, options.image_size) == (("vita", "act"), ("int8",), (32, 48))
    assert bench.options_from_args(parse()).policies == ()  # all: every built-in variant
