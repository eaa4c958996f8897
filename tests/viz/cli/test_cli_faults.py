"""Faults around the input's content, as a user meets them at the command line: undecodable files,
output locations that cannot be written, resuming into another run's folder, a full disk, unreachable
Ray addresses, too many workers, empty banks, unbounded error lines, file modes, help texts, wording.

Each bad input must give one line on stderr and exit code 2, no traceback, and leave no stray file.
Most run `main()` in-process (a traceback would fail the test as an uncaught exception); the network
bounds run the real command line.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from memoguard.viz import cli
from memoguard.viz.cli import build_parser, main

from conftest import fixture_path

GOLDEN = fixture_path("golden_linear_corridor.json")
BINARY = b"\x89PNG\r\n\x1a\n\xff\xfe\x00\x01binary"


def run(capsys, *args) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def refused(capsys, *args, cause: str) -> str:
    """Exit 2 with one stderr line that names `cause`; the line."""
    code, _, err = run(capsys, *args)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and cause in lines[0], (code, err[:500])
    assert len(lines[0]) <= cli.ERROR_LINE_CHARS + 40
    return lines[0]


def tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.fixture
def unwritable(tmp_path) -> Path:
    """A folder nobody here can create files in: read-only for a normal user; for root (who ignores
    permissions) a folder of sysfs, where even root cannot create files."""
    if os.geteuid() != 0:
        folder = tmp_path / "readonly"
        folder.mkdir()
        folder.chmod(0o555)
        yield folder
        folder.chmod(0o755)
    else:
        if not Path("/sys/kernel").is_dir():
            pytest.skip("no sysfs to stand in for a read-only folder")
        yield Path("/sys/kernel")


@pytest.fixture
def bank(tmp_path_factory) -> Path:
    from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank
    from memoguard.sim.eval.runspec import RunSpec
    from memoguard.sim.scenarios.scenario import load_scenario
    path = tmp_path_factory.mktemp("bank") / "bank.json"
    build_bank([load_scenario(GOLDEN)], NOMINAL_BANK_POLICIES, 2, 0, RunSpec(), progress=False).save(path)
    return path


# --- 1. undecodable inputs and output locations ------------------------------------------------------
@pytest.mark.parametrize("args", [
    ["run", "{binary}", "--policy", "always_reasoning"],
    ["eval", "{binary}", "--policies", "always_reasoning", "--out", "{tmp}/e"],
    ["scene", "{binary}", "--out", "{tmp}/s.xml"],
    ["scenarios", "traps", "{binary}", "--out", "{tmp}/t"],
    ["run", "{golden}", "--policy", "memo_guard", "--memory", "{binary}"],
    ["run", "{golden}", "--policy", "always_reasoning", "--world", "physical", "--world-config", "{binary}"],
])
def test_an_undecodable_input_is_one_line_naming_the_file(capsys, tmp_path, args):
    binary = tmp_path / "scenario_binary.json"
    binary.write_bytes(BINARY)
    before = tree(tmp_path)
    refused(capsys, *[a.format(binary=binary, golden=GOLDEN, tmp=tmp_path) for a in args], cause=str(binary))
    assert tree(tmp_path) == before  # nothing written, no temporary file


def test_an_undecodable_results_file_is_refused_on_resume(capsys, tmp_path):
    out = tmp_path / "e"
    assert run(capsys, "eval", GOLDEN, "--policies", "always_reasoning", "--out", out)[0] == 0
    (out / "results.jsonl").write_bytes(BINARY + b"\n")
    refused(capsys, "eval", GOLDEN, "--policies", "always_reasoning", "--out", out, cause="results.jsonl")


OUTPUTS = [  # (command line with {out}, the kind of output it writes)
    (["eval", "{golden}", "--policies", "always_reasoning", "--out", "{out}"], "folder"),
    (["eval", "{golden}", "--policies", "always_reasoning", "--out", "{tmp}/e", "--rrd-dir", "{out}"], "folder"),
    (["run", "{golden}", "--policy", "always_reasoning", "--out", "{out}"], "file"),
    (["memory", "build", "--scenarios", "{golden}", "--out", "{out}", "--trials", "1"], "file"),
    (["scenarios", "generate", "--out", "{out}", "--per-family", "1", "--filter-trials", "1"], "folder"),
    (["scenarios", "traps", "{golden}", "--out", "{out}"], "folder"),
    (["scene", "{golden}", "--out", "{out}"], "file"),
    (["demo", "--out", "{out}", "--per-family", "1"], "folder"),
    (["calibrate", "--out", "{out}"], "file"),
]


@pytest.mark.parametrize("args, kind", OUTPUTS, ids=lambda v: v[0] if isinstance(v, list) else v)
def test_an_unwritable_output_location_is_refused_before_any_work(capsys, tmp_path, unwritable, args, kind):
    target = unwritable / "memoguard-out" / ("x.json" if kind == "file" else "d")
    started = time.monotonic()
    line = refused(capsys, *[a.format(golden=GOLDEN, out=target, tmp=tmp_path) for a in args], cause=str(target))
    assert "cannot write" in line and time.monotonic() - started < 2.0  # before any work (demo, calibrate, run)
    assert not (tmp_path / "e").exists()


@pytest.mark.parametrize("args, kind", OUTPUTS, ids=lambda v: v[0] if isinstance(v, list) else v)
def test_an_output_of_the_wrong_kind_is_refused_and_left_alone(capsys, tmp_path, args, kind):
    wrong = tmp_path / "wrong"
    if kind == "file":
        wrong.mkdir()  # a folder where the file should go
    else:
        wrong.write_text("a file where the folder should go")
    before = tree(tmp_path)
    code, out, err = run(capsys, *[a.format(golden=GOLDEN, out=wrong, tmp=tmp_path) for a in args])
    assert code == 2 and len(err.strip().splitlines()) == 1 and "not a" in err and str(wrong) in err, err[:300]
    assert out == ""  # `run` did not run its trial first
    assert tree(tmp_path) == before  # and no `.wrong.tmp` beside it


def test_a_failed_atomic_write_leaves_no_temporary_file(tmp_path):
    from memoguard.atomic import write_text_atomic
    (tmp_path / "keep.json").write_text("old")
    with pytest.raises(UnicodeEncodeError):
        write_text_atomic(tmp_path / "keep.json", "half \ud800 written")  # fails mid-write
    assert tree(tmp_path) == {"keep.json"} and (tmp_path / "keep.json").read_text() == "old"


# --- 2. run identity ---------------------------------------------------------------------------------
def _eval(out: Path, *extra) -> list:
    return ["eval", GOLDEN, "--policies", "always_reasoning", "--trials", 2, "--out", out, *extra]


@pytest.mark.parametrize("change, field", [
    (["--seed", 5], "seed 0 → 5"), (["--profile", "paper"], "profile default → paper"),
    (["--trials", 3], "trials 2 → 3"), (["--policies", "always_reasoning,oracle"], "policies"),
    (["--memory", "{bank}"], "bank None → "), (["--world-config", "{cfg}", "--world", "physical"], "world graph → physical"),
])
def test_resuming_with_other_parameters_is_refused_naming_the_difference(capsys, tmp_path, bank, change, field):
    out = tmp_path / "e"
    assert run(capsys, *_eval(out))[0] == 0
    results = (out / "results.jsonl").read_bytes()
    cfg = tmp_path / "world.toml"
    cfg.write_text("[step]\nscan_s = 12.0\n")
    args = _eval(out)[:-2] + [a.format(bank=bank, cfg=cfg) if isinstance(a, str) else a for a in change] + ["--out", out]
    if "--policies" in change:
        args = ["eval", GOLDEN, *change, "--trials", 2, "--out", out]
    line = refused(capsys, *args, cause=field)
    assert "--force-new" in line and (out / "results.jsonl").read_bytes() == results  # nothing touched


def test_the_same_parameters_resume_exactly_and_the_summary_carries_the_manifest(capsys, tmp_path):
    out = tmp_path / "e"
    assert run(capsys, *_eval(out))[0] == 0
    first = {name: (out / name).read_bytes() for name in ("results.jsonl", "summary.json", "table.md", "manifest.json")}
    code, stdout, _ = run(capsys, *_eval(out))
    assert code == 0 and "0 trials run, 2 already done" in stdout
    assert {name: (out / name).read_bytes() for name in first} == first  # byte-identical
    summary, manifest = json.loads(first["summary.json"]), json.loads(first["manifest.json"])
    assert {"overall", "by_trap", "by_family"} <= set(summary) and summary["run"] == manifest
    import memoguard
    assert manifest["seed"] == 0 and manifest["trials"] == 2 and manifest["code_version"] == memoguard.__version__


def test_force_new_moves_the_old_run_aside(capsys, tmp_path):
    out = tmp_path / "e"
    assert run(capsys, *_eval(out))[0] == 0
    old = (out / "results.jsonl").read_bytes()
    code, _, err = run(capsys, *_eval(out, "--seed", 9, "--force-new"))
    assert code == 0 and "moved to" in err
    (aside,) = out.glob("replaced-*")
    assert (aside / "results.jsonl").read_bytes() == old and json.loads((aside / "manifest.json").read_text())["seed"] == 0
    assert json.loads((out / "manifest.json").read_text())["seed"] == 9


def test_a_folder_with_trials_but_no_manifest_is_refused(capsys, tmp_path):
    out = tmp_path / "e"
    out.mkdir()
    (out / "results.jsonl").write_text('{"key": "x"}\n')
    refused(capsys, *_eval(out), cause="without a run manifest")


def test_summaries_count_only_the_trials_the_command_asked_for(capsys, tmp_path):
    out = tmp_path / "e"
    block = fixture_path("golden_linear_corridor_block_edges.json")
    assert run(capsys, "eval", GOLDEN, block, "--policies", "always_reasoning", "--trials", 2, "--out", out)[0] == 0
    assert run(capsys, *_eval(out))[0] == 0  # the same run, one scenario fewer
    summary = json.loads((out / "summary.json").read_text())
    assert summary["overall"]["always_reasoning"]["trials"] == 2 and set(summary["by_trap"]) == {"clean"}


# --- 3. a full disk -----------------------------------------------------------------------------------
def test_disk_full_on_append_is_one_line_and_keeps_every_finished_trial(capsys, tmp_path, monkeypatch):
    from memoguard.sim.eval import evaluate as evaluate_module
    real_open = open

    class FullDisk:
        """results.jsonl on a disk that fills up after two lines."""

        def __init__(self, fh):
            self.fh, self.lines = fh, 0

        def write(self, text):
            if self.lines == 2:
                self.fh.write(text[: len(text) // 2])  # a torn line, as a real full disk leaves
                self.fh.flush()
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            self.lines += 1
            return self.fh.write(text)

        def __getattr__(self, name):
            return getattr(self.fh, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

    monkeypatch.setattr(evaluate_module, "open",
                        lambda path, mode="r", **kw: FullDisk(real_open(path, mode, **kw)) if mode == "a"
                        else real_open(path, mode, **kw), raising=False)
    out = tmp_path / "e"
    line = refused(capsys, *_eval(out)[:-4], "--trials", 5, "--out", out, cause="No space left on device")
    assert "results.jsonl" in line and "kept" in line
    assert not list(out.glob(".*.tmp"))
    monkeypatch.undo()
    code, stdout, _ = run(capsys, *_eval(out)[:-4], "--trials", 5, "--out", out)
    assert code == 0 and "3 trials run, 2 already done" in stdout
    keys = [json.loads(x)["key"] for x in (out / "results.jsonl").read_text().splitlines()]
    assert len(keys) == len(set(keys)) == 5


# --- 4. network bounds and workers --------------------------------------------------------------------
def _cli(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "memoguard.viz.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture
def silent_port():
    """A TCP port that accepts connections and never says a word (a firewall, a wrong service)."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    held = []
    stop = threading.Event()

    def accept():
        server.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(server.accept()[0])
            except OSError:
                pass

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    yield f"127.0.0.1:{server.getsockname()[1]}"
    stop.set()
    thread.join()
    for conn in held:
        conn.close()
    server.close()


@pytest.mark.slow  # Ray's import alone takes a few seconds; the silent port waits out the probe (~15 s)
@pytest.mark.solo
@pytest.mark.parametrize("kind", ["nothing listening", "silent port", "ray client, nothing listening"])
def test_an_unreachable_ray_address_fails_within_30_s_in_one_line(tmp_path, kind, request):
    pytest.importorskip("ray")
    from memoguard.sim.eval.backends import RAY_PROBE_TIMEOUT_S
    address = {"nothing listening": "127.0.0.1:1", "ray client, nothing listening": "ray://127.0.0.1:1"}.get(kind)
    address = address or request.getfixturevalue("silent_port")
    started = time.monotonic()
    r = _cli("eval", GOLDEN, "--policies", "always_reasoning", "--backend", "ray", "--ray-address", address,
             "--out", tmp_path / "e")
    took = time.monotonic() - started
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and address in r.stderr, r.stderr[-500:]
    assert took < 30 and (kind != "silent port" or took >= RAY_PROBE_TIMEOUT_S - 1)


def test_workers_are_capped_at_the_trials_and_warned_above_the_cpus(capsys, tmp_path, monkeypatch):
    from memoguard.sim.eval import backends
    from memoguard.sim.eval.backends import LocalBackend, fit_workers
    assert fit_workers(LocalBackend(1000), 60).workers == 60 and fit_workers(LocalBackend(2), 60).workers == 2
    opened = []
    real = backends.LocalBackend.open
    monkeypatch.setattr(backends.LocalBackend, "open", lambda self, job: opened.append(self.workers) or real(self, job))
    code, _, err = run(capsys, *_eval(tmp_path / "e", "--workers", 1000))
    assert code == 0 and opened == [2]  # two trials: two workers, not a thousand
    assert f"--workers 1000 is more than the {os.cpu_count()} CPUs" in err


# --- 5. banks, bounded lines, modes, help, wording -----------------------------------------------------
@pytest.mark.parametrize("content", ["[]", '{"format": "memoguard.memory_bank", "version": 1, "memories": []}'])
@pytest.mark.parametrize("command", ["run", "eval"])
def test_an_empty_bank_is_refused_by_memory_policies(capsys, tmp_path, content, command):
    empty = tmp_path / "bank.json"
    empty.write_text(content)
    args = (["run", GOLDEN, "--policy", "memo_guard"] if command == "run"
            else ["eval", GOLDEN, "--policies", "always_reasoning,memo_guard", "--out", tmp_path / "e"])
    refused(capsys, *args, "--memory", empty, cause="empty" if command == "run" else "holds no memories")


def test_a_wrong_kind_of_bank_is_refused(capsys):
    refused(capsys, "run", GOLDEN, "--policy", "memo_guard", "--memory", GOLDEN, cause="format")


def test_error_lines_list_a_few_names_then_how_many_more(capsys, tmp_path):
    from memoguard.registry import Registry
    reg = Registry("gadget")
    for i in range(40):
        reg.register(f"gadget_{i}", i)
    with pytest.raises(Exception, match=r"… and 32 more$"):
        reg.get("nope")
    # a 2,000-node map whose layout block positions one node: the error names a few missing nodes, not all
    big = json.loads(GOLDEN.read_text())
    big["layout"] = {"positions": {"Base": [0.0, 0.0]}}
    conf = big["map_configuration"]
    conf["nodes"] += [{"id": f"N{i}", "visibility": "high", "has_alt_viewpoint": False, "has_target": False}
                      for i in range(2000)]
    conf["edges"] += [{"nodes": ["Base" if i == 0 else f"N{i - 1}", f"N{i}"], "battery_cost": 1.0, "obstacle": "none"}
                      for i in range(2000)]
    path = tmp_path / "scenario_big.json"
    path.write_text(json.dumps(big))
    line = refused(capsys, "scene", path, "--out", tmp_path / "big.xml", cause="… and 1998 more")
    assert len(line) < 500
    del big["layout"]  # without positions it is too big to draw: one line, at once
    path.write_text(json.dumps(big))
    refused(capsys, "scene", path, "--out", tmp_path / "big.xml", cause="more than max_nodes")


def test_every_file_written_has_the_umask_mode(capsys, tmp_path, bank):
    from memoguard.atomic import file_mode
    out = tmp_path / "e"
    assert run(capsys, "eval", GOLDEN, "--policies", "always_reasoning,memo_guard", "--memory", bank, "--out", out)[0] == 0
    assert run(capsys, "scene", GOLDEN, "--out", tmp_path / "scene.xml")[0] == 0
    assert run(capsys, "run", GOLDEN, "--policy", "always_reasoning", "--out", tmp_path / "trial.json")[0] == 0
    assert run(capsys, "scenarios", "traps", GOLDEN, "--out", tmp_path / "traps")[0] == 0
    files = [bank, tmp_path / "scene.xml", tmp_path / "trial.json", *out.iterdir(), *(tmp_path / "traps").rglob("*.json")]
    modes = {f.name: oct(f.stat().st_mode & 0o777) for f in files}
    assert set(modes.values()) == {oct(file_mode())}, modes
    assert file_mode() == 0o666 & ~_umask()


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _options(parser: argparse.ArgumentParser, name: str = "memoguard"):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub, subparser in action.choices.items():
                yield from _options(subparser, f"{name} {sub}")
        elif not isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
            yield name, action


def test_every_option_has_help_showing_its_default():
    for command, action in _options(build_parser()):
        text = (action.help or "") % {"default": action.default, "prog": command}
        assert text, f"{command} {action.option_strings or action.dest}: no help"
        if action.option_strings:
            assert "default" in text or "required" in text, f"{command} {action.option_strings}: no default shown"
        if action.default not in (None, False) and action.option_strings:
            assert str(action.default) in text or "default:" in text, (command, action.option_strings, text)


def test_reductions_are_worded_as_fewer_never_a_plus_sign():
    from memoguard.viz.tables import claims, fewer
    row = {"mission_success": 50.0, "safety_violation": 64.8, "fallback_calls": 18.62}
    mg = {"mission_success": 80.0, "safety_violation": 12.6, "fallback_calls": 13.96}
    text = " ".join(claims({"top1_reuse": row, "always_reasoning": row, "memo_guard": mg}))
    assert "80.6 % fewer" in text and "25.0 % fewer" in text and "+" not in text.replace("+30.0 points", "")
    assert "relative cut" not in text and fewer(-12.0) == "12.0 % more"


def test_ctrl_c_mentions_results_only_for_eval(capsys, tmp_path, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("memoguard.sim.physics.scene.export_scene_xml", interrupted)
    monkeypatch.setattr("memoguard.sim.eval.evaluate.evaluate", interrupted)
    code, _, err = run(capsys, "scene", GOLDEN, "--out", tmp_path / "s.xml")
    assert code == 130 and err.strip() == "memoguard: interrupted"
    code, _, err = run(capsys, *_eval(tmp_path / "e"))
    assert code == 130 and str(tmp_path / "e" / "results.jsonl") in err


# --- 8. generation: bounded before work, refused when it can yield nothing, traps drawn once ----------
def _family_file(tmp_path: Path, **changes: str) -> Path:
    from memoguard.sim.scenarios.families import FAMILIES_DIR
    text = (FAMILIES_DIR / "linear_corridor.toml").read_text(encoding="utf-8")
    text = text.replace('class = "Linear_Corridor"', 'class = "Own_Corridor"').replace(
        'scenario_type = "clean_linear_corridor_0"', 'scenario_type = "clean_own_corridor_0"')
    for old, new in changes.items():
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "family.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_a_generation_too_big_is_refused_in_one_line_before_any_work(capsys, tmp_path):
    out = tmp_path / "x"
    started = time.monotonic()
    refused(capsys, "scenarios", "generate", "--family", _family_file(tmp_path), "--out", out,
            "--per-family", 100_000_000_000, cause="--per-family: 100,000,000,000 is more than")
    refused(capsys, "scenarios", "generate", "--out", out, "--per-family", 100_000, "--filter-trials", 1000,
            cause="filter rollouts, more than")
    assert time.monotonic() - started < 5 and not out.exists()


def test_a_generation_the_disk_cannot_hold_is_refused(capsys, tmp_path, monkeypatch):
    import shutil
    from types import SimpleNamespace
    monkeypatch.setattr(shutil, "disk_usage", lambda path: SimpleNamespace(free=10_000))
    refused(capsys, "scenarios", "generate", "--out", tmp_path / "x", "--per-family", 50, cause="MB free there")
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("changes,cause", [
    ({'target_node_candidates = ["Corridor_C"]': 'target_node_candidates = ["Base"]'}, "the only target is Base"),
    ({'{ id = "Safe_WP", class = "Safe_Waypoint" },': "", '{ nodes = ["Corridor_A", "Safe_WP"] },': "",
      ', Safe_WP = "high"': ""}, "the charger a mission returns to"),
])
def test_a_family_that_can_generate_nothing_says_why_before_generating(capsys, tmp_path, changes, cause):
    out = tmp_path / "x"
    refused(capsys, "scenarios", "generate", "--family", _family_file(tmp_path, **changes), "--out", out,
            "--per-family", 5, cause=cause)
    assert not out.exists()


def test_generate_says_how_many_the_filter_removed_and_why(capsys, tmp_path):
    code, out, err = run(capsys, "scenarios", "generate", "--out", tmp_path / "x", "--per-family", 4,
                         "--filter-trials", 5, "--seed", 3)
    assert code == 0, err
    clean = len(list((tmp_path / "x" / "clean").rglob("*.json")))
    kept = len(list((tmp_path / "x" / "filtered").rglob("*.json")))
    assert f"filtered out {clean - kept}: " in out and "too easy (success > 0.95)" in out and "too hard" in out
    assert "scenarios" in err  # the progress line


def test_scenarios_traps_draws_the_traps_generate_wrote(capsys, tmp_path):
    gen = tmp_path / "gen"
    assert run(capsys, "scenarios", "generate", "--out", gen, "--per-family", 15, "--filter-trials", 3,
               "--seed", 7)[0] == 0
    assert run(capsys, "scenarios", "traps", gen / "filtered", "--out", tmp_path / "again", "--seed", 7)[0] == 0
    written = {p.relative_to(gen / "traps"): p.read_bytes() for p in (gen / "traps").rglob("*.json")}
    again = {p.relative_to(tmp_path / "again"): p.read_bytes() for p in (tmp_path / "again").rglob("*.json")}
    assert len(written) > 20 and written == again


def test_memory_build_writes_no_empty_bank(capsys, tmp_path):
    from memoguard.sim.scenarios.scenario import load_scenario, save_scenario
    for i in range(3):
        save_scenario(load_scenario(GOLDEN).with_changes(id=f"clean_linear_corridor_0_{i}", battery=20.0),
                      tmp_path / "in" / f"scenario_{i}.json")
    code, out, err = run(capsys, "memory", "build", "--scenarios", tmp_path / "in", "--out", tmp_path / "bank.json",
                         "--trials", 2)
    last = err.strip().splitlines()[-1]  # after the rollouts' progress lines
    assert code == 2 and not out and last.startswith("memoguard: error: no memory to write: no nominal mission "
                                                      "succeeded (success per scenario: clean_linear_corridor_0_0 0/4")
    assert not (tmp_path / "bank.json").exists()
