"""The command line as a user meets it: real subprocesses, exit codes, messages, files."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]


def memoguard(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "memoguard.viz.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd or ROOT, timeout=600)


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen")
    r = memoguard("scenarios", "generate", "--out", out, "--per-family", 4, "--filter-trials", 5, "--seed", 3)
    assert r.returncode == 0, r.stderr
    return out


def test_generate_writes_the_documented_tree(generated):
    families = {"clean_alternate_path_0", "clean_linear_corridor_0", "clean_long_return_cost_0"}
    assert {p.name for p in (generated / "clean").iterdir()} == families
    assert len(list((generated / "clean").rglob("scenario_*.json"))) == 3 * 4
    assert {p.name for p in (generated / "filtered").iterdir()} <= families  # a family may filter out entirely
    traps = list((generated / "traps").rglob("scenario_*.json"))
    filtered = list((generated / "filtered").rglob("scenario_*.json"))
    assert len(traps) == 3 * len(filtered) > 0
    assert {p.parent.name for p in traps} == {"remove_alt_viewpoint", "block_edges", "reduce_battery"}


@pytest.mark.slow  # four CLI subprocesses: bank, run, eval, resumed eval (~2.5 s)
def test_build_run_and_eval_end_to_end(generated, tmp_path):
    bank = tmp_path / "bank.json"
    r = memoguard("memory", "build", "--scenarios", generated / "filtered", "--out", bank, "--trials", 3)
    assert r.returncode == 0, r.stderr
    assert json.loads(bank.read_text())["format"] == "memoguard.memory_bank"
    scenario = sorted((generated / "traps").rglob("scenario_*.json"))[0]
    out = tmp_path / "trial.json"
    r = memoguard("run", scenario, "--policy", "memo_guard", "--memory", bank, "--seed", 4, "--out", out)
    assert r.returncode == 0, r.stderr
    trial = json.loads(out.read_text())
    assert trial["policy"] == "memo_guard" and trial["steps"] and trial["termination"] in r.stdout
    ev = tmp_path / "eval"
    r = memoguard("eval", generated / "traps", "--policies", "paper", "--memory", bank, "--trials", 2, "--out", ev)
    assert r.returncode == 0, r.stderr
    summary = json.loads((ev / "summary.json").read_text())
    assert list(summary["overall"]) == ["top1_reuse", "threshold_reuse", "always_reasoning", "memo_guard"]
    assert (ev / "table.md").read_text().startswith("# MemoGuard evaluation")
    rerun = memoguard("eval", generated / "traps", "--policies", "paper", "--memory", bank, "--trials", 2,
                      "--out", ev)
    assert "0 trials run" in rerun.stdout


@pytest.mark.parametrize("args, cause", [
    (["run", "{bad_json}", "--policy", "always_reasoning"], "malformed JSON"),
    (["run", "{scenario}", "--policy", "teleport"], "unknown policy 'teleport'"),
    (["run", "{scenario}", "--policy", "memo_guard"], "needs a memory bank"),
    (["run", "{scenario}", "--policy", "always_reasoning", "--profile", "fast"], "unknown profile 'fast'"),
    (["run", "{scenario}", "--policy", "always_reasoning", "--world", "moon"], "unknown world 'moon'"),
    (["run", "{unknown_node}", "--policy", "always_reasoning"], "unknown node 'Attic'"),
    (["run", "{disconnected}", "--policy", "always_reasoning"], "disconnected"),
    (["run", "{battery}", "--policy", "always_reasoning"], "agent_initial_state.battery"),
    (["eval", "{scenario}", "--policies", "memo_guard", "--memory", "{bad_json}", "--out", "{tmp}/e"],
     "malformed JSON"),
    (["eval", "{tmp}/nowhere", "--policies", "always_reasoning", "--out", "{tmp}/e"], "no such file"),
    (["run", "{scenario}", "--policy", "always_reasoning", "--fallback", "ollama",
      "--ollama-url", "http://127.0.0.1:9", "--fallback-timeout", "0.5"], "cannot reach Ollama"),
    (["eval", "{scenario}", "--policies", "always_reasoning", "--trials", "0", "--out", "{tmp}/e"], "--trials"),
])
def test_bad_input_is_one_clear_line_and_exit_2(tmp_path, golden_scenario, args, cause):
    good = golden_scenario.to_json()
    files = {"scenario": good, "bad_json": None}
    unknown = json.loads(json.dumps(good)); unknown["metadata"]["target_node"] = "Attic"  # noqa: E702
    disconnected = json.loads(json.dumps(good)); disconnected["map_configuration"]["edges"].pop(0)  # noqa: E702
    battery = json.loads(json.dumps(good)); battery["agent_initial_state"]["battery"] = 250  # noqa: E702
    files.update(unknown_node=unknown, disconnected=disconnected, battery=battery)
    paths = {}
    for name, data in files.items():
        path = tmp_path / f"scenario_{name}.json"
        path.write_text("{oops" if data is None else json.dumps(data))
        paths[name] = path
    r = memoguard(*[a.format(tmp=tmp_path, **paths) for a in args])
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert cause in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) <= 3


def test_interrupted_eval_keeps_finished_trials(generated, tmp_path):
    ev = tmp_path / "eval"
    ev.mkdir()
    (ev / "results.jsonl").write_text("")  # the folder of this run, before its first trial ...
    from memoguard.sim.eval.manifest import MANIFEST, run_identity
    from memoguard.sim.eval.runspec import RunSpec
    from memoguard.atomic import write_json_atomic
    write_json_atomic(ev / MANIFEST, run_identity(RunSpec(), ("always_reasoning",), 1, 0).to_json())
    (ev / "results.jsonl").write_text('{"key": "x|always_reasoning|0|graph|default", "scenario_id": "x", '
                                      '"family": "f", "trap": "t", "policy": "always_reasoning", "metrics": '
                                      '{"mission_success": true, "target_inspected": true, "battery_depletion": '
                                      'false, "safety_violation": false, "fallback_calls": 1, "execution_cost": 1.0}}\n')
    r = memoguard("eval", generated / "traps", "--policies", "always_reasoning", "--trials", 1, "--out", ev)
    assert r.returncode == 0, r.stderr
    assert (ev / "results.jsonl").read_text().startswith('{"key": "x|always_reasoning|0|graph|default"')
    # ... kept, but not counted: the summary holds only the trials this command asked for
    summary = json.loads((ev / "summary.json").read_text())
    assert summary["overall"]["always_reasoning"]["trials"] == len(list((generated / "traps").rglob("scenario_*.json")))


@pytest.mark.slow  # generate, build a bank, evaluate, then a physical check of 3 traps in one subprocess (~1 min)
def test_demo_runs_on_embedded_defaults(tmp_path):
    r = memoguard("demo", "--out", tmp_path / "demo", "--per-family", 6, "--bank-trials", 4, "--trials", 2)
    assert r.returncode == 0, r.stderr
    assert "| memo_guard |" in r.stdout and (tmp_path / "demo" / "eval" / "summary.json").exists()
    check = tmp_path / "demo" / "check"
    physical = json.loads((check / "results" / "physical" / "summary.json").read_text())
    assert set(physical["overall"]) == {"top1_reuse", "threshold_reuse", "always_reasoning", "memo_guard"}
    assert "physical world (MuJoCo)" in r.stdout and (check / "results" / "report.md").is_file()
    recording = r.stdout.split("`rerun ")[1].split("`")[0]
    assert recording.endswith(".rrd") and Path(recording).is_file()


@pytest.mark.slow  # 3 physical MuJoCo trials and one counterfactual replay (~20 s)
def test_a_physical_eval_announces_and_counts_its_audit_replays_and_keeps_their_number(tmp_path, golden_scenario):
    pytest.importorskip("mujoco")
    from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank, make_traps, write_trap_tree
    from memoguard.sim.eval.runspec import RunSpec
    build_bank([golden_scenario], NOMINAL_BANK_POLICIES, 3, 0, RunSpec(), progress=False).save(tmp_path / "bank.json")
    write_trap_tree(make_traps([golden_scenario], 0), tmp_path / "traps")
    args = ["eval", tmp_path / "traps", "--policies", "memo_guard", "--memory", tmp_path / "bank.json",
            "--world", "physical", "--out", tmp_path / "e"]
    r = memoguard(*args, "--audit-replays", 1)
    assert r.returncode == 0, r.stderr
    assert "physical audit: after the trials, up to 1 rejected memories are replayed" in r.stderr
    assert "4/4 trials and audit replays" in r.stderr.splitlines()[-1]  # 3 trials + 1 replay, in one ETA
    audit = json.loads((tmp_path / "e" / "audit.json").read_text())
    assert audit["false_rejects"]["sampled"] + audit["false_rejects"]["diverged"] == 1
    assert json.loads((tmp_path / "e" / "manifest.json").read_text())["audit"].startswith("replays 1,")
    again = memoguard(*args, "--audit-replays", 0)  # another audit: another run, refused before any work
    assert again.returncode == 2 and "audit replays 1" in again.stderr and "→ replays 0" in again.stderr
    resumed = memoguard(*args, "--audit-replays", 1)
    assert resumed.returncode == 0 and "0 trials run" in resumed.stdout and "audit replays" not in resumed.stderr


def test_audit_replays_is_one_option_of_eval_and_check(tmp_path, golden_scenario):
    for command in (["eval", "x", "--policies", "memo_guard", "--out", tmp_path / "e"],
                    ["check", "claims.toml", "--out", tmp_path / "c"]):
        r = memoguard(*command, "--audit-replays", -1)
        assert r.returncode == 2 and "--audit-replays must be >= 0, got -1" in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
        assert "--audit-replays N" in memoguard(command[0], "--help").stdout
