"""The layering rule, read from the source: the core (the repository folder memoguard/) is pure Python
+ numpy + networkx. It never imports mujoco or rerun, and never reaches up into memoguard.sim or
memoguard.viz. memoguard/__main__.py, the `python -m memoguard` shim onto the command line, is the one
exception. Every import statement counts, including function-local and TYPE_CHECKING-guarded ones."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parents[2] / "memoguard"
SHIM = CORE / "__main__.py"
FORBIDDEN_THIRD_PARTY = ("mujoco", "rerun")
FORBIDDEN_LAYERS = ("memoguard.sim", "memoguard.viz")


def _module_name(path: Path) -> str:
    parts = path.relative_to(CORE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _package(path: Path) -> str:
    name = _module_name(path)
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def imported_modules(path: Path, source: str | None = None) -> set[str]:
    """Absolute names of every module the core file `path` imports (relative imports resolved; for
    `from X import y` both X and X.y, since y may be a submodule), and literal
    importlib.import_module/__import__ calls. `source` stands in for the file's text."""
    tree = ast.parse(path.read_text() if source is None else source, filename=str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = _package(path).split(".")
                base = base[:len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.add(module)
            out.update(f"{module}.{alias.name}" for alias in node.names if alias.name != "*")
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
            if name in ("import_module", "__import__"):
                out.add(node.args[0].value)
    return out


def _violations(modules: set[str], forbidden: tuple[str, ...]) -> list[str]:
    return sorted(m for m in modules if any(m == f or m.startswith(f + ".") for f in forbidden))


CORE_FILES = sorted(p for p in CORE.rglob("*.py") if p != SHIM)


def test_the_core_is_where_the_rule_expects_it():
    assert (CORE / "__init__.py").is_file() and SHIM.is_file()
    names = {p.relative_to(CORE).as_posix() for p in CORE_FILES}
    assert {"contracts.py", "retrieval.py", "policies.py", "graph.py", "fallback/planner.py"} <= names
    assert not any(name.startswith(("sim/", "viz/")) for name in names), "sim/ and viz/ are not the core"
    assert _violations(imported_modules(SHIM), FORBIDDEN_LAYERS), "the shim is exempt because it reaches viz"


@pytest.mark.parametrize("path", CORE_FILES, ids=lambda p: p.relative_to(CORE).as_posix())
def test_core_modules_never_import_mujoco_or_rerun(path):
    assert _violations(imported_modules(path), FORBIDDEN_THIRD_PARTY) == []


@pytest.mark.parametrize("path", CORE_FILES, ids=lambda p: p.relative_to(CORE).as_posix())
def test_core_modules_never_import_sim_or_viz(path):
    assert _violations(imported_modules(path), FORBIDDEN_LAYERS) == []


def test_the_checker_sees_every_import_form():
    """The checker itself: each way of importing a forbidden module is caught (else the rule tests could
    pass on a file that breaks the rule)."""
    probe = CORE / "fallback" / "probe.py"  # relative imports resolve as from memoguard/fallback/ (not read)
    sources = {
        "import mujoco": "mujoco",
        "import rerun as rr": "rerun",
        "from rerun.chunk import RrdReader": "rerun.chunk",
        "def f():\n    import mujoco.viewer": "mujoco.viewer",
        "from memoguard.sim.scenarios import scenario": "memoguard.sim.scenarios",
        "from memoguard import viz": "memoguard.viz",
        "from .. import sim": "memoguard.sim",
        "from ..viz.cli import main": "memoguard.viz.cli",
        "import importlib\nimportlib.import_module('mujoco')": "mujoco",
        "if TYPE_CHECKING:\n    from memoguard.sim.scenarios.scenario import Scenario": "memoguard.sim.scenarios.scenario",
    }
    for source, expected in sources.items():
        modules = imported_modules(probe, source + "\n")
        assert expected in modules, (source, modules)
        assert _violations(modules, FORBIDDEN_THIRD_PARTY + FORBIDDEN_LAYERS), source
    modules = imported_modules(probe, "import numpy as np\nfrom . import base\nfrom memoguard.graph import TopoGraph\n"
                                      "from memoguard.simulation import x\nimport mujocoish\n")
    assert {"numpy", "memoguard.fallback", "memoguard.fallback.base", "memoguard.graph", "mujocoish"} <= modules
    assert _violations(modules, FORBIDDEN_THIRD_PARTY + FORBIDDEN_LAYERS) == []
