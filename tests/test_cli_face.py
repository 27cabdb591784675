"""What a user sees first: --version, help with defaults and valid names, one-line refusals,
task names in any case, and `policies --show`."""

from __future__ import annotations

import argparse

import pytest
from helpers.cli import one_error_line

from vita_bench import __version__
from vita_bench.cli import HelpFormatter, build_parser, main, show_policy
from vita_bench.envs import TASKS
from vita_bench.pipeline import plan_run
from vita_bench.policies.act.configuration import ACTConfig
from vita_bench.policies.config import field_docs
from vita_bench.policies.registry import discover

VALID_POLICIES = "valid policies: " + ", ".join(n for n, e in discover().items() if e.error is None)


def subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"vita-bench {__version__}"


def test_top_level_help_is_for_users():
    text = build_parser().format_help()
    assert "typical use:" in text and "vita-bench eval --policy vita --task PushT" in text
    assert "calls the library" not in text  # the module's developer docstring stays out


def test_every_flag_of_every_command_shows_its_default():
    for name, sub in subparsers(build_parser()).items():
        formatter = HelpFormatter(name)
        for action in sub._actions:
            if action.required or isinstance(action, (argparse._HelpAction, argparse._StoreTrueAction)):
                continue
            text = formatter._get_help_string(action) % vars(action) if action.help else ""
            assert "default" in text, f"vita-bench {name} {'/'.join(action.option_strings)}: {text!r}"


def test_help_lists_valid_tasks_policies_presets_and_variants():
    commands = subparsers(build_parser())
    train = commands["train"].format_help()
    assert all(task in train for task in TASKS)
    assert "vita     variants: mlp, grid; presets: cpu" in train and "fm       variants: transformer" in train
    assert "dp       variants: -; presets: cpu" in commands["eval"].format_help()
    assert all(task in commands["demos"].format_help() for task in TASKS)


@pytest.mark.parametrize("args, valid", [
    (["--policy", "nope", "--task", "PushT"], VALID_POLICIES),
    (["--policy", "vita", "--task", "PushT", "--preset", "fast"], "valid presets: paper, cpu"),
    (["--policy", "vita", "--task", "PushT", "--set", "variant=big"], "valid values: mlp, grid"),
])
def test_unknown_names_are_refused_in_one_line_naming_the_valid_ones(args, valid, workdir, capsys):
    assert main(["train", *args, "--quiet"]) == 2
    assert valid in one_error_line(capsys)


def test_unknown_task_is_refused_in_one_line(workdir, capsys):
    assert main(["demos", "--task", "PushX"]) == 2
    assert "valid tasks: " in (line := one_error_line(capsys)) and "ThreadNeedle" in line


def test_task_names_are_case_insensitive_and_canonical(pusht_store_path):
    args = build_parser().parse_args(["train", "--policy", "vita", "--task", "threadneedle"])
    assert args.task == "ThreadNeedle"
    lower = plan_run("pusht", "vita", "state", "cpu", demos_path=pusht_store_path).spec
    canonical = plan_run("PushT", "vita", "state", "cpu", demos_path=pusht_store_path).spec
    assert lower.task == "PushT" and lower == canonical and lower.run_id == canonical.run_id


def test_policies_show_lists_variants_presets_and_documented_fields(capsys):
    assert main(["policies", "--show", "vita"]) == 0
    out = capsys.readouterr().out
    assert "chunks: 16 actions predicted, 8 executed" in out
    assert "variants (--set variant=NAME): mlp (default), grid" in out
    assert "cpu: vision_backbone=conv" in out and "latent_dim=128, flow_layers=2" in out
    assert "    lr: float = 0.0001\n        Peak learning rate" in out
    assert "ot_pairing: bool = True\n        Exact minibatch OT re-pairing (OT-CFM)" in out
    assert "presets (--preset NAME):\n    cpu:" in "\n".join(show_policy("dp"))
    assert main(["policies", "--show", "nope"]) == 2
    assert VALID_POLICIES in one_error_line(capsys)


def test_field_docs_inherit_unless_redefined():
    docs = field_docs(ACTConfig)
    assert docs["lr"].startswith("Peak learning rate")  # redefined without a docstring: the base's
    assert docs["ema"] == "LeRobot's ACT keeps no EMA weights."  # redefined with one: its own
    assert "presets" not in docs and "variants" not in docs  # class variables are no fields


def _all_parsers(parser: argparse.ArgumentParser):
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):
                yield from _all_parsers(sub)


def test_abbreviated_flags_are_refused_on_every_parser(capsys):
    """``--episode 5`` used to be taken for ``--episodes 5``; every parser has allow_abbrev off, and
    the error points to the subcommand's help, not the top-level one."""
    parsers = list(_all_parsers(build_parser()))
    assert len(parsers) > 10 and all(p.allow_abbrev is False for p in parsers)
    with pytest.raises(SystemExit) as exit_:
        main(["eval", "--policy", "vita", "--task", "PushT", "--episode", "5"])
    assert exit_.value.code == 2
    line = one_error_line(capsys)
    assert "unrecognized arguments: --episode 5" in line and "(see `vita-bench eval --help`)" in line


def test_rl_has_a_description_and_the_seed_default_of_every_command():
    rl, train = subparsers(build_parser())["rl"], subparsers(build_parser())["train"]
    assert rl.description and "Stable-Baselines3" in rl.description
    assert rl.get_default("seed") == train.get_default("seed") == 42


def test_the_default_observation_mode_is_said(pusht_store_path, capsys):
    """Without --obs the run is an image run: the first line says so and how to ask for state."""
    from types import SimpleNamespace

    from vita_bench.cli.context import OBS_DEFAULT_LINE, plan_from_args
    from vita_bench.pipeline import Execution
    from vita_bench.workspace import Workspace

    said = []
    args = SimpleNamespace(task="PushT", policy="vita", obs=None, preset="cpu", set=None, seed=42, steps=2,
                           batch_size=None, demo_episodes=None, demo_seed=0, demos_path=None)
    run = plan_from_args(args, Workspace(), Execution(say=said.append))
    assert run.spec.obs_mode == "image" and said[0] == OBS_DEFAULT_LINE
    assert "observation: image (the default" in OBS_DEFAULT_LINE and "--obs state" in OBS_DEFAULT_LINE
    said.clear()
    plan_from_args(SimpleNamespace(**{**vars(args), "obs": "image"}), Workspace(), Execution(say=said.append))
    assert OBS_DEFAULT_LINE not in said


def test_small_wording():
    from vita_bench.recipes import duration_text

    assert duration_text(60) == "1 minute" and duration_text(20) == "1 minute" and duration_text(150) == "2 minutes"


def test_an_sb3_assertion_stays_out_of_the_wrong_algorithm_line(tmp_path):
    from vita_bench.rl.sb3.safe_load import _not_a_model

    line = str(_not_a_model(tmp_path / "model.zip", "ddpg", AssertionError("len(net_arch) internal SB3 text")))
    assert "internal SB3" not in line and "do not build ddpg's policy" in line
