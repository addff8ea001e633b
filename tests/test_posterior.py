"""The particle-filter posterior of one source: convergence with and without a wall, lost and saturated
readings, systematic resampling, the credible region and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy import stats

from formplan.geometry import Obstacle, World
from formplan.sensing import (PointSource, PosteriorSettings, RadiationError, RadiationField, Shielding,
                              SourcePosterior)

SHAPE = np.array([[4, 0], [2, 2], [2, -2], [0, 2], [0, -2], [-2, 2], [-2, -2]], float)   # Zhao's 7 robots
BOUNDS = np.array([[0, 40], [0, 40]], float)
SOURCE = PointSource((22.0, 26.0), 1.0e9)


def loop_run(wall: bool, seed: int, n_particles: int = 2000, steps: int = 60):
    """The formation drives once round a 13 m circle about (20, 20), starting below the wall (in its shadow)."""
    obstacles = [Obstacle.box((22, 21), (12, 0.5), name="wall")] if wall else []
    sh = Shielding(World(BOUNDS, obstacles), "concrete") if wall else None
    truth = RadiationField((SOURCE,), background=0.5, shielding=sh)
    pf = SourcePosterior(RadiationField((), shielding=sh),
                         PosteriorSettings(BOUNDS, (1e7, 1e11), (0.0, 5.0), n_particles=n_particles, seed=seed))
    rng = np.random.default_rng(seed + 100)
    a = np.linspace(-math.pi / 2, 1.5 * math.pi, steps)
    for x, y in zip(20 + 13 * np.cos(a), 20 + 13 * np.sin(a)):
        p = SHAPE + (x, y)
        pf.update(p, rng.poisson(truth.rate(p) * 1.0), 1.0)
    return pf


@pytest.mark.parametrize("wall", [False, True])
def test_converges_on_a_seeded_field(wall):
    pf = loop_run(wall, seed=3)
    region = pf.credible_region(0.95)
    assert np.linalg.norm(region.center - SOURCE.position) < 1.0
    assert region.contains(SOURCE.position)
    assert region.in_ellipse(SOURCE.position)
    assert pf.mean_strength == pytest.approx(SOURCE.strength, rel=0.2)
    assert 0.0 <= pf.mean_background <= 2.0
    assert pf.n_readings == 60 * 7


@pytest.mark.slow
@pytest.mark.parametrize("wall", [False, True])
def test_converges_for_every_seed(wall):
    for seed in range(5):
        region = loop_run(wall, seed).credible_region()
        assert np.linalg.norm(region.center - SOURCE.position) < 1.0, seed
        assert region.contains(SOURCE.position), seed


@pytest.mark.slow
def test_ignoring_the_wall_biases_the_strength_low():
    """The same shielded data read with an unshielded model: the source seems weaker (why the model matters)."""
    sh = Shielding(World(BOUNDS, [Obstacle.box((22, 21), (12, 0.5), name="wall")]), "concrete")
    truth = RadiationField((SOURCE,), background=0.5, shielding=sh)
    rng = np.random.default_rng(7)
    fit = {}
    for name, model in (("shielded", RadiationField((), shielding=sh)), ("air", RadiationField(()))):
        pf = SourcePosterior(model, PosteriorSettings(BOUNDS, (1e7, 1e11), n_particles=2000, seed=1))
        r = np.random.default_rng(7)
        for x in np.linspace(8, 36, 30):                      # a pass below the wall, then one above it
            for y in (12.0, 32.0):
                p = SHAPE + (x, y)
                pf.update(p, r.poisson(truth.rate(p)), 1.0)
        fit[name] = pf.mean_strength
    del rng
    assert fit["shielded"] == pytest.approx(SOURCE.strength, rel=0.25)
    assert fit["air"] < 0.8 * fit["shielded"]


def filter_(seed=0, n=500):
    return SourcePosterior(RadiationField(()), PosteriorSettings(BOUNDS, n_particles=n, seed=seed))


def test_lost_readings_do_not_move_the_posterior():
    pf = filter_()
    before = pf.particles.copy(), pf.log_weights.copy(), pf.rng.bit_generator.state
    p = SHAPE + 10.0
    assert pf.update(p, np.full(7, np.nan), 1.0) is False
    assert pf.update(p, np.arange(7), 1.0, valid=np.zeros(7, bool)) is False
    np.testing.assert_array_equal(pf.particles, before[0])
    np.testing.assert_array_equal(pf.log_weights, before[1])
    assert pf.rng.bit_generator.state == before[2] and pf.n_readings == 0
    # a partly lost step is the step without those readings, not with zeros
    counts = np.array([3, np.nan, 5, 0, 2, np.nan, 1])
    keep = ~np.isnan(counts) & (np.arange(7) != 4)
    a, b, z = filter_(), filter_(), filter_()
    a.update(p, counts, 1.0, valid=np.arange(7) != 4)
    b.update(p[keep], counts[keep], 1.0)
    z.update(p, np.nan_to_num(counts), 1.0)
    np.testing.assert_array_equal(a.log_weights, b.log_weights)
    np.testing.assert_array_equal(a.particles, b.particles)
    assert not np.array_equal(a.log_weights, z.log_weights)


def test_likelihoods_are_poisson_and_censored_poisson():
    pf = filter_(n=50)
    p = np.array([[5.0, 5.0], [30.0, 10.0]])
    c = np.array([4.0, 40.0])
    lam = pf.expected_counts(p, 2.0)                          # (2, 50)
    exact = pf._log_likelihood(p, c, np.array([False, False]), 2.0)
    ref = stats.poisson.logpmf(c[:, None], lam).sum(axis=0) + np.sum([math.lgamma(x + 1) for x in c])
    np.testing.assert_allclose(exact, ref, rtol=1e-9, atol=1e-9)
    censored = pf._log_likelihood(p, c, np.array([False, True]), 2.0)
    ref = (stats.poisson.logpmf(c[0], lam[0]) + math.lgamma(c[0] + 1)
           + np.log(stats.poisson.sf(c[1] - 1, lam[1])))       # P(N >= n) = sf(n - 1)
    np.testing.assert_allclose(censored, ref, rtol=1e-9, atol=1e-9)


def test_saturated_reading_is_a_lower_bound_not_exact():
    """A reading censored at n says 'at least n': particles predicting far more than n are not penalised."""
    pf = filter_(n=2000)
    p = np.array([[20.0, 20.0]])
    lam = pf.expected_counts(p, 1.0)[0]
    ll = pf._log_likelihood(p, np.array([50.0]), np.array([True]), 1.0)
    hi, lo = lam > 500, lam < 5
    assert hi.any() and lo.any()
    np.testing.assert_allclose(ll[hi], 0.0, atol=1e-12)           # P(N >= 50) = 1: all equally likely
    assert np.all(ll[lo] < -50)
    # read as exact, the same count would penalise them
    assert np.all(pf._log_likelihood(p, np.array([50.0]), np.array([False]), 1.0)[hi] < ll[hi] - 100)


def test_systematic_resampling_is_seeded_and_stratified():
    a, b = filter_(seed=5, n=1000), filter_(seed=5, n=1000)
    lw = np.log(np.random.default_rng(0).random(1000) ** 4)
    for f in (a, b):
        f.log_weights = lw - np.log(np.exp(lw).sum())
    w = a.weights
    src = a.particles.copy()
    a.settings.__dict__["jitter"] = 0.0                       # frozen dataclass: a test-only override
    a.resample()
    # without jitter each particle i is copied floor(N w_i) or ceil(N w_i) times
    copies = np.array([np.sum(np.all(a.particles == s, axis=1)) for s in src])
    assert np.all((copies >= np.floor(1000 * w) - 1e-9) & (copies <= np.ceil(1000 * w) + 1e-9))
    np.testing.assert_array_equal(a.log_weights, -math.log(1000))
    b.resample()
    c = filter_(seed=5, n=1000)
    c.log_weights = b.log_weights * 0 + (lw - np.log(np.exp(lw).sum()))
    c.resample()
    np.testing.assert_array_equal(b.particles, c.particles)      # same seed, same draws
    assert np.all(b.particles >= b._lo) and np.all(b.particles <= b._hi)   # jitter stays in the prior's support


def test_credible_region_of_known_particles():
    pf = filter_(n=1000)
    rng = np.random.default_rng(2)
    xy = rng.normal([10.0, 20.0], [2.0, 0.5], (1000, 2))
    pf.particles[:, :2] = xy
    pf.log_weights = np.full(1000, -math.log(1000))
    r = pf.credible_region(0.95)
    m = xy.mean(axis=0)
    np.testing.assert_allclose(r.center, m, rtol=1e-12)
    d = np.sort(np.linalg.norm(xy - m, axis=1))
    assert r.radius == pytest.approx(d[949], rel=1e-12)        # the 950th closest holds 95 % of the weight
    np.testing.assert_allclose(r.covariance, np.cov(xy.T, bias=True), rtol=1e-9)
    ev = np.linalg.eigvalsh(r.covariance)[::-1]
    np.testing.assert_allclose(r.axes, np.sqrt(ev * -2 * math.log(0.05)), rtol=1e-12)
    assert abs(math.cos(r.angle)) > 0.99                       # the long axis along x
    assert r.contains(m) and not r.contains(m + [r.radius + 1e-6, 0.0])


@pytest.mark.parametrize("kwargs, name", [
    ({"strength_bounds": (0.0, 1e9)}, "strength_bounds"),
    ({"strength_bounds": (-5.0, 1e9)}, "strength_bounds"),
    ({"strength_bounds": (1e9, 1e6)}, "strength_bounds"),
    ({"strength_bounds": (1e6, 1e31)}, "strength_bounds"),
    ({"background_bounds": (-1.0, 1.0)}, "background_bounds"),
    ({"bounds": [[0, np.nan], [0, 1]]}, "bounds"),
    ({"n_particles": 5}, "n_particles"),
    ({"resample_threshold": 0.0}, "resample_threshold"),
    ({"jitter": -1.0}, "jitter"),
    ({"max_stages": 0}, "max_stages"),
])
def test_bad_settings_name_the_argument(kwargs, name):
    args = {"bounds": BOUNDS, **kwargs}
    with pytest.raises(ValueError, match=f"^{name}"):
        PosteriorSettings(**args)


def test_bad_readings_name_the_argument():
    pf = filter_()
    p = SHAPE + 10.0
    bad = p.copy()
    bad[2, 0] = np.nan
    for call, name in [(lambda: pf.update(bad, np.ones(7), 1.0), "positions"),
                       (lambda: pf.update(p, -np.ones(7), 1.0), "counts"),
                       (lambda: pf.update(p, np.full(7, 1.5), 1.0), "counts"),
                       (lambda: pf.update(p, np.ones(6), 1.0), "counts"),
                       (lambda: pf.update(p, np.ones(7), 0.0), "dt"),
                       (lambda: pf.update(p, np.ones(7), 1.0, valid=np.ones(3, bool)), "valid"),
                       (lambda: pf.credible_region(1.0), "level"),
                       (lambda: Shielding(World(BOUNDS, []), mu=-0.1), "mu")]:
        with pytest.raises(ValueError, match=f"^{name}"):
            call()
    assert isinstance(RadiationError("x"), ValueError)
    # a lost reading's position is not read, so it may be NaN
    pf.update(bad, np.array([1, 1, np.nan, 1, 1, 1, 1]), 1.0)


def test_saturated_detectors_read_as_censored_find_the_source():
    """Near a strong source the detectors saturate. Read as censored, the source is found; read as exact
    counts at the top of the range, the posterior is confidently wrong: the source is outside its 95 % region."""
    from formplan.sensing import DetectorSpec, Detectors
    src = PointSource((20.0, 20.0), 1.0e10)
    spec = DetectorSpec(dose_per_count=0.01, max_dose_rate=50.0)             # top of range: 5000 cps
    det = Detectors(RadiationField((src,), background=0.5), spec, seed=4)
    n_sat = spec.max_dose_rate * 1.0 / spec.dose_per_count
    fits, n_flagged = {}, 0
    for mode in ("censored", "exact"):
        pf = SourcePosterior(RadiationField(()), PosteriorSettings(BOUNDS, (1e8, 1e12), n_particles=2000, seed=0))
        det.rng = np.random.default_rng(4)
        a = np.linspace(0, 2 * math.pi, 40)
        for x, y in zip(20 + 6 * np.cos(a), 20 + 6 * np.sin(a)):
            p = SHAPE + (x, y)
            r = det.read(p, 1.0)
            counts = np.where(r.saturated, n_sat, r.counts)
            n_flagged += int(r.saturated.sum())
            pf.update(p, counts, 1.0, saturated=r.saturated if mode == "censored" else None)
        fits[mode] = pf
    assert n_flagged > 40                                                    # a good share of the readings
    assert fits["censored"].mean_strength == pytest.approx(src.strength, rel=0.05)
    assert np.linalg.norm(fits["censored"].mean_position - src.position) < 0.1
    assert fits["censored"].credible_region().contains(src.position)
    assert not fits["exact"].credible_region().contains(src.position)


@pytest.mark.parametrize("wall", [False, True])
def test_the_compiled_likelihood_equals_the_count_model(wall):
    """The compiled log-likelihood of uncensored readings is sum c log(lambda) - lambda with lambda from
    expected_counts (the numpy count model, shielding included)."""
    obstacles = [Obstacle.box((22, 21), (12, 0.5), name="wall")] if wall else []
    sh = Shielding(World(BOUNDS, obstacles), "concrete") if wall else None
    pf = SourcePosterior(RadiationField((), shielding=sh), PosteriorSettings(BOUNDS, n_particles=500, seed=4))
    p = SHAPE + (20.0, 15.0)
    c = np.random.default_rng(5).poisson(50.0, len(p)).astype(float)
    lam = np.maximum(pf.expected_counts(p, 2.0), 1e-300)
    want = np.sum(c[:, None] * np.log(lam) - lam, axis=0)
    got = pf._log_likelihood(p, c, np.zeros(len(c), bool), 2.0)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-8)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=60), st.floats(0.0, 0.999999), st.integers(1, 80))
def test_systematic_indices_are_the_searchsorted_draw(w, u, k):
    from formplan.sensing import _kernels
    w = np.array(w) + 1e-3
    w /= w.sum()
    cdf = np.cumsum(w)
    cdf[-1] = 1.0
    expected = np.minimum(np.searchsorted(cdf, (u + np.arange(k)) / k, side="right"), len(w) - 1)
    np.testing.assert_array_equal(_kernels.systematic_indices(w, u, k), expected)


def test_regularised_jitter_is_h_sigma_with_a_floor_and_clipped():
    from formplan.sensing import _kernels
    rng = np.random.default_rng(3)
    theta = rng.normal([5.0, 5.0, 20.0, 1.0], [2.0, 0.5, 1.0, 0.0], (400, 4))
    w = rng.random(400)
    w /= w.sum()
    idx = rng.integers(0, 400, 400)
    h, floor = 0.3, np.array([0.0, 0.0, 0.0, 0.07])
    lo, hi = np.full(4, -1e9), np.full(4, 1e9)
    out = _kernels.regularised_resample(theta, w, idx, np.ones((400, 4)), h, floor, lo, hi)
    sigma = np.sqrt(w @ (theta - w @ theta) ** 2)
    np.testing.assert_allclose(out - theta[idx], np.broadcast_to(np.maximum(h * sigma, floor), (400, 4)), rtol=1e-9)
    hi = theta.max(0)
    step = np.maximum(h * sigma, floor) * 0.5                          # reflected at the upper bound
    out = _kernels.regularised_resample(theta, w, idx, np.full((400, 4), 0.5), h, floor, lo, hi)
    np.testing.assert_allclose(out, np.where(theta[idx] + step > hi, 2 * hi - theta[idx] - step, theta[idx] + step),
                               rtol=1e-12)
    far = _kernels.regularised_resample(theta, w, idx, np.full((400, 4), 1e6), h, floor, hi - 1.0, hi)
    np.testing.assert_array_equal(far, np.broadcast_to(hi - 1.0, (400, 4)))   # past both bounds: clipped
    np.testing.assert_array_equal(_kernels.regularised_resample(theta, w, idx, np.zeros((1, 4)), 0.0, floor, lo, hi),
                                  theta[idx])


def test_refocus_moves_a_cloud_collapsed_off_the_source_back_onto_it():
    # readings round the source, then the cloud pushed 4 m off it and squeezed to a point (a filter that
    # lost it): refocusing with every reading brings the estimate back within 1 m (the region it reports
    # is too narrow to hold the source: the redraw is importance sampling with 4000 particles)
    truth = RadiationField((SOURCE,), background=0.5)
    pf = SourcePosterior(RadiationField(()), PosteriorSettings(BOUNDS, (1e7, 1e11), (0.0, 5.0), n_particles=1000,
                                                              seed=4, min_jitter=(0.05, 0.05, 0.05, 0.25)))
    rng = np.random.default_rng(9)
    a = np.linspace(0, 2 * math.pi, 40, endpoint=False)
    pos = np.concatenate([SHAPE + (22 + 8 * math.cos(t), 26 + 8 * math.sin(t)) for t in a])
    counts = rng.poisson(truth.rate(pos)).astype(float)
    pf.particles = np.tile([26.0, 26.0, math.log(3e8), 0.5], (1000, 1)) + rng.normal(0, 0.01, (1000, 4))
    assert not pf.credible_region().contains(SOURCE.position)
    pf.refocus(pos, counts, np.ones(len(counts)), centres=pos[np.argmax(counts)][None])
    region = pf.credible_region()
    assert np.linalg.norm(region.center - SOURCE.position) < 1.0 and region.radius < 1.5
    np.testing.assert_array_equal(pf.log_weights, -math.log(1000))
    assert np.all(pf.particles >= pf._lo) and np.all(pf.particles <= pf._hi)


def test_refocus_without_readings_redraws_the_prior():
    # importance weights prior / proposal: with no readings the redraw is the prior (uniform over the
    # 40 m box, log-uniform strength), however the proposal leans (here a cloud at (34, 34))
    pf = SourcePosterior(RadiationField(()), PosteriorSettings(BOUNDS, (1e7, 1e11), (0.0, 5.0), n_particles=4000,
                                                              seed=2))
    pf.particles = np.tile([34.0, 34.0, math.log(1e10), 4.0], (4000, 1))
    pf.refocus(np.zeros((0, 2)), np.zeros(0), np.zeros(0), spread=(25.0, 25.0, 3.0))
    x = pf.particles
    np.testing.assert_allclose(x[:, :2].mean(axis=0), [20.0, 20.0], atol=1.5)   # the proposal's mean is 34
    np.testing.assert_allclose(x[:, :2].std(axis=0), 40 / math.sqrt(12), rtol=0.15)
    assert abs(x[:, 2].mean() - 0.5 * (math.log(1e7) + math.log(1e11))) < 0.5


def test_refocus_far_readings_weigh_the_background_exactly():
    # readings where no particle predicts source counts (strengths below 1e4 Bq) enter as C log B - B T:
    # the background's posterior is Gamma(C + 1, T) on the prior's [0, 5], mean (C + 1) / T
    pf = SourcePosterior(RadiationField(()), PosteriorSettings(BOUNDS, (1e3, 1e4), (0.0, 5.0), n_particles=2000,
                                                              seed=3))
    pos = np.random.default_rng(0).uniform(0, 40, (300, 2))
    counts = np.random.default_rng(1).poisson(0.8 * 2.0, 300).astype(float)    # 2 s readings at 0.8 counts/s
    pf.refocus(pos, counts, np.full(300, 2.0))
    assert pf.mean_background == pytest.approx((counts.sum() + 1) / 600.0, rel=0.03)
