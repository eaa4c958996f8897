"""A cheaper scene: raw physics of mission scenes as built today vs. proposed (docs/performance.md).

    python benchmarks/bench_scene.py [--repeats R] [--scenarios FILE ...] [--check | --check-only]
    python benchmarks/bench_scene.py --compare-tables TODAY.json CANDIDATE.json [CONTROL.json ...]

Part 1 (always). Each mission scene is exported as MJCF (`export_scene_xml`, what `memoguard scene`
writes) and reopened; the proposed changes are applied to that MJCF's spec in memory (`cheapen`):

* filter  — contype/conaffinity so that only robot–world pairs can collide: walls, debris, barriers
  (conaffinity 1) and the floor (conaffinity 3) have contype 0, so no two static geoms ever pass the
  filter; the chassis (contype 1) meets walls, debris, barriers and the floor; wheels and caster
  (contype 2) meet only the floor — they sit inside the chassis footprint, below its top, so they
  cannot reach a wall or a piece of debris before the chassis does. This also removes the only
  non-analytic pair type of the scene (wheel cylinder vs box: general convex collision).
  Rangefinders are unaffected: the rangefinder's `mj_ray` ignores contype/conaffinity (it takes no
  geom-group mask, so it sees every geom, visual ones included, except the robot body's own); each
  scene is checked for identical readings in every traced state.
* dt      — a larger physics timestep (it must divide the 20 ms control period).

Every variant replays the same recorded controller trace (the 50 Hz voltages and wheel friction of
real `drive_edge` crossings on today's scene: a clear, a partially blocked and a blocked corridor
when the scenario has them), sensors off as inside the drive's chunks, `mj_step(m, d, nstep)` per
control tick. The variants are timed interleaved in short blocks, on the thread's CPU clock, best
of R, so other load on the machine hits all of them alike: the ratios are the figures to read.
Printed per scene: raw steps/s, simulated seconds per CPU second, their ratios to today; candidate
geom pairs per step (pairs the broadphase/midphase hand to the contact filter, counted with a
`mjcb_contactfilter` that applies the built-in bitmask rule), pairs that pass the filter
(narrowphase tests), and contacts (`d.ncon`) and constraint rows (`d.nefc`) per step.

Part 2 (`--check`, ~20 s). The robot's behaviour and energy on the proposed scene at each candidate
timestep against today's, with the real controller (`drive_edge`, ground-truth pose), on 15
crossings (clear, partially blocked, blocked; drawn and generated layouts; costs 1-7): per crossing
the outcome, energy units, simulated time and final-pose offset; and for scale, today's scene
driven from a start displaced by the calibration's docking jitter (3 cm, 5 degrees), variation
the calibration already averages over. Tolerance: `ENERGY_TOL_MAX_PCT`, `ENERGY_TOL_MEAN_PCT`.
The filter at today's 2 ms is checked to be bit-identical to today.

Part 3 (`--compare-tables`). The same question over the whole calibration plan (1080 crossings):
row-by-row outcome and energy of two or more `memoguard calibrate` tables (no simulation here).
"""

from __future__ import annotations

import argparse
import math
import random
import statistics
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

from memoguard.sim.physics.calibrate import START_JITTER, calibration_layouts, uniform_scenario
from memoguard.sim.physics.drive import drive_edge, start_sim
from memoguard.sim.physics.settings import PhysicsConfig
from memoguard.sim.physics.robot import RobotHandles
from memoguard.sim.physics.scene import Scene, build_scene, export_scene_xml, trial_debris_rng

STATIC_PREFIXES = ("wall/", "debris/", "barrier/")
FLOOR_CONTACTS = ("caster", "wheel_left", "wheel_right")
ROBOT_WORLD, ROBOT_FLOOR = 1, 2
"""Collision bits: the chassis against everything solid, wheels and caster against the floor only."""
CONTROL_S = 0.02
TIMESTEPS = tuple(CONTROL_S / n for n in (10, 8, 7, 6, 5, 4, 2, 1))
"""Every timestep that divides the 20 ms control period, from today's 2 ms up (20 ms / n substeps)."""
ENERGY_TOL_MAX_PCT = 2.0
ENERGY_TOL_MEAN_PCT = 1.0
"""Tolerance of a candidate: every crossing keeps its outcome and end room, no crossing's energy moves by
more than 2 % and the mean |dE| stays within 1 %. Both are below what the rest of the system resolves:
the calibrated energy model's own median error on clear crossings is 1.6-1.8 %, and a 2 % shift of the
largest paper cost (7 units) is 0.14 units, under the smallest graph cost step. The docking jitter
row shows the spread the calibration already treats as noise."""


# --- the proposed changes, on a spec ---------------------------------------------------------------
def cheapen(spec: mujoco.MjSpec, filter_contacts: bool = True, timestep: float | None = None,
            sphere_wheels: bool = False, physics_only: bool = False) -> mujoco.MjSpec:
    """Apply the proposal to `spec` (a scene's, or an exported MJCF reopened) in place; returns it.

    Two further candidates, measured but not proposed unless the check below passes them:
    `sphere_wheels` (each wheel a sphere of the tyre's radius, the cylinder's inertia kept: one contact
    per wheel instead of two) and `physics_only` (the visual-only geoms — floor decals, node markers,
    beacons — discarded from the compiled model, as MuJoCo's discardvisual does). Measured on MuJoCo
    4.0.1: sphere wheels ~1.1x steps/s; physics-only ~1.02x but its rangefinder readings differ from
    today's (the rangefinder's `mj_ray` takes no group mask, so visual geoms are in its world).
    """
    if filter_contacts:
        for g in spec.geoms:
            name = g.name
            if name == "floor":
                g.contype, g.conaffinity = 0, ROBOT_WORLD | ROBOT_FLOOR
            elif name.startswith(STATIC_PREFIXES):
                g.contype, g.conaffinity = 0, ROBOT_WORLD
            elif name == "chassis":
                g.contype, g.conaffinity = ROBOT_WORLD, 0
            elif name in FLOOR_CONTACTS:
                g.contype, g.conaffinity = ROBOT_FLOOR, 0
            elif g.contype or g.conaffinity:
                raise ValueError(f"cheapen: unexpected collidable geom {name!r}")
    if sphere_wheels:
        cfg = PhysicsConfig()
        mass, r, hw = cfg.wheel_mass_kg, cfg.wheel_radius_m, cfg.wheel_half_width_m
        across = mass * (3 * r * r + 4 * hw * hw) / 12
        for side in ("left", "right"):
            body, geom = spec.body(f"wheel_{side}"), spec.geom(f"wheel_{side}")
            body.explicitinertial, body.mass = True, mass
            body.ipos, body.iquat, body.inertia = [0, 0, 0], [1, 0, 0, 0], [across, 0.5 * mass * r * r, across]
            geom.type, geom.size = mujoco.mjtGeom.mjGEOM_SPHERE, [r, 0, 0]
    if physics_only:
        spec.discard_visual()
    if timestep is not None:
        if abs(CONTROL_S / timestep - round(CONTROL_S / timestep)) > 1e-9:
            raise ValueError(f"timestep {timestep} does not divide the {CONTROL_S * 1e3:g} ms control period")
        spec.option.timestep = timestep
    return spec


def cheap_scene(scene: Scene, filter_contacts: bool = True, sphere_wheels: bool = False) -> Scene:
    """`scene` (built with the candidate timestep in its PhysicsConfig) with the filter applied and recompiled."""
    spec = cheapen(scene.spec, filter_contacts, sphere_wheels=sphere_wheels)
    model = spec.compile()
    return replace(scene, spec=spec, model=model, handles=RobotHandles.resolve(model, scene.cfg))


# --- recorded controller traces --------------------------------------------------------------------
@dataclass
class Trace:
    label: str
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    """(ticks, 2) motor voltages per 20 ms control tick"""
    friction: np.ndarray
    """(ticks, 2) wheel-joint frictionloss per tick (the terrain under the robot)"""


def record(scene: Scene, u: str, v: str, label: str) -> Trace:
    """Drive u -> v with the real controller on `scene`, recording what it sent to the physics."""
    (ux, uy), (vx, vy) = scene.node_position(u), scene.node_position(v)
    data = start_sim(scene, u, math.atan2(vy - uy, vx - ux))
    qpos, qvel = data.qpos.copy(), data.qvel.copy()
    h, m = scene.handles, scene.model
    ctrl, fric = [], []
    real = mujoco.mj_step

    def spy(model, d, nstep=1):
        if model is m:
            ctrl.append(d.ctrl[list(h.motors)].copy())
            fric.append(model.dof_frictionloss[list(h.wheel_dof)].copy())
        return real(model, d, nstep)

    mujoco.mj_step = spy
    try:
        t = drive_edge(scene, data, u, v)
    finally:
        mujoco.mj_step = real
    return Trace(f"{label} ({t.outcome}, {t.sim_time_s:.0f} s)", qpos, qvel, np.array(ctrl), np.array(fric))


def pick_crossings(scene: Scene) -> list[tuple[str, str, str]]:
    """The first clear, partially blocked and blocked corridor of the scenario, from its lower-sorted end."""
    out, seen = [], set()
    for e in sorted(scene.scenario.edges, key=lambda e: (e.a, e.b)):
        if e.obstacle not in seen:
            seen.add(e.obstacle)
            out.append((e.a, e.b, e.obstacle))
    return out


# --- raw stepping -----------------------------------------------------------------------------------
class Replay:
    """One model replaying traces block by block; accumulates CPU time and steps."""

    def __init__(self, model: mujoco.MjModel, cfg: PhysicsConfig):
        self.m, self.h = model, RobotHandles.resolve(model, cfg)
        self.nstep = round(CONTROL_S / model.opt.timestep)
        self.m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        self.d = mujoco.MjData(model)

    def start(self, tr: Trace) -> None:
        mujoco.mj_resetData(self.m, self.d)
        self.d.qpos[:], self.d.qvel[:] = tr.qpos, tr.qvel
        mujoco.mj_forward(self.m, self.d)

    def run(self, tr: Trace, lo: int, hi: int) -> tuple[int, float]:
        m, d, h, nstep = self.m, self.d, self.h, self.nstep
        motors, dofs = list(self.h.motors), list(h.wheel_dof)
        t0 = time.thread_time()
        for k in range(lo, hi):
            d.ctrl[motors] = tr.ctrl[k]
            m.dof_frictionloss[dofs] = tr.friction[k]
            mujoco.mj_step(m, d, nstep)
        return (hi - lo) * nstep, time.thread_time() - t0


def time_variants(models: dict[str, mujoco.MjModel], traces: list[Trace], cfg: PhysicsConfig,
                  repeats: int, block: int = 25) -> dict[str, tuple[float, float]]:
    """{variant: (best steps per CPU second, best simulated seconds per CPU second)} over all traces."""
    replays = {k: Replay(m, cfg) for k, m in models.items()}
    best = {k: math.inf for k in models}
    steps = {}
    for _ in range(repeats):
        cpu = dict.fromkeys(models, 0.0)
        n = dict.fromkeys(models, 0)
        for tr in traces:
            for r in replays.values():
                r.start(tr)
            for lo in range(0, len(tr.ctrl), block):
                hi = min(len(tr.ctrl), lo + block)
                for k in random.sample(list(replays), len(replays)):  # no variant always runs first
                    s, c = replays[k].run(tr, lo, hi)
                    n[k] += s
                    cpu[k] += c
        for k in models:
            best[k] = min(best[k], cpu[k])
            steps[k] = n[k]
    sim_s = sum(len(tr.ctrl) for tr in traces) * CONTROL_S
    return {k: (steps[k] / best[k], sim_s / best[k]) for k in models}


def pair_counts(model: mujoco.MjModel, traces: list[Trace], cfg: PhysicsConfig) -> tuple[float, float, float, float]:
    """Per physics step: candidate pairs reaching the contact filter, pairs passing it, ncon, nefc."""
    seen = [0, 0]
    ct, ca = model.geom_contype, model.geom_conaffinity

    def bitmask(m, d, g1, g2):  # the built-in rule, counted
        seen[0] += 1
        reject = not (ct[g1] & ca[g2]) and not (ct[g2] & ca[g1])
        seen[1] += not reject
        return int(reject)

    r = Replay(model, cfg)
    ncon = nefc = steps = cand = passed = 0
    mujoco.set_mjcb_contactfilter(bitmask)
    try:
        for tr in traces:
            r.start(tr)
            before = list(seen)  # mj_forward's pass is not a step
            for k in range(len(tr.ctrl)):
                r.d.ctrl[list(r.h.motors)] = tr.ctrl[k]
                r.m.dof_frictionloss[list(r.h.wheel_dof)] = tr.friction[k]
                for _ in range(r.nstep):
                    mujoco.mj_step(r.m, r.d)
                    ncon += r.d.ncon
                    nefc += r.d.nefc
                    steps += 1
            cand += seen[0] - before[0]
            passed += seen[1] - before[1]
    finally:
        mujoco.set_mjcb_contactfilter(None)
    return cand / steps, passed / steps, ncon / steps, nefc / steps


def admitted_pairs(model: mujoco.MjModel) -> tuple[int, int]:
    """Geom pairs the contype/conaffinity bitmask admits: (all, of them between two world-body geoms)."""
    ct, ca, body = model.geom_contype, model.geom_conaffinity, model.geom_bodyid
    ok = ((ct[:, None] & ca[None, :]) | (ct[None, :] & ca[:, None])) != 0
    ok = np.triu(ok, 1)
    static = (body[:, None] == 0) & (body[None, :] == 0)
    return int(ok.sum()), int((ok & static).sum())


def same_ranges(today: mujoco.MjModel, cheap: mujoco.MjModel, traces: list[Trace], cfg: PhysicsConfig) -> bool:
    """Rangefinder readings of `cheap` equal today's in every state of the traces (today's model replayed,
    each state copied into the other model and its sensors evaluated)."""
    h = RobotHandles.resolve(today, cfg)
    sl = slice(h.range_adr, h.range_adr + h.n_ranges)
    r = Replay(today, cfg)
    db = mujoco.MjData(cheap)
    for tr in traces:
        r.start(tr)
        for k in range(len(tr.ctrl)):
            r.run(tr, k, k + 1)
            for m, d in ((today, r.d), (cheap, db)):
                if d is db:
                    d.qpos[:], d.qvel[:] = r.d.qpos, r.d.qvel
                off = m.opt.disableflags
                m.opt.disableflags = off & ~int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
                mujoco.mj_kinematics(m, d)
                mujoco.mj_sensorPos(m, d)
                m.opt.disableflags = off
            if not np.array_equal(r.d.sensordata[sl], db.sensordata[sl]):
                return False
    return True


def mission_scenarios(paths: list[str]):
    """Scenarios from files, else one block_edges trap per paper family generated here (clear, partially
    blocked and blocked corridors), plus the first on a generated layout (circular rooms, panel rings)."""
    if paths:
        from memoguard.sim.scenarios.scenario import load_scenarios
        return load_scenarios(paths)
    from memoguard.sim.scenarios.families import FAMILIES
    from memoguard.sim.scenarios.generate import generate_family
    from memoguard.sim.eval.pipeline import make_traps
    rng = random.Random(0)
    traps = make_traps([s for f in FAMILIES.values() for s in generate_family(f, 3, rng)], 0)
    out, families = [], set()
    for t in traps:
        if t.trap_type == "block_edges" and t.family not in families:
            families.add(t.family)
            out.append(t)
    return out + [replace(out[0], id=out[0].id + "_generated", map_class="Spiral", map_id="Spiral_0")]


def part1(args) -> None:
    cfg = PhysicsConfig()
    print(f"mujoco {mujoco.__version__}; best of {args.repeats} interleaved repeats on the thread CPU clock\n")
    variants = {"today": dict(filter_contacts=False), "filter": {}, "filter+physics-only": dict(physics_only=True),
                "filter+sphere wheels": dict(sphere_wheels=True)}
    variants.update({f"filter dt={dt * 1e3:.3g}ms": dict(timestep=dt) for dt in args.timesteps
                     if abs(dt - cfg.timestep_s) > 1e-12})
    tmp = Path(tempfile.mkdtemp(prefix="bench_scene_"))
    totals = {k: [] for k in variants}
    for scenario in mission_scenarios(args.scenarios):
        path = export_scene_xml(scenario, tmp / f"{scenario.id}.xml", trial_seed=0, cfg=cfg)
        scene = build_scene(scenario, trial_debris_rng(scenario, 0), cfg)
        traces = [record(scene, u, v, f"{u}->{v} {o}") for u, v, o in pick_crossings(scene)]
        models = {k: cheapen(mujoco.MjSpec.from_file(str(path)), **kw).compile() for k, kw in variants.items()}
        today = models["today"]
        ngeom = today.ngeom
        solid = int(np.count_nonzero(today.geom_contype | today.geom_conaffinity))
        rates = time_variants(models, traces, cfg, args.repeats)
        print(f"{scenario.id}: {ngeom} geoms ({solid} collidable); traces: {'; '.join(t.label for t in traces)}")
        same = {k: same_ranges(today, models[k], traces, cfg) for k in ("filter", "filter+physics-only")}
        print(f"  rangefinder readings identical to today's in every traced state: {same}")
        for k in ("today", "filter"):
            a, st = admitted_pairs(models[k])
            print(f"  {k}: the bitmask admits {a} geom pairs, {st} of them static-static (never tested: same body)")
        print(f"  {'variant':20s} {'steps/s':>9s} {'ratio':>6s} {'sim s/s':>8s} {'ratio':>6s}"
              f" {'cand/step':>9s} {'pass/step':>9s} {'ncon':>5s} {'nefc':>5s}")
        base_steps, base_sim = rates["today"]
        for k, m in models.items():
            st, sim = rates[k]
            cand, passed, ncon, nefc = pair_counts(m, traces, cfg)
            totals[k].append((st / base_steps, sim / base_sim))
            print(f"  {k:20s} {st:9.0f} {st / base_steps:6.2f} {sim:8.0f} {sim / base_sim:6.2f}"
                  f" {cand:9.2f} {passed:9.2f} {ncon:5.2f} {nefc:5.1f}")
        print()
    print("geometric mean over scenes (steps/s ratio, simulated-time ratio):")
    for k, v in totals.items():
        g = [math.exp(statistics.fmean(math.log(x[i]) for x in v)) for i in (0, 1)]
        print(f"  {k:20s} {g[0]:5.2f}x {g[1]:6.2f}x")


# --- part 2: behaviour and energy ------------------------------------------------------------------
CROSSINGS = (  # layout, obstacle, cost, debris seed, u, v
    ("Linear_Corridor", "none", 4.0, 0, "Corridor_A", "Corridor_B"),
    ("Alternate_Path", "none", 4.0, 0, "Corridor_F", "Corridor_G"),
    ("Calibration_Spokes", "none", 7.0, 0, "S3", "S5"),
    ("Linear_Corridor", "partial_blockage", 4.0, 1, "Corridor_A", "Corridor_B"),
    ("Linear_Corridor", "partial_blockage", 4.0, 2, "Corridor_A", "Corridor_B"),
    ("Alternate_Path", "partial_blockage", 3.0, 3, "Corridor_F", "Corridor_G"),
    ("Calibration_Spokes", "partial_blockage", 5.0, 1, "S2", "S3"),
    ("Linear_Corridor", "none", 1.0, 0, "Corridor_B", "Corridor_A"),
    ("Calibration_Wheel", "none", 3.0, 0, "W0", "W3"),
    ("Calibration_Spokes", "none", 5.0, 0, "S1", "S4"),
    ("Long_Return_Cost", "partial_blockage", 7.0, 4, "Corridor_C", "Corridor_D"),
    ("Calibration_Wheel", "partial_blockage", 4.0, 5, "W1", "W2"),
    ("Calibration_Spokes", "partial_blockage", 2.0, 6, "S3", "S6"),
    ("Long_Return_Cost", "blocked", 4.0, 0, "Corridor_C", "Corridor_D"),
    ("Calibration_Spokes", "blocked", 3.0, 0, "S1", "S2"),
)


def _drive(scene: Scene, u: str, v: str, jitter: bool = False):
    (ux, uy), (vx, vy) = scene.node_position(u), scene.node_position(v)
    yaw = math.atan2(vy - uy, vx - ux) + (START_JITTER[1] if jitter else 0.0)
    data = start_sim(scene, u, yaw)
    if jitter:
        a = scene.handles.qpos_adr
        data.qpos[a:a + 2] += START_JITTER[0] / math.sqrt(2)
        mujoco.mj_forward(scene.model, data)
    return drive_edge(scene, data, u, v)


def part2(args) -> None:
    base_cfg = PhysicsConfig()
    layouts = calibration_layouts()
    print(f"\nbehaviour and energy check: real controller, ground-truth pose; tolerance: identical outcome, "
          f"|dE| <= {ENERGY_TOL_MAX_PCT:g} % on every crossing, mean |dE| <= {ENERGY_TOL_MEAN_PCT:g} %")
    print(f"{'crossing':52s} {'variant':16s} {'outcome':>10s} {'units':>7s} {'dE %':>6s} {'time s':>7s} "
          f"{'dt s':>5s} {'pose cm':>7s} {'wall s':>6s}")
    worst: dict[str, tuple[float, bool]] = {}
    errors: dict[str, list[float]] = {}
    identical: list[bool] = []
    walls: dict[str, float] = {}
    jit: list[float] = []
    for family, obstacle, cost, seed, u, v in CROSSINGS:
        scenario = uniform_scenario(layouts[family], cost, obstacle)
        label = f"{family} {u}->{v} {obstacle} c{cost:g} s{seed}"
        runs = {}
        today = build_scene(scenario, np.random.default_rng(seed), base_cfg, layout=layouts[family])
        runs["today"] = _drive(today, u, v)
        runs["today, jittered"] = _drive(today, u, v, jitter=True)
        for dt in args.timesteps:
            cfg = replace(base_cfg, timestep_s=dt)
            scene = cheap_scene(build_scene(scenario, np.random.default_rng(seed), cfg, layout=layouts[family]))
            runs[f"filter {dt * 1e3:.3g} ms"] = _drive(scene, u, v)
        for dt in args.sphere_timesteps:
            cfg = replace(base_cfg, timestep_s=dt)
            scene = cheap_scene(build_scene(scenario, np.random.default_rng(seed), cfg, layout=layouts[family]),
                                sphere_wheels=True)
            runs[f"sphere {dt * 1e3:.3g} ms"] = _drive(scene, u, v)
        ref = runs["today"]
        exact = runs.get("filter 2 ms")
        if exact is not None:
            identical.append(exact.final_pose == ref.final_pose and exact.energy_j == ref.energy_j)
        jit.append(abs(runs["today, jittered"].energy_units / ref.energy_units - 1) * 100)
        for k, t in runs.items():
            de = (t.energy_units - ref.energy_units) / ref.energy_units * 100
            dpose = math.dist(t.final_pose[:2], ref.final_pose[:2]) * 100
            print(f"{label:52s} {k:16s} {t.outcome:>10s} {t.energy_units:7.3f} {de:+6.2f} {t.sim_time_s:7.2f} "
                  f"{t.sim_time_s - ref.sim_time_s:+5.2f} {dpose:7.1f} {t.wall_time_s:6.2f}")
            if k.startswith(("filter", "sphere")):
                e, same = worst.get(k, (0.0, True))
                worst[k] = (max(e, abs(de)), same and t.outcome == ref.outcome and t.end_node == ref.end_node)
                errors.setdefault(k, []).append(abs(de))
            walls[k] = walls.get(k, 0.0) + t.wall_time_s
        print()
    if identical:
        print(f"filter at 2 ms bit-identical to today (final pose and energy, every crossing): {all(identical)}")
    print(f"per candidate over {len(CROSSINGS)} crossings: largest and mean |dE| %, outcomes (and end rooms)"
          f" identical; today jittered: largest |dE| {max(jit):.2f} %, mean {statistics.fmean(jit):.2f} %")
    ok = []
    for k, (e, same) in worst.items():
        mean = statistics.fmean(errors[k])
        within = same and e <= ENERGY_TOL_MAX_PCT and mean <= ENERGY_TOL_MEAN_PCT
        verdict = "within tolerance" if within else ""
        print(f"  {k:16s} {e:6.2f} % {mean:5.2f} %  {'yes' if same else 'NO ':3s}  {verdict}")
        if within and k.startswith("filter"):
            ok.append(k)
    print(f"largest filtered timestep within tolerance: {ok[-1] if ok else 'none'}")
    print("drive wall time over all crossings (controller + physics; today = 1): "
          + ", ".join(f"{k} {walls['today'] / w:.2f}x" for k, w in walls.items() if k != "today, jittered"))


# --- part 3: whole calibration tables ------------------------------------------------------------
def compare_tables(paths: list[str]) -> None:
    """Row-by-row comparison of calibration tables of the same plan (every calibration crossing, both
    directions, every cost and edge state): the first is the reference, e.g. today's; the others a
    candidate (the patched code's `memoguard calibrate` table) and a control (today's code with a
    negligible start perturbation, which shows how much a crossing moves for no physical reason)."""
    import json
    tables = [json.loads(Path(p).read_text()) for p in paths]
    ref = tables[0]["edges"]
    print(f"\ncalibration tables against {paths[0]} ({len(ref)} crossings)")
    for path, table in zip(paths[1:], tables[1:]):
        rows = table["edges"]
        if [(r["family"], r["direction"], r["obstacle"], r["battery_cost"]) for r in rows] != \
                [(r["family"], r["direction"], r["obstacle"], r["battery_cost"]) for r in ref]:
            raise SystemExit(f"{path}: not the same plan")
        same = sum(a["outcome"] == b["outcome"] for a, b in zip(ref, rows))
        print(f"  {path}: identical outcomes {same}/{len(ref)}; summary {table['summary']}")
        for obstacle in ("none", "partial_blockage", "blocked"):
            de = [(b["energy_units"] - a["energy_units"]) / a["energy_units"] * 100 for a, b in zip(ref, rows)
                  if a["obstacle"] == obstacle and a["outcome"] == b["outcome"]]
            mag = sorted(map(abs, de))
            print(f"    {obstacle:17s} dE % mean {statistics.fmean(de):+5.2f}"
                  f"  median |dE| {statistics.median(mag):4.2f}"
                  f"  p95 {mag[int(0.95 * (len(mag) - 1))]:5.2f}  max {mag[-1]:5.2f}  (n={len(de)})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenarios", nargs="*", default=[], help="scenario files or folders (default: generated traps)")
    ap.add_argument("--timesteps", type=float, nargs="*", default=list(TIMESTEPS))
    ap.add_argument("--sphere-timesteps", type=float, nargs="*", default=[0.002, 0.004],
                    help="timesteps at which the sphere-wheel candidate is checked")
    ap.add_argument("--check", action="store_true", help="also run the behaviour/energy check (part 2)")
    ap.add_argument("--check-only", action="store_true")
    ap.add_argument("--compare-tables", nargs="+", metavar="TABLE",
                    help="only compare calibration tables (part 3): reference first, then candidates")
    args = ap.parse_args()
    if args.compare_tables:
        compare_tables(args.compare_tables)
        return
    if not args.check_only:
        part1(args)
    if args.check or args.check_only:
        part2(args)


if __name__ == "__main__":
    main()
