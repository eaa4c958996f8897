"""The package's modules and what each imports, read from the source (no module is executed).

The folders that make up the `memoguard` namespace are read from pyproject.toml's package-dir, so the
tests follow the packaging: a module's name is the one it is installed under. Every import statement
counts — top-level, function-local, TYPE_CHECKING-guarded — and literal importlib.import_module /
__import__ calls.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def package_dirs() -> dict[str, Path]:
    """Top-level package name → its folder, as pyproject.toml maps them."""
    table = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    return {name: ROOT / folder for name, folder in table.items()}


def module_name(path: Path) -> str:
    """The installed name of the source file `path` (sim/worlds/world.py is memoguard.sim.worlds.world)."""
    for package, folder in package_dirs().items():
        if path.is_relative_to(folder):
            parts = path.relative_to(folder).with_suffix("").parts
            return ".".join((package, *(parts[:-1] if parts[-1] == "__init__" else parts)))
    raise ValueError(f"{path} is in none of the package's folders")


def package_modules() -> dict[str, Path]:
    """Every module of the package: installed name → source file."""
    out: dict[str, Path] = {}
    for package, folder in package_dirs().items():
        for path in folder.rglob("*.py"):
            out[module_name(path)] = path
    return dict(sorted(out.items()))


def import_statements(module: str, source: str, is_package: bool = False) -> list[tuple[str, tuple[str, ...]]]:
    """Each import in `source` (the text of `module`) as (absolute module, names taken from it): `import a.b`
    is ("a.b", ()), `from a import b, c` is ("a", ("b", "c")); relative imports are resolved."""
    out: list[tuple[str, tuple[str, ...]]] = []
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.extend((alias.name, ()) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            out.append((target, tuple(alias.name for alias in node.names if alias.name != "*")))
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
            if name in ("import_module", "__import__"):
                out.append((node.args[0].value, ()))
    return out


def imported_modules(module: str, source: str, is_package: bool = False) -> set[str]:
    """Absolute names of every module `source` imports; for `from X import y` both X and X.y, since y
    may be a submodule."""
    out: set[str] = set()
    for target, names in import_statements(module, source, is_package):
        out.add(target)
        out.update(f"{target}.{name}" for name in names)
    return out


def imports_of(name: str, path: Path) -> set[str]:
    return imported_modules(name, path.read_text(), path.name == "__init__.py")


def _owner(name: str, modules: dict[str, Path]) -> str:
    """The package module `name` is or lies in (memoguard.memory.MemoryBank → memoguard.memory); "" if none."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Module → the package modules it imports. `from X import y` is an edge to X.y when that is a module,
    else to X (a name defined in X)."""
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        targets = set()
        for target, names in import_statements(name, path.read_text(), path.name == "__init__.py"):
            submodules = {f"{target}.{n}" for n in names} & modules.keys()
            targets |= submodules
            if not names or len(submodules) < len(names):
                targets.add(_owner(target, modules))
        graph[name] = targets - {name, ""}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The modules of each import cycle: every strongly connected component of more than one module
    (Tarjan), sorted, the components in order of their first module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(components)


def describe_cycle(graph: dict[str, set[str]], component: list[str]) -> str:
    """One line per import inside the cycle `component`: what to cut to break it."""
    members = set(component)
    edges = [f"    {v} -> {w}" for v in component for w in sorted(graph[v] & members)]
    return "\n".join([f"cycle of {len(component)} modules:", *edges])
