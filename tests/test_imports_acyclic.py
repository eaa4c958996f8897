"""The package's module import graph (core, sim, viz, models; function-local and TYPE_CHECKING imports
count) has no cycle: every module can be understood, and imported, after the modules it names."""

from __future__ import annotations

from import_graph import cycles, describe_cycle, import_graph, package_modules


def test_the_package_imports_without_cycles():
    graph = import_graph(package_modules())
    found = cycles(graph)
    assert not found, "import cycles remain:\n" + "\n".join(describe_cycle(graph, c) for c in found)


def test_the_cycle_finder_sees_cycles_of_every_length_and_names_their_imports():
    graph = {"a": {"b"}, "b": {"a", "c"}, "c": {"d"}, "d": {"e"}, "e": {"c"}, "f": {"a"}, "g": set()}
    assert cycles(graph) == [["a", "b"], ["c", "d", "e"]]
    assert describe_cycle(graph, ["c", "d", "e"]) == "cycle of 3 modules:\n    c -> d\n    d -> e\n    e -> c"
    assert cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_the_graph_follows_function_local_and_type_checking_imports(tmp_path, monkeypatch):
    """An edge per module imported, wherever the import statement stands, to the module not the name."""
    sources = {
        "memoguard.alpha": "def f():\n    from memoguard.beta import thing\n",
        "memoguard.beta": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from memoguard import gamma\n",
        "memoguard.gamma": "import numpy\nfrom . import alpha\nfrom memoguard.beta import other\n",
    }
    modules = {}
    for name, text in sources.items():
        path = tmp_path / f"{name.rpartition('.')[2]}.py"
        path.write_text(text)
        modules[name] = path
    graph = import_graph(modules)
    assert graph == {"memoguard.alpha": {"memoguard.beta"}, "memoguard.beta": {"memoguard.gamma"},
                     "memoguard.gamma": {"memoguard.alpha", "memoguard.beta"}}
    assert cycles(graph) == [["memoguard.alpha", "memoguard.beta", "memoguard.gamma"]]
