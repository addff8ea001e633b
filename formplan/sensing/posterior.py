r"""Bayesian posterior over one source's position and strength and the background: a particle filter.

**One source only.** The state is ``theta = (x, y, log S, B)``: the position [m] and strength [Bq] of a
single point source and the background rate ``B`` [counts/s]. Several sources, or an unknown number
of them, are not modelled; with two sources the posterior settles between or on one of them.

The model
---------
A detector at ``p`` counting for ``dt`` sees ``N ~ Poisson(lambda dt)`` with the count model of
:class:`~formplan.sensing.RadiationField`, shielding included when the field has one:

.. math::  \lambda(p; \theta) = S \frac{\eta\, e^{-\mu_{air} d}}{4 \pi d^2}
           \exp\Big(-\sum_k \mu_k L_k(s, p)\Big) + B, \qquad d = \max(\lVert p - s\rVert, r_d)

The log-likelihood of a reading ``n`` is ``n log(lambda dt) - lambda dt`` (the ``log n!`` constant
dropped); a *saturated* reading, one at the top of the detector's range, only says the count was at
least ``n``: it is censored, ``log P(N >= n) = log P(n, lambda dt)`` with ``P`` the regularised lower
incomplete gamma function. A reading lost to a fault (``valid`` False, or a NaN count) carries no
information and is skipped: it is never read as zero counts.

The filter
----------
``N`` weighted particles drawn from the prior (position uniform over ``bounds``, strength log-uniform
over ``strength_bounds``, background uniform over ``background_bounds``). Each
:meth:`SourcePosterior.update` adds every valid reading's log-likelihood to the log-weights (all robots x
particles in one array, shielding chords included). When the effective sample size ``1 / sum w²`` falls
below ``resample_threshold N`` the particles are resampled systematically (one uniform draw of the seeded
:class:`numpy.random.Generator`) and regularised: each coordinate of ``theta`` is jittered by a Gaussian
of ``jitter h sigma`` (at least ``min_jitter``), ``sigma`` the posterior's standard deviation of that
coordinate and ``h = (4 / ((d + 2) N))^(1 / (d + 4))``, ``d = 4``, the Gaussian kernel's optimal
bandwidth (Silverman; Musso, Oudjane & Le Gland, "Improving regularised particle filters", 2001), then
reflected into the prior's support (clipping would pile particles onto its bounds). A reading so
informative that a single Bayes step would leave fewer than ``resample_threshold N`` effective
particles (early on, a prior of 100 m x 100 m against a robot next to the source) is applied in
stages, progressive correction: the likelihood raised to the largest power ``e`` that keeps the ESS
at the threshold (bisection), resample and jitter, then the rest of the power, at most
``max_stages`` times. The stages' powers sum to 1, so the target is Bayes' rule; what
changes is that the jitter gets to move particles towards the peak before the weights collapse onto one
particle. This is the filter of Ristic et al. (2017, *Sensors* 17:918) for one source, without their
Rényi-divergence search.

The 95 % credible region
------------------------
:meth:`SourcePosterior.credible_region` gives (a) the smallest disc around the posterior mean holding
``level`` of the weight, and (b) the covariance ellipse ``(x - m)^T C^{-1} (x - m) <= chi2_2(level)``,
``chi2_2(0.95) = -2 log 0.05 = 5.99``, which equals the region only for a Gaussian posterior.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.special import gammainc

from formplan.sensing.radiation import MAX_STRENGTH, RadiationError, RadiationField

_DIM = 4   # x, y, log S, B
#: Most tempering stages of a :meth:`SourcePosterior.refocus` (each reads every reading near the cloud).
REFOCUS_STAGES = 20
#: The compiled likelihood's obstacle arguments for an unshielded field (none).
_NO_OBSTACLES = (np.zeros((2, 0)), np.zeros(0), 1, np.zeros((0, 4)), np.zeros((0, 1, 2)), np.zeros(0),
                 np.zeros((0, 3)), np.zeros(0))


def _normalised(lw: np.ndarray) -> np.ndarray:
    lw = lw - lw.max()
    return lw - math.log(np.exp(lw).sum())


def _ess(lw: np.ndarray) -> float:
    w = np.exp(lw - lw.max())
    return float(w.sum() ** 2 / np.dot(w, w))


def _interval(name: str, v, lo_min: float, allow_zero: bool) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in v)
    except (TypeError, ValueError):
        raise RadiationError(f"{name}: expected (low, high), got {v!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise RadiationError(f"{name}: bounds must be finite, got ({a}, {b})")
    if a < lo_min or (a == 0 and not allow_zero):
        raise RadiationError(f"{name}: the low bound must be {'>= 0' if allow_zero else 'positive'}, got {a}")
    if not b > a:
        raise RadiationError(f"{name}: the high bound must exceed the low bound, got ({a}, {b})")
    return a, b


@dataclass(frozen=True)
class PosteriorSettings:
    """Prior and filter settings of :class:`SourcePosterior`.

    Parameters
    ----------
    bounds:
        ``(2, 2)`` prior support of the position ``[[xmin, xmax], [ymin, ymax]]`` [m] (uniform).
    strength_bounds:
        ``(S_min, S_max)`` [Bq], ``0 < S_min < S_max <= MAX_STRENGTH``: the log-uniform prior of ``S``.
    background_bounds:
        ``(B_min, B_max)`` [counts/s], ``0 <= B_min < B_max``: the uniform prior of the background.
    n_particles:
        Number of particles, at least 10.
    resample_threshold:
        Resample when the effective sample size falls below this fraction of ``n_particles``, in (0, 1].
    jitter:
        Multiplier of the regularisation kernel's bandwidth [-], ``>= 0`` (0: plain resampling).
    seed:
        Seed of the filter's :class:`numpy.random.Generator` (prior draw, resampling, jitter).
    max_stages:
        Most tempering stages per update, at least 1 (1: plain Bayes' rule, no tempering).
    min_jitter:
        ``(4,)`` smallest standard deviation of the regularisation jitter per coordinate ``(x [m], y [m],
        log S, B [counts/s])``, ``>= 0`` (default zeros). Without a floor a cloud that has collapsed onto
        one point (``sigma = 0``) can never move again, even when later readings contradict it.
    """

    bounds: np.ndarray
    strength_bounds: tuple[float, float] = (1.0e6, 1.0e11)
    background_bounds: tuple[float, float] = (0.0, 5.0)
    n_particles: int = 5000
    resample_threshold: float = 0.5
    jitter: float = 1.0
    seed: int | None = 0
    max_stages: int = 30
    min_jitter: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        mj = np.asarray(self.min_jitter, float)
        if mj.shape != (_DIM,) or not np.all(np.isfinite(mj)) or np.any(mj < 0):
            raise RadiationError(f"min_jitter: expected 4 finite values >= 0, got {self.min_jitter!r}")
        object.__setattr__(self, "min_jitter", tuple(float(v) for v in mj))
        b = np.asarray(self.bounds, float)
        if b.shape != (2, 2) or not np.all(np.isfinite(b)) or not np.all(b[:, 1] > b[:, 0]):
            raise RadiationError(f"bounds: expected finite [[xmin, xmax], [ymin, ymax]], got {self.bounds!r}")
        b.setflags(write=False)
        object.__setattr__(self, "bounds", b)
        s = _interval("strength_bounds", self.strength_bounds, 0.0, allow_zero=False)
        if s[1] > MAX_STRENGTH:
            raise RadiationError(f"strength_bounds: the high bound must be at most {MAX_STRENGTH:g} Bq, got {s[1]:g}")
        object.__setattr__(self, "strength_bounds", s)
        object.__setattr__(self, "background_bounds",
                           _interval("background_bounds", self.background_bounds, 0.0, allow_zero=True))
        if isinstance(self.n_particles, bool) or int(self.n_particles) != self.n_particles or self.n_particles < 10:
            raise RadiationError(f"n_particles: expected an integer >= 10, got {self.n_particles!r}")
        object.__setattr__(self, "n_particles", int(self.n_particles))
        r = float(self.resample_threshold)
        if not 0 < r <= 1:
            raise RadiationError(f"resample_threshold: must be in (0, 1], got {r}")
        if isinstance(self.max_stages, bool) or int(self.max_stages) != self.max_stages or self.max_stages < 1:
            raise RadiationError(f"max_stages: expected an integer >= 1, got {self.max_stages!r}")
        object.__setattr__(self, "max_stages", int(self.max_stages))
        j = float(self.jitter)
        if not (math.isfinite(j) and j >= 0):
            raise RadiationError(f"jitter: must be >= 0 and finite, got {j}")


@dataclass(frozen=True)
class CredibleRegion:
    """Where the source is, with probability ``level``.

    Attributes
    ----------
    level:
        Posterior probability the region holds [-] (0.95).
    center:
        ``(2,)`` posterior mean position [m].
    radius:
        Smallest radius [m] of a disc around ``center`` holding ``level`` of the posterior weight.
    covariance:
        ``(2, 2)`` posterior covariance of the position [m²].
    axes:
        ``(2,)`` semi-axes [m] of the ellipse ``(x - c)^T C^{-1} (x - c) <= chi2_2(level)``, largest first.
    angle:
        Direction of the largest semi-axis [rad], from the x axis.
    """

    level: float
    center: np.ndarray
    radius: float
    covariance: np.ndarray
    axes: np.ndarray
    angle: float

    def contains(self, point: np.ndarray) -> bool:
        """True when ``point`` ``(2,)`` [m] lies in the disc of :attr:`radius` around :attr:`center`."""
        return bool(np.linalg.norm(np.asarray(point, float) - self.center) <= self.radius)

    def in_ellipse(self, point: np.ndarray) -> bool:
        """True when ``point`` ``(2,)`` [m] lies in the covariance ellipse."""
        d = np.asarray(point, float) - self.center
        return bool(d @ np.linalg.solve(self.covariance, d) <= -2.0 * math.log(1.0 - self.level))


class SourcePosterior:
    """Particle filter over one source's position and strength and the background (module docstring).

    Parameters
    ----------
    field:
        The count model: its ``efficiency``, air ``attenuation``, ``detector_radius`` and ``shielding``
        are known to the filter; its sources and background are not used (they are what is estimated).
    settings:
        Prior, particle count, resampling and seed.
    """

    def __init__(self, field: RadiationField, settings: PosteriorSettings) -> None:
        self.field = field
        self.settings = settings
        self.rng = np.random.default_rng(settings.seed)
        n = settings.n_particles
        b = settings.bounds
        s0, s1 = settings.strength_bounds
        self._lo = np.array([b[0, 0], b[1, 0], math.log(s0), settings.background_bounds[0]])
        self._hi = np.array([b[0, 1], b[1, 1], math.log(s1), settings.background_bounds[1]])
        #: ``(N, 4)`` particles ``(x [m], y [m], log S [log Bq], B [counts/s])``.
        self.particles = self._lo + (self._hi - self._lo) * self.rng.random((n, _DIM))
        #: ``(N,)`` normalised log-weights.
        self.log_weights = np.full(n, -math.log(n))
        #: Number of readings used so far.
        self.n_readings = 0
        #: Number of resampling steps so far.
        self.n_resamples = 0

    # ------------------------------------------------------------------ model
    def expected_counts(self, positions: np.ndarray, dt: float, particles: np.ndarray | None = None) -> np.ndarray:
        """``(n, N)`` expected counts ``lambda dt`` of ``n`` detectors at ``positions`` ``(n, 2)`` [m]
        counting ``dt`` [s], under every particle (or under ``particles`` ``(N, 4)``, rows like
        :attr:`particles`)."""
        f = self.field
        theta = self.particles if particles is None else np.asarray(particles, float)
        q = theta[:, :2]
        p = np.asarray(positions, float).reshape(-1, 2)
        diff = p[:, None, :] - q[None, :, :]
        g = f.geometry(np.sqrt(np.einsum("ijk,ijk->ij", diff, diff)))
        if f.shielding is not None and f.shielding.active:
            g = g * f.shielding.transmission_pairs(p, q)
        return (np.exp(theta[:, 2]) * g + theta[:, 3]) * dt

    def draw(self, k: int) -> np.ndarray:
        """``(k, 4)`` particles drawn from the posterior (systematic, with the filter's generator), for
        predictions that need equally weighted samples."""
        from formplan.sensing import _kernels

        return self.particles[_kernels.systematic_indices(self.weights, self.rng.random(), int(k))]

    def update(self, positions: np.ndarray, counts: np.ndarray, dt: float, valid: np.ndarray | None = None,
               saturated: np.ndarray | None = None) -> bool:
        """Bayes' rule with one step's readings of ``n`` detectors, then resampling if needed.

        Parameters
        ----------
        positions:
            ``(n, 2)`` detector positions [m], finite.
        counts:
            ``(n,)`` counts in the step; NaN marks a lost reading. For a saturated reading, the count
            at the top of the detector's range, ``max_dose_rate * dt / dose_per_count`` for a
            :class:`~formplan.sensing.DetectorSpec`.
        dt:
            Counting time [s], positive.
        valid:
            ``(n,)`` which readings exist (default: every non-NaN count). Lost readings are skipped.
        saturated:
            ``(n,)`` which readings are at the top of the range: censored, likelihood ``P(N >= n)``.

        Returns
        -------
        True when the particles were resampled.

        Raises
        ------
        RadiationError
            (a ``ValueError``) naming ``positions``, ``counts``, ``dt``, ``valid`` or ``saturated``.
        """
        p = np.asarray(positions, float)
        if p.ndim != 2 or p.shape[1] != 2:
            raise RadiationError(f"positions: expected an (n, 2) array, got shape {p.shape}")
        n = len(p)
        c = np.asarray(counts, float).reshape(-1)
        if c.shape != (n,):
            raise RadiationError(f"counts: expected {n} counts (one per position), got {c.size}")
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise RadiationError(f"dt: counting time must be positive and finite, got {dt}")
        ok = ~np.isnan(c)
        for name, m in (("valid", valid), ("saturated", saturated)):
            if m is not None and np.shape(m) != (n,):
                raise RadiationError(f"{name}: expected {n} flags, got shape {np.shape(m)}")
        if valid is not None:
            ok &= np.asarray(valid, bool)
        if not np.all(np.isfinite(p[ok])):
            raise RadiationError(f"positions: reading {int(np.flatnonzero(ok & ~np.isfinite(p).all(1))[0])} "
                                 "has a non-finite detector position")
        bad = ok & (~np.isfinite(c) | (c < 0) | (c != np.round(c)))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise RadiationError(f"counts: reading {i} is {c[i]!r}, expected a non-negative integer or NaN (lost)")
        if not ok.any():
            return False
        p, c = p[ok], c[ok]
        cens = np.zeros(len(c), bool) if saturated is None else np.asarray(saturated, bool)[ok]
        self.n_readings += len(c)
        thr = self.settings.resample_threshold * self.settings.n_particles
        remaining, resampled = 1.0, False
        for stage in range(self.settings.max_stages):
            ll = self._log_likelihood(p, c, cens, dt)
            step = remaining
            if stage < self.settings.max_stages - 1 and _ess(self.log_weights + step * ll) < thr:
                step = self._tempered_step(ll, remaining, thr)
            self.log_weights = _normalised(self.log_weights + step * ll)
            tempered = step < remaining
            remaining -= step
            if tempered or self.effective_sample_size() < thr:
                self.resample()
                resampled = True
            if remaining <= 0.0:
                break
        return resampled

    def refocus(self, positions: np.ndarray, counts: np.ndarray, dt: np.ndarray, saturated: np.ndarray | None = None,
                centres: np.ndarray | None = None, factor: int = 4,
                spread: tuple[float, float, float] = (2.0, 2.0, 1.0), centre_spread: float = 5.0,
                min_signal: float = 0.05) -> None:
        """Redraw the cloud with every reading so far, around itself and around ``centres``: for a cloud
        narrower than its readings allow (a sharp likelihood, such as a source inside a water tank seen
        through a few decimetres of water, that the jitter cannot resolve), or one that missed the
        source when it first showed (``centres`` where the counts were high).

        ``factor N`` particles are drawn from a mixture of Gaussians: one around the posterior mean, its
        covariance 4 times the posterior's plus ``spread²`` on the diagonal (``x [m], y [m], log S``; the
        background's floor is a quarter of its prior range), and one per row of ``centres`` ``(k, 2)``
        [m] (position sd ``centre_spread``, log-strength sd half the prior's range, the background as
        the cloud's), all with equal weight. Particles outside the prior's support are dropped (and more drawn), the
        rest weighted by prior / proposal (importance sampling: valid where the proposal covers the
        posterior). The readings where no proposal particle (a sample of 500) predicts ``min_signal``
        source counts are the same for every particle but for the background: they enter as the exact
        background term ``C log B - B T`` (``C`` their counts, ``T`` their counting time). The others
        are applied by :meth:`update`, tempered in at most :data:`REFOCUS_STAGES` stages. The result is
        resampled down to ``N`` particles.

        Parameters
        ----------
        positions:
            ``(m, 2)`` every reading's detector position [m].
        counts:
            ``(m,)`` the counts (NaN where lost: skipped).
        dt:
            ``(m,)`` each reading's counting time [s].
        saturated:
            ``(m,)`` censored readings (:meth:`update`).
        centres:
            ``(k, 2)`` further places to draw around [m].
        """
        p = np.asarray(positions, float).reshape(-1, 2)
        c = np.asarray(counts, float).reshape(-1)
        t = np.broadcast_to(np.asarray(dt, float), c.shape)
        sat = np.zeros(len(c), bool) if saturated is None else np.asarray(saturated, bool).reshape(-1)
        ok = np.isfinite(c)
        p, c, t, sat = p[ok], c[ok], t[ok], sat[ok]
        n = self.settings.n_particles
        w = self.weights
        m = w @ self.particles
        d = self.particles - m
        floor = np.array([*spread, 0.25 * (self._hi[3] - self._lo[3])], float)
        means = [m]
        covs = [4.0 * (d * w[:, None]).T @ d + np.diag(floor ** 2)]
        for q in np.asarray(centres if centres is not None else np.zeros((0, 2)), float).reshape(-1, 2):
            means.append(np.array([q[0], q[1], m[2], m[3]]))
            covs.append(np.diag([centre_spread ** 2, centre_spread ** 2, (0.5 * (self._hi[2] - self._lo[2])) ** 2,
                                 covs[0][3, 3]]))
        chols = [np.linalg.cholesky(cv) for cv in covs]
        k = len(means)
        want, x = int(factor) * n, np.zeros((0, _DIM))
        for _ in range(8):   # draw until the prior's support holds enough (a broad cloud spills over it)
            which = self.rng.integers(k, size=want)
            z = self.rng.standard_normal((want, _DIM))
            y = np.empty_like(z)
            for j in range(k):   # a handful of components
                y[which == j] = means[j] + z[which == j] @ chols[j].T
            x = np.concatenate([x, y[np.all((y >= self._lo) & (y <= self._hi), axis=1)]])[:want]
            if len(x) == want:
                break
        if len(x) < n:
            return   # the proposal lies outside the prior: keep the cloud
        logq = np.empty((k, len(x)))
        for j in range(k):
            u = np.linalg.solve(chols[j], (x - means[j]).T)
            logq[j] = -0.5 * np.einsum("ij,ij->j", u, u) - np.log(np.diag(chols[j])).sum()
        top = logq.max(axis=0)
        logq = top + np.log(np.exp(logq - top).sum(axis=0))
        sub = x[self.rng.choice(len(x), min(500, len(x)), replace=False)]
        signal = (self.expected_counts(p, 1.0, particles=sub) - sub[:, 3]) * t[:, None]     # (m, 500)
        near = np.max(signal, axis=1) > min_signal
        far = ~near & ~sat
        b = np.maximum(x[:, 3], 1e-300)
        lw = -logq + float(c[far].sum()) * np.log(b) - float(t[far].sum()) * x[:, 3]
        big = SourcePosterior(self.field, dataclasses.replace(self.settings, n_particles=len(x),
                                                              max_stages=min(self.settings.max_stages, REFOCUS_STAGES)))
        big.rng = self.rng
        big.particles, big.log_weights = x, _normalised(lw)
        for dt_k in np.unique(t[near]):
            rows = near & (t == dt_k)
            big.update(p[rows], c[rows], float(dt_k), saturated=sat[rows])
        self.particles = big.draw(n)
        self.log_weights = np.full(n, -math.log(n))
        self.n_resamples += 1

    def _log_likelihood(self, p: np.ndarray, c: np.ndarray, cens: np.ndarray, dt: float) -> np.ndarray:
        """``(N,)`` log-likelihood of readings ``c`` ``(m,)`` at ``p`` ``(m, 2)`` (censored where ``cens``).

        Without censored readings, one compiled loop over the particles and readings, in parallel, each
        pair's optical depth computed in place (:func:`formplan.sensing._kernels.poisson_ll`); with them,
        the numpy arrays of :meth:`expected_counts`."""
        if not cens.any():
            from formplan.sensing import _kernels   # numba, imported at the first update

            f = self.field
            p = np.ascontiguousarray(p, dtype=float)
            theta = np.ascontiguousarray(self.particles)
            shielded = f.shielding is not None and f.shielding.active
            terms = f.shielding.pair_terms() if shielded else _NO_OBSTACLES
            ll = np.empty(len(theta))
            _kernels.poisson_ll(p, np.ascontiguousarray(c, dtype=float), float(dt), theta, f.efficiency,
                                f.attenuation, f.detector_radius, shielded, *terms, ll)
            return ll
        lam = np.maximum(self.expected_counts(p, dt), 1e-300)            # (m, N)
        ll = np.zeros(lam.shape[1])
        exact = ~cens
        if exact.all():
            ll += np.sum(c[:, None] * np.log(lam) - lam, axis=0)
        elif exact.any():
            ll += np.sum(c[exact, None] * np.log(lam[exact]) - lam[exact], axis=0)
        if cens.any():
            ll += np.sum(np.log(np.maximum(gammainc(np.maximum(c[cens, None], 1e-300), lam[cens]), 1e-300)), axis=0)
        return ll

    def _tempered_step(self, ll: np.ndarray, remaining: float, thr: float) -> float:
        """Largest exponent ``e <= remaining`` (bisection, 30 halvings) keeping the ESS of ``w L^e`` >= ``thr``."""
        lo, hi = 0.0, remaining
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if _ess(self.log_weights + mid * ll) >= thr:
                lo = mid
            else:
                hi = mid
        return max(lo, 1e-6 * remaining)

    # ------------------------------------------------------------------ resampling
    def resample(self) -> None:
        """Systematic resampling, then the regularisation jitter (module docstring); weights reset to uniform."""
        from formplan.sensing import _kernels

        n = self.settings.n_particles
        w = self.weights
        idx = _kernels.systematic_indices(w, self.rng.random(), n)
        h = self.settings.jitter * (4.0 / ((_DIM + 2) * n)) ** (1.0 / (_DIM + 4))
        noise = self.rng.standard_normal((n, _DIM)) if h > 0 else np.zeros((1, _DIM))
        self.particles = _kernels.regularised_resample(np.ascontiguousarray(self.particles), w, idx, noise, h,
                                                       np.asarray(self.settings.min_jitter), self._lo, self._hi)
        self.log_weights = np.full(n, -math.log(n))
        self.n_resamples += 1

    # ------------------------------------------------------------------ summaries
    @property
    def weights(self) -> np.ndarray:
        """``(N,)`` normalised weights."""
        return np.exp(self.log_weights)

    def effective_sample_size(self) -> float:
        """``1 / sum w²`` [particles]."""
        w = self.weights
        return float(1.0 / np.dot(w, w))

    @property
    def mean_position(self) -> np.ndarray:
        """``(2,)`` posterior mean of the source position [m]."""
        return self.weights @ self.particles[:, :2]

    @property
    def mean_strength(self) -> float:
        """Posterior mean of the strength ``S`` [Bq]."""
        return float(self.weights @ np.exp(self.particles[:, 2]))

    @property
    def mean_background(self) -> float:
        """Posterior mean of the background ``B`` [counts/s]."""
        return float(self.weights @ self.particles[:, 3])

    @property
    def covariance(self) -> np.ndarray:
        """``(2, 2)`` posterior covariance of the source position [m²]."""
        w = self.weights
        d = self.particles[:, :2] - w @ self.particles[:, :2]
        return (d * w[:, None]).T @ d

    def credible_region(self, level: float = 0.95) -> CredibleRegion:
        """The ``level`` credible region of the position: disc radius and covariance ellipse (module docstring).

        Parameters
        ----------
        level:
            Posterior probability in (0, 1).
        """
        level = float(level)
        if not 0 < level < 1:
            raise RadiationError(f"level: must be in (0, 1), got {level}")
        w = self.weights
        m = w @ self.particles[:, :2]
        r = np.linalg.norm(self.particles[:, :2] - m, axis=1)
        order = np.argsort(r)
        k = min(int(np.searchsorted(np.cumsum(w[order]), level)), len(r) - 1)
        cov = self.covariance
        ev, vec = np.linalg.eigh(cov)
        axes = np.sqrt(np.maximum(ev[::-1], 0.0) * (-2.0 * math.log(1.0 - level)))
        return CredibleRegion(level, m, float(r[order[k]]), cov, axes, float(math.atan2(vec[1, -1], vec[0, -1])))
