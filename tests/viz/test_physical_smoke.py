"""CI's physical smoke evaluation: a few trap scenarios × the four paper policies × one trial in MuJoCo,
headless, with every trial recorded into one known folder and each recording checked by
`rerun rrd verify`. The folder (ci_artifacts/physical_smoke/) is kept for inspection after the run."""

import json
import random
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # a 12-trial physical evaluation in a subprocess, plus the full calibration

from memoguard.sim.scenarios.families import FAMILIES
from memoguard.sim.scenarios.generate import generate_family
from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank, make_traps, write_trap_tree
from memoguard.sim.eval.runspec import RunSpec

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "ci_artifacts" / "physical_smoke"
RERUN = Path(sys.executable).with_name("rerun")


@pytest.fixture(scope="module")
def smoke_run():
    if ARTIFACTS.exists():
        shutil.rmtree(ARTIFACTS)
    clean = generate_family(FAMILIES["Linear_Corridor"], 2, random.Random(5))
    traps = make_traps(clean, 5)[:3]  # one of each trap type
    write_trap_tree(traps, ARTIFACTS / "traps")
    build_bank(clean, NOMINAL_BANK_POLICIES, 5, 0, RunSpec(), progress=False).save(ARTIFACTS / "bank.json")
    r = subprocess.run([sys.executable, "-m", "memoguard.viz.cli", "eval", str(ARTIFACTS / "traps"), "--policies", "paper",
                        "--memory", str(ARTIFACTS / "bank.json"), "--world", "physical", "--trials", "1",
                        "--workers", "2", "--rrd-dir", str(ARTIFACTS / "recordings"), "--out", str(ARTIFACTS / "eval")],
                       capture_output=True, text=True, cwd=ROOT, timeout=1200)
    assert r.returncode == 0, r.stderr
    return traps


def test_every_policy_ran_physically(smoke_run):
    summary = json.loads((ARTIFACTS / "eval" / "summary.json").read_text())
    assert list(summary["overall"]) == ["top1_reuse", "threshold_reuse", "always_reasoning", "memo_guard"]
    assert all(m["trials"] == len(smoke_run) for m in summary["overall"].values())
    rows = [json.loads(line) for line in (ARTIFACTS / "eval" / "results.jsonl").read_text().splitlines()]
    steps = [s for r in rows for s in r["steps"]]
    assert all(r["world"] == "physical" and not r["error"] for r in rows)
    assert all({"pose_error_m", "sim_time_s", "energy_j"} <= set(s["physics"]) for s in steps)
    assert all(s["predicted_cost"] >= 0 and s["realized_cost"] >= 0 for s in steps)


def test_the_contract_audit_is_written(smoke_run):
    audit = json.loads((ARTIFACTS / "eval" / "audit.json").read_text())
    assert {"steps", "median_abs_cost_error_pct", "p90_abs_cost_error_pct", "accepted_reuses", "false_accepts",
            "false_accept_rate", "by_obstacle"} <= set(audit)
    assert audit["steps"] > 0 and 0 <= audit["false_accept_rate"] <= 1


def test_every_recording_verifies(smoke_run):
    files = sorted((ARTIFACTS / "recordings").glob("*.rrd"))
    assert len(files) == 4 * len(smoke_run)
    for f in files:
        r = subprocess.run([str(RERUN), "rrd", "verify", str(f)], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, (f.name, r.stdout, r.stderr)
