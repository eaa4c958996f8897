"""The documentation a newcomer reads stays true to the tree: a short README, every module placed in
docs/architecture.md, every page the README links to present, and no tracker references."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README_MAX_LINES = 300
PACKAGE_FOLDERS = ("memoguard", "sim", "viz", "models")


def _tracked(*patterns: str) -> list[str]:
    try:
        out = subprocess.run(["git", "ls-files", *patterns], cwd=ROOT, capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return out.stdout.split()


def test_the_readme_is_short():
    assert len((ROOT / "README.md").read_text().splitlines()) <= README_MAX_LINES


def test_every_module_has_a_line_in_the_architecture_page():
    page = (ROOT / "docs" / "architecture.md").read_text()
    modules = [p for folder in PACKAGE_FOLDERS for p in sorted((ROOT / folder).rglob("*.py"))]
    missing = [p.relative_to(ROOT).as_posix() for p in modules if f"`{p.relative_to(ROOT).as_posix()}`" not in page]
    assert missing == []


def test_every_local_link_of_the_readme_and_docs_resolves():
    broken = []
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if not target.startswith(("http://", "https://")) and not (page.parent / target).exists():
                broken.append(f"{page.relative_to(ROOT)} → {target}")
    assert broken == []


def test_no_tracker_references_outside_the_changelog():
    pattern = re.compile(r"issue #?\d+", re.IGNORECASE)
    hits = [f"{name}:{n}" for name in _tracked("*.py", "*.md", "*.toml") if name != "CHANGELOG.md"
            for n, line in enumerate((ROOT / name).read_text(errors="replace").splitlines(), 1) if pattern.search(line)]
    assert hits == []
