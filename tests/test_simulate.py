"""The closed loop: metrics on hand-made trajectories, the robot stage, and a short mission whose error decays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formplan.control import SphericalRobots, time_reference
from formplan.formation import zhao_seven_agent
from formplan.formation.stress import design_stress
from formplan.geometry import World
from formplan.sensing import RadiationField
from formplan.sim import Simulator, compute_metrics, convergence_time
from formplan.errors import SimulationError
from formplan.sim import SimulationSettings


def test_convergence_time_definition():
    t = np.arange(0, 20, 0.1)
    e = np.ones_like(t)
    e[(t >= 3) & (t < 6)] = 0.3          # 3 s below: too short
    e[t >= 6.5] = 0.1                    # stays below from 6.5 s on
    assert convergence_time(t, e) == pytest.approx(6.5)
    assert convergence_time(t, np.ones_like(t)) is None
    short = np.ones_like(t)
    short[t >= 17] = 0.1                 # only 3 s left in the record
    assert convergence_time(t, short) is None
    # exactly 5 s qualifies
    five = np.ones_like(t)
    five[(t >= 10) & (t < 15)] = 0.2
    assert convergence_time(t, five) == pytest.approx(10.0)


def test_metrics_on_hand_made_trajectory():
    st = SimulationSettings()
    dt = st.dt
    t = np.arange(0, 30, dt)
    T = len(t)
    e = np.where(t < 2, 2.0 - t * 0.8, 0.2)      # converges at 2 s (first below 0.5 with 5 s to spare)
    e[(t > 10) & (t < 11)] = 0.45                # a turn spike after convergence
    vel = np.zeros((T, 2, 2))
    vel[5, 1] = [0.6, 0.8]
    pos = np.zeros((T, 2, 2))
    pos[-1] = [[9.0, 10.0], [11.0, 10.0]]
    m = compute_metrics(t, e, e / 2, np.full(T, 0.4), np.full(T, 2.0), vel, 3, np.zeros((T, 2)), pos,
                        np.array([10.0, 10.0]), 1.0, 0.3, st)
    tc = t[np.argmax(e < 0.5)]
    assert m.convergence_time_s == pytest.approx(tc)
    assert m.tracking_error_max_after_convergence_m == pytest.approx(0.45)
    assert m.max_robot_speed_mps == pytest.approx(1.0)
    assert m.reached_goal and m.collision_free and m.mpc_fallbacks == 3
    m2 = compute_metrics(t, e, e, np.r_[np.full(T - 1, 0.4), -0.01], np.full(T, 2.0), vel, 0, np.zeros((T, 2)), pos,
                         np.array([20.0, 10.0]), 1.0, 0.3, st)
    assert not m2.collision_free and not m2.reached_goal
    assert "obstacle" in m2.failure_reason()


def test_robot_stage_delivers_commanded_velocity_and_reanchors():
    robots = SphericalRobots(0.3, 10.0)
    q = robots.initial_pose(np.zeros((3, 2)))
    v = np.array([[0.5, 0.2], [-0.3, 0.4], [0.0, -0.7]])
    q1, vr = robots.step(q, v, 0.01)
    np.testing.assert_allclose(vr, v, atol=2e-2)
    # rolling sideways drives beta towards pi/2; the chart is re-anchored before it gets there
    for _ in range(200):
        q1, vr = robots.step(q1, np.tile([1.0, 0.0], (3, 1)), 0.05)
    assert robots.reanchors > 0
    assert np.all(np.abs(np.cos(q1[:, 3])) > 0.3)
    np.testing.assert_allclose(vr, np.tile([1.0, 0.0], (3, 1)), atol=0.05)


def test_settings_validation():
    with pytest.raises(SimulationError, match="control_dt"):
        SimulationSettings(dt=0.05, control_dt=0.12)
    with pytest.raises(SimulationError, match="v_max"):
        SimulationSettings(v_max=-1.0)
    with pytest.raises(SimulationError, match="reference_speed"):
        SimulationSettings(reference_speed=1.5)
    # built in code, a bad value is named by its scenario key
    with pytest.raises(SimulationError, match=r"^control\.mpc\.r_rate: Input should be greater than 0"):
        SimulationSettings(mpc={"r_rate": -1.0})
    with pytest.raises(SimulationError, match=r"^control\.control_dt: must be a multiple of dt"):
        SimulationSettings(dt=0.05).replace(control_dt=0.12)


def _mission(speed_limits=True, hold=6.0, path=None, **kw):
    fm = zhao_seven_agent()
    design = design_stress(fm)
    world = World(np.array([[-10.0, 40.0], [-10.0, 40.0]]), [])
    st = SimulationSettings(hold_time=hold, tail_time=3.0, speed_limits=speed_limits, **kw)
    if path is None:
        path = np.array([[0.0, 0.0, 0.0, 1.0], [12.0, 0.0, 0.0, 1.0]])
    ref = time_reference(path, fm, st)
    rng = np.random.default_rng(5)
    p0 = ref.targets(0.0) + rng.uniform(-1.5, 1.5, (fm.n, 2))
    sim = Simulator(fm, design.omega, ref, world, RadiationField(()), st, p0, path[-1, :2], 1.0)
    return sim.run()


@pytest.mark.slow
def test_closed_loop_error_decays_and_mission_completes():
    r = _mission()
    e = r.error_max
    t = r.t
    assert e[0] > 1.0
    # the formation assembles during the hold: error falls by orders of magnitude
    assert e[(t > 5.5) & (t < 6.0)].max() < 0.05 * e[0]
    # and its decay is at least as fast as exp(-k t / 2) over the first seconds (k = 1)
    early = (t > 1.0) & (t < 4.0) & (e > 1e-3)
    slope = np.polyfit(t[early], np.log(e[early]), 1)[0]
    assert slope < -0.5
    m = r.metrics
    assert m.reached_goal and m.collision_free
    assert m.convergence_time_s is not None and m.convergence_time_s < 6.0
    assert m.mpc_fallbacks == 0
    assert max(np.linalg.norm(r.velocities, axis=-1).max(), 0) <= r.settings.v_max * 1.05
    moving = (t > 6.0) & (t < r.reference_end_s)
    assert e[moving].max() < 0.1


@pytest.mark.slow
def test_speed_limits_beat_the_baseline_in_a_turn_with_scaling():
    path = np.array([[0.0, 0.0, 0.0, 1.0], [10.0, 0.0, 0.0, 1.0], [10.0, 10.0, math.pi / 2, 0.5],
                     [0.0, 12.0, math.pi, 1.0]])
    lim, base = _mission(True, path=path), _mission(False, path=path)
    sel = lambda r: (r.t > 6.0) & (r.t < r.reference_end_s)  # noqa: E731
    peak_lim, peak_base = lim.error_max[sel(lim)].max(), base.error_max[sel(base)].max()
    assert peak_lim < 0.3
    assert peak_base > 3 * peak_lim


def test_closed_loop_top_speed_stays_within_v_max():
    # a short turn with scaling: the outer robots run at the cap while their shells roll
    path = np.array([[0.0, 0.0, 0.0, 1.0], [4.0, 0.0, 0.0, 1.0], [4.0, 4.0, math.pi / 2, 0.7]])
    r = _mission(hold=2.0, path=path, reference_speed=1.0)
    speed = np.linalg.norm(r.velocities, axis=-1)
    assert speed.max() <= r.settings.v_max + 1e-9
    assert r.metrics.max_robot_speed_mps <= r.settings.v_max + 1e-9
    assert speed.max() > 0.9 * r.settings.v_max          # the robots do reach the cap


def test_closest_pairs_is_the_smallest_pdist_of_each_step():
    from scipy.spatial.distance import pdist

    from formplan.sim.record import closest_pairs

    rng = np.random.default_rng(3)
    for n in (2, 7, 31, 40):
        pos = rng.normal(size=(57, n, 2))
        expect = np.array([pdist(p).min() for p in pos])
        np.testing.assert_array_equal(closest_pairs(pos), expect)
        np.testing.assert_array_equal(closest_pairs(pos, chunk_values=50), expect)   # blocks of steps
    assert np.isinf(closest_pairs(rng.normal(size=(4, 1, 2)))).all()
