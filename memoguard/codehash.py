"""A fingerprint of Python code that survives moving it: what cached calibrations are keyed by.

A module's fingerprint is its syntax tree with import statements and docstrings removed, so a file
moved to another package (its imports rewritten) or re-documented keeps its fingerprint, while any
change to what the code does changes it. Modules are given by name and combined order-free.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
from pathlib import Path
from typing import Iterable


def _is_docstring(node: ast.stmt) -> bool:
    """A bare string statement: a docstring, or the attribute docstrings that follow constants."""
    return isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str)


def _strip(tree: ast.AST) -> ast.AST:
    """The tree without imports and bare strings (a body left empty gets a `pass`)."""
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list):
            kept = [s for s in body if not isinstance(s, (ast.Import, ast.ImportFrom)) and not _is_docstring(s)]
            node.body = kept or [ast.Pass()]
    return tree


def module_fingerprint(module: str) -> str:
    """sha256 of the module's code without imports and docstrings (any string statement)."""
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        raise ModuleNotFoundError(module)
    source = Path(spec.origin).read_text(encoding="utf-8")
    return hashlib.sha256(ast.dump(_strip(ast.parse(source))).encode()).hexdigest()


def code_fingerprint(modules: Iterable[str]) -> bytes:
    """One digest of several modules' fingerprints, independent of their names and order."""
    return "".join(sorted(module_fingerprint(m) for m in modules)).encode()
