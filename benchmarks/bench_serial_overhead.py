"""Serial physical trials against the bare physics they simulate (target: wall ≤ 1.6× physics; docs/performance.md).

    python benchmarks/bench_serial_overhead.py TRAPS_DIR --bank BANK [--trials 12] [--repeats 3]

Runs `--trials` physical trials in this process (trap files of TRAPS_DIR in sorted order, every
eighth from the fifth, the four paper policies in turn, seed 0). Each trial is first run once with
its drives recorded: the state at the start of every `drive_edge` and every physics chunk's controls
and wheel friction (a proxy for `sim.physics.drive`'s `mujoco` module). Then, `--repeats` times: every trial
is timed, and its recorded chunks are replayed as raw `mj_step(m, d, nstep)` on the exported scene
(MJCF reopened, sensors off, as inside the drive's chunks) — the same steps the trial simulated,
without the 50 Hz controller, sensing, EKF and supervisor. Printed per repeat and as medians: wall
time of the trials and of their drives over the replayed physics, and the median trial. Last, the
floor the scene's physics sets for a sweep (`--sweep` trials like these on `--cores` cores, scaling
perfectly, with no controller at all): what any executor, batched or not, cannot beat at this timestep.

Then the same recorded physics stepped in lockstep through `mujoco.batch.Batch` (`--batch-sizes`,
`--cores` C threads, persistent): each of N simulations of a trial's scene replays that trial's chunks
(controls through `bind('ctrl')`, wheel friction through `expand('dof_frictionloss')`, one `step` per
50 Hz tick), trials in turn until N × steps reaches `--batch-steps`. Simulation 0 must end every drive
bit-identical to the serial replay (checked). Printed per N: simulated steps/s and the physical trials/s
they amount to — the ceiling of a batched executor whose controller, sensing and EKF cost nothing.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco.batch import Batch

import memoguard.sim.physics.drive as drive_module
import memoguard.sim.worlds.physical_world as physical_world
from memoguard.policies import PAPER_POLICIES, make_policy
from memoguard.sim.worlds.runner import run_episode, trial_seed
from memoguard.sim.eval.runspec import RunSpec, build_runtime, make_world
from memoguard.sim.scenarios.scenario import load_scenario

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


class _Recorder:
    """Stands in for `mujoco` inside `sim.physics.drive`: records what every `mj_step` chunk was given."""

    def __init__(self):
        self.drives: list[tuple[np.ndarray, list]] = []

    def __getattr__(self, name):
        return getattr(mujoco, name)

    def start(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        state = np.empty(mujoco.mj_stateSize(m, _STATE))
        mujoco.mj_getState(m, d, state, _STATE)
        self.drives.append((state, []))

    def mj_step(self, m, d, nstep=1):
        self.drives[-1][1].append((d.ctrl.copy(), m.dof_frictionloss.copy(), nstep))
        mujoco.mj_step(m, d, nstep)


def _run(world, runtime, path: Path, policy: str):
    scenario = load_scenario(path, runtime.config)
    return run_episode(world, make_policy(policy, runtime), scenario, trial_seed(0, scenario.id, 0))


def _record(world, runtime, path: Path, policy: str):
    """(exported scene MJCF, recorded drives) of one trial."""
    recorder, drive_edge = _Recorder(), physical_world.drive_edge

    def recorded(scene, data, *args, **kwargs):
        recorder.start(scene.model, data)
        return drive_edge(scene, data, *args, **kwargs)
    physical_world.drive_edge, drive_module.mujoco = recorded, recorder
    try:
        _run(world, runtime, path, policy)
    finally:
        physical_world.drive_edge, drive_module.mujoco = drive_edge, mujoco
    return world.scene.to_xml(), recorder.drives


def _start(m: mujoco.MjModel, state: np.ndarray) -> mujoco.MjData:
    """A fresh MjData at a recorded drive start."""
    d = mujoco.MjData(m)
    mujoco.mj_setState(m, d, state, _STATE)
    mujoco.mj_forward(m, d)
    return d


def _step_chunks(m: mujoco.MjModel, d: mujoco.MjData, chunks) -> None:
    """One drive's recorded chunks as raw mj_step."""
    for ctrl, friction, nstep in chunks:
        d.ctrl[:] = ctrl
        m.dof_frictionloss[:] = friction
        mujoco.mj_step(m, d, nstep)


def _bare_model(xml: str) -> mujoco.MjModel:
    """The exported scene reopened, sensors off (as inside the drive's chunks)."""
    m = mujoco.MjModel.from_xml_string(xml)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
    return m


def _replay(xml: str, drives) -> float:
    """Seconds of raw mj_step over the recorded chunks, sensors off."""
    m = _bare_model(xml)
    wall = 0.0
    for state, chunks in drives:
        d = _start(m, state)
        t0 = time.perf_counter()
        _step_chunks(m, d, chunks)
        wall += time.perf_counter() - t0
    return wall


def _batched(xml: str, drives, nsim: int, nthread: int, budget: int) -> tuple[int, float]:
    """(steps, seconds) of `nsim` lockstep copies replaying `drives` until nsim × steps ≥ `budget`."""
    m = _bare_model(xml)
    batch = Batch(m, nsim, nthread=nthread, persistent=True)
    ctrl, friction_loss = batch.bind("ctrl"), batch.expand("dof_frictionloss")
    d, steps, wall = mujoco.MjData(m), 0, 0.0
    for state, chunks in drives:
        mujoco.mj_setState(m, d, state, _STATE)
        for field in ("qpos", "qvel", "act", "qacc_warmstart", "time", "ctrl"):
            batch.bind(field)[:] = getattr(d, field)
        batch.forward()
        t0 = time.perf_counter()
        for c, f, nstep in chunks:
            ctrl[:] = c
            friction_loss[:] = f
            batch.step(nstep=nstep)
            steps += nstep
        wall += time.perf_counter() - t0
        serial = _start(m, state)  # the same drive, one mj_step loop
        _step_chunks(m, serial, chunks)
        if not np.array_equal(batch.bind("qpos")[0], serial.qpos):
            raise SystemExit(f"batched physics differs from the serial replay (nsim {nsim})")
        if steps * nsim >= budget:
            break
    return steps * nsim, wall


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("traps")
    ap.add_argument("--bank", required=True)
    ap.add_argument("--trials", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sweep", type=int, default=720, help="trials of the sweep whose physics floor is printed")
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--batch-sizes", default="1,8,32,128", help="lockstep batch sizes of the batched-physics part")
    ap.add_argument("--batch-steps", type=int, default=3_000_000, help="simulated steps per batch size")
    args = ap.parse_args()
    files = sorted(Path(args.traps).rglob("*.json"))[4::8][:args.trials]
    trials = [(f, PAPER_POLICIES[i % len(PAPER_POLICIES)]) for i, f in enumerate(files)]
    spec = RunSpec(world="physical", bank_path=args.bank)
    runtime, world = build_runtime(spec), make_world(spec)
    recorded = [_record(world, runtime, *t) for t in trials]
    rows = []
    for rep in range(args.repeats):
        trial_s, drive_s, physics_s, per_trial = 0.0, 0.0, 0.0, []
        for (path, policy), (xml, drives) in zip(trials, recorded):
            drive_walls, drive_edge = [], physical_world.drive_edge

            def timed(*a, **kw):
                traversal = drive_edge(*a, **kw)
                drive_walls.append(traversal.wall_time_s)
                return traversal
            physical_world.drive_edge = timed
            t0 = time.perf_counter()
            _run(world, runtime, path, policy)
            per_trial.append(time.perf_counter() - t0)
            physical_world.drive_edge = drive_edge
            physics_s += _replay(xml, drives)
            trial_s, drive_s = trial_s + per_trial[-1], drive_s + sum(drive_walls)
        rows.append((trial_s / physics_s, drive_s / physics_s, trial_s, physics_s, statistics.median(per_trial)))
        print(f"repeat {rep}: trials/physics {rows[-1][0]:.3f}  drives/physics {rows[-1][1]:.3f}  "
              f"trials {trial_s:.2f} s  physics {physics_s:.2f} s  median trial {rows[-1][4]:.2f} s", flush=True)
    med = [statistics.median(c) for c in zip(*rows)]
    print(f"median of {args.repeats}: trials/physics {med[0]:.3f}  drives/physics {med[1]:.3f}  trials {med[2]:.2f} s  "
          f"physics {med[3]:.2f} s  median trial {med[4]:.2f} s ({len(trials)} trials, one process)")
    steps = sum(nstep for _, drives in recorded for _, chunks in drives for _, _, nstep in chunks)
    per_trial = med[3] / len(trials)
    print(f"bare physics: {steps / len(trials):,.0f} steps per trial at {steps / med[3]:,.0f} steps/s, {per_trial:.2f} s; "
          f"a {args.sweep}-trial sweep on {args.cores} cores needs >= {per_trial * args.sweep / args.cores:.0f} s of "
          f"physics alone ({args.sweep / (per_trial * args.sweep / args.cores):.2f} trials/s at most)")
    serial_rate = steps / med[3]
    for nsim in (int(n) for n in args.batch_sizes.split(",")):
        total, wall = 0, 0.0
        for xml, drives in recorded:
            s, w = _batched(xml, drives, nsim, args.cores, args.batch_steps - total)
            total, wall = total + s, wall + w
            if total >= args.batch_steps:
                break
        rate = total / wall
        print(f"batched physics, {nsim:>3} simulations on {args.cores} threads: {rate:,.0f} steps/s "
              f"({rate / serial_rate:.2f}x serial mj_step), {rate / (steps / len(trials)):.2f} physical trials/s "
              f"with a free controller")


if __name__ == "__main__":
    main()
