"""XK-I spherical robot, eq. (1): rolling without slipping, inverse o forward = identity, saturation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from formplan.control.kinematics import (SphericalRobot, SphericalRobots, forward_kinematics, integrate,
                                         inverse_kinematics, max_speed_over_step, planar_velocity, saturate)
from formplan.errors import FormplanError

R = 0.3


def random_poses(n, seed, beta_max=1.2):
    rng = np.random.default_rng(seed)
    q = np.zeros((n, 5))
    q[:, :2] = rng.normal(size=(n, 2))
    q[:, 2] = rng.uniform(-np.pi, np.pi, n)
    q[:, 3] = rng.uniform(-beta_max, beta_max, n)
    q[:, 4] = rng.uniform(-np.pi, np.pi, n)
    return q


def test_forward_kinematics_is_eq1():
    q = np.array([[1.0, 2.0, 0.4, 0.3, 0.1]])
    w = np.array([[2.0, -1.5]])
    qd = forward_kinematics(q, w, R)[0]
    psi, beta = 0.4, 0.3
    bd, pd = 2.0, -1.5
    # the constraint equations of eq. (1) hold
    assert abs(qd[0] - pd * R * np.cos(beta) * np.sin(psi) - bd * R * np.cos(psi)) < 1e-15
    assert abs(qd[1] + pd * R * np.cos(beta) * np.cos(psi) - bd * R * np.sin(psi)) < 1e-15
    assert abs(qd[2] - pd * np.sin(beta)) < 1e-15
    np.testing.assert_allclose(qd[3:], w[0])


def test_rolling_without_slipping_distance_is_radius_times_rolled_angle():
    # pure beta rolling: straight line, distance R * delta beta
    q0 = np.array([[0.0, 0.0, 0.7, 0.2, 0.0]])
    w = np.array([[3.0, 0.0]])
    q1 = integrate(q0, w, R, 2.0)
    np.testing.assert_allclose(np.linalg.norm(q1[0, :2] - q0[0, :2]), R * 3.0 * 2.0, rtol=1e-12)
    np.testing.assert_allclose(q1[0, 3] - q0[0, 3], 6.0)
    # pure phi rolling at fixed beta: a circle of radius R cos(beta)/sin(beta); arc length R cos(beta) dphi
    q0 = np.array([[0.0, 0.0, 0.0, 0.5, 0.0]])
    w = np.array([[0.0, 2.0]])
    qs = [q0]
    for _ in range(400):
        qs.append(integrate(qs[-1], w, R, 0.005))
    path = np.sum(np.linalg.norm(np.diff(np.array(qs)[:, 0, :2], axis=0), axis=1))
    np.testing.assert_allclose(path, R * np.cos(0.5) * 2.0 * 2.0, rtol=1e-4)
    np.testing.assert_allclose(qs[-1][0, 2], np.sin(0.5) * 4.0, rtol=1e-12)


def test_general_rolling_path_length_matches_contact_speed():
    q = np.array([[0.0, 0.0, 0.3, -0.4, 0.0]])
    w = np.array([[0.8, 1.7]])
    dt, steps = 0.002, 1000
    pts, speed_int = [q[0, :2].copy()], 0.0
    for _ in range(steps):
        beta_mid = q[0, 3] + 0.5 * dt * w[0, 0]
        speed_int += R * np.hypot(w[0, 0], w[0, 1] * np.cos(beta_mid)) * dt
        q = integrate(q, w, R, dt)
        pts.append(q[0, :2].copy())
    path = np.sum(np.linalg.norm(np.diff(np.array(pts), axis=0), axis=1))
    np.testing.assert_allclose(path, speed_int, rtol=1e-5)


def test_exact_and_rk4_agree():
    q = random_poses(20, 0)
    w = np.random.default_rng(1).normal(size=(20, 2))
    a = integrate(q, w, R, 0.5, method="exact")
    b = integrate(q, w, R, 0.5, method="rk4", substeps=200)
    np.testing.assert_allclose(a, b, atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_inverse_of_forward_is_identity(seed):
    q = random_poses(30, seed)
    w = np.random.default_rng(seed + 1).normal(size=(30, 2))
    w_back, singular = inverse_kinematics(q, planar_velocity(q, w, R), R)
    assert not singular.any()
    np.testing.assert_allclose(w_back, w, atol=1e-10)
    v = np.random.default_rng(seed + 2).normal(size=(30, 2))
    np.testing.assert_allclose(planar_velocity(q, inverse_kinematics(q, v, R)[0], R), v, atol=1e-12)


def test_singular_band_at_beta_half_pi_is_bounded_and_reported():
    q = np.zeros((3, 5))
    q[:, 2] = 0.0  # heading +x; the cross direction is (0, -1)
    q[:, 3] = [np.pi / 2, np.pi / 2 - 0.01, 0.3]
    v = np.array([[1.0, -1.0]] * 3)
    w, singular = inverse_kinematics(q, v, R, cos_beta_min=0.05)
    np.testing.assert_array_equal(singular, [True, True, False])
    assert np.all(np.isfinite(w))
    assert np.all(np.abs(w[:2, 1]) <= 1.0 / (R * 0.05) + 1e-9)
    got = planar_velocity(q, w, R)
    np.testing.assert_allclose(got[:, 0], 1.0, atol=1e-12)  # along the heading: exact
    assert abs(got[0, 1]) < 1e-12  # exactly at the singularity no cross motion is possible
    np.testing.assert_allclose(got[1, 1], -np.cos(np.pi / 2 - 0.01) / 0.05, rtol=1e-9)  # reduced, same sign
    np.testing.assert_allclose(got[2], v[2], atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10_000), lim_b=st.floats(0.1, 5), lim_p=st.floats(0.1, 5))
def test_saturation_keeps_direction(seed, lim_b, lim_p):
    q = random_poses(10, seed)
    v = np.random.default_rng(seed).normal(scale=3.0, size=(10, 2))
    w, _ = inverse_kinematics(q, v, R)
    ws, factor = saturate(w, [lim_b, lim_p])
    assert np.all(np.abs(ws[:, 0]) <= lim_b * (1 + 1e-12)) and np.all(np.abs(ws[:, 1]) <= lim_p * (1 + 1e-12))
    assert np.all((factor > 0) & (factor <= 1))
    vs = planar_velocity(q, ws, R)
    cross = vs[:, 0] * v[:, 1] - vs[:, 1] * v[:, 0]
    np.testing.assert_allclose(cross, 0, atol=1e-10)
    assert np.all(np.sum(vs * v, axis=1) > 0)
    np.testing.assert_allclose(vs, factor[:, None] * v, atol=1e-10)
    # at least one limit is active where the factor is below one
    active = factor < 1
    assert np.all(np.isclose(np.abs(ws[active]), [lim_b, lim_p]).any(axis=1))


def test_robot_command_and_step():
    robot = SphericalRobot(radius=R, max_beta_rate=2.0, max_phi_rate=2.0)
    q = random_poses(5, 3, beta_max=0.5)
    v = np.full((5, 2), 0.1)
    w, factor, singular = robot.command(q, v)
    np.testing.assert_allclose(factor, 1.0)
    q1, w1 = robot.step(q, v, 0.01)
    np.testing.assert_allclose(w1, w)
    np.testing.assert_allclose((q1[:, :2] - q[:, :2]) / 0.01, v, atol=1e-3)
    for bad in (dict(radius=0.0), dict(max_beta_rate=-1.0), dict(cos_beta_min=1.5)):
        with pytest.raises(FormplanError):
            SphericalRobot(**bad)
    with pytest.raises(ValueError):
        integrate(q, w, R, 0.1, method="euler")


def test_max_speed_over_step_is_the_supremum_of_eq1_speed():
    rng = np.random.default_rng(3)
    n, R, dt = 200, 0.3, 0.05
    q = np.zeros((n, 5))
    q[:, 2:5] = rng.uniform(-np.pi, np.pi, (n, 3))
    w = rng.uniform(-10.0, 10.0, (n, 2))
    top = max_speed_over_step(q, w, R, dt)
    # dense samples of |v(t)| = R sqrt(bd^2 + pd^2 cos^2(beta0 + bd t)) over the step, ends included
    t = np.linspace(0.0, dt, 4001)
    beta = q[:, 3, None] + w[:, 0, None] * t
    dense = R * np.sqrt(w[:, 0, None] ** 2 + w[:, 1, None] ** 2 * np.cos(beta) ** 2).max(axis=1)
    assert np.all(top >= dense - 1e-12)
    np.testing.assert_allclose(top, dense, rtol=1e-6)
    # and it is the speed eq. (1) gives at the start, when beta does not move
    w0 = w.copy()
    w0[:, 0] = 0.0
    np.testing.assert_allclose(max_speed_over_step(q, w0, R, dt),
                               np.linalg.norm(planar_velocity(q, w0, R), axis=1), rtol=1e-12)


def test_robot_stage_never_exceeds_v_max_while_the_shell_rolls():
    # commands at exactly the top speed, turning every step: the held rates roll beta within the
    # step, |cos beta| rises and, without the bound, the realised speed overshoots the cap
    rng = np.random.default_rng(11)
    n, dt, v_max = 40, 0.05, 1.0
    capped, free = SphericalRobots(0.3, 10.0, v_max=v_max), SphericalRobots(0.3, 10.0)
    q_c = q_f = capped.initial_pose(rng.uniform(0, 5, (n, 2)))
    angle = rng.uniform(-np.pi, np.pi, n)
    top_c = top_f = 0.0
    for _ in range(300):
        angle = angle + rng.normal(0.0, 0.4, n)
        v = v_max * np.c_[np.cos(angle), np.sin(angle)]
        q_c, vr_c = capped.step(q_c, v, dt)
        q_f, vr_f = free.step(q_f, v, dt)
        top_c = max(top_c, float(np.linalg.norm(vr_c, axis=1).max()))
        top_f = max(top_f, float(np.linalg.norm(vr_f, axis=1).max()))
    assert top_f > v_max + 1e-3          # the cause: held rates while beta rolls
    assert top_c <= v_max + 1e-9
    assert top_c > 0.95 * v_max          # the cap trims, it does not stall the robots
    with pytest.raises(FormplanError, match="v_max"):
        SphericalRobots(0.3, 10.0, v_max=0.0)


@pytest.mark.parametrize("v_max, rate", [(1.0, 10.0), (np.inf, 10.0), (0.8, 2.5)])
def test_compiled_step_is_the_numpy_pipeline(v_max, rate):
    """SphericalRobots.step (one compiled call) against step_numpy over 300 random steps: same poses,
    velocities, rates and re-anchor count to rounding, through saturation, the speed bound and re-anchoring."""
    rng = np.random.default_rng(11)
    fast, ref = SphericalRobots(0.3, rate, v_max=v_max), SphericalRobots(0.3, rate, v_max=v_max)
    q = fast.initial_pose(rng.uniform(-5, 5, (9, 2)))
    q[:, 2:] = rng.uniform(-3, 3, (9, 3))
    qr = q.copy()
    for _ in range(300):
        v = rng.normal(scale=0.9, size=(9, 2))
        q, vel = fast.step(q, v, 0.05)
        qr, vel_r = ref.step_numpy(qr, v, 0.05)
        np.testing.assert_allclose(q, qr, rtol=0, atol=1e-9)
        np.testing.assert_allclose(vel, vel_r, rtol=0, atol=1e-9)
        np.testing.assert_allclose(fast._w_prev, ref._w_prev, rtol=0, atol=1e-9)
    assert fast.reanchors == ref.reanchors > 0
    if np.isfinite(v_max):
        assert np.linalg.norm(vel, axis=1).max() <= v_max * (1 + 1e-12)
