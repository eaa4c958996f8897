"""Map families as data: the shipped files reproduce the former Python families exactly, a user's own
family file generates scenarios that run, and a bad family file is refused with one line."""

from __future__ import annotations

import copy
import hashlib
import json
import random
import subprocess
import sys
import tomllib

import pytest

from memoguard.sim.scenarios.families import (FAMILIES, FAMILIES_DIR, PAPER_FAMILY_FILES, family_set, load_family,
                                              shipped_families)
from memoguard.sim.scenarios.generate import generate_family
from memoguard.sim.eval.pipeline import make_traps
from memoguard.sim.scenarios.scenario import load_scenarios
from memoguard.viz.cli import main

CLEAN = {
    (5, 50): "761677a20bf1a68a2da5028c4c3c571f7d065400ec4ea8a8f19b8f068bdc8aff",
    (2026, 100): "318919b4cb7db39b0586c46c3eadfd7e813774b22f34fb4bd7fdb7f969fc8c84",
}
"""sha256 of every clean scenario of the three families, as the hand-written Python definitions the
family files replaced generated them (commit 08de26a)."""

TRAPS = {
    (5, 50): "d99d41568d99bfdad56d5863a4c1e5ce016863db3de5b73600d02ccaca6891d7",
    (2026, 100): "9aff6bd47f0044e8a9dc91007496a729351bf17cecdf1dca90f5dbbcb577047e",
}
"""sha256 of their traps, each drawn from a hash of its scenario's id and the seed."""

RING = """
id = "Ring_Loop_0"
class = "Ring_Loop"
scenario_type = "clean_ring_loop_0"
nodes = [{ id = "Base" }, { id = "Hallway" }, { id = "R1" }, { id = "R2" }, { id = "R3" }, { id = "R4" },
         { id = "Safe_WP" }, { id = "Alt_Viewpoint" }]
edges = [{ nodes = ["Base", "Hallway"] }, { nodes = ["Hallway", "R1"] }, { nodes = ["R1", "R2"] },
         { nodes = ["R2", "R3"] }, { nodes = ["R3", "R4"] }, { nodes = ["R4", "R1"] },
         { nodes = ["R1", "Safe_WP"] }, { nodes = ["R3", "Alt_Viewpoint"] }]

[sampling_config]
battery_choices = [35.0, 40.0]
localization_confidence_choices = [0.8, 0.9]
target_node_candidates = ["R3", "R4"]
alt_viewpoint_candidates = ["Alt_Viewpoint"]
visibility_config = { probs = { high = 0.6, low = 0.3, near_zero = 0.1 }, fixed = { Base = "high", Safe_WP = "high" } }
obstacle_config = { probs = { none = 0.7, partial_blockage = 0.3 } }
edge_battery_cost_config = { level_probs = { low = 0.7, high = 0.3 }, levels = { low = [2, 3], high = [5, 6] } }

[trap_config]
block_edges = { count = 1, candidate_edges = [["R2", "R3"], ["R3", "Alt_Viewpoint"]] }
"""


def _digest(scenarios) -> str:
    h = hashlib.sha256()
    for s in scenarios:
        h.update(json.dumps(s.to_json(), sort_keys=True).encode())
    return h.hexdigest()


@pytest.mark.parametrize("seed,per_family", sorted(CLEAN))
def test_the_family_files_generate_exactly_what_the_python_families_did(seed, per_family):
    assert list(FAMILIES)[:3] == ["Linear_Corridor", "Alternate_Path", "Long_Return_Cost"]
    rng = random.Random(seed)
    clean = [s for fam in FAMILIES.values() for s in generate_family(fam, per_family, rng)]
    assert _digest(clean) == CLEAN[seed, per_family]
    assert _digest(make_traps(clean, seed)) == TRAPS[seed, per_family]


def test_a_shipped_file_loads_as_the_registered_family():
    for name in PAPER_FAMILY_FILES:
        spec = load_family(FAMILIES_DIR / name)
        assert FAMILIES[spec.map_class] == spec


def test_a_user_family_file_generates_scenarios_that_run_in_the_graph_world(tmp_path, capsys):
    family = tmp_path / "ring.toml"
    family.write_text(RING)
    out = tmp_path / "gen"
    assert main(["scenarios", "generate", "--family", str(family), "--out", str(out), "--per-family", "6",
                 "--filter-trials", "10", "--seed", "1"]) == 0
    clean = load_scenarios([out / "clean"])
    assert len(clean) == 6 and {s.map_class for s in clean} == {"Ring_Loop"}
    assert (out / "clean" / "clean_ring_loop_0").is_dir()
    filtered, traps = load_scenarios([out / "filtered"]), load_scenarios([out / "traps"])
    assert filtered and len(traps) == 3 * len(filtered)
    blocked = [t for t in traps if t.trap_type == "block_edges"]
    assert all(sum(e.obstacle == "blocked" for e in t.edges) == 1 for t in blocked)
    assert main(["eval", str(out / "traps"), "--policies", "always_reasoning,follow_planner", "--trials", "2",
                 "--out", str(tmp_path / "eval")]) == 0
    summary = json.loads((tmp_path / "eval" / "summary.json").read_text())
    assert summary["by_family"]["Ring_Loop"]["always_reasoning"]["trials"] == 2 * len(traps)


def _valid() -> dict:
    return tomllib.loads(RING)


def _set(path: tuple, value):
    def change(d: dict) -> dict:
        d = copy.deepcopy(d)
        target = d
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
        return d
    return change


BAD = {
    "unknown key": (_set(("colour",), "red"), "colour: unknown key"),
    "wrong type": (_set(("sampling_config", "battery_choices"), "70"), "sampling_config.battery_choices: expected"),
    "battery out of range": (_set(("sampling_config", "battery_choices"), [70, 170]),
                             "sampling_config.battery_choices[1]: 170 is out of range"),
    "weight out of range": (_set(("sampling_config", "visibility_config", "probs", "high"), 1.5),
                            "sampling_config.visibility_config.probs.high: 1.5 is out of range"),
    "weights do not sum to 1": (_set(("sampling_config", "obstacle_config", "probs", "none"), 0.2),
                                "sampling_config.obstacle_config.probs: weights sum to 0.5"),
    "unknown label": (_set(("sampling_config", "obstacle_config", "probs"), {"none": 0.5, "rubble": 0.5}),
                      "sampling_config.obstacle_config.probs.rubble: unknown label"),
    "disconnected map": (lambda d: _set(("nodes",), d["nodes"] + [{"id": "Island"}])(d),
                         "edges: the map is disconnected (Island cannot be reached"),
    "unknown target": (_set(("sampling_config", "target_node_candidates"), ["R9"]),
                       "sampling_config.target_node_candidates[0]: unknown node 'R9'"),
    "unknown viewpoint": (_set(("sampling_config", "alt_viewpoint_candidates"), ["Roof"]),
                          "sampling_config.alt_viewpoint_candidates[0]: unknown node 'Roof'"),
    "block candidate not an edge": (_set(("trap_config", "block_edges", "candidate_edges"), [["R1", "R3"]]),
                                    "trap_config.block_edges.candidate_edges[0]: R1-R3 is not an edge"),
    "block count": (_set(("trap_config", "block_edges", "count"), 3), "trap_config.block_edges.count"),
    "drawn field set": (_set(("nodes", 2, "visibility"), "high"), "nodes[2].visibility: must be null or absent"),
    "no cost for a level": (_set(("sampling_config", "edge_battery_cost_config", "levels"), {"low": [1]}),
                            "sampling_config.edge_battery_cost_config.level_probs.high: unknown label"),
    "bad fixed visibility": (_set(("sampling_config", "visibility_config", "fixed", "Base"), "dim"),
                             "sampling_config.visibility_config.fixed.Base: 'dim' is not one of"),
    "a paper class with other settings": (_set(("class",), "Linear_Corridor"), "class: 'Linear_Corridor' is a "
                                                                               "registered family"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_family_file_is_one_line_naming_the_file_and_field(case, tmp_path, capsys):
    change, message = BAD[case]
    path = tmp_path / "family.json"
    path.write_text(json.dumps(change(_valid())))
    assert main(["scenarios", "generate", "--family", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"memoguard: error: {path}: {message}"), err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_malformed_toml_and_a_repeated_class_are_one_line(tmp_path, capsys):
    broken = tmp_path / "broken.toml"
    broken.write_text("id = \n")
    assert main(["scenarios", "generate", "--family", str(broken), "--out", str(tmp_path / "o1")]) == 2
    assert capsys.readouterr().err.startswith(f"memoguard: error: {broken}: malformed TOML")
    ring = tmp_path / "ring.toml"
    ring.write_text(RING)
    assert main(["scenarios", "generate", "--family", str(ring), "--family", str(ring),
                 "--out", str(tmp_path / "o2")]) == 2
    assert capsys.readouterr().err.startswith(f"memoguard: error: {ring}: class: 'Ring_Loop' is also the class of")


def test_a_command_with_family_files_leaves_the_shipped_registry_as_it_was(tmp_path, capsys):
    before = FAMILIES.items()
    ring = tmp_path / "ring.toml"
    ring.write_text(RING)
    assert main(["scenarios", "generate", "--family", str(ring), "--out", str(tmp_path / "gen"), "--per-family", "2",
                 "--filter-trials", "2"]) == 0
    assert main(["scenarios", "traps", str(tmp_path / "gen" / "clean"), "--family", str(ring),
                 "--out", str(tmp_path / "traps")]) == 0
    assert FAMILIES is shipped_families() and FAMILIES.items() == before and "Ring_Loop" not in FAMILIES
    own = family_set([ring])
    assert "Ring_Loop" in own.known and [f.map_class for f in own.generated] == ["Ring_Loop"]
    assert own.known is not FAMILIES and "Ring_Loop" not in FAMILIES


def test_importing_the_families_reads_no_file():
    probe = ("import sys\nopened = []\n"
             "sys.addaudithook(lambda event, args: opened.append(str(args[0])) if event == 'open' else None)\n"
             "import memoguard.sim.scenarios.families as families\n"
             "read_at_import = [p for p in opened if p.endswith('.toml')]\n"
             "families.shipped_families()\n"
             "print(read_at_import, len([p for p in opened if p.endswith('.toml')]))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["[]", str(len(PAPER_FAMILY_FILES))]  # none at import, the shipped files at first use
