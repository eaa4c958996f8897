"""Cost of the localization EKF per control tick, against filterpy's stock EKF and against physics.

    python benchmarks/bench_ekf.py [--ticks N] [--repeats R]

Prints µs per `predict` and per `update` with 1–3 beacons, the same work done by filterpy's stock
`ExtendedKalmanFilter.predict_update` (generic matrices, stacked measurement) and their ratio, and
the EKF's share of a traversal's wall time (~1000 physics steps of 2 ms, a control tick every 10
steps), with physics timed on a minimal differential-drive model (the real scenes add walls, so
their physics is slower and the share smaller).
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace
from types import MappingProxyType

import mujoco
import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from memoguard.sim.physics.ekf import LocalizationEKF
from memoguard.sim.physics.sensing import sense_landmarks, wheel_odometry
from memoguard.sim.physics.sensing_config import LocalizationConfig

STEPS_PER_TRAVERSAL = 1000
STEPS_PER_TICK = 10
TICK_DISTANCE = 0.01  # 0.5 m/s at 50 Hz

ROBOT_XML = """
<mujoco>
  <option timestep="0.002" integrator="implicitfast"/>
  <worldbody>
    <geom type="plane" size="20 20 0.1"/>
    <body name="chassis" pos="0 0 0.06">
      <freejoint/>
      <geom type="box" size="0.18 0.12 0.03" mass="4"/>
      <geom type="sphere" size="0.03" pos="-0.14 0 -0.03" friction="0 0 0"/>
      <body pos="0.05 0.15 -0.01"><joint name="left" axis="0 1 0"/>
        <geom type="cylinder" size="0.05 0.015" euler="90 0 0" mass="0.3"/></body>
      <body pos="0.05 -0.15 -0.01"><joint name="right" axis="0 1 0"/>
        <geom type="cylinder" size="0.05 0.015" euler="90 0 0" mass="0.3"/></body>
    </body>
  </worldbody>
  <actuator>
    <velocity joint="left" kv="2"/><velocity joint="right" kv="2"/>
  </actuator>
</mujoco>
"""


def workload(ticks: int, landmarks_per_tick: int, seed: int = 0):
    """(wheel deltas, detections) per tick along a beaconed corridor, exactly k detections a tick."""
    high = replace(LocalizationConfig().sensing["high"], landmark_detect_prob=1.0, outlier_prob=0.0)
    config = replace(LocalizationConfig(), max_landmarks_per_tick=landmarks_per_tick,
                     sensing=MappingProxyType({**LocalizationConfig().sensing, "high": high}))
    beacons = np.array([(x, side) for x in np.arange(0.0, ticks * TICK_DISTANCE + 10.0, 2.5) for side in (-0.8, 0.8)])
    rng = np.random.default_rng(seed)
    wheel = TICK_DISTANCE / config.wheel_radius
    return [(wheel_odometry(wheel, wheel, rng), sense_landmarks((t * TICK_DISTANCE, 0.0, 0.0), beacons, "high", rng, config))
            for t in range(1, ticks + 1)]


def time_subclass(work) -> tuple[float, float]:
    """µs per predict and per update, each call timed on its own."""
    ekf = LocalizationEKF((0.0, 0.0, 0.0), 0.9)
    clock = time.perf_counter
    predict = update = 0.0
    for wheels, obs in work:
        t0 = clock()
        ekf.predict(*wheels)
        t1 = clock()
        ekf.update(obs)
        t2 = clock()
        predict += t1 - t0
        update += t2 - t1
    return 1e6 * predict / len(work), 1e6 * update / len(work)


def time_stock(work) -> float:
    """µs per tick for filterpy's stock EKF doing the same model: F, Q, then predict_update on stacked z."""
    cfg = LocalizationConfig()
    k = len(work[0][1])
    ekf = ExtendedKalmanFilter(dim_x=3, dim_z=2 * k)
    ekf.P = np.diag([0.07 ** 2, 0.07 ** 2, 0.03 ** 2])
    ekf.x, ekf.B = np.zeros(3), np.eye(3)

    def hx(x, landmarks):
        d = landmarks - x[:2]
        return np.column_stack([np.hypot(d[:, 0], d[:, 1]), np.arctan2(d[:, 1], d[:, 0]) - x[2]]).ravel()

    def jacobian(x, landmarks):
        d = landmarks - x[:2]
        q = (d ** 2).sum(axis=1)
        rho = np.sqrt(q)
        H = np.zeros((2 * len(landmarks), 3))
        H[0::2, 0], H[0::2, 1] = -d[:, 0] / rho, -d[:, 1] / rho
        H[1::2, 0], H[1::2, 1], H[1::2, 2] = d[:, 1] / q, -d[:, 0] / q, -1.0
        return H

    start = time.perf_counter()
    for (left, right), obs in work:
        dl, dr = cfg.wheel_radius * left, cfg.wheel_radius * right
        d, dth = 0.5 * (dl + dr), (dr - dl) / cfg.track_width
        mid = ekf.x[2] + 0.5 * dth
        V = np.array([[math.cos(mid), -0.5 * d * math.sin(mid)], [math.sin(mid), 0.5 * d * math.cos(mid)], [0.0, 1.0]])
        ekf.F = np.array([[1.0, 0.0, V[0, 1] * 2], [0.0, 1.0, V[1, 1] * 2], [0.0, 0.0, 1.0]])
        ekf.Q = V @ np.diag([cfg.slip_dist_per_m * abs(d) + cfg.slip_dist_per_rad * abs(dth),
                             cfg.slip_heading_per_m * abs(d) + cfg.slip_heading_per_rad * abs(dth)]) @ V.T
        step = np.array([d * math.cos(mid), d * math.sin(mid), dth])
        landmarks = np.array([o.landmark for o in obs])
        ekf.R = np.diag([s for o in obs for s in (o.range_sigma ** 2, o.bearing_sigma ** 2)])
        z = np.array([v for o in obs for v in (o.range, o.bearing)])
        ekf.predict_update(z, jacobian, hx, args=(landmarks,), hx_args=(landmarks,),
                           u=ekf.x + step - ekf.F @ ekf.x)  # B u makes F x + B u the unicycle step
    return 1e6 * (time.perf_counter() - start) / len(work)


def time_physics(steps: int) -> float:
    """µs per 2 ms physics step of a minimal differential drive, stepped in control-tick chunks."""
    model = mujoco.MjModel.from_xml_string(ROBOT_XML)
    data = mujoco.MjData(model)
    data.ctrl[:] = 10.0
    start = time.perf_counter()
    for _ in range(steps // STEPS_PER_TICK):
        mujoco.mj_step(model, data, nstep=STEPS_PER_TICK)
    return 1e6 * (time.perf_counter() - start) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ticks", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=3, help="report the fastest of this many runs")
    args = parser.parse_args()
    physics = min(time_physics(50 * STEPS_PER_TRAVERSAL) for _ in range(args.repeats))
    ticks_per_traversal = STEPS_PER_TRAVERSAL // STEPS_PER_TICK
    print(f"physics (minimal robot): {physics:.1f} µs/step, {physics * STEPS_PER_TRAVERSAL / 1e3:.1f} ms/traversal")
    for k in (1, 2, 3):
        work = workload(args.ticks, k)
        assert all(len(obs) == k for _, obs in work)
        predict, update = (min(t) for t in zip(*(time_subclass(work) for _ in range(args.repeats))))
        stock = min(time_stock(work) for _ in range(args.repeats))
        ekf_traversal = (predict + update) * ticks_per_traversal
        share = ekf_traversal / (ekf_traversal + physics * STEPS_PER_TRAVERSAL)
        print(f"{k} beacon(s): predict {predict:5.1f} µs, update {update:5.1f} µs, tick {predict + update:5.1f} µs | "
              f"stock filterpy predict_update {stock:6.1f} µs/tick, ratio {stock / (predict + update):4.1f}x | "
              f"EKF share of a traversal {100 * share:4.1f} %")


if __name__ == "__main__":
    main()
