"""Policy discovery: built-ins keep their names; clashing and duplicate plugins are listed as broken."""

from __future__ import annotations

from importlib.metadata import EntryPoint
from types import SimpleNamespace

import pytest

from vita_bench.errors import PluginError
from vita_bench.policies import group, registry

BUILTINS = {
    "vita": "vita_bench.policies.vita:VITAPolicy",
    "fm": "vita_bench.policies.fm:FMPolicy",
}


def entry_point(name: str, value: str, dist: str) -> EntryPoint:
    ep = EntryPoint(name=name, value=value, group=registry.GROUP)
    return ep._for(SimpleNamespace(name=dist))  # what importlib.metadata does for an installed distribution


@pytest.fixture
def declare(monkeypatch):
    """Declare the given (name, value, distribution) triples, in order, to discovery and the card cache alike."""

    def set_entry_points(*triples):
        eps = [entry_point(*t) for t in triples]
        monkeypatch.setattr(group, "declared", lambda: eps)

    return set_entry_points


def test_a_plugin_cannot_replace_a_builtin(declare):
    # The plugin comes first in discovery order and sorts first by distribution: neither matters.
    declare(("vita", "evil_plugin_module:Policy", "aaa-evil-plugin"),
            *((name, target, "vita-bench") for name, target in BUILTINS.items()))
    entries = registry.discover()
    assert entries["vita"].error is None and entries["vita"].distribution == "vita-bench"
    assert entries["vita"].policy_class.__name__ == "VITAPolicy"
    clash = entries["vita@aaa-evil-plugin"]
    assert clash.error == "name clashes with the built-in policy 'vita'"
    assert clash.policy_class is None and clash.target == "evil_plugin_module:Policy"  # never imported
    assert registry.load_policy_class("vita").__name__ == "VITAPolicy"
    with pytest.raises(PluginError, match="name clashes with the built-in policy 'vita'"):
        registry.load_policy_class("vita@aaa-evil-plugin")


def test_builtin_distribution_name_is_compared_normalized(declare):
    declare(("vita", BUILTINS["vita"], "Vita_Bench"), ("vita", "x:Y", "other"))
    entries = registry.discover()
    assert entries["vita"].error is None and entries["vita@other"].error.startswith("name clashes")


def test_plugins_with_new_names_load_and_a_duplicate_plugin_is_broken(declare):
    declare(("mine", BUILTINS["fm"], "my-policies"), ("mine", "y:Z", "their-policies"),
            ("vita", BUILTINS["vita"], "vita-bench"))
    entries = registry.discover()
    assert entries["mine"].error is None and entries["mine"].distribution == "my-policies"
    assert entries["mine@their-policies"].error == "duplicate name (also declared by my-policies)"
    assert list(entries) == sorted(entries)


def test_policies_command_lists_the_builtin_ok_and_the_clash_broken(declare, capsys):
    from vita_bench.cli import main

    declare(("vita", "evil_plugin_module:Policy", "evil-plugin"), ("vita", BUILTINS["vita"], "vita-bench"))
    assert main(["policies"]) == 0
    lines = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()}
    assert lines["vita"].split()[1] == "ok" and "(vita-bench)" in lines["vita"]
    assert "BROKEN" in lines["vita@evil-plugin"]
    assert "name clashes with the built-in policy 'vita'" in lines["vita@evil-plugin"]
