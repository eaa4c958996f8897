"""One registration idiom: a plug-in policy is found by name and gets the same bank check as a built-in;
unknown names fail with one line naming the kind and the choices."""

import subprocess
import sys

import pytest

from memoguard import policies
from memoguard.config import DEFAULT, PROFILES, SimConfig, profile_named
from memoguard.errors import MemoGuardError
from memoguard.fallback.planner import PlannerReasoner
from memoguard.fallback.registry import REASONERS, make_reasoner
from memoguard.policies import (POLICIES, Decision, Runtime, Top1Reuse, make_policy, memory_policies,
                                policy_names, register_policy, uses_memory)
from memoguard.registry import Registry
from memoguard.sim.scenarios.families import FAMILIES, family_of
from memoguard.vocabulary import DecisionSource


@pytest.fixture
def plugin():
    """A memory policy registered from outside the package, removed again afterwards."""

    @register_policy
    class RememberFirst(Top1Reuse):
        name = "plugin_remember_first"

    yield RememberFirst
    POLICIES._entries.pop(RememberFirst.name)


def runtime(retriever=None) -> Runtime:
    config = SimConfig()
    return Runtime(config, DEFAULT, PlannerReasoner(config), retriever)


def test_a_plugin_policy_is_found_by_name(plugin):
    assert POLICIES.get(plugin.name) is plugin and plugin.name in POLICIES
    assert policy_names(f"always_reasoning,{plugin.name}") == ("always_reasoning", plugin.name)
    assert uses_memory(plugin.name) and plugin.name in memory_policies()
    assert plugin.name in policies.MEMORY_POLICIES  # computed on access, not frozen at import


def test_a_plugin_policy_is_refused_without_a_bank_exactly_like_a_builtin(plugin):
    messages = {}
    for name in ("top1_reuse", plugin.name):
        with pytest.raises(MemoGuardError) as err:
            make_policy(name, runtime())
        messages[name] = str(err.value).replace(name, "P")
    assert messages["top1_reuse"] == messages[plugin.name]
    assert "needs a memory bank" in messages["top1_reuse"] and "--" not in messages["top1_reuse"]


def test_the_cli_bank_check_covers_plugins(plugin):
    from memoguard.viz.cli.options import needs_bank as _needs_bank
    for name in ("memo_guard", plugin.name):
        with pytest.raises(MemoGuardError, match="needs a memory bank: pass --memory BANK"):
            _needs_bank([name], None)
    _needs_bank([plugin.name], "bank.json")  # with a bank it passes
    _needs_bank(["always_reasoning"], None)  # a policy without memory needs none


def test_a_policy_without_memory_runs_without_a_bank():
    decision = make_policy("always_reasoning", runtime())
    assert not uses_memory("always_reasoning") and decision.name == "always_reasoning"


@pytest.mark.parametrize("lookup, kind, some_choice", [
    (lambda: make_policy("teleport", runtime()), "policy", "memo_guard"),
    (lambda: policy_names("teleport"), "policy", "top1_reuse"),
    (lambda: profile_named("fast"), "profile", "paper"),
    (lambda: make_reasoner("gpt", config=SimConfig()), "reasoner", "ollama"),
    (lambda: FAMILIES.get("Spiral"), "family", "Linear_Corridor"),
])
def test_unknown_names_fail_in_one_line_naming_the_kind_and_the_choices(lookup, kind, some_choice):
    with pytest.raises(MemoGuardError) as err:
        lookup()
    message = str(err.value)
    assert "\n" not in message and message.startswith(f"unknown {kind} ") and some_choice in message


def test_family_lookup_names_the_scenario_field():
    with pytest.raises(MemoGuardError, match=r"^map_class: unknown family 'Spiral'; choose from Linear_Corridor"):
        family_of("Spiral")


def test_registries_list_the_builtins():
    assert {"top1_reuse", "threshold_reuse", "always_reasoning", "memo_guard", "oracle"} <= set(POLICIES)
    assert list(REASONERS) == ["planner", "ollama"]
    assert list(PROFILES) == ["paper", "default"]
    assert set(FAMILIES) == {"Linear_Corridor", "Alternate_Path", "Long_Return_Cost"}


def test_registering_a_different_entry_under_a_taken_name_fails():
    reg: Registry[int] = Registry("widget")
    reg.register("a", 1)
    with pytest.raises(MemoGuardError, match="widget 'a' is registered twice"):
        reg.register("a", 2)


def test_a_lazy_entry_keeps_its_place_and_is_imported_at_its_first_lookup(tmp_path, monkeypatch):
    (tmp_path / "lazy_widget_probe.py").write_text("VALUE = 42\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    reg: Registry[int] = Registry("widget")
    reg.register("a", 1)
    reg.register_lazy("b", "lazy_widget_probe:VALUE")
    reg.register("c", 3)
    assert list(reg) == ["a", "b", "c"] and "b" in reg
    assert "lazy_widget_probe" not in sys.modules, "listing names imports nothing"
    assert reg.get("b") == 42 and "lazy_widget_probe" in sys.modules
    assert reg.values() == [1, 42, 3] and reg.items()[1] == ("b", 42)
    with pytest.raises(MemoGuardError, match="widget 'b' is registered twice"):
        reg.register("b", 7)
    monkeypatch.delitem(sys.modules, "lazy_widget_probe")


def test_memoguard_plus_is_registered_last_and_loaded_only_when_looked_up():
    """The policies module registers MemoGuard+ by reference (it builds on the policies): same names, same
    order as the built-ins were always listed in, and importing the policies does not import it."""
    probe = ("import sys\nfrom memoguard.policies import POLICIES\n"
             "before = 'memoguard.guard_plus' in sys.modules\nnames = list(POLICIES)\n"
             "cls = POLICIES.get('memo_guard_plus')\nprint(before, names, cls.__module__, cls.name)")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout.strip()
    assert out == ("False ['top1_reuse', 'threshold_reuse', 'topk_count_reuse', 'always_reasoning', 'memo_guard', "
                   "'oracle', 'inspect_alternate_viewpoint', 'follow_planner', 'memo_guard_plus'] "
                   "memoguard.guard_plus memo_guard_plus")


def test_policy_sources_are_the_vocabulary():
    from memoguard.sim.scenarios.scenario import load_scenario  # noqa: F401  (sim imports resolve)
    assert DecisionSource.FORCED_ABORT == "forced_abort" and isinstance(Decision, type)
