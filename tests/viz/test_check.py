"""`memoguard check`: claims judged on a real sweep, exit codes, JUnit, resumption, refusals, recordings."""

import json
import random
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from memoguard.claims import Verdict
from memoguard.sim.eval.backends import LocalBackend
from memoguard.sim.scenarios.families import FAMILIES
from memoguard.sim.scenarios.generate import generate_family
from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank, make_traps, write_trap_tree
from memoguard.sim.eval.runspec import RunSpec
from memoguard.sim.eval.check import (EXIT_FAILS, EXIT_HOLDS, EXIT_INCONCLUSIVE, Inconclusive, accepted_reuse_violation,
                                      choose_recordings)
from memoguard.viz.check import check
from memoguard.viz.check_report import junit_xml

ROOT = Path(__file__).resolve().parents[2]
RERUN = Path(sys.executable).with_name("rerun")

HOLDING = [("MemoGuard calls the fallback less than always-reasoning",
            "memo_guard.fallback_calls <= always_reasoning.fallback_calls"),
           ("MemoGuard violates the floor less than Top-1", "memo_guard.safety_violation <= top1_reuse.safety_violation")]
CANNOT_HOLD = ("MemoGuard never calls the fallback", "memo_guard.fallback_calls <= 0")


def claims_toml(claims, *, worlds=("graph",), trials=None, policies=("top1_reuse", "always_reasoning", "memo_guard"),
                world="graph", scenarios="traps/") -> str:
    trials = trials or {"graph": 6}
    lines = [f'scenarios = ["{scenarios}"]', 'memory = "bank.json"', f"policies = {json.dumps(list(policies))}",
             f"worlds = {json.dumps(list(worlds))}", "seed = 0", "[trials]"]
    lines += [f"{w} = {n}" for w, n in trials.items()]
    for name, expr in claims:
        lines += ["[[claim]]", f"name = {json.dumps(name)}", f'world = "{world}"', f"expr = {json.dumps(expr)}"]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """A folder with traps/ (two per trap type) and bank.json, where claims files are written."""
    root = tmp_path_factory.mktemp("site")
    clean = generate_family(FAMILIES["Long_Return_Cost"], 2, random.Random(11))
    write_trap_tree(make_traps(clean, 3), root / "traps")
    build_bank(clean, NOMINAL_BANK_POLICIES, 5, 0, RunSpec(), progress=False).save(root / "bank.json")
    return root


def memoguard(*args, cwd):
    return subprocess.run([sys.executable, "-m", "memoguard.viz.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=900)


def write(site, name, text) -> Path:
    path = site / name
    path.write_text(text)
    return path


def test_holding_claims_exit_0_and_a_passing_junit_case_each(site):
    write(site, "holds.toml", claims_toml(HOLDING))
    r = memoguard("check", "holds.toml", "--out", "out_holds", "--junit", "out_holds/junit.xml", cwd=site)
    assert r.returncode == EXIT_HOLDS, r.stdout + r.stderr
    suite = ET.parse(site / "out_holds" / "junit.xml").getroot().find("testsuite")
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == [name for name, _ in HOLDING]
    assert all(c.find("failure") is None and c.find("skipped") is None for c in cases)
    report = (site / "out_holds" / "report.md").read_text()
    assert "2 hold, 0 fail, 0 inconclusive" in report and "exit 0" in report
    png = (site / "out_holds" / "safety_efficiency.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 10_000


def test_a_claim_that_cannot_hold_exits_1_with_its_case_failing(site):
    write(site, "fails.toml", claims_toml([*HOLDING, CANNOT_HOLD]))
    r = memoguard("check", "fails.toml", "--out", "out_fails", "--junit", "out_fails/junit.xml", cwd=site)
    assert r.returncode == EXIT_FAILS, r.stdout + r.stderr
    cases = {c.get("name"): c for c in ET.parse(site / "out_fails" / "junit.xml").getroot().iter("testcase")}
    assert cases[CANNOT_HOLD[0]].find("failure") is not None
    assert all(cases[name].find("failure") is None for name, _ in HOLDING)
    assert "fails" in r.stdout and CANNOT_HOLD[0] in r.stdout
    report = (site / "out_fails" / "report.md").read_text()
    row = next(line for line in report.splitlines() if line.startswith("| ❌ fails | " + CANNOT_HOLD[0]))
    assert "(recordings/graph/" in row and "memo_guard" in row  # the trial with the most calls is recorded


@pytest.mark.parametrize("edit, cause", [
    (lambda t: t.replace("memo_guard.fallback_calls <=", "memo_guard.falback_calls <="), "fallback_calls"),
    (lambda t: t.replace('expr = "memo_guard.safety', 'expr = "memo_guard.safety and'), "claim[2]"),
    (lambda t: t.replace("[trials]", "[trials"), "malformed TOML"),
    (lambda t: t.replace('"bank.json"', '"no_bank.json"'), "memory"),
])
def test_a_malformed_claims_file_is_one_line_and_exit_2(site, edit, cause):
    write(site, "bad.toml", edit(claims_toml(HOLDING)))
    r = memoguard("check", "bad.toml", "--out", "out_bad", cwd=site)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and cause in r.stderr and "Traceback" not in r.stderr
    assert not (site / "out_bad" / "graph").exists()  # refused before any trial


@pytest.mark.slow  # two sweeps and a resumed one (~5 s)
def test_rerun_does_no_trial_twice_and_another_sweep_in_the_folder_is_refused(site):
    path = write(site, "resume.toml", claims_toml(HOLDING))
    first = check(path, site / "out_resume", LocalBackend(1), progress=False)
    lines = (site / "out_resume" / "graph" / "results.jsonl").read_text()
    again = check(path, site / "out_resume", LocalBackend(1), progress=False)
    traps = len(list((site / "traps").rglob("scenario_*.json")))
    assert first.ran == {"graph": traps * 3 * 6} and again.ran == {"graph": 0}
    assert (site / "out_resume" / "graph" / "results.jsonl").read_text() == lines
    assert [c.result for c in again.claims] == [c.result for c in first.claims]
    write(site, "resume.toml", claims_toml([*HOLDING, CANNOT_HOLD]))  # new claims, same sweep: fine
    assert check(path, site / "out_resume", LocalBackend(1), progress=False).ran == {"graph": 0}
    write(site, "resume.toml", claims_toml(HOLDING, trials={"graph": 7}))
    r = memoguard("check", "resume.toml", "--out", "out_resume", cwd=site)
    assert r.returncode == 2 and "another sweep" in r.stderr and "trials" in r.stderr
    assert (site / "out_resume" / "graph" / "results.jsonl").read_text() == lines  # nothing pooled or lost


def test_failing_claims_link_verified_recordings_of_the_trials_they_read(site):
    claim = ("Top-1 always completes the mission", "top1_reuse.mission_success >= 100")
    path = write(site, "rec.toml", claims_toml([claim]))
    outcome = check(path, site / "out_rec", LocalBackend(1), progress=False)
    (checked,) = outcome.claims
    assert checked.verdict == Verdict.FAILS and checked.recordings
    assert all(r.policy == "top1_reuse" and r.world == "graph" and r.reproduced for r in checked.recordings)
    report = (site / "out_rec" / "report.md").read_text()
    row = next(line for line in report.splitlines() if line.startswith("| ❌ fails | " + claim[0]))
    assert "(recordings/graph/" in row
    for rec in outcome.recordings:
        assert subprocess.run([str(RERUN), "rrd", "verify", str(rec.path)], capture_output=True).returncode == 0


def _row(key, *, violation, accepted, mission=False, policy="memo_guard"):
    steps = [{"decision": {"source": "memory", "verdict": {"accepted": accepted}}},
             {"decision": {"source": "fallback"}}]
    return {"key": key, "policy": policy, "scenario_id": key, "trial": 0, "seed": 1, "steps": steps,
            "metrics": {"safety_violation": violation, "mission_success": mission}}


def test_accepted_reuse_violations_are_all_chosen_and_failed_trials_sampled():
    assert accepted_reuse_violation(_row("a", violation=True, accepted=True))
    assert not accepted_reuse_violation(_row("b", violation=True, accepted=False))
    assert not accepted_reuse_violation(_row("c", violation=False, accepted=True))
    rows = {"graph": [_row("v1", violation=True, accepted=True), _row("v2", violation=True, accepted=True),
                      *[_row(f"f{i}", violation=False, accepted=False) for i in range(5)],
                      _row("ok", violation=False, accepted=True, mission=True)]}
    chosen, found = choose_recordings(rows, ["memo_guard"], seed=0, failed_sample=2)
    keys = [row["key"] for _, row, _ in chosen]
    assert found == {"graph": 2} and keys[:2] == ["v1", "v2"] and len(keys) == 4
    assert set(keys[2:]) <= {f"f{i}" for i in range(5)} and "ok" not in keys
    assert choose_recordings(rows, ["memo_guard"], seed=0, failed_sample=2)[0] == chosen  # seeded


def test_inconclusive_has_its_own_exit_code_or_counts_as_failure_or_pass(site):
    from dataclasses import replace
    path = write(site, "inc.toml", claims_toml([HOLDING[0]]))
    outcome = check(path, site / "out_inc", LocalBackend(1), progress=False)
    assert outcome.exit_code() == EXIT_HOLDS
    (holds,) = outcome.claims
    unsure = replace(outcome, claims=(replace(holds, result=replace(holds.result, verdict=Verdict.INCONCLUSIVE)),))
    assert unsure.exit_code(Inconclusive.REPORT) == EXIT_INCONCLUSIVE
    assert unsure.exit_code(Inconclusive.FAIL) == EXIT_FAILS
    assert unsure.exit_code(Inconclusive.PASS) == EXIT_HOLDS
    assert ET.fromstring(junit_xml(unsure)).find("testsuite/testcase/skipped") is not None
    assert ET.fromstring(junit_xml(unsure, Inconclusive.FAIL)).find("testsuite/testcase/failure") is not None


@pytest.mark.slow  # 6 physical MuJoCo trials plus re-runs for recordings (needs the calibration)
def test_physical_check_audits_compares_and_records(site):
    (site / "few").mkdir()
    for trap in sorted((site / "traps").rglob("scenario_*.json"))[:3]:  # one of each trap type
        (site / "few" / f"scenario_{trap.parent.name}_{trap.stem.removeprefix('scenario_')}.json").write_bytes(trap.read_bytes())
    claims = [("MemoGuard keeps the floor after accepting, physically", "audit.false_accept_rate <= 0.5"),
              ("graph and physical agree on MemoGuard's mission success within 50 points",
               "abs(physical.memo_guard.mission_success - graph.memo_guard.mission_success) <= 50")]
    write(site, "phys.toml", claims_toml(claims, worlds=("graph", "physical"), trials={"graph": 4, "physical": 1},
                                         policies=("top1_reuse", "memo_guard"), world="physical", scenarios="few/"))
    r = memoguard("check", "phys.toml", "--out", "out_phys", "--junit", "out_phys/junit.xml", "--workers", 2, cwd=site)
    assert r.returncode in (EXIT_HOLDS, EXIT_FAILS, EXIT_INCONCLUSIVE), r.stderr
    out = site / "out_phys"
    audit = json.loads((out / "physical" / "audit.json").read_text())
    assert audit["accepted_reuses"] > 0 and (out / "comparison.md").is_file()
    report = (out / "report.md").read_text()
    assert "## Graph vs physical, paired" in report and "Contract audit (physical)" in report
    assert len(ET.parse(out / "junit.xml").getroot().findall("testsuite/testcase")) == 2
    recordings = list((out / "recordings" / "physical").glob("*.rrd"))
    assert recordings  # Top-1 fails some trap missions
    for rrd in recordings:
        assert subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True).returncode == 0


def test_a_guard_gates_memoguard_plus_in_the_sweep_and_belongs_to_its_identity(site):
    """`--guard` reaches MemoGuard+ in every trial of the sweep (an always-reason guard: no memory is
    reused), is named in the report, and a different guard in the same folder is another sweep."""
    claim = ("MemoGuard+ asks the fallback at least as often as MemoGuard", "memo_guard_plus.fallback_calls >= memo_guard.fallback_calls")
    write(site, "guarded.toml", claims_toml([claim], policies=("memo_guard", "memo_guard_plus"), trials={"graph": 2}))
    write(site, "never.json", json.dumps({"format": "memoguard.guard", "threshold": "inf"}))
    r = memoguard("check", "guarded.toml", "--out", "out_guard", "--guard", "never.json", cwd=site)
    assert r.returncode == EXIT_HOLDS, r.stdout + r.stderr
    rows = [json.loads(line) for line in (site / "out_guard" / "graph" / "results.jsonl").read_text().splitlines()]
    plus = [row for row in rows if row["policy"] == "memo_guard_plus"]
    assert plus and all(s["decision"]["source"] != "memory" for row in plus for s in row["steps"])
    assert "MemoGuard+ guard threshold inf" in (site / "out_guard" / "report.md").read_text()
    write(site, "half.json", json.dumps({"format": "memoguard.guard", "threshold": 0.5}))
    r = memoguard("check", "guarded.toml", "--out", "out_guard", "--guard", "half.json", cwd=site)
    assert r.returncode == 2 and "another sweep" in r.stderr and "guard" in r.stderr


def test_a_claim_dividing_by_a_zero_metric_is_inconclusive_with_one_reason_everywhere(site):
    """Top-1 never calls the fallback: a ratio over its calls is undefined, said the same way on stdout, in
    report.md and in JUnit, with no library warning on stderr."""
    claim = ("MemoGuard calls at most as often as Top-1", "memo_guard.fallback_calls / top1_reuse.fallback_calls <= 1")
    write(site, "ratio.toml", claims_toml([claim]))
    r = memoguard("check", "ratio.toml", "--out", "out_ratio", "--junit", "out_ratio/junit.xml", cwd=site)
    assert r.returncode == EXIT_INCONCLUSIVE, r.stdout + r.stderr
    reason = "undefined: top1_reuse.fallback_calls is 0 in the data"
    assert "Warning" not in r.stderr and "inf" not in r.stdout and "nan" not in r.stdout
    line = next(line for line in r.stdout.splitlines() if claim[0] in line)
    assert line.split() [0] == "inconclusive" and line.endswith(reason)
    row = next(line for line in (site / "out_ratio" / "report.md").read_text().splitlines() if claim[0] in line)
    assert row.startswith("| ❔ inconclusive |") and f"| n/a | n/a | {reason} |" in row
    case = ET.parse(site / "out_ratio" / "junit.xml").getroot().find("testsuite/testcase")
    assert reason in case.find("skipped").get("message") and reason in case.find("system-out").text


@pytest.mark.slow  # a sweep, its resume and two refusals (~5 s)
def test_the_sweeps_settings_are_recorded_so_a_flagless_rerun_resumes_and_others_are_refused(site):
    write(site, "settings.toml", claims_toml([CANNOT_HOLD], trials={"graph": 2}))
    first = memoguard("check", "settings.toml", "--out", "out_settings", "--record-failed", 0, cwd=site)
    assert first.returncode == EXIT_FAILS, first.stderr
    out = site / "out_settings"
    sweep = json.loads((out / "sweep.json").read_text())
    assert sweep["settings"] == {"audit_replays": 20, "record_failed": 0, "rrd_every": 0}
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    again = memoguard("check", "settings.toml", "--out", "out_settings", cwd=site)  # no flag: the sweep's own
    assert again.returncode == EXIT_FAILS and "trials run by this call: graph 0" in again.stdout
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before  # nothing redone or rewritten
    for flag, value in (("--record-failed", 2), ("--audit-replays", 3), ("--rrd-every", 5)):
        r = memoguard("check", "settings.toml", "--out", "out_settings", flag, value, cwd=site)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and flag in r.stderr, r.stderr
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before  # refused before writing anything


def test_recordings_the_report_no_longer_lists_are_removed(site):
    path = write(site, "stale.toml", claims_toml([CANNOT_HOLD], trials={"graph": 2}))
    first = check(path, site / "out_stale", LocalBackend(1), progress=False)
    witness = [r.path for r in first.claims[0].recordings]
    assert witness and all(p.is_file() for p in witness)
    write(site, "stale.toml", claims_toml(HOLDING, trials={"graph": 2}))  # new claims: that witness bears on none
    again = check(path, site / "out_stale", LocalBackend(1), progress=False)
    listed = {r.path for r in again.recordings}
    on_disk = set((site / "out_stale" / "recordings" / "graph").glob("*.rrd"))
    assert on_disk == listed and set(again.removed) == set(witness) - listed


@pytest.mark.slow  # a small demo (~50 s with its MuJoCo check) and its resume
def test_the_demos_printed_resume_command_runs_nothing_and_leaves_the_same_files(tmp_path):
    from memoguard.sim.eval.pipeline import demo_check_of
    r = memoguard("demo", "--out", "d", "--per-family", 4, "--bank-trials", 4, "--trials", 2, "--check-traps", 3,
                  cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    command = demo_check_of(Path("d")).resume_command
    assert command in r.stdout
    results = tmp_path / demo_check_of(Path("d")).results
    before = {p: p.read_bytes() for p in results.rglob("*") if p.is_file()}
    again = memoguard(*command.split()[1:], cwd=tmp_path)
    assert again.returncode in (EXIT_HOLDS, EXIT_FAILS, EXIT_INCONCLUSIVE), again.stderr
    assert "trials run by this call: graph 0, physical 0" in again.stdout
    assert "trials that bear on the claims" not in again.stdout  # every recording is there already
    assert {p: p.read_bytes() for p in results.rglob("*") if p.is_file()} == before  # no trial, replay or recording


def test_the_demos_resume_command_is_the_one_the_docs_and_its_claims_file_give():
    from memoguard.sim.eval.pipeline import demo_check_of
    command = demo_check_of(Path("DIR")).resume_command
    for doc in ("README.md", "docs/ci.md", "models/claims/demo.toml"):
        assert command in " ".join((ROOT / doc).read_text().split()), doc  # (a line break may fall inside)
