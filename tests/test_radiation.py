"""The radiation model and the live source estimate: hand-computed rates, Poisson statistics, the MLE."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formplan.errors import ScenarioError
from formplan.scenario import load_scenario
from formplan.sensing import (DetectorSpec, Detectors, EstimatorSettings, PointSource, RadiationError, RadiationField,
                              SourceEstimator, check_readings, check_sources, field_from_spec)


def field(S=1.0e6, eta=1.0e-3, mu=0.01, B=2.0, rd=0.1, at=(0.0, 0.0)):
    return RadiationField((PointSource(at, S),), eta, mu, B, rd)


def test_count_rate_matches_hand_computation():
    f = field()
    # d = 5 m: 1e6 * 1e-3 / (4 pi 25) * exp(-0.05) + 2
    expected = 1e6 * 1e-3 / (4 * math.pi * 25.0) * math.exp(-0.05) + 2.0
    np.testing.assert_allclose(f.rate(np.array([[3.0, 4.0]])), [expected], rtol=1e-12)
    # two sources add; background counted once
    f2 = RadiationField((PointSource((0, 0), 1e6), PointSource((10, 0), 2e6)), 1e-3, 0.0, 1.0, 0.1)
    r = 1e6 * 1e-3 / (4 * math.pi * 25) + 2e6 * 1e-3 / (4 * math.pi * 25) + 1.0
    np.testing.assert_allclose(f2.rate(np.array([5.0, 0.0])), r, rtol=1e-12)


def test_distance_never_below_detector_radius():
    f = field(rd=0.5)
    at_source = f.rate(np.array([[0.0, 0.0], [0.2, 0.0], [0.5, 0.0]]))
    np.testing.assert_allclose(at_source, at_source[2])
    assert np.all(np.isfinite(at_source))


def test_poisson_counts_mean_and_variance_with_seed():
    f = field()
    det = Detectors(f, seed=42)
    p = np.tile([[3.0, 4.0]], (20000, 1))
    c = det.read(p, 0.05).counts
    lam = f.rate(p[:1])[0] * 0.05
    assert abs(c.mean() - lam) < 4 * math.sqrt(lam / len(c))
    assert abs(c.var() - lam) < 0.05 * lam
    # same seed, same draws
    np.testing.assert_array_equal(Detectors(f, seed=42).read(p[:50], 0.05).counts, c[:50])


def test_dose_rate_calibration_and_saturation():
    spec = DetectorSpec(dose_per_count=0.01, max_dose_rate=5.0)
    np.testing.assert_allclose(spec.dose_rate(np.array([10, 0]), 0.05), [2.0, 0.0])
    det = Detectors(field(S=1e9), spec, seed=0)
    r = det.read(np.array([[1.0, 0.0], [90.0, 0.0]]), 0.05)
    assert r.saturated.tolist() == [True, False]
    assert r.dose_rate[0] == 5.0
    # the documented calibration: 0.080 uSv/h per MBq at 1 m with the defaults
    f = RadiationField((PointSource((0, 0), 1e6),), 1e-4, 0.0, 0.0, 0.1)
    np.testing.assert_allclose(0.01 * f.rate(np.array([1.0, 0.0])), 0.0796, rtol=1e-3)


@pytest.mark.parametrize("counts, msg", [([1, -1], "count"), ([1.5, 2], "count"), ([np.nan, 1], "count")])
def test_bad_readings_are_rejected(counts, msg):
    with pytest.raises(RadiationError, match=msg):
        check_readings(np.zeros((2, 2)), counts, 0.05)
    with pytest.raises(RadiationError, match="counting time"):
        check_readings(np.zeros((2, 2)), [1, 2], [0.05, 0.0])


def test_bad_settings_are_rejected():
    with pytest.raises(RadiationError, match="efficiency"):
        RadiationField((), efficiency=-1.0)
    with pytest.raises(RadiationError, match="strength"):
        PointSource((0, 0), 0.0)


def test_source_in_tank_allowed_buried_source_rejected():
    sc = load_scenario("paper-plant")
    fld, _ = field_from_spec(sc.radiation, sc.world, sc.obstacle_names)    # leaking tank at the goal: fine
    assert fld.sources[0].position.tolist() == [95.0, 95.0]
    buried = RadiationField((PointSource((25.0, 28.0), 1e9),))         # centre of the reactor containment
    with pytest.raises(ScenarioError, match="inside obstacle 'reactor-containment'"):
        check_sources(buried, sc.world, sc.obstacle_names)


def _survey(f, seed=3, steps=1200, n=5):
    """Detectors driving past the source on a curved track, seeded."""
    det = Detectors(f, seed=seed)
    est = SourceEstimator(f, EstimatorSettings([[-20, 20], [-20, 20]]), n)
    offs = np.linspace(-2, 2, n)
    for k in range(steps):
        s = k / steps
        c = np.array([-15 + 30 * s, 4 + 3 * math.sin(3 * s)])
        p = c + np.column_stack([np.zeros(n), offs])
        est.add(p, det.read(p, 0.05).counts, 0.05)
        est.update()
    return est, est.update(force=True)


@pytest.mark.slow
def test_mle_recovers_known_source():
    truth = np.array([1.5, -2.0])
    f = field(S=5e7, eta=1e-4, B=0.5, at=truth)
    est, e = _survey(f)
    err = np.linalg.norm(e.position - truth)
    assert err < 0.5
    assert err < 4 * e.position_std + 0.05                             # consistent with its Cramér-Rao bound
    assert abs(e.strength / 5e7 - 1) < 0.1
    # the estimate is the likelihood's maximum: nearby points are worse
    ll = est.log_likelihood(e.position, e.strength)
    for d in ([0.3, 0], [0, 0.3], [-0.3, 0]):
        assert est.log_likelihood(e.position + d, e.strength) < ll


def test_gradient_of_negative_log_likelihood():
    f = field(S=5e7, eta=1e-4, B=0.5, at=(1.5, -2.0))
    est, _ = _survey(f, steps=300)
    p, c, t = est.data()
    th = np.array([0.7, -1.1, math.log(3e7)])
    _, g = est._nll(th, p, c, t)
    num = np.zeros(3)
    for i in range(3):
        h = np.zeros(3)
        h[i] = 1e-6
        num[i] = (est._nll(th + h, p, c, t)[0] - est._nll(th - h, p, c, t)[0]) / 2e-6
    np.testing.assert_allclose(g, num, rtol=1e-5, atol=1e-3)


def test_compiled_likelihood_refinement_and_grid_search():
    """The compiled likelihood, gradient and information against numpy's; the compiled Fisher scoring
    at a local optimum (scipy's bounded L-BFGS-B finds nothing lower); the grid search against numpy's."""
    from scipy.optimize import minimize

    from formplan.sensing import _likelihood as lk

    f = field(S=5e7, eta=1e-4, B=0.5, at=(1.5, -2.0))
    est, _ = _survey(f, steps=300)
    p, c, t = est.data()
    args = (f.detector_radius, f.efficiency, f.attenuation, f.background)
    for th in ([0.7, -1.1, math.log(3e7)], [1.5, -2.0, math.log(5e7)], [p[0, 0], p[0, 1], math.log(1e6)]):
        th = np.array(th)
        nll, g = est._nll(th, p, c, t)
        nll_c, g_c = lk.nll_and_gradient(th, p, c, t, *args)
        assert nll_c == pytest.approx(nll, rel=1e-12)
        np.testing.assert_allclose(g_c, g, rtol=1e-9, atol=1e-9 * np.abs(g).max())
        np.testing.assert_allclose(lk.fisher(th[0], th[1], math.exp(th[2]), p, t, *args),
                                   est.fisher(th[:2], math.exp(th[2]), p, t), rtol=1e-10)
        # the refinement ends at a local optimum of the likelihood: lower than its start, no gradient
        # left, and scipy's bounded L-BFGS-B started there finds nothing lower
        got, got_f = est._refine(th, p, c, t, iters=50)
        assert got_f == pytest.approx(est._nll(got, p, c, t)[0], rel=1e-12) and got_f < nll
        lo, hi = est._theta_box()
        inside = (got > lo + 1e-6) & (got < hi - 1e-6)
        g = est._nll(got, p, c, t)[1]
        assert np.all(np.abs(g[inside]) <= 1e-3 * max(1.0, abs(got_f)))
        ref = minimize(lambda x: est._nll(x, p, c, t), got, jac=True, method="L-BFGS-B", bounds=list(zip(lo, hi)))
        assert ref.fun >= got_f - 1e-7 * abs(got_f)
    for factor in (1, 4):   # the grid search, on the data and on merged bins
        bp, bc, bt = est._binned(factor)
        (pos, s), (pos_ref, s_ref) = est._grid_search(bp, bc, bt), est._grid_search_numpy(bp, bc, bt)
        np.testing.assert_array_equal(pos, pos_ref)
        assert s == pytest.approx(s_ref, rel=1e-9)


def test_grid_binning_conserves_counts_and_exposure():
    f = RadiationField((PointSource((0, 0), 1e6),))
    est = SourceEstimator(f, EstimatorSettings([[-5, 5], [-5, 5]]), 3)
    rng = np.random.default_rng(0)
    P, C = rng.normal(size=(21, 3, 2)), rng.poisson(3, (21, 3)).astype(float)
    for k in range(21):
        est.add(P[k], C[k], 0.5)                                        # bin_time 0.5: one flush per step
    p2, c2, t2 = est._binned(4)
    assert len(c2) == 6 * 3                                            # 5 full blocks + the last row
    assert c2.sum() == C.sum() and t2.sum() == pytest.approx(21 * 3 * 0.5)
    np.testing.assert_allclose(p2[:3], P[:4].mean(axis=0))              # exposure-weighted mean position
    np.testing.assert_allclose(c2[:3], C[:4].sum(axis=0))


def test_missing_readings_add_no_exposure_and_bins_merge_per_robot():
    """A robot's missing readings add neither counts nor counting time, and the grid's coarse bins
    merge only that robot's own bins, wherever the others' rows leave gaps."""
    f = RadiationField((PointSource((0, 0), 1e6),))
    est = SourceEstimator(f, EstimatorSettings([[-5, 5], [-5, 5]], bin_time=0.5), 3)
    rng = np.random.default_rng(1)
    P, C = rng.normal(size=(8, 3, 2)), rng.poisson(3, (8, 3)).astype(float)
    valid = np.ones((8, 3), bool)
    valid[2:6, 1] = False                                              # robot 1 reads nothing for 4 bins
    valid[7, 0] = False
    for k in range(8):
        est.add(P[k], C[k], 0.25, valid[k])                            # two steps per bin
        est.add(P[k], C[k], 0.25, valid[k])
    p, c, t = est.data()
    assert len(c) == valid.sum() and np.all(t == 0.5)
    assert c.sum() == 2 * C[valid].sum()
    p2, c2, t2 = est._binned(4)
    # blocks of 4 flushes: robot 0 has 4 + 3 bins, robot 1 has 2 + 2, robot 2 has 4 + 4
    np.testing.assert_allclose(np.sort(t2), np.sort([2.0, 1.0, 2.0, 1.5, 1.0, 2.0]))
    assert c2.sum() == c.sum() and t2.sum() == pytest.approx(t.sum())
    k1 = [0, 1, 6, 7]                                                  # robot 1's flushes that read
    i = int(np.flatnonzero(np.isclose(p2, P[k1[:2], 1].mean(axis=0)).all(axis=1))[0])
    assert c2[i] == 2 * C[k1[:2], 1].sum() and t2[i] == 1.0
