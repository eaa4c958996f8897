"""A fast start: the graph-world path never loads the physical stack (mujoco, rerun, scipy through filterpy's
EKF), and `--help` loads neither that nor requests, networkx or numpy. Checked in a fresh interpreter's sys.modules."""

from __future__ import annotations

import json
import subprocess
import sys

from conftest import fixture_path
from memoguard.sim.eval.pipeline import NOMINAL_BANK_POLICIES, build_bank
from memoguard.sim.eval.runspec import RunSpec
from memoguard.sim.scenarios.scenario import load_scenario

PHYSICAL_STACK = ("mujoco", "rerun", "scipy", "filterpy")


def _loaded_after(code: str) -> set[str]:
    probe = (f"import sys\n{code}\nimport json\n"
             "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def test_a_graph_world_run_never_imports_the_physical_stack(tmp_path):
    scenario = fixture_path("golden_linear_corridor.json")
    bank = tmp_path / "bank.npz"
    build_bank([load_scenario(scenario)], NOMINAL_BANK_POLICIES, 2, 0, RunSpec(), progress=False).save(bank)
    run = ["run", "--world", "graph", "--policy", "memo_guard", "--memory", str(bank), str(scenario),
           "--out", str(tmp_path / "trial.json")]
    loaded = _loaded_after(f"from memoguard.viz.cli import main\nassert main({run!r}) in (0, None)")
    assert (tmp_path / "trial.json").is_file()
    assert loaded.isdisjoint(PHYSICAL_STACK), sorted(loaded & set(PHYSICAL_STACK))


def test_help_loads_only_the_command_line():
    loaded = _loaded_after("from memoguard.viz.cli import main\n"
                           "try:\n    main(['--help'])\nexcept SystemExit:\n    pass")
    assert loaded.isdisjoint(PHYSICAL_STACK + ("requests", "networkx", "numpy")), sorted(loaded)


def test_a_physical_command_does_not_probe_for_an_opengl_backend(tmp_path):
    out = tmp_path / "scene.xml"
    loaded = _loaded_after("from memoguard.viz.cli import main\n"
                           f"assert main(['scene', {str(fixture_path('golden_linear_corridor.json'))!r}, "
                           f"'--out', {str(out)!r}]) in (0, None)")
    assert out.is_file() and "mujoco" in loaded
    assert "glfw" not in loaded, "import mujoco probed for a GL backend"
