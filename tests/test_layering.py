"""The layering rule, read from the source: each room of the package imports only the rooms to its left
(core ← sim ← viz; inside sim: scenarios ← geometry ← physics ← worlds ← eval, with sim.progress shared),
and the heavy third-party stacks stay in one room each (mujoco and filterpy in sim.physics, rerun in viz).
The table below is the rule; docs/architecture.md prints the same table. Every import statement counts,
including function-local and TYPE_CHECKING-guarded ones."""

from __future__ import annotations

import pytest

from import_graph import ROOT, import_statements, package_modules

CORE = "memoguard"
PROGRESS = "memoguard.sim.progress"
SCENARIOS, GEOMETRY = "memoguard.sim.scenarios", "memoguard.sim.geometry"
PHYSICS, WORLDS, EVAL = "memoguard.sim.physics", "memoguard.sim.worlds", "memoguard.sim.eval"
SITES = "memoguard.sim.sites"
SIM, VIZ, MODELS, SHIM = "memoguard.sim", "memoguard.viz", "memoguard.models", "memoguard.__main__"

ROOMS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    # room: (the package's rooms it may import besides itself, the heavy third-party stacks it may import)
    CORE: ((), ()),
    MODELS: ((), ()),
    SIM: ((CORE,), ()),
    PROGRESS: ((CORE,), ()),
    SCENARIOS: ((CORE, PROGRESS), ()),
    GEOMETRY: ((CORE, PROGRESS, SCENARIOS), ()),
    PHYSICS: ((CORE, PROGRESS, SCENARIOS, GEOMETRY), ("mujoco", "filterpy")),
    SITES: ((CORE, PROGRESS, SCENARIOS, GEOMETRY, PHYSICS), ()),
    WORLDS: ((CORE, PROGRESS, SCENARIOS, GEOMETRY, PHYSICS), ()),
    EVAL: ((CORE, PROGRESS, SCENARIOS, GEOMETRY, PHYSICS, WORLDS), ()),
    VIZ: ((CORE, MODELS, SIM, PROGRESS, SCENARIOS, GEOMETRY, PHYSICS, SITES, WORLDS, EVAL), ("rerun",)),
    SHIM: ((CORE, VIZ), ()),
}
"""A module belongs to the room that is the longest prefix of its name (memoguard.sim.eval.bank: sim.eval;
memoguard.sim itself is the sim package's __init__). The shim is `python -m memoguard`, onto the CLI."""
HEAVY = ("mujoco", "filterpy", "rerun")


def room_of(name: str) -> str | None:
    """The room of a module or of a name inside one; None for a module outside the package."""
    rooms = [r for r in ROOMS if name == r or name.startswith(r + ".")]
    return max(rooms, key=len) if rooms else None


def violations(module: str, source: str, is_package: bool = False) -> list[str]:
    """Every import in `source`, the text of `module`, that the table forbids, one line each."""
    room = room_of(module)
    assert room is not None, f"{module} is in no room of the table"
    internal, heavy = ROOMS[room]
    found = set()
    for target, names in import_statements(module, source, is_package):
        for imported in [f"{target}.{n}" for n in names] or [target]:
            top = imported.partition(".")[0]
            if top in HEAVY and top not in heavy:
                owners = [r for r, (_, h) in ROOMS.items() if top in h]
                found.add(f"{module} imports {imported}: only {', '.join(owners)} may import {top}")
            other = room_of(imported)
            if other is None or other == room or other in internal or module.startswith(imported + "."):
                continue  # outside the package, its own room, allowed, or a package it sits in
            found.add(f"{module} imports {imported}: {room} may not import {other}")
    return sorted(found)


MODULES = package_modules()


def table_rows() -> list[str]:
    """The table as docs/architecture.md prints it, one Markdown row per room."""
    def cell(names):
        return ", ".join(f"`{n}`" for n in names) or "—"
    return [f"| `{room}` | {cell(internal)} | {cell(heavy)} |" for room, (internal, heavy) in ROOMS.items()]


def test_every_room_holds_modules_and_every_module_is_in_a_room():
    by_room = {room: [m for m in MODULES if room_of(m) == room] for room in ROOMS}
    assert all(by_room.values()), [room for room, modules in by_room.items() if not modules]
    assert None not in {room_of(m) for m in MODULES}
    assert by_room[SIM] == [SIM], "sim's root holds only its __init__ and progress; other modules go in a room"
    assert {"memoguard.contracts", "memoguard.policies", "memoguard.fallback.planner"} <= set(by_room[CORE])
    assert "memoguard.sim.worlds.world" in by_room[WORLDS] and "memoguard.viz.recording" in by_room[VIZ]


def test_architecture_page_prints_the_same_table():
    page = (ROOT / "docs" / "architecture.md").read_text()
    missing = [row for row in table_rows() if row not in page]
    assert not missing, "docs/architecture.md lacks the rows\n" + "\n".join(missing)


@pytest.mark.parametrize("module", MODULES)
def test_module_imports_only_what_its_room_may(module):
    path = MODULES[module]
    assert violations(module, path.read_text(), path.name == "__init__.py") == []


def test_the_checker_flags_planted_forbidden_imports():
    """The checker itself fails on a rule break (else the rule tests could pass on a broken layering)."""
    assert violations(f"{GEOMETRY}.layout", "import mujoco\n") == [
        f"{GEOMETRY}.layout imports mujoco: only {PHYSICS} may import mujoco"]
    assert violations(f"{EVAL}.bank", "from memoguard.viz import recording\n") == [
        f"{EVAL}.bank imports memoguard.viz.recording: {EVAL} may not import {VIZ}"]
    assert violations(f"{PHYSICS}.scene", "def f():\n    from memoguard.sim.worlds.world import World\n")
    assert violations(f"{WORLDS}.runner", "import filterpy.kalman\n")
    assert violations(f"{EVAL}.audit", "import rerun as rr\n")
    assert violations("memoguard.graph", "from .sim.scenarios import scenario\n")
    assert violations(f"{SCENARIOS}.traps", "from memoguard.sim import geometry\n")
    # allowed: a room to its left, its own room, the heavy stack of its own room, a package it sits in
    assert violations(f"{WORLDS}.runner", "from memoguard.sim.physics.scene import build_scene\n"
                                         "from memoguard.sim import progress\nfrom . import world\n") == []
    assert violations(f"{PHYSICS}.ekf", "import mujoco\nfrom filterpy.kalman import ExtendedKalmanFilter\n") == []
    assert violations(f"{VIZ}.recording", "import rerun\nfrom memoguard.sim.eval import audit\n") == []


def test_the_checker_sees_every_import_form():
    """Each way of importing a module is named (relative imports resolved as from memoguard/fallback/)."""
    probe = "memoguard.fallback.probe"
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
        assert violations(probe, source + "\n"), source
        named = {f"{t}.{n}" for t, names in import_statements(probe, source + "\n") for n in names}
        named |= {t for t, _ in import_statements(probe, source + "\n")}
        assert expected in named, (source, named)
    clean = ("import numpy as np\nfrom . import base\nfrom memoguard.graph import TopoGraph\n"
             "from memoguard.simulation import x\nimport mujocoish\n")
    assert violations(probe, clean) == []
    assert {t for t, _ in import_statements(probe, clean)} >= {"numpy", "memoguard.fallback", "memoguard.graph",
                                                               "mujocoish"}
