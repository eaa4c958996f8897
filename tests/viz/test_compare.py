"""Paired comparison of two eval runs: `memoguard compare` and `memoguard eval --world a,b` (graph world only)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from memoguard.sim.worlds.graph_world import GraphWorld
from memoguard.sim.worlds.world import WORLDS, WorldSpec
from memoguard.viz.cli import main
from memoguard.claims import METRICS
from memoguard.sim.eval.compare import compare, run_from_lines
from memoguard.viz.compare import compare_folders, render_markdown

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "fixtures"
SCENARIOS = [FIXTURES / "golden_linear_corridor.json", FIXTURES / "golden_linear_corridor_block_edges.json"]
POLICIES = "always_reasoning,follow_planner"


def memoguard(*args):
    return subprocess.run([sys.executable, "-m", "memoguard.viz.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, timeout=600)


def _eval(out: Path, *extra) -> Path:
    """An ordinary graph eval (in this process: one worker runs here, which keeps the tests fast)."""
    assert main(["eval", *map(str, SCENARIOS), "--policies", POLICIES, "--no-steps", "--out", str(out),
                 *map(str, extra)]) == 0
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    return {"base": _eval(root / "base", "--trials", 3),
            "paper": _eval(root / "paper", "--trials", 3, "--profile", "paper"),
            "seed1": _eval(root / "seed1", "--trials", 3, "--seed", 1),
            "two": _eval(root / "two", "--trials", 2),
            "one_policy": _eval(root / "one_policy", "--trials", 3, "--policies", "always_reasoning"),
            "root": root}


def _compare(a: Path, b: Path, tmp_path: Path, *extra):
    md, js = tmp_path / "c.md", tmp_path / "c.json"
    r = memoguard("compare", a, b, "--out", md, "--json", js, *extra)
    return r, (json.loads(js.read_text()) if r.returncode == 0 else None), md


def _one_error_line(r, cause: str) -> None:
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("memoguard") and "error: " in lines[0], r.stderr
    assert cause in lines[0], r.stderr


def test_the_key_embeds_world_and_profile_so_pairs_are_scenario_policy_trial(runs):
    a = [json.loads(x) for x in (runs["base"] / "results.jsonl").read_text().splitlines()]
    b = [json.loads(x) for x in (runs["paper"] / "results.jsonl").read_text().splitlines()]
    assert all(r["key"].endswith("|graph|default") for r in a) and all(r["key"].endswith("|graph|paper") for r in b)
    assert not {r["key"] for r in a} & {r["key"] for r in b}  # the keys alone would pair nothing
    seeds = {(r["scenario_id"], r["policy"], r["trial"]): r["seed"] for r in a}
    assert all(seeds[(r["scenario_id"], r["policy"], r["trial"])] == r["seed"] for r in b)  # same draws per pair


def test_identical_runs_differ_by_zero_with_a_zero_interval(runs, tmp_path):
    r, doc, md = _compare(runs["base"], runs["paper"], tmp_path, "--bootstrap", 300)
    assert r.returncode == 0, r.stderr
    assert doc["pairs"] == 2 * 2 * 3 and doc["unpaired"] == {"a": 0, "b": 0}
    assert doc["a"] == str(runs["base"]) and doc["b"] == str(runs["paper"])
    assert list(doc["by_policy"]) == POLICIES.split(",")
    for cells in doc["by_policy"].values():
        assert set(cells) == set(METRICS)
        for cell in cells.values():  # these two policies behave the same in both profiles
            assert cell["a"] == cell["b"] and cell["diff"] == 0 and cell["ci"] == [0, 0]
    summary = json.loads((runs["base"] / "summary.json").read_text())["overall"]["always_reasoning"]
    assert doc["by_policy"]["always_reasoning"]["mission_success"]["a"] == pytest.approx(summary["mission_success"])
    text = md.read_text()
    assert "12 paired trials over 2 scenarios" in text and "95 % CI +0.0 … +0.0" in text and "bootstrap" in text
    assert "## Failed steps by reason" in text and "movement_failed" in text
    assert doc["failures"]["a"] == summary_failures(runs["base"])


def summary_failures(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())["failures"]


def test_other_seeds_pair_by_trial_and_the_bootstrap_is_seeded(runs, tmp_path):
    r1, d1, _ = _compare(runs["base"], runs["seed1"], tmp_path, "--seed", 5)
    r2, d2, _ = _compare(runs["base"], runs["seed1"], tmp_path, "--seed", 5)
    assert r1.returncode == r2.returncode == 0 and d1 == d2 and d1["pairs"] == 12
    for cells in d1["by_policy"].values():
        for cell in cells.values():
            assert cell["diff"] == pytest.approx(cell["b"] - cell["a"], abs=1e-6)
            assert cell["ci"][0] <= cell["ci"][1]


def test_unpaired_trials_are_counted_and_left_out(runs, tmp_path):
    r, doc, md = _compare(runs["base"], runs["two"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert doc["pairs"] == 8 and doc["unpaired"] == {"a": 4, "b": 0}
    assert "unpaired: 4 in" in md.read_text()


def test_the_bootstrap_resamples_scenarios_deterministically():
    def lines(shift):
        out = []
        for s in range(20):
            for t in range(2):
                ok = (s * 7 + t + shift) % 3 != 0
                out.append({"key": f"s{s}|p|{t}|w|x", "scenario_id": f"s{s}", "policy": "p", "trial": t,
                            "metrics": {"mission_success": ok, "target_inspected": True, "battery_depletion": False,
                                        "safety_violation": not ok, "fallback_calls": s % 4,
                                        "execution_cost": 10.0 + s + shift}})
        return out
    a, b = run_from_lines("A", lines(0)), run_from_lines("B", lines(1))
    one, same, other = (compare(a, b, bootstrap=400, seed=s) for s in (3, 3, 4))
    assert one == same and one != other
    cost = one["by_policy"]["p"]["execution_cost"]
    assert cost["diff"] == 1.0 and cost["ci"] == [1.0, 1.0]  # every pair differs by 1: every replicate too
    ms = one["by_policy"]["p"]["mission_success"]
    assert ms["ci"][0] <= ms["diff"] <= ms["ci"][1] and ms["ci"][0] < ms["ci"][1]
    assert "95 % CI" in render_markdown(one)
    failed = lines(0) + [{"key": "s0|p|9|w|x", "scenario_id": "s0", "policy": "p", "trial": 9, "error": "boom"}]
    assert compare(run_from_lines("A", failed), b, bootstrap=50)["unpaired"] == {"a": 0, "b": 0}  # errors skipped


def test_bad_inputs_are_one_line_and_exit_2(runs, tmp_path):
    _one_error_line(_compare(runs["base"], runs["one_policy"], tmp_path)[0],
                    "different policies (only in " + str(runs["base"]) + ": follow_planner)")
    _one_error_line(_compare(runs["base"], tmp_path, tmp_path)[0], "no results.jsonl")
    _one_error_line(_compare(runs["base"], tmp_path / "nowhere", tmp_path)[0], "no such eval folder")
    one_scenario = tmp_path / "one_scenario"
    one_scenario.mkdir()
    lines = (runs["base"] / "results.jsonl").read_text().splitlines()
    (one_scenario / "results.jsonl").write_text("\n".join(x for x in lines if '"trap":"clean"' in x) + "\n")
    _one_error_line(_compare(runs["base"], one_scenario, tmp_path)[0], "different scenarios")
    shifted = tmp_path / "shifted"
    shifted.mkdir()
    rows = [json.loads(x) for x in lines]
    (shifted / "results.jsonl").write_text("".join(json.dumps({**x, "trial": x["trial"] + 10}) + "\n" for x in rows))
    _one_error_line(_compare(runs["base"], shifted, tmp_path)[0], "share no trial")
    _one_error_line(_compare(runs["base"], runs["paper"], tmp_path, "--bootstrap", 0)[0], "--bootstrap")


@pytest.mark.parametrize("world, extra, cause", [
    ("graph,moon", [], "unknown world 'moon'"),
    ("graph,graph", [], "graph given twice"),
    ("graph,", [], "an empty name"),
    ("graph,physical", ["--learn-online", "x.json"], "--learn-online"),
])
def test_paired_eval_refuses_bad_world_lists(tmp_path, world, extra, cause):
    r = memoguard("eval", SCENARIOS[0], "--policies", "always_reasoning", "--world", world, "--out", tmp_path / "e",
                  *extra)
    _one_error_line(r, cause)
    assert not (tmp_path / "e").exists()


class GraphTwin(GraphWorld):
    name = "graph_twin"


@pytest.fixture
def twin_world(monkeypatch):
    """A second registered world that is the graph world under another name: pairing without physics
    (registered in this process only, where a one-worker eval runs its trials)."""
    monkeypatch.setitem(WORLDS._entries, "graph_twin", WorldSpec("graph_twin", f"{__name__}:GraphTwin"))


def test_paired_eval_runs_the_same_trials_in_each_world(tmp_path, twin_world, capsys):
    out = tmp_path / "paired"
    argv = [str(x) for x in ["eval", *SCENARIOS, "--policies", POLICIES, "--trials", 2, "--no-steps",
                             "--world", "graph,graph_twin", "--out", out, "--bootstrap", 200]]
    assert main(argv) == 0
    for world in ("graph", "graph_twin"):
        folder = out / world
        assert {p.name for p in folder.iterdir()} >= {"results.jsonl", "summary.json", "table.md", "manifest.json"}
        assert json.loads((folder / "manifest.json").read_text())["world"] == world
        keys = {json.loads(x)["key"] for x in (folder / "results.jsonl").read_text().splitlines()}
        assert len(keys) == 8 and all(k.endswith(f"|{world}|default") for k in keys)
    doc = json.loads((out / "comparison.json").read_text())
    assert doc["a"] == "graph" and doc["b"] == "graph_twin" and doc["pairs"] == 8
    assert all(c["diff"] == 0 and c["ci"] == [0, 0] for cells in doc["by_policy"].values() for c in cells.values())
    assert (out / "comparison.md").read_text().startswith("# Paired comparison: graph → graph_twin")
    # the paired mode's comparison is the `compare` of the two folders
    assert compare_folders(out / "graph", out / "graph_twin", labels=("graph", "graph_twin"), bootstrap=200) == doc
    capsys.readouterr()
    assert main(argv) == 0
    assert capsys.readouterr().out.count("0 trials run, 8 already done") == 2  # each world's folder resumes


def test_paired_eval_refuses_a_world_config_no_listed_world_takes(tmp_path, twin_world, capsys):
    cfg = tmp_path / "w.toml"
    cfg.write_text("[physics]\n")  # a physical-world table: neither graph world takes it
    assert main([str(x) for x in ["eval", SCENARIOS[0], "--policies", "always_reasoning", "--world",
                                  "graph,graph_twin", "--world-config", cfg, "--out", tmp_path / "e"]]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--world-config" in err[0] and "physics" in err[0]  # names what neither takes
    assert not (tmp_path / "e").exists()


def test_one_world_is_the_ordinary_eval(tmp_path):
    out = _eval(tmp_path / "single", "--trials", 1, "--world", "graph")
    assert {p.name for p in out.iterdir()} == {"results.jsonl", "summary.json", "table.md", "manifest.json"}
