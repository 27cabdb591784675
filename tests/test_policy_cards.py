"""The cached policy listing (vita_bench/policies/cards.py): reused while nothing changed, rebuilt
when a plugin's file, the installed set or the cache itself changes; `policies` and the run
commands' `--help` then start without torch."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from vita_bench.policies import cards

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = '''"""{summary}"""
from vita_bench.policies import Policy, PolicyConfig


class Config(PolicyConfig):
    presets = {{"tiny": {{}}}}


class CardPolicy(Policy):
    config_class = Config
'''


@pytest.fixture
def plugin_site(tmp_path, monkeypatch):
    """A plugin package on sys.path, declared by its own dist-info, and a private cache folder."""
    site = tmp_path / "site"
    (site / "card_plugin").mkdir(parents=True)
    (site / "card_plugin" / "__init__.py").write_text(PLUGIN.format(summary="First summary."))
    dist = site / "card_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: card-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[vita_bench.policies]\ncard = card_plugin:CardPolicy\n")
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    yield site
    sys.modules.pop("card_plugin", None)


def _loads(monkeypatch) -> list[str]:
    """Record each time the cards are built by loading the policies."""
    calls: list[str] = []
    real = cards._load_cards

    def counting():
        calls.append("load")
        return real()

    monkeypatch.setattr(cards, "_load_cards", counting)
    return calls


def test_cards_are_reused_until_a_plugin_file_changes(plugin_site, monkeypatch):
    loads = _loads(monkeypatch)
    first = cards.policy_cards()
    assert first["card"].summary == "First summary." and first["card"].presets == ("tiny",)
    assert first["vita"].error is None and "mlp" in first["vita"].variants
    assert cards.policy_cards() == first and loads == ["load"]

    init = plugin_site / "card_plugin" / "__init__.py"
    init.write_text(PLUGIN.format(summary="Second, longer summary."))
    os.utime(init, ns=(init.stat().st_atime_ns, init.stat().st_mtime_ns + 10**9))
    sys.modules.pop("card_plugin", None)
    assert cards.policy_cards()["card"].summary == "Second, longer summary." and len(loads) == 2


def test_a_new_plugin_and_a_corrupt_cache_rebuild_the_cards(plugin_site, monkeypatch):
    loads = _loads(monkeypatch)
    cards.policy_cards()
    dist = plugin_site / "other-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: other\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[vita_bench.policies]\nother = no_such_module:Policy\n")
    listed = cards.policy_cards()
    assert "No module named 'no_such_module'" in listed["other"].error and len(loads) == 2
    cards.cache_path().write_bytes(b"\xff{not json")
    assert cards.policy_cards() == listed and len(loads) == 3
    assert cards.policy_cards() == listed and len(loads) == 3  # rewritten, so reused again


PROBE = """
import contextlib, io, sys
from vita_bench.cli import main
with contextlib.redirect_stdout(io.StringIO()) as out:
    try:
        code = main(sys.argv[1:])
    except SystemExit as exc:  # --help exits through argparse
        code = exc.code
print(code, "vita" in out.getvalue(), "torch" in sys.modules)
"""


@pytest.mark.parametrize("argv", [["policies"], ["train", "--help"], ["eval", "--help"]])
def test_policies_and_run_help_start_without_torch_once_cached(argv, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "XDG_CACHE_HOME": str(tmp_path)}
    runs = [subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, cwd=ROOT,
                           env=env, timeout=300) for _ in range(2)]
    assert [r.returncode for r in runs] == [0, 0], runs[-1].stderr
    assert runs[0].stdout.split() == ["0", "True", "True"]  # the first call loads the policies
    assert runs[1].stdout.split() == ["0", "True", "False"]
