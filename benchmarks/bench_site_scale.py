"""A ~100-node site at scale: importing it, generating, banking and evaluating on it, building its scenes,
and the depot's MuJoCo cost, each against a paper family measured in the same run.

    python benchmarks/bench_site_scale.py [--noise 0.15] [--per-family 30] [--builds 10] [--steps 5000] [--keep DIR]

Writes bench_site_scene.py's 30 x 50 m warehouse at 3 cm (1000 x 1667 px) and a Nav2 Route Server graph
of 98 waypoints along its seven aisles (3.5 m apart; junctions where the three cross aisles meet them,
109 corridors, each once each way; the importer checks every lane straight and free at the robot's half
width plus margin, and a refusal stops the benchmark). Then:

1. `memoguard site import` on it: a fresh process end to end, then `import_site` in this process (its
   first call looks the energy model up: the calibration hash builds the calibration scenes, and a hash
   the shipped fit does not match calibrates, minutes) and again (warm).
2. `scenarios generate --family ... --per-family N`, `memory build --trials 10` on the filtered scenarios
   and a graph-world `eval --policies paper --trials 3` on the traps, each a fresh process, for the
   warehouse and for the paper family Alternate_Path at the same N: wall and CPU seconds, per scenario,
   as a ratio; the counts and the warehouse's table.
3. `build_scene` per trial, as the physical world calls it: a site's first trial (its layout with beacons
   and its wall boxes, cached per grid, then the build) and the next trials on other scenarios
   of the site, against Alternate_Path's.
4. Bare `mj_step` (sensors off, as inside the drive's chunks; and on) with the robot idle at its start
   on the depot (../shared/sites/depot, imported, 5 scenarios generated), the warehouse and
   Alternate_Path, best of alternating rounds; the scenes' geom counts and the step's kinematics and
   collision time (`mjData.timer`).

Prints the numbers and ratios, asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_site_scene import DEPOT, warehouse

REPO = Path(__file__).resolve().parents[1]
PAPER_FAMILY = REPO / "models" / "families" / "alternate_path.toml"
AISLES = [2.0 + 4.0 * k for k in range(7)]
"""The warehouse's aisle centre lines (bench_site_scene.warehouse)."""
STOPS = [2.5, 6.0, 9.5, 13.0, 16.5, 20.0, 23.5, 26.5, 30.0, 33.5, 37.0, 40.5, 44.0, 47.0]
"""Waypoints along every aisle; 2.5, 26.5 and 47.0 are on the cross aisles (the junctions)."""
CROSS = (0, 7, 13)
BANK_TRIALS, EVAL_TRIALS = 10, 3
ROUNDS = 3


def route_graph(path: Path) -> tuple[int, int]:
    """Write the warehouse's route graph (Nav2 Route Server GeoJSON); (nodes, corridors)."""
    ids = {(i, j): i * len(STOPS) + j for i in range(len(AISLES)) for j in range(len(STOPS))}
    at = {n: [STOPS[j], AISLES[i]] for (i, j), n in ids.items()}
    features = [{"type": "Feature", "properties": {"id": n}, "geometry": {"type": "Point", "coordinates": at[n]}}
                for n in ids.values()]
    pairs = [(ids[i, j], ids[i, j + 1]) for i in range(len(AISLES)) for j in range(len(STOPS) - 1)]
    pairs += [(ids[i, j], ids[i + 1, j]) for i in range(len(AISLES) - 1) for j in CROSS]
    for k, (a, b) in enumerate(p for pair in pairs for p in (pair, pair[::-1])):
        features.append({"type": "Feature", "properties": {"id": 10000 + k, "startid": a, "endid": b},
                         "geometry": {"type": "LineString", "coordinates": [at[a], at[b]]}})
    path.write_text(json.dumps({"type": "FeatureCollection", "name": path.stem, "features": features}))
    return len(ids), len(pairs)


def cli(*args: str | Path) -> tuple[float, float, str]:
    """(wall s, CPU s, stdout) of `memoguard ARGS` in a fresh process; a failure stops the benchmark."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "memoguard", *map(str, args)], capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode:
        sys.exit(f"memoguard {' '.join(map(str, args))}: exit {done.returncode}\n{done.stderr}")
    return wall, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime, done.stdout


def count(folder: Path) -> int:
    return sum(1 for _ in folder.rglob("scenario_*.json"))


def import_warehouse(folder: Path, noise: float) -> Path:
    """Section 1; returns the family file."""
    yaml, _, _ = warehouse(folder, noise)
    graph = folder / "warehouse.geojson"
    nodes, corridors = route_graph(graph)
    print(f"1. site import: warehouse 30 x 50 m at 3 cm (noise {noise}), {nodes} nodes, {corridors} corridors")
    from memoguard.sim.physics.calibrate import default_cache_dir
    from memoguard.sim.physics.settings import CALIBRATION_SEED, CALIBRATION_TRIALS, PhysicsConfig
    from memoguard.sim.physics.shipped_calibration import plan_hash, shipped
    from memoguard.sim.sites.importer import import_site

    start = time.perf_counter()
    code = plan_hash(CALIBRATION_TRIALS, CALIBRATION_SEED, PhysicsConfig())
    lookup = time.perf_counter() - start
    if (shipped() or {}).get("model_hash") == code:
        fit = "the shipped fit matches this code"
    elif (default_cache_dir() / f"{code}.json").is_file():
        fit = "the shipped fit does not match this code; its calibration is cached on disk"
    else:
        fit = "no fit for this code yet: the first import calibrates (about 3 min), later ones read its cache"
    print(f"  energy model: {fit}")
    wall, cpu, _ = cli("site", "import", yaml, "--graph", graph, "--out", folder / "cli.toml")
    print(f"  {'fresh process (CLI)':<34} {wall:7.2f} s wall {cpu:6.2f} s CPU")
    start = time.perf_counter()
    site = import_site(yaml, graph, folder / "warehouse.toml", name="Warehouse")
    first = time.perf_counter() - start
    start = time.perf_counter()
    import_site(yaml, graph, folder / "again.toml", name="Warehouse")
    warm = time.perf_counter() - start
    print(f"  {'in process, first':<34} {lookup + first:7.2f} s   (of which the calibration hash {lookup:.2f} s)")
    print(f"  {'in process, again':<34} {warm:7.2f} s   target <= 10 s")
    for line in site.choices + site.warnings:
        print(f"    {line[:150]}")
    return site.out


def pipeline(family: Path, folder: Path, per_family: int) -> dict[str, tuple[float, float, int]]:
    """Section 2 for one family: stage → (wall s, CPU s, scenarios it worked on)."""
    gen, bank, ev = folder / "scenarios", folder / "bank.npz", folder / "eval"
    out = {}
    wall, cpu, text = cli("scenarios", "generate", "--family", family, "--out", gen, "--per-family", per_family)
    out["generate"] = (wall, cpu, count(gen / "clean"))
    print(f"  {family.stem}: {count(gen / 'clean')} clean, {count(gen / 'filtered')} filtered, "
          f"{count(gen / 'traps')} traps; {text.strip().splitlines()[-1].split('; ')[-1]}")
    wall, cpu, _ = cli("memory", "build", "--scenarios", gen / "filtered", "--trials", BANK_TRIALS, "--out", bank)
    out[f"memory build --trials {BANK_TRIALS}"] = (wall, cpu, count(gen / "filtered"))
    wall, cpu, _ = cli("eval", gen / "traps", "--policies", "paper", "--memory", bank, "--trials", EVAL_TRIALS,
                       "--out", ev)
    out[f"eval paper --trials {EVAL_TRIALS}"] = (wall, cpu, count(gen / "traps"))
    return out


def print_pipelines(site: dict, paper: dict) -> None:
    print(f"  {'stage':<26} {'warehouse wall/CPU s':>21} {'per scen.':>9} {'paper wall/CPU s':>17} "
          f"{'per scen.':>9} {'ratio/scen. (CPU)':>17}")
    for stage in site:
        (sw, sc, sn), (pw, pc, pn) = site[stage], paper[stage]
        print(f"  {stage:<26} {sw:>12.1f} / {sc:>6.1f} {sc / sn:>9.3f} {pw:>8.1f} / {pc:>6.1f} {pc / pn:>9.3f} "
              f"{(sc / sn) / (pc / pn):>17.2f}")


def scene_builds(site_dir: Path, paper_dir: Path, builds: int):
    """Section 3; returns (energy model, {label: a scene}) for section 4."""
    from memoguard.sim.geometry.placement import layout_of
    from memoguard.sim.physics.scene import _grid_walls, build_scene, trial_debris_rng
    from memoguard.sim.physics.settings import CALIBRATION_SEED, CALIBRATION_TRIALS, PhysicsConfig
    from memoguard.sim.physics.shipped_calibration import energy_model
    from memoguard.sim.scenarios.scenario import load_scenario

    from scipy import ndimage, spatial  # noqa: F401  (imported before the clock starts: once a process, not a trial)

    cfg = PhysicsConfig()
    energy = energy_model(CALIBRATION_TRIALS, CALIBRATION_SEED, cfg)
    print("3. build_scene per trial (as the physical world calls it: the trial's debris, the energy model)")
    rows, scenes = {}, {}
    for label, folder in (("warehouse", site_dir), ("Alternate_Path", paper_dir)):
        files = sorted((folder / "scenarios" / "clean").rglob("scenario_*.json"))[:builds + 1]
        start = time.perf_counter()
        scenarios = [load_scenario(f) for f in files]
        load = (time.perf_counter() - start) / len(files)
        start = time.perf_counter()
        grid = layout_of(scenarios[0]).grid
        lay = time.perf_counter() - start
        start = time.perf_counter()
        if grid is not None:
            _grid_walls(grid)  # the first build's wall boxes, timed on their own
        walls = time.perf_counter() - start
        times = []
        for k, scenario in enumerate(scenarios):
            start = time.perf_counter()
            scene = build_scene(scenario, trial_debris_rng(scenario, k), cfg, energy=energy)
            times.append(time.perf_counter() - start)
        scenes[label] = scene
        first = lay + walls + times[0]
        rows[label] = (load, lay, walls, times[0], first, statistics.median(times[1:]), max(times[1:]),
                       scene.model.ngeom)
    print(f"  {'family':<16} {'load file':>9} {'layout':>7} {'walls':>7} {'build':>7} {'1st trial':>9} "
          f"{'next trials (median, max)':>26} {'geoms':>6}")
    for label, (load, lay, walls, build, first, median, worst, ngeom) in rows.items():
        print(f"  {label:<16} {load:>8.3f}s {lay:>6.3f}s {walls:>6.3f}s {build:>6.3f}s {first:>8.3f}s "
              f"{median:>17.3f}s, {worst:.3f}s {ngeom:>6}")
    site, paper = rows["warehouse"], rows["Alternate_Path"]
    print(f"  warehouse / Alternate_Path: first trial {site[4] / paper[4]:.0f}x, next trials {site[5] / paper[5]:.1f}x; "
          f"target <= 1 s per trial (the first pays the site's layout and walls, once per grid and process)")
    return energy, scenes


def step_rate(scene, steps: int, sensors: bool) -> tuple[float, float, float]:
    """(bare mj_step per second, µs of it in kinematics, in collision), the robot idle at the scenario's start."""
    import mujoco

    from memoguard.sim.physics.drive import start_sim

    model = scene.model
    flags = model.opt.disableflags
    if not sensors:
        model.opt.disableflags = flags | int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    data = start_sim(scene, scene.scenario.start_node)
    data.ctrl[:] = 0.0
    mujoco.mj_forward(model, data)
    start = time.perf_counter()
    mujoco.mj_step(model, data, steps)
    rate = steps / (time.perf_counter() - start)
    model.opt.disableflags = flags
    per_step = [data.timer[int(t)].duration / max(data.timer[int(t)].number, 1) * 1e6
                for t in (mujoco.mjtTimer.mjTIMER_POS_KINEMATICS, mujoco.mjtTimer.mjTIMER_POS_COLLISION)]
    return rate, *per_step


def depot_scene(folder: Path, energy):
    """The depot imported, five scenarios generated, its first clean scenario's scene."""
    from memoguard.sim.physics.scene import build_scene, trial_debris_rng
    from memoguard.sim.scenarios.scenario import load_scenario

    cli("site", "import", DEPOT, "--graph", DEPOT.parent / "depot_graph.geojson", "--out", folder / "depot.toml")
    cli("scenarios", "generate", "--family", folder / "depot.toml", "--out", folder / "scenarios", "--per-family", 5)
    scenario = load_scenario(min((folder / "scenarios" / "clean").rglob("scenario_*.json")))
    return build_scene(scenario, trial_debris_rng(scenario, 0), energy=energy)


def step_rates(scenes: dict, steps: int) -> None:
    print(f"4. bare mj_step, robot idle at its start, {steps} steps, best of {ROUNDS} alternating rounds")
    rates = {label: [(0.0, 0.0, 0.0), (0.0, 0.0, 0.0)] for label in scenes}
    for _ in range(ROUNDS):
        for label, scene in scenes.items():
            for k, sensors in enumerate((False, True)):
                rates[label][k] = max(rates[label][k], step_rate(scene, steps, sensors))
    base = [r[0] for r in rates["Alternate_Path"]]
    print(f"  {'scene':<16} {'geoms':>6} {'wall boxes':>10} {'sensors off /s':>14} {'vs paper':>8} "
          f"{'µs kinem./collis.':>18} {'sensors on /s':>14} {'vs paper':>8}")
    for label, scene in scenes.items():
        (off, kinematics, collision), (on, _, _) = rates[label]
        print(f"  {label:<16} {scene.model.ngeom:>6} {len(scene.wall_boxes):>10} {off:>14.0f} {off / base[0]:>8.2f} "
              f"{kinematics:>10.1f} / {collision:>5.1f} {on:>14.0f} {on / base[1]:>8.2f}")
    if "depot" in rates:
        print(f"  depot / Alternate_Path (sensors off): {rates['depot'][0][0] / base[0]:.0%}; target >= 50 %")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--noise", type=float, default=0.15, help="the warehouse's jagged wall share (default 0.15)")
    parser.add_argument("--per-family", type=int, default=30)
    parser.add_argument("--builds", type=int, default=10, help="scene builds after the first (default 10)")
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--keep", type=Path, help="work in this folder and keep it (default: a temporary one)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        site_dir, paper_dir, depot_dir = root / "warehouse", root / "paper", root / "depot"
        for d in (site_dir, paper_dir, depot_dir):
            d.mkdir(parents=True, exist_ok=True)
        family = import_warehouse(site_dir, args.noise)
        print(f"2. generate (--per-family {args.per_family}), bank, evaluate; each a fresh process, 1 worker")
        site = pipeline(family, site_dir, args.per_family)
        paper = pipeline(PAPER_FAMILY, paper_dir, args.per_family)
        print_pipelines(site, paper)
        print("  warehouse eval table (graph world, all traps):")
        table = (site_dir / "eval" / "table.md").read_text().splitlines()
        first = next(k for k, line in enumerate(table) if line.startswith("|"))
        for line in table[first:]:
            if not line.startswith("|"):
                break
            print(f"    {line}")
        energy, scenes = scene_builds(site_dir, paper_dir, args.builds)
        if DEPOT.is_file():
            scenes = {"depot": depot_scene(depot_dir, energy)} | scenes
        step_rates(scenes, args.steps)


if __name__ == "__main__":
    main()
