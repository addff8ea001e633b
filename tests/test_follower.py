"""Follower law, eq. (5): exponential error decay exp(-k t), distributed form -> centralised as dt -> 0."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from formplan.control import FollowerLaw, MessageBuffer
from formplan.errors import FormationError
from formplan.formation.affine import affine_matrix, affine_matrix_rate, target_positions
from formplan.formation import zhao_seven_agent
from formplan.formation.stress import design_stress


@pytest.fixture(scope="module")
def zhao():
    f = zhao_seven_agent()
    return f, design_stress(f)


def leader_motion(f, t):
    """Leaders on an affine maneuver: rotate, scale and translate; returns (p_l, v_l) at time t."""
    lead = list(f.leaders)
    th, s, sy = 0.3 * t, 1.0 + 0.2 * np.sin(t), 1.0 + 0.1 * t
    a = affine_matrix(th, s, sy, 0.0)
    a_dot = affine_matrix_rate(th, s, sy, 0.0, heading_rate=0.3, scale_rate=0.2 * np.cos(t), scale_y_rate=0.1)
    b, b_dot = np.array([0.5 * t, np.sin(t)]), np.array([0.5, np.cos(t)])
    return target_positions(a, b, f.r[lead]), target_positions(a_dot, b_dot, f.r[lead])


def simulate_centralised(law, f, p0, k_moving, t_end=6.0):
    lead, fol = list(f.leaders), list(f.followers)

    def rhs(t, y):
        p = np.empty((f.n, 2))
        p[fol] = y.reshape(-1, 2)
        if k_moving:
            p[lead], v_l = leader_motion(f, t)
        else:
            p[lead], v_l = p0[lead], np.zeros((len(lead), 2))
        return law.centralised(p, v_l).ravel()

    ts = np.linspace(0, t_end, 61)
    sol = solve_ivp(rhs, (0, t_end), p0[fol].ravel(), t_eval=ts, rtol=1e-10, atol=1e-12)
    errs = []
    for t, y in zip(sol.t, sol.y.T):
        p = np.empty((f.n, 2))
        p[fol] = y.reshape(-1, 2)
        p[lead] = leader_motion(f, t)[0] if k_moving else p0[lead]
        errs.append(np.linalg.norm(law.error(p)))
    return sol.t, np.array(errs)


@pytest.mark.slow
@pytest.mark.parametrize("gain", [1.0, 2.5])
@pytest.mark.parametrize("moving", [False, True])
def test_centralised_error_decays_at_exp_minus_k_t(zhao, gain, moving):
    f, d = zhao
    law = FollowerLaw.from_design(d, gain=gain)
    rng = np.random.default_rng(1)
    p0 = f.r + rng.normal(scale=2.0, size=f.r.shape)
    if moving:
        p0[list(f.leaders)] = leader_motion(f, 0.0)[0]
    t, e = simulate_centralised(law, f, p0, moving)
    slope = np.polyfit(t, np.log(e), 1)[0]
    np.testing.assert_allclose(slope, -gain, rtol=1e-4)


def test_targets_are_the_affine_image_the_leaders_span(zhao):
    f, d = zhao
    law = FollowerLaw.from_design(d)
    p_l, _ = leader_motion(f, 1.3)
    lead = list(f.leaders)
    from formplan.formation.affine import fit_affine
    a, b, _ = fit_affine(p_l, f.r[lead])
    np.testing.assert_allclose(law.targets(p_l), target_positions(a, b, f.r[list(f.followers)]), atol=1e-10)


def test_distributed_fixed_point_is_the_centralised_solve(zhao):
    """Exchanging messages with positions frozen: each round is one (relaxed) Jacobi sweep."""
    f, d = zhao
    law = FollowerLaw.from_design(d, gain=1.5)
    rng = np.random.default_rng(2)
    p = f.r + rng.normal(size=f.r.shape)
    v = np.zeros((f.n, 2))
    v[list(f.leaders)] = rng.normal(size=(3, 2))
    ref = law.centralised(p, v[list(f.leaders)])
    buf = law.new_buffer()
    fol = list(f.followers)
    errs = []
    for _ in range(1000):
        buf.broadcast(p, v, 0.0)
        v[fol] = law.distributed(p, buf, v[fol])
        errs.append(np.abs(v[fol] - ref).max())
    assert errs[-1] < 1e-10
    # contraction per round at the predicted rate
    rate = np.exp(np.polyfit(np.arange(100, 200), np.log(errs[100:200]), 1)[0])
    assert rate <= law.jacobi_radius + 1e-3
    assert law.jacobi_radius < 1


def test_optimal_relaxation_contracts_the_sweeps_fastest(zhao):
    """``relaxation="optimal"`` is 2 / (mu_min + mu_max): the smallest Jacobi radius over all relaxations."""
    f, d = zhao
    law = FollowerLaw.from_design(d, relaxation="optimal")
    assert law.relaxation == pytest.approx(min(1.9, 2.0 / (law.mu_min + law.mu_max)), rel=1e-15)
    assert law.jacobi_radius == pytest.approx((law.mu_max - law.mu_min) / (law.mu_max + law.mu_min))
    for w in np.linspace(0.1, 1.9, 37):
        assert FollowerLaw.from_design(d, relaxation=w).jacobi_radius >= law.jacobi_radius - 1e-12


def run_distributed(law, f, p0, dt, t_end):
    lead, fol = list(f.leaders), list(f.followers)
    p = p0.copy()
    v = np.zeros((f.n, 2))
    buf = law.new_buffer()
    for k in range(int(round(t_end / dt))):
        t = k * dt
        p[lead], v[lead] = leader_motion(f, t)
        buf.broadcast(p, v, t)
        v[fol] = law.distributed(p, buf, v[fol])
        p[fol] += dt * v[fol]
    p[lead] = leader_motion(f, t_end)[0]
    return p


@pytest.mark.slow
def test_distributed_converges_to_centralised_as_dt_goes_to_zero(zhao):
    f, d = zhao
    law = FollowerLaw.from_design(d)
    rng = np.random.default_rng(4)
    p0 = f.r + rng.normal(scale=1.0, size=f.r.shape)
    p0[list(f.leaders)] = leader_motion(f, 0.0)[0]
    t_end = 3.0
    lead, fol = list(f.leaders), list(f.followers)

    def rhs(t, y):
        p = np.empty((f.n, 2))
        p[fol] = y.reshape(-1, 2)
        p[lead], v_l = leader_motion(f, t)
        return law.centralised(p, v_l).ravel()

    ref = solve_ivp(rhs, (0, t_end), p0[fol].ravel(), rtol=1e-10, atol=1e-12).y[:, -1].reshape(-1, 2)
    gaps = [np.abs(run_distributed(law, f, p0, dt, t_end)[fol] - ref).max() for dt in (0.004, 0.002, 0.001)]
    assert gaps[0] > gaps[1] > gaps[2]
    order = np.log2(gaps[0] / gaps[1]), np.log2(gaps[1] / gaps[2])
    assert min(order) > 0.8  # first order in dt
    assert gaps[2] < 0.02


@pytest.mark.slow
def test_distributed_error_decays_with_static_leaders_and_lags_by_o_dt_with_moving_ones(zhao):
    f, d = zhao
    law = FollowerLaw.from_design(d)
    rng = np.random.default_rng(5)
    p0 = f.r + rng.normal(scale=1.0, size=f.r.shape)
    lead, fol = list(f.leaders), list(f.followers)
    e0 = np.linalg.norm(law.error(p0))
    # static leaders, a realistic control step of 50 ms: the error vanishes
    p, v, buf = p0.copy(), np.zeros((f.n, 2)), law.new_buffer()
    for k in range(1200):
        buf.broadcast(p, v, k * 0.05)
        v[fol] = law.distributed(p, buf, v[fol])
        p[fol] += 0.05 * v[fol]
    assert np.linalg.norm(law.error(p)) < 1e-6 * e0
    # moving (accelerating) leaders: the one-step-old neighbour velocities leave an O(dt) lag
    p0[lead] = leader_motion(f, 0.0)[0]
    lag = [np.linalg.norm(law.error(run_distributed(law, f, p0, dt, 8.0))) for dt in (0.01, 0.005)]
    assert lag[0] < 0.1 * e0
    np.testing.assert_allclose(lag[0] / lag[1], 2.0, rtol=0.25)


def test_message_loss_keeps_the_last_delivered_message(zhao):
    f, _ = zhao
    buf = MessageBuffer(f.n, f.edges)
    assert buf.n_links == 2 * len(f.edges)
    p = np.arange(14.0).reshape(7, 2)
    buf.broadcast(p, -p, 1.0)
    lost = np.zeros(buf.n_links, dtype=bool)
    lost[:3] = True
    buf.broadcast(p + 100, p, 2.0, delivered=~lost)
    np.testing.assert_allclose(buf.position[:3], p[buf.sender[:3]])
    np.testing.assert_allclose(buf.position[3:], p[buf.sender[3:]] + 100)
    np.testing.assert_allclose(buf.age(2.5)[:3], 1.5)
    buf.deliver(np.array([0]), np.array([[9.0, 9.0]]), np.array([[0.0, 0.0]]), np.array([0.5]))
    np.testing.assert_allclose(buf.position[0], [9, 9])


def test_missing_messages_and_bad_settings_are_reported(zhao):
    f, d = zhao
    law = FollowerLaw.from_design(d)
    with pytest.raises(ValueError, match="no message yet"):
        law.distributed(f.r, law.new_buffer())
    with pytest.raises(FormationError, match="gain"):
        FollowerLaw.from_design(d, gain=0.0)
    with pytest.raises(FormationError, match="relaxation"):
        FollowerLaw.from_design(d, relaxation=2.5)
    with pytest.raises(FormationError, match="gamma"):
        FollowerLaw(f, -d.omega)


@pytest.mark.slow
@pytest.mark.parametrize("n", [7, 300])   # dense sums, and sparse ones past 65,536 weights
def test_loss_free_sweeps_equal_the_message_rounds(zhao, n):
    """:meth:`FollowerLaw.sweeps` is ``rounds`` broadcasts each followed by :meth:`distributed`."""
    import sys
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
    from test_stress import random_formation

    f, d = zhao if n == 7 else (random_formation(n, 1), None)
    law = FollowerLaw.from_design(d or design_stress(f), gain=1.3, relaxation="optimal")
    assert isinstance(law._w_send, np.ndarray) == (n == 7)
    rng = np.random.default_rng(4)
    p, v = f.r + rng.normal(size=f.r.shape), rng.normal(size=(f.n, 2))
    fol, buf, v_msg = list(f.followers), law.new_buffer(), v.copy()
    for _ in range(3):
        buf.broadcast(p, v_msg, 0.0)
        v_msg[fol] = law.distributed(p, buf, v_msg[fol])
    v_sw = v.copy()
    out = law.sweeps(p, v_sw, 3)
    np.testing.assert_allclose(out, v_msg[fol], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(v_sw[fol], out)
    np.testing.assert_array_equal(v_sw[list(f.leaders)], v[list(f.leaders)])   # leaders' rows untouched
    v_np = v.copy()
    np.testing.assert_allclose(law._sweeps_numpy(p, v_np, 3), out, rtol=1e-13, atol=1e-13)  # compiled vs numpy


def test_law_is_vectorised_and_sparse_for_a_hundred_robots():
    import sys
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
    from test_stress import random_formation

    f = random_formation(100, 0)
    d = design_stress(f)
    law = FollowerLaw.from_design(d, gain=2.0)
    p = f.r + 0.1
    v_l = np.ones((3, 2))
    vf = law.centralised(p, v_l)
    assert vf.shape == (97, 2)
    # a rigid translation of the whole formation is reproduced exactly (zero error, feedforward only)
    np.testing.assert_allclose(vf, 1.0, atol=1e-8)
    buf = law.new_buffer()
    v = np.ones((100, 2))
    buf.broadcast(p, v, 0.0)
    np.testing.assert_allclose(law.distributed(p, buf, v[list(f.followers)]), 1.0, atol=1e-8)


def _static_run(law, f, dt, steps, seed=6):
    rng = np.random.default_rng(seed)
    p = f.r + rng.normal(scale=0.5, size=f.r.shape)
    fol = list(f.followers)
    e0 = np.linalg.norm(law.error(p))
    v, buf = np.zeros((f.n, 2)), law.new_buffer()
    for k in range(steps):
        buf.broadcast(p, v, k * dt)
        v[fol] = law.distributed(p, buf, v[fol])
        p[fol] += dt * v[fol]
    return np.linalg.norm(law.error(p)) / e0


@pytest.mark.slow
def test_distributed_stability_boundary_is_as_predicted(zhao):
    """Per mode z^2 - (2 - a(1 + k dt)) z + (1 - a) = 0, a = omega mu: stable iff omega mu_max < 4/(2 + k dt)."""
    f, d = zhao
    plain = FollowerLaw.from_design(d, relaxation=1.0)  # the paper's law
    dt_max = plain.max_stable_dt()
    np.testing.assert_allclose(dt_max, 4.0 / plain.mu_max - 2.0)
    assert 0.05 < dt_max < 0.1
    assert _static_run(plain, f, 0.9 * dt_max, 3000) < 1e-3
    assert _static_run(plain, f, 1.1 * dt_max, 3000) > 1e3
    safe = FollowerLaw.from_design(d)  # default relaxation: omega mu_max = 1
    np.testing.assert_allclose(safe.relaxation * safe.mu_max, 1.0)
    assert safe.max_stable_dt() == pytest.approx(2.0)
    for dt in (0.1, 0.5, 1.5):  # slow modes contract by about sqrt(1 - a) per step
        assert _static_run(safe, f, dt, 2000) < 1e-6
    # the mean of D^-1 Omega_ff's spectrum is 1, so mu_max >= 1 always
    assert plain.mu_max >= 1.0


@pytest.mark.slow
def test_stability_with_several_message_rounds_per_step(zhao):
    f, d = zhao
    plain = FollowerLaw.from_design(d, relaxation=1.0)
    assert plain.max_stable_dt(rounds=2) == pytest.approx(2.0)  # even rounds: stable for every k dt < 2
    dt3 = plain.max_stable_dt(rounds=3)
    np.testing.assert_allclose(dt3, 4.0 / (1.0 - (1.0 - plain.mu_max) ** 3) - 2.0)

    def run(dt, rounds, steps=3000):
        rng = np.random.default_rng(7)
        p = f.r + rng.normal(scale=0.5, size=f.r.shape)
        fol = list(f.followers)
        e0 = np.linalg.norm(plain.error(p))
        v, buf = np.zeros((f.n, 2)), plain.new_buffer()
        for k in range(steps):
            for _ in range(rounds):
                buf.broadcast(p, v, k * dt)
                v[fol] = plain.distributed(p, buf, v[fol])
            p[fol] += dt * v[fol]
        return np.linalg.norm(plain.error(p)) / e0

    assert run(0.9 * dt3, 3) < 1e-6
    assert run(1.1 * dt3, 3) > 1e3
    assert run(0.5, 2) < 1e-6


# --- how fast the followers settle, in seconds ---------------------------------------------------------


def _step_map(f, law, dt, rounds):
    """The exact linear map of one closed-loop step on (x-error, x-velocity) of the followers, leaders still."""
    nf = len(law.followers)
    target = law.targets(f.r[law.leaders])

    def step(state):
        p, v = f.r.copy(), np.zeros((f.n, 2))
        p[law.followers] = target + np.c_[state[:nf], np.zeros(nf)]
        v[law.followers, 0] = state[nf:]
        buf = law.new_buffer()
        for _ in range(rounds):
            buf.broadcast(p, v, 0.0)
            v[law.followers] = law.distributed(p, buf, v[law.followers])
        p[law.followers] += dt * v[law.followers]
        return np.r_[law.error(p)[:, 0], v[law.followers, 0]]

    return np.column_stack([step(e) for e in np.eye(2 * nf)])


@pytest.mark.parametrize("relaxation", [None, "optimal", 1.0])
@pytest.mark.parametrize("rounds", [1, 2, 3, 4])
def test_step_radius_is_the_spectral_radius_of_the_closed_loop_step(relaxation, rounds):
    from formplan.formation import Formation
    from formplan.formation.stress import lateration_edges

    r = np.random.default_rng(5).uniform(-5, 5, (14, 2))
    f = Formation(r, lateration_edges(r, 4), (0, 1, 2))
    law = FollowerLaw.from_design(design_stress(f), relaxation=relaxation, gain=1.3)
    exact = float(np.max(np.abs(np.linalg.eigvals(_step_map(f, law, 0.05, rounds)))))
    assert law.step_radius(0.05, rounds) == pytest.approx(exact, rel=1e-9, abs=1e-12)


def test_convergence_figures_in_seconds(zhao):
    f, d = zhao
    law = FollowerLaw.from_design(d, relaxation="optimal")
    c = law.convergence(0.05, 4)
    assert c.time_constant_s == pytest.approx(-0.05 / np.log(c.step_radius))
    assert c.settling_time_s == pytest.approx(c.time_constant_s * np.log(100))
    assert c.centralised_time_constant_s == pytest.approx(-0.05 / np.log(1 - 0.05))  # Euler, k = 1
    assert c.jacobi_radius == law.jacobi_radius and c.rounds == 4 and c.dt == 0.05
    # well-coupled: every mode is held back by the gain, so the distributed law settles like the centralised one
    assert c.step_radius <= 1 - 0.05 + 1e-12 and c.step_radius == pytest.approx(1 - 0.05, rel=1e-4)
    assert c.slowdown == pytest.approx(1.0, rel=1e-3)
    # odd exchange counts with the optimal relaxation overshoot the stiffest mode: not stable at all here
    assert FollowerLaw.from_design(d, relaxation=1.0).convergence(0.1, 1).settling_time_s == np.inf
    assert c.to_dict()["settling_time_s"] == pytest.approx(c.settling_time_s)


@pytest.mark.slow
def test_soft_modes_settle_at_rho_to_the_half_rounds_per_step():
    # a large, softly held formation: the envelope of its slowest mode shrinks by rho^(rounds/2) per step,
    # twice the sweeps' own dt / (rounds (-ln rho)) time constant
    from formplan.formation import Formation
    from formplan.formation.stress import lateration_edges

    rng = np.random.default_rng(0)
    g = np.stack(np.meshgrid(np.arange(8), np.arange(8)), -1).reshape(-1, 2).astype(float)
    r = g + rng.uniform(-0.3, 0.3, g.shape)
    lead = tuple(int(i) for i in np.argsort(np.linalg.norm(r - r.mean(0), axis=1))[:3])
    f = Formation(r, lateration_edges(r, 4), lead)
    law = FollowerLaw.from_design(design_stress(f), relaxation="optimal")
    c = law.convergence(0.05, 4)
    rho = law.jacobi_radius
    assert c.step_radius == pytest.approx(rho ** 2, rel=1e-9)
    assert c.time_constant_s == pytest.approx(2 * 0.05 / (4 * -np.log(rho)), rel=1e-6)
