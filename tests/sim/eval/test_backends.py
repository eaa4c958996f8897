"""Backends: the same sweep on a local pool and on Ray, retries then failed trials, killed workers and a
killed sweep resumed. The Ray tests share one local Ray instance (2 CPUs, a 100 MB object store)."""

import json
import os
import signal
import subprocess
import sys
import time
from functools import partial
from pathlib import Path

import pytest

from memoguard import policies as policy_registry
from memoguard.errors import MemoGuardError
from memoguard.policies import FollowPlanner
from memoguard.sim.eval.backends import LocalBackend, RayBackend, check_ray_address, make_backend
from memoguard.sim.eval.evaluate import evaluate, read_results, summarise
from memoguard.sim.scenarios.scenario import load_scenarios
from memoguard.sim.eval.runspec import RunSpec

try:
    import ray
except ImportError:
    ray = None

ROOT = Path(__file__).resolve().parents[3]
PAPER = ("top1_reuse", "threshold_reuse", "always_reasoning", "memo_guard")

pytestmark = pytest.mark.solo  # Ray instances and killed sweeps: not beside other tests


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """18 trap scenarios written as files, and a nominal bank."""
    import random
    from memoguard.sim.scenarios.families import FAMILIES
    from memoguard.sim.scenarios.generate import generate_family
    from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank, make_traps, write_trap_tree
    root = tmp_path_factory.mktemp("sweep")
    rng = random.Random(5)
    clean = [s for fam in FAMILIES.values() for s in generate_family(fam, 2, rng)]
    build_bank(clean, NOMINAL_BANK_POLICIES, 3, 0, RunSpec(), progress=False).save(root / "bank.json")
    write_trap_tree(make_traps(clean, 1), root / "traps")
    return load_scenarios([root / "traps"]), RunSpec(bank_path=str(root / "bank.json")), root


@pytest.fixture(scope="module")
def ray_cluster():
    """A local Ray instance for this module; its GCS address (HOST:PORT) for command-line drivers."""
    if ray is None:
        pytest.skip("Ray is not installed (pip install 'memoguard[ray]')")
    ray.init(address="local", num_cpus=2, object_store_memory=100 * 1024 * 1024, include_dashboard=False,
             logging_level="warning")
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the fault-injecting policies below
    yield ray.get_runtime_context().gcs_address
    ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    ray.shutdown()


@pytest.fixture(params=["local", "ray"])
def make(request):  # the tests using it are slow: 2-worker sweeps with injected faults (3-14 s)
    """A 2-worker backend of either kind, given an optional worker_init."""
    if request.param == "ray":
        request.getfixturevalue("ray_cluster")
        return lambda worker_init=None: RayBackend(2, worker_init=worker_init)
    return lambda worker_init=None: LocalBackend(2, worker_init)


# --- fault injection through the backends' worker_init seam -----------------------------------------
def _first(marker: Path) -> bool:
    """True for exactly one caller, across processes."""
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL))
        return True
    except FileExistsError:
        return False


def _raise() -> None:
    raise RuntimeError("injected fault")


def _die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


class _Faulty(FollowPlanner):
    """follow_planner under another name, after a fault when it is built for a trial (always, or once)."""

    def __init__(self, runtime, name, fault, marker):
        if marker is None or _first(marker):
            fault()
        super().__init__(runtime)
        self.name = name


FAULTS = {"raises_always": (_raise, False), "raises_once": (_raise, True),
          "dies_always": (_die, False), "dies_once": (_die, True)}


def install_faults(tmp: str) -> None:
    for name, (fault, once) in FAULTS.items():
        policy_registry.POLICIES.register(name, partial(_Faulty, name=name, fault=fault,
                                                        marker=Path(tmp, name) if once else None), replace=True)


# --- tests -------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_failures_are_retried_then_recorded(make, sweep, tmp_path):
    traps, spec, _ = sweep
    policies = ["follow_planner", *FAULTS]
    out = evaluate(traps[:2], policies, 1, 0, spec, tmp_path / "eval", with_steps=False, progress=False,
                   backend=make(partial(install_faults, str(tmp_path))))
    rows = read_results(tmp_path / "eval" / "results.jsonl")
    assert sorted(r["key"] for r in rows) == sorted({r["key"] for r in rows}) and len(rows) == 2 * len(policies)
    assert (tmp_path / "raises_once").exists() and (tmp_path / "dies_once").exists()  # the faults did happen
    failed = {(r["policy"], r["scenario_id"]): r for r in rows if r.get("error")}
    assert {p for p, _ in failed} == {"raises_always", "dies_always"} and out.failed == len(failed) == 4
    assert all(r["attempts"] == 3 for r in failed.values())
    for (policy, _), r in failed.items():
        if policy == "raises_always":
            assert r["error"] == "RuntimeError: injected fault" and "_raise" in r["traceback"]
        else:
            assert any(word in r["error"] for word in ("killed by SIGKILL", "WorkerCrashedError")), r["error"]
    # a trial that failed once and then ran is exactly the trial that never failed
    plain = lambda r: {k: v for k, v in r.items() if k not in ("key", "policy")}  # noqa: E731
    by = {(r["policy"], r["scenario_id"]): plain(r) for r in rows if not r.get("error")}
    for s in traps[:2]:
        assert by[("raises_once", s.id)] == by[("dies_once", s.id)] == by[("follow_planner", s.id)]
    assert set(out.summary["overall"]) == {"follow_planner", "raises_once", "dies_once"}


@pytest.mark.slow
def test_local_and_ray_summaries_are_byte_identical(ray_cluster, sweep, tmp_path):
    traps, spec, _ = sweep
    for name, backend in (("local", LocalBackend(2)), ("ray", RayBackend(2))):
        evaluate(traps, PAPER, 3, 11, spec, tmp_path / name, progress=False, backend=backend)
    local, on_ray = (tmp_path / "local" / "summary.json").read_bytes(), (tmp_path / "ray" / "summary.json").read_bytes()
    assert local == on_ray and json.loads(local)["overall"]["memo_guard"]["trials"] == 3 * len(traps)
    rows = lambda d: sorted(read_results(tmp_path / d / "results.jsonl"), key=lambda r: r["key"])  # noqa: E731
    assert rows("local") == rows("ray")
    tables = {k: v for k, v in json.loads(local).items() if k != "run"}  # "run" is the manifest, not a table
    assert tables == summarise(rows("local"), PAPER)  # what the file says, not just what the driver saw


def _session_alive(sid: int) -> list[int]:
    """Processes still in session `sid` (the killed command line's pool workers, if any survived it)."""
    alive = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] != "Z":
            alive.append(int(stat.parent.name))
    return alive


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["local", "ray"])
def test_killed_sweep_resumes_with_every_trial_once(kind, sweep, tmp_path, request):
    traps, spec, root = sweep
    args = [sys.executable, "-m", "memoguard.viz.cli", "eval", str(root / "traps"), "--policies", "paper", "--memory",
            spec.bank_path, "--trials", "30", "--seed", "4", "--workers", "2", "--out", str(tmp_path / "eval"),
            "--backend", kind]
    # on Ray: killed while connected to a running cluster (HOST:PORT), resumed on a Ray instance of its own
    first = args + (["--ray-address", request.getfixturevalue("ray_cluster")] if kind == "ray" else [])
    results, total = tmp_path / "eval" / "results.jsonl", len(traps) * len(PAPER) * 30
    proc = subprocess.Popen(first, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not (results.exists() and results.stat().st_size > 0) and time.monotonic() < deadline:
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        if kind == "local":  # the pool workers notice the dead driver and go
            deadline = time.monotonic() + 10
            while _session_alive(proc.pid) and time.monotonic() < deadline:
                time.sleep(0.1)
            assert not _session_alive(proc.pid)
    finally:
        if _session_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.stderr.close()
    before = len(read_results(results))
    assert 0 < before < total
    rerun = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{total - before} trials run, {before} already done, 0 failed" in rerun.stdout
    keys = [r["key"] for r in read_results(results)]
    assert len(keys) == len(set(keys)) == total
    reference = evaluate(traps, PAPER, 30, 4, spec, tmp_path / "reference", progress=False)
    assert (tmp_path / "eval" / "summary.json").read_bytes() == (reference.out_dir / "summary.json").read_bytes()


def test_backend_ray_without_ray_says_how_to_install(sweep, tmp_path):
    _, _, root = sweep
    code = "import sys; sys.modules['ray'] = None; from memoguard.viz.cli import main; sys.exit(main(sys.argv[1:]))"
    r = subprocess.run([sys.executable, "-c", code, "eval", str(root / "traps"), "--policies", "follow_planner",
                        "--backend", "ray", "--out", str(tmp_path / "e")], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "memoguard: error: --backend ray needs Ray, which is not installed: pip install 'memoguard[ray]'"]
    assert not (tmp_path / "e").exists()


@pytest.mark.parametrize("address", ["auto", "ray://head:10001", "10.0.0.7:6379", "[::1]:6379"])
def test_ray_addresses_accepted(address):
    if ray is None:
        pytest.skip("Ray is not installed (pip install 'memoguard[ray]')")
    backend = make_backend("ray", 2, address)  # validates the address; connects only when a sweep opens
    assert isinstance(backend, RayBackend) and (backend.address, backend.workers) == (address, 2)


@pytest.mark.parametrize("address", ["head", "ray://head", "http://head:8265", "head:port", ""])
def test_ray_addresses_rejected(address):
    with pytest.raises(MemoGuardError, match="--ray-address"):
        check_ray_address(address)


def test_ray_address_needs_the_ray_backend():
    with pytest.raises(MemoGuardError, match="--ray-address needs --backend ray"):
        make_backend("local", 2, "auto")
