"""The EKF on synthetic traversals: a kinematic unicycle driven on the *estimate*, noisy odometry, beacons.

Run as a script (`PYTHONPATH=. python tests/sim/physics/test_ekf.py`) to print the tuning numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter
from scipy.stats import chi2

from memoguard.config import SimConfig
from memoguard.sim.physics.ekf import ConfidenceMap, LocalizationEKF
from memoguard.sim.physics.sensing import Observation, WallBeams, sense_landmarks, wheel_odometry, wrap_angle
from memoguard.sim.physics.sensing_config import LocalizationConfig

CFG = LocalizationConfig()

# A straight-and-turn route of five 5 m corridors laid out like models/maps: one wall beacon at a
# corner of each node room (0.95 m off both centre lines).
ROUTE = ((0.0, 0.0), (5.0, 0.0), (10.0, 0.0), (10.0, 5.0), (15.0, 5.0), (15.0, 0.0))
LANDMARKS = np.array([(0.95, 0.95), (4.05, 0.95), (9.05, -0.95), (10.95, 4.05), (15.95, 5.95), (14.05, -0.95)])
DT, SPEED, TURN_RATE = 0.02, 0.5, 1.0
N_CONSISTENCY = 50
N_MC = 20
N_QUICK = 4
"""Runs per visibility in the fast subset's ordering check: 4 seeded runs keep the order of 20 with margins of
0.04-0.07 in mean confidence change (near-zero -0.092, low -0.025, high +0.019)."""


@dataclass(frozen=True)
class EdgeEnd:
    confidence: float
    min_confidence: float
    """Lowest confidence seen during the edge."""
    error: float
    nees: float


@dataclass(frozen=True)
class Run:
    edges: tuple[EdgeEnd, ...]
    squared_errors: tuple[float, ...]
    """Position error² at every tick."""
    estimates: tuple[tuple[float, float, float], ...]


def simulate(seed: int, visibility: str, confidence0: float) -> Run:
    """Drive ROUTE towards each node as the *estimate* sees it; the truth moves exactly as commanded."""
    rng = np.random.default_rng(seed)
    ekf = LocalizationEKF((*ROUTE[0], 0.0), confidence0, CFG)  # one config object for the ~3000 ticks of a run
    start = np.array((*ROUTE[0], 0.0)) + rng.standard_normal(3) * np.sqrt(np.diag(ekf.P))
    true = tuple(start.tolist())
    r, b = CFG.wheel_radius, CFG.track_width
    edges, sq, est = [], [], []
    for (ax, ay), (bx, by) in zip(ROUTE, ROUTE[1:]):
        length = math.hypot(bx - ax, by - ay)
        ux, uy = (bx - ax) / length, (by - ay) / length
        low = ekf.confidence
        while True:
            ex, ey, eth = ekf.pose()
            if (ex - ax) * ux + (ey - ay) * uy >= length:
                break
            heading_error = wrap_angle(math.atan2(by - ey, bx - ex) - eth)
            if abs(heading_error) > 0.2:
                v, w = 0.0, math.copysign(TURN_RATE, heading_error)
            else:
                v, w = SPEED, max(-TURN_RATE, min(TURN_RATE, 2.0 * heading_error))
            d, dth = v * DT, w * DT
            mid = true[2] + 0.5 * dth
            true = (true[0] + d * math.cos(mid), true[1] + d * math.sin(mid), wrap_angle(true[2] + dth))
            ekf.predict(*wheel_odometry((d - 0.5 * b * dth) / r, (d + 0.5 * b * dth) / r, rng, CFG))
            ekf.update(sense_landmarks(true, LANDMARKS, visibility, rng, CFG))
            low = min(low, ekf.confidence)
            pose = ekf.pose()
            sq.append((pose[0] - true[0]) ** 2 + (pose[1] - true[1]) ** 2)
            est.append(pose)
        ex, ey, _ = ekf.pose()
        edges.append(EdgeEnd(ekf.confidence, low, math.hypot(ex - true[0], ey - true[1]), ekf.nees(true)))
    return Run(tuple(edges), tuple(sq), tuple(est))


traverse = lru_cache(maxsize=None)(simulate)


def runs(visibility: str, confidence0: float, n: int = N_MC) -> list[Run]:
    return [traverse(seed, visibility, confidence0) for seed in range(n)]


def per_edge_change(visibility: str, confidence0: float, n: int = N_MC) -> np.ndarray:
    """Mean confidence change of each edge over the Monte Carlo runs."""
    conf = np.array([[e.confidence for e in run.edges] for run in runs(visibility, confidence0, n)])
    return np.diff(np.column_stack([np.full(len(conf), confidence0), conf]), axis=1).mean(axis=0)


def edge_rmse(visibility: str, confidence0: float, n: int = N_MC) -> np.ndarray:
    err = np.array([[e.error for e in run.edges] for run in runs(visibility, confidence0, n)])
    return np.sqrt((err ** 2).mean(axis=0))


def nees_bounds(n: int) -> np.ndarray:
    return chi2.ppf([0.025, 0.975], 3 * n) / n


# --- consistency and accuracy in high visibility ---------------------------------------------------
@pytest.mark.slow  # with the next test: the N_CONSISTENCY Monte Carlo runs (~10 s, cached between them)
def test_average_nees_inside_chi2_bounds_high_visibility():
    consistency = runs("high", 0.9, N_CONSISTENCY)
    nees = np.array([[e.nees for e in run.edges] for run in consistency])
    lo, hi = nees_bounds(N_CONSISTENCY)
    assert lo <= nees[:, -1].mean() <= hi
    assert lo <= nees.mean() <= hi


@pytest.mark.slow
def test_position_rmse_high_visibility():
    sq = np.concatenate([run.squared_errors for run in runs("high", 0.9, N_CONSISTENCY)])
    assert math.sqrt(sq.mean()) <= 0.10


# --- visibility drives confidence ---------------------------------------------------------------
@pytest.mark.slow  # N_MC high-visibility Monte Carlo runs (~3 s)
def test_confidence_stays_high_in_high_visibility():
    level = SimConfig().confidence_level
    assert all(level(e.min_confidence) == "high" for run in runs("high", 0.9) for e in run.edges)


@pytest.mark.slow
def test_confidence_recovers_gradually_in_high_visibility():
    gains = per_edge_change("high", 0.6)
    assert (gains > 0).all()
    assert gains.max() <= 0.1  # no single edge restores trust: graph-world pace (+0.05)
    final = np.mean([run.edges[-1].confidence for run in runs("high", 0.6)])
    assert final > 0.6 + 0.5 * 0.05 * len(ROUTE[1:])


@pytest.mark.slow  # many EKF runs over the route (~9 s); low-vs-high visibility stays in the fast set
def test_near_zero_visibility_confidence_falls_every_edge_and_error_grows():
    assert (per_edge_change("near_zero", 0.9) <= -0.05).all()
    rmse = edge_rmse("near_zero", 0.9)
    assert rmse[2:].mean() > rmse[:2].mean() > 5 * edge_rmse("high", 0.9).max()


@pytest.mark.parametrize("n", [pytest.param(N_MC, marks=pytest.mark.slow), N_QUICK])
def test_low_visibility_sits_between_high_and_near_zero(n):
    low = per_edge_change("low", 0.9, n).mean()
    assert per_edge_change("near_zero", 0.9, n).mean() < low < 0.0 < per_edge_change("high", 0.9, n).mean()
    assert edge_rmse("high", 0.9, n).mean() < edge_rmse("low", 0.9, n).mean() < edge_rmse("near_zero", 0.9, n).mean()


def test_same_seed_same_estimates():
    first = simulate(7, "low", 0.9).estimates
    assert simulate(7, "low", 0.9).estimates == first
    assert simulate(8, "low", 0.9).estimates != first


# --- filter mechanics ------------------------------------------------------------------------------
def _observation(truth, landmark, sigma_r=0.03, sigma_b=0.02, extra_range=0.0):
    dx, dy = landmark[0] - truth[0], landmark[1] - truth[1]
    return Observation(landmark, math.hypot(dx, dy) + extra_range, wrap_angle(math.atan2(dy, dx) - truth[2]),
                       sigma_r, sigma_b)


def test_predict_wraps_heading_across_pi():
    ekf = LocalizationEKF((0.0, 0.0, math.pi - 0.05), 0.9)
    turn = 0.1 * CFG.track_width / (2 * CFG.wheel_radius)  # wheel angle for +0.1 rad on the spot
    ekf.predict(-turn, turn)
    assert ekf.pose()[2] == pytest.approx(-math.pi + 0.05)


def test_update_wraps_bearing_residual_across_pi():
    truth = (0.0, 0.0, -math.pi + 0.01)
    ekf = LocalizationEKF((0.0, 0.0, math.pi - 0.01), 0.99)  # 0.02 rad off, across the cut
    # A beacon behind the robot: its bearing is near ±π as well.
    assert ekf.update([_observation(truth, (3.0, 0.2)), _observation(truth, (-3.0, 0.5))]) == 2
    assert abs(wrap_angle(ekf.pose()[2] - truth[2])) < 0.02
    assert -math.pi <= ekf.pose()[2] < math.pi


def test_gate_rejects_gross_outlier_and_too_close_beacon():
    truth = (1.0, 2.0, 0.3)
    ekf = LocalizationEKF(truth, 0.95)
    x, p = ekf.x.copy(), ekf.P.copy()
    assert ekf.update([_observation(truth, (4.0, 2.0), extra_range=1.5)]) == 0
    assert ekf.update([_observation(truth, (1.0 + 1e-3, 2.0))]) == 0
    assert np.array_equal(ekf.x, x) and np.array_equal(ekf.P, p)
    assert ekf.update([_observation(truth, (4.0, 2.0))]) == 1


def test_closed_forms_equal_filterpy_generic_ekf():
    """Without re-linearization, the subclass computes what filterpy's matrix path computes: predict, then each
    beacon detection and each wall beam of a scan as one update."""
    ekf = LocalizationEKF((1.0, 2.0, 0.3), 0.8, replace(CFG, max_iterations=1))
    ref = ExtendedKalmanFilter(dim_x=3, dim_z=2)
    ref.x, ref.P = ekf.x.copy(), ekf.P.copy()
    ekf.predict(2.0, 2.6)
    ref.F, ref.Q = ekf.F, ekf.Q
    ref.predict()
    ref.x = ekf.x  # filterpy's predict is linear (F x); the unicycle step is the subclass's
    assert np.allclose(ref.P, ekf.P)
    truth = (1.05, 2.02, 0.31)
    obs = [_observation(truth, (3.0, 3.0), 0.05, 0.03), _observation(truth, (0.0, 5.0), 0.05, 0.03)]

    def hx(x, lm):
        return np.array([math.hypot(lm[0] - x[0], lm[1] - x[1]), math.atan2(lm[1] - x[1], lm[0] - x[0]) - x[2]])

    def jac(x, lm):
        dx, dy = lm[0] - x[0], lm[1] - x[1]
        q = dx * dx + dy * dy
        return np.array([[-dx / math.sqrt(q), -dy / math.sqrt(q), 0.0], [dy / q, -dx / q, -1.0]])

    for ob in obs:
        ref.update(np.array([ob.range, ob.bearing]), jac, hx, R=np.diag([ob.range_sigma ** 2, ob.bearing_sigma ** 2]),
                   args=(ob.landmark,), hx_args=(ob.landmark,),
                   residual=lambda a, b: np.array([a[0] - b[0], wrap_angle(a[1] - b[1])]))
    assert ekf.update(obs) == 2
    for name in ("x", "P", "K", "S", "SI", "y", "z"):
        assert np.allclose(getattr(ekf, name), getattr(ref, name)), name
    assert np.allclose(ekf.R, np.diag([0.05 ** 2, 0.03 ** 2]))  # the last detection's noise

    beams = _stacked([_beam(truth, a, 2.9) for a in (math.radians(80), math.radians(100))]
                     + [_beam(truth, -math.radians(90), -0.75)])
    walls = ExtendedKalmanFilter(dim_x=3, dim_z=1)
    walls.x, walls.P = ekf.x, ekf.P
    noise = np.eye(1) * CFG.wall_range_sigma_m ** 2
    for angle, (_, wall_y), r in zip(beams.beam_angle, beams.line_point, beams.range):
        before = walls.x.copy()
        walls.update(np.array([r]), lambda x: np.array([[0.0, -1.0 / math.sin(x[2] + angle),
                                                          -(wall_y - x[1]) * math.cos(x[2] + angle)
                                                          / math.sin(x[2] + angle) ** 2]]),
                     lambda x: np.array([(wall_y - x[1]) / math.sin(x[2] + angle)]), R=noise)
    assert ekf.update_walls(beams) == 3
    for name in ("x", "P", "K", "S", "SI", "y", "z"):
        assert np.allclose(getattr(ekf, name), getattr(walls, name), rtol=1e-7, atol=1e-12), name
    assert np.allclose(ekf.R, noise) and np.allclose(ekf.H[0, 1], -1.0 / math.sin(before[2] + beams.beam_angle[-1]))
    assert isinstance(ekf, ExtendedKalmanFilter)


def test_iterated_update_recovers_from_a_broad_prior():
    """A first fix against a 3σ-wrong prior: one linearization lands far off, iterating lands near the truth."""
    truth = (0.51, -0.64, 0.0)
    fixes = [_observation(truth, (0.0, 0.8)), _observation(truth, (2.5, -0.8)), _observation(truth, (3.2, 0.0))]
    error = {}
    for iterations in (1, CFG.max_iterations):
        ekf = LocalizationEKF((0.0, 0.0, 0.0), 0.6, replace(CFG, max_iterations=iterations, gate_probability=0.9999))
        ekf.update(fixes[:1])
        error[iterations] = math.hypot(ekf.x[0] - truth[0], ekf.x[1] - truth[1])
        assert ekf.update(fixes[1:]) == (2 if iterations > 1 else 0)  # a locked-on EKF rejects the rest
    assert error[CFG.max_iterations] < 0.05 < 0.2 < error[1]


def test_nees_is_chi2_distributed_for_a_draw_from_p():
    rng = np.random.default_rng(3)
    ekf = LocalizationEKF((0.0, 0.0, 0.0), 0.7)
    draws = rng.multivariate_normal(ekf.x, ekf.P, 4000)
    mean = np.mean([ekf.nees(tuple(d)) for d in draws])
    assert mean == pytest.approx(3.0, rel=0.05)


# --- confidence mapping ----------------------------------------------------------------------------
def test_confidence_map_is_monotone_and_anchored_on_the_paper_levels():
    cmap = ConfidenceMap(CFG)
    sigmas = np.geomspace(1e-3, 3.0, 200)
    values = [cmap.confidence(s) for s in sigmas]
    assert all(a > b for a, b in zip(values, values[1:]))
    level = SimConfig().confidence_level
    assert level(cmap.confidence(0.99 * CFG.sigma_at_high)) == "high"
    assert level(cmap.confidence(1.01 * CFG.sigma_at_high)) == "medium"
    assert level(cmap.confidence(1.01 * CFG.sigma_at_medium)) == "low"
    for c in (0.3, 0.6, 0.85, 0.95):
        assert cmap.confidence(cmap.sigma(c)) == pytest.approx(c)


def test_inconsistent_innovations_lower_confidence():
    truth = (0.0, 0.0, 0.0)
    honest, fooled = LocalizationEKF(truth, 0.9), LocalizationEKF(truth, 0.9)
    rng = np.random.default_rng(0)
    for _ in range(200):
        n = rng.standard_normal(2)
        ob = _observation(truth, (3.0, 1.0))
        honest.update([Observation(ob.landmark, ob.range + 0.03 * n[0], ob.bearing, 0.03, 0.02)])
        fooled.update([Observation(ob.landmark, ob.range + 0.09 * n[0], ob.bearing, 0.03, 0.02)])
    assert fooled.consistency() < honest.consistency() == pytest.approx(1.0)


if __name__ == "__main__":
    nees = np.array([[e.nees for e in run.edges] for run in runs("high", 0.9, N_CONSISTENCY)])
    sq = np.concatenate([run.squared_errors for run in runs("high", 0.9, N_CONSISTENCY)])
    print(f"high visibility, {N_CONSISTENCY} runs: average NEES {nees.mean():.2f} (final edge {nees[:, -1].mean():.2f}),"
          f" 95% bounds {np.round(nees_bounds(N_CONSISTENCY), 2)}; position RMSE {math.sqrt(sq.mean()):.4f} m")
    for vis, c0 in (("high", 0.9), ("high", 0.6), ("low", 0.9), ("near_zero", 0.9)):
        print(f"{vis:9s} from {c0}: per-edge Δconfidence {np.round(per_edge_change(vis, c0), 3)}"
              f"  edge-end RMSE {np.round(edge_rmse(vis, c0), 3)} m")


def _stacked(beams):
    """One scan of single-beam `WallBeams`."""
    return WallBeams((0.0, 0.0), *(sum((getattr(b, f) for b in beams), ())
                                   for f in ("beam_angle", "line_point", "line_normal", "range")))


def _beam(true_pose, angle, wall_y):
    """A side beam from the robot centre to the wall y = wall_y, as the rangefinder would read it."""
    x, y, th = true_pose
    normal = (0.0, 1.0 if wall_y > 0 else -1.0)
    r = (wall_y - y) / math.sin(th + angle)
    return WallBeams.of((0.0, 0.0), [(angle, (0.0, wall_y), normal, r)])


def test_wall_beams_pin_the_lateral_offset_and_heading_not_the_position_along():
    true = (2.0, 0.12, 0.03)
    ekf = LocalizationEKF((2.3, 0.0, 0.0), 0.5)
    p_along = ekf.P[0, 0]
    for _ in range(25):  # half a second of 50 Hz ticks
        beams = [_beam(true, a, 0.75) for a in (math.radians(90), math.radians(60))]
        beams += [_beam(true, -a, -0.75) for a in (math.radians(90), math.radians(60))]
        assert ekf.update_walls(_stacked(beams)) == 4
    x, y, th = ekf.pose()
    assert y == pytest.approx(0.12, abs=0.01) and th == pytest.approx(0.03, abs=0.01)
    assert x == pytest.approx(2.3, abs=0.02) and ekf.P[0, 0] == pytest.approx(p_along, rel=0.05)
    assert ekf.P[1, 1] < 0.01 * p_along


def test_a_beam_on_debris_is_gated_out():
    true = (0.0, 0.0, 0.0)
    ekf = LocalizationEKF(true, 0.95)
    short = _beam(true, math.radians(90), 0.75)
    short = WallBeams(short.sensor_offset, short.beam_angle, short.line_point, short.line_normal, (0.3,))
    before = ekf.pose()
    assert ekf.update_walls(short) == 0 and ekf.pose() == before


def test_the_wall_gate_is_the_chi_square_quantile_it_says():
    assert CFG.wall_gate_chi2 == pytest.approx(chi2.ppf(0.99, 1), abs=1e-3)
