"""Live maximum-likelihood estimate of one source's position and strength from every robot's counts.

:class:`SourceEstimator` is the maximum-likelihood estimate of one source's position and strength
from every robot's counts so far (background known). The Poisson log-likelihood of counts ``c_j``
with exposures ``t_j`` at positions ``p_j`` is ``L = sum_j c_j log(lambda_j t_j) - lambda_j t_j``.

1. *Data.* Each robot's counts are binned over ``bin_time`` (0.5 s): summed counts, the robot's
   own summed exposure (a missing reading adds none), exposure-weighted mean position. At 1 m/s a
   bin spans 0.5 m, small against the distances that carry information.
2. *Grid search* (every ``grid_interval`` s and at the final update): for a fixed position
   the log-likelihood is concave in ``S``, so it is profiled out with a vectorised Newton solve at
   every cell of a ``grid_step`` grid over the map (coarser data: each robot's bins merged over
   ``grid_bin_time``).
3. *Local refinement* (every ``update_interval`` s): Fisher scoring (Newton's method with the
   expected information in place of the Hessian, step halving, box bounds) on ``(x, y, log S)``
   with the exact gradient, from the previous estimate and the grid's best cell; the better one
   is kept. Scoring converges in a handful of iterations where a quasi-Newton method needs
   hundreds of likelihood evaluations.
4. *Uncertainty*: the inverse of the Fisher information ``I = sum_j t_j grad(lambda_j) grad(lambda_j)^T
   / lambda_j`` at the estimate (Cramér-Rao), reported as the (3, 3) covariance of (x, y, S) and
   the position standard deviation ``sqrt(lambda_max(Cov_xy))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formplan.sensing.radiation import _FOUR_PI, RadiationError, RadiationField, _positive, check_readings

#: What the commands say when a scenario's obstacles shield: :class:`SourceEstimator`'s count model
#: has no shielding (:class:`~formplan.sensing.posterior.SourcePosterior` has).
SHIELDING_NOTE = ("the live source estimate does not model the obstacles' shielding, so it is biased where "
                  "walls lie between the source and the robots")

@dataclass(frozen=True)
class EstimatorSettings:
    """Settings of :class:`SourceEstimator`.

    Parameters
    ----------
    bounds:
        ``(2, 2)`` search region ``[[xmin, xmax], [ymin, ymax]]`` [m] (the map).
    bin_time:
        Each robot's counts are summed over this long [s] before entering the likelihood.
    update_interval:
        Local refinement every this many seconds [s].
    grid_interval:
        Full grid search every this many seconds [s].
    grid_step:
        Grid spacing [m].
    grid_bin_time:
        Coarser binning [s] used by the grid search only.
    min_strength:
        Lower bound on ``S`` [Bq] (the log-parameterisation needs one).
    grid_max_data, grid_max_cells:
        Caps on the grid search's cost (``cells x data``): longer time blocks, coarser cells beyond them.
    """

    bounds: np.ndarray
    bin_time: float = 0.5
    update_interval: float = 1.0
    grid_interval: float = 10.0
    grid_step: float = 2.5
    grid_bin_time: float = 4.0
    min_strength: float = 1.0
    grid_max_data: int = 150
    grid_max_cells: int = 1200

    def __post_init__(self) -> None:
        b = np.asarray(self.bounds, float)
        if b.shape != (2, 2) or not np.all(np.isfinite(b)) or not np.all(b[:, 1] > b[:, 0]):
            raise RadiationError(f"bounds: expected [[xmin, xmax], [ymin, ymax]], got {self.bounds!r}")
        object.__setattr__(self, "bounds", b)
        for k in ("bin_time", "update_interval", "grid_interval", "grid_step", "grid_bin_time", "min_strength"):
            _positive(k, getattr(self, k))


@dataclass(frozen=True)
class SourceEstimate:
    """A maximum-likelihood source estimate.

    Attributes
    ----------
    t:
        Time of the estimate [s].
    position:
        ``(2,)`` estimated position [m].
    strength:
        Estimated ``S`` [Bq].
    covariance:
        ``(3, 3)`` Cramér-Rao covariance of (x, y, S) (inverse Fisher information); NaN when singular.
    log_likelihood:
        Poisson log-likelihood at the estimate (without the ``log c!`` constant).
    counts:
        Total counts used.
    significance:
        Likelihood-ratio statistic ``2 (L - L_background-only)`` (~ chi² with 3 degrees of freedom
        when there is no source; 25 is about 5 sigma).
    """

    t: float
    position: np.ndarray
    strength: float
    covariance: np.ndarray
    log_likelihood: float
    counts: float
    significance: float = float("inf")

    @property
    def position_std(self) -> float:
        """Largest standard deviation of the position [m]: ``sqrt(lambda_max(Cov_xy))``."""
        c = self.covariance[:2, :2]
        if not np.all(np.isfinite(c)):
            return float("inf")
        return float(np.sqrt(max(np.linalg.eigvalsh(c)[-1], 0.0)))

    @property
    def strength_std(self) -> float:
        """Standard deviation of the strength [Bq]."""
        v = self.covariance[2, 2]
        return float(np.sqrt(v)) if np.isfinite(v) and v >= 0 else float("inf")


class SourceEstimator:
    """Live maximum-likelihood estimate of one point source from all robots' counts.

    The method is in the module docstring. Feed every step with :meth:`add`; call :meth:`update`
    as often as you like: it only does work every ``update_interval`` seconds of data.

    Each robot's readings are binned over ``bin_time`` with the robot's *own* counting time, so a
    missing reading (``valid`` False in :meth:`add`) adds neither counts nor exposure; counting it as
    a zero would bias the strength low by the fraction of readings missing.

    Parameters
    ----------
    field:
        The count model; its efficiency, attenuation, background and detector radius are known to the
        estimator (its sources are not used).
    settings:
        Search region and rates.
    n_robots:
        Number of robots (detectors) :meth:`add` reads.
    capacity:
        Expected number of bins per robot (grown when exceeded).
    """

    def __init__(self, field: RadiationField, settings: EstimatorSettings, n_robots: int, capacity: int = 1024) -> None:
        self.field = field
        self.settings = settings
        self.n = int(n_robots)
        self._cap = max(int(capacity), 16) * self.n
        self._pos = np.zeros((self._cap, 2))
        self._cnt = np.zeros(self._cap)
        self._exp = np.zeros(self._cap)
        self._robot = np.zeros(self._cap, np.int64)       # which robot read each bin (-1: given by add_readings)
        self._row = np.zeros(self._cap, np.int64)         # which flush of the open bins it came from
        self._m = 0
        self._rows = 0
        # the open bin, one per robot: exposure-weighted position sum, counts, each robot's counting time
        self._bin_pos = np.zeros((self.n, 2))
        self._bin_cnt = np.zeros(self.n)
        self._bin_exp = np.zeros(self.n)
        self._bin_t = 0.0
        self._t = 0.0
        self._last_update = -np.inf
        self._last_grid = -np.inf
        self.estimate: SourceEstimate | None = None
        b = settings.bounds
        area = float((b[0, 1] - b[0, 0]) * (b[1, 1] - b[1, 0]))
        step = max(settings.grid_step, math.sqrt(area / settings.grid_max_cells))
        gx = np.arange(b[0, 0], b[0, 1] + 1e-9, step)
        gy = np.arange(b[1, 0], b[1, 1] + 1e-9, step)
        self.grid = np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2)

    # ------------------------------------------------------------------ data
    @property
    def n_bins(self) -> int:
        """Number of closed bins stored."""
        return self._m

    def add(self, positions: np.ndarray, counts: np.ndarray, dt: float, valid: np.ndarray | None = None) -> None:
        """Add one step of all robots' counts.

        Parameters
        ----------
        positions:
            ``(n, 2)`` detector positions during the step [m].
        counts:
            ``(n,)`` counts in the step.
        dt:
            Step length [s].
        valid:
            ``(n,)`` which robots' readings exist (default: all). A missing reading adds no counts and
            no counting time to its robot's bin.
        """
        w = dt if valid is None else np.where(valid, dt, 0.0)         # each robot's counting time this step
        self._bin_pos += positions * (w if valid is None else w[:, None])
        self._bin_cnt += counts if valid is None else np.where(valid, counts, 0)
        self._bin_exp += w
        self._bin_t += dt
        self._t += dt
        if self._bin_t >= self.settings.bin_time - 1e-12:
            self._flush()

    def add_readings(self, positions: np.ndarray, counts: np.ndarray, exposure: np.ndarray | float) -> None:
        """Add already binned, validated readings (``(m, 2)``, ``(m,)``, ``(m,)``) -- e.g. logged data.

        Which detector read what is not known here, so the grid search never merges these bins.
        """
        p, c, t = check_readings(positions, counts, exposure)
        self._append(p, c, t, np.full(len(c), -1), -1)

    def _flush(self) -> None:
        if self._bin_t <= 0:
            return
        ok = self._bin_exp > 0                                        # robots that read during the bin
        if ok.all():
            self._append(self._bin_pos / self._bin_exp[:, None], self._bin_cnt, self._bin_exp.copy(),
                         np.arange(self.n), self._rows)
            self._rows += 1
        elif ok.any():
            self._append(self._bin_pos[ok] / self._bin_exp[ok, None], self._bin_cnt[ok], self._bin_exp[ok],
                         np.flatnonzero(ok), self._rows)
            self._rows += 1
        self._bin_pos[:] = 0.0
        self._bin_cnt[:] = 0.0
        self._bin_exp[:] = 0.0
        self._bin_t = 0.0

    def _append(self, p: np.ndarray, c: np.ndarray, t: np.ndarray, robot: np.ndarray, row: int) -> None:
        k = len(c)
        if self._m + k > self._cap:
            self._cap = 2 * (self._m + k)
            self._pos = np.resize(self._pos, (self._cap, 2))
            self._cnt = np.resize(self._cnt, self._cap)
            self._exp = np.resize(self._exp, self._cap)
            self._robot = np.resize(self._robot, self._cap)
            self._row = np.resize(self._row, self._cap)
        sl = slice(self._m, self._m + k)
        self._pos[sl], self._cnt[sl], self._exp[sl], self._robot[sl], self._row[sl] = p, c, t, robot, row
        self._m += k

    def data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(m, 2)`` positions, ``(m,)`` counts, ``(m,)`` exposures of the closed bins (views)."""
        m = self._m
        return self._pos[:m], self._cnt[:m], self._exp[:m]

    # ------------------------------------------------------------------ likelihood
    def log_likelihood(self, position: np.ndarray, strength: float) -> float:
        """Poisson log-likelihood ``sum c log(lambda t) - lambda t`` of the data at (position, S)."""
        p, c, t = self.data()
        lam = t * (strength * self.field.geometry(np.linalg.norm(p - position, axis=1)) + self.field.background)
        return float(np.sum(c * np.log(np.maximum(lam, 1e-300)) - lam))

    def _nll(self, theta: np.ndarray, p, c, t) -> tuple[float, np.ndarray]:
        """Negative log-likelihood and gradient in ``theta = (x, y, log S)``."""
        f = self.field
        s = math.exp(theta[2])
        diff = p - theta[:2]
        r = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        clamped = r < f.detector_radius
        d = np.maximum(r, f.detector_radius)
        g = f.efficiency * np.exp(-f.attenuation * d) / (_FOUR_PI * d * d)
        lam = t * (s * g + f.background)
        lam = np.maximum(lam, 1e-300)
        w = c / lam - 1.0                                  # dL/dlam
        # dg/dd = -g (2/d + mu); dd/dsource = -(p - s)/d (0 where clamped)
        dg_dd = np.where(clamped, 0.0, -g * (2.0 / d + f.attenuation))
        coef = w * t * s * dg_dd / d                       # multiplies -(diff) for d/dsource
        # dL/dsource = sum w t s dg/dd * dd/dsource, with dd/dsource = -(diff)/d
        grad_xy = -(coef[:, None] * diff).sum(axis=0)
        grad_logs = np.sum(w * t * s * g)
        ll = np.sum(c * np.log(lam) - lam)
        return -float(ll), -np.array([grad_xy[0], grad_xy[1], grad_logs])

    def _grid_search(self, p, c, t) -> tuple[np.ndarray, float]:
        """Profile likelihood over the grid: best cell and its strength (Newton in S per cell).

        One compiled call (:func:`formplan.sensing._likelihood.grid_search`); :meth:`_grid_search_numpy`
        is the same search in numpy.
        """
        from formplan.sensing._likelihood import grid_search

        f = self.field
        k, s = grid_search(self.grid, np.ascontiguousarray(p, dtype=float), np.ascontiguousarray(c, dtype=float),
                           np.ascontiguousarray(t, dtype=float), float(f.detector_radius), float(f.efficiency),
                           float(f.attenuation), float(f.background), float(self.settings.min_strength))
        return self.grid[k].copy(), float(s)

    def _grid_search_numpy(self, p, c, t) -> tuple[np.ndarray, float]:
        """:meth:`_grid_search` vectorised in numpy (the tested reference)."""
        f = self.field
        d = np.sqrt(((self.grid[:, None, :] - p[None, :, :]) ** 2).sum(axis=-1))  # (G, m)
        a = t * f.geometry(d)                                                   # expected counts per Bq
        bt = t * f.background
        sa = a.sum(axis=1)
        s = np.maximum((c.sum() - bt.sum()) / np.maximum(sa, 1e-300), self.settings.min_strength)
        for _ in range(5):
            lam = s[:, None] * a + bt
            g1 = (c * a / lam).sum(axis=1) - sa
            g2 = -(c * a * a / (lam * lam)).sum(axis=1)
            step = g1 / np.minimum(g2, -1e-300)
            s_new = np.maximum(s - step, 0.5 * s)                              # damped, stays positive
            s_new = np.maximum(s_new, self.settings.min_strength)
            if np.all(np.abs(s_new - s) <= 1e-6 * s):
                s = s_new
                break
            s = s_new
        lam = s[:, None] * a + bt
        ll = (c * np.log(lam) - lam).sum(axis=1)
        k = int(np.argmax(ll))
        return self.grid[k].copy(), float(s[k])

    def _binned(self, factor: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All data with each robot's bins merged in blocks of ``factor`` consecutive flushes.

        A merged bin sums one robot's counts and exposure over the block (the last block may be
        shorter) at its exposure-weighted mean position; a robot that did not read in a block has no
        bin there. Bins given by :meth:`add_readings` are kept as they are, after the merged ones.
        """
        p, c, t = self.data()
        if factor <= 1 or self._rows <= 1:
            return p, c, t
        robot, row = self._robot[:self._m], self._row[:self._m]
        mine = robot >= 0
        n = self.n
        idx = (row[mine] // factor) * n + robot[mine]                      # (block, robot) slot of each bin
        slots = (int(row[mine].max()) // factor + 1) * n
        tm = t[mine]
        tt = np.bincount(idx, weights=tm, minlength=slots)
        cc = np.bincount(idx, weights=c[mine], minlength=slots)
        sx = np.bincount(idx, weights=p[mine, 0] * tm, minlength=slots)
        sy = np.bincount(idx, weights=p[mine, 1] * tm, minlength=slots)
        used = np.bincount(idx, minlength=slots) > 0
        tt, cc = tt[used], cc[used]
        merged = np.column_stack([sx[used] / tt, sy[used] / tt])
        return (np.concatenate([merged, p[~mine]]), np.concatenate([cc, c[~mine]]),
                np.concatenate([tt, t[~mine]]))

    def fisher(self, position: np.ndarray, strength: float, p: np.ndarray | None = None,
               t: np.ndarray | None = None) -> np.ndarray:
        """``(3, 3)`` Fisher information of (x, y, S) at the given source (all data, or ``p``, ``t``)."""
        f = self.field
        if p is None:
            p, _, t = self.data()
        diff = p - position
        r = np.linalg.norm(diff, axis=1)
        clamped = r < f.detector_radius
        d = np.maximum(r, f.detector_radius)
        g = f.geometry(d)
        lam = strength * g + f.background
        dg_dd = np.where(clamped, 0.0, -g * (2.0 / d + f.attenuation))
        jac = np.column_stack([-(strength * dg_dd / d)[:, None] * diff, g])     # d lambda / d(x, y, S)
        return (jac * (t / lam)[:, None]).T @ jac

    def _theta_box(self) -> tuple[np.ndarray, np.ndarray]:
        b = self.settings.bounds
        lo = np.array([b[0, 0], b[1, 0], math.log(self.settings.min_strength)])
        hi = np.array([b[0, 1], b[1, 1], math.log(1e20)])
        return lo, hi

    def _refine(self, x0: np.ndarray, p, c, t, iters: int = 12) -> tuple[np.ndarray, float]:
        """Fisher scoring on ``theta = (x, y, log S)`` from ``x0`` with step halving; returns (theta, nll).

        One compiled call (:func:`formplan.sensing._likelihood.refine`, its likelihood and information
        those of :meth:`_nll` and :meth:`fisher`).
        """
        from formplan.sensing._likelihood import refine

        f = self.field
        lo, hi = self._theta_box()
        th, nll = refine(np.asarray(x0, float), lo, hi, int(iters), np.ascontiguousarray(p, dtype=float),
                         np.ascontiguousarray(c, dtype=float), np.ascontiguousarray(t, dtype=float),
                         float(f.detector_radius), float(f.efficiency), float(f.attenuation), float(f.background))
        return th, float(nll)

    def solve(self, t_now: float | None = None, grid: bool = True) -> SourceEstimate | None:
        """Estimate now from all data (grid search when ``grid``, then local refinement)."""
        p, c, t = self.data()
        if len(c) == 0 or c.sum() <= 0:
            return None
        t_now = self._t if t_now is None else t_now
        st = self.settings
        starts = []
        if self.estimate is not None:
            starts.append(np.r_[self.estimate.position, math.log(self.estimate.strength)])
        if grid or not starts:
            factor = max(1, int(round(st.grid_bin_time / st.bin_time)), int(math.ceil(len(c) / st.grid_max_data)))
            g_pos, g_s = self._grid_search(*self._binned(factor))
            starts.append(np.r_[g_pos, math.log(g_s)])
            self._last_grid = t_now
        best_th, best_f = None, np.inf
        for x0 in starts:
            th, f = self._refine(x0, p, c, t)
            if f < best_f:
                best_th, best_f = th, f
        pos, s = best_th[:2].copy(), float(math.exp(best_th[2]))
        info = self.fisher(pos, s)
        try:
            cov = np.linalg.inv(info)
            if not np.all(np.isfinite(cov)) or np.any(np.diag(cov) < 0):
                raise np.linalg.LinAlgError
        except np.linalg.LinAlgError:
            cov = np.full((3, 3), np.nan)
        bt = t * self.field.background
        ll0 = float(np.sum(c * np.log(np.maximum(bt, 1e-300)) - bt)) if self.field.background > 0 else -np.inf
        self.estimate = SourceEstimate(float(t_now), pos, s, cov, -float(best_f), float(c.sum()),
                                       2.0 * (-float(best_f) - ll0))
        self._last_update = t_now
        return self.estimate

    def update(self, force: bool = False) -> SourceEstimate | None:
        """Refine the estimate when ``update_interval`` of data has passed (grid every ``grid_interval``).

        Returns the current estimate (possibly unchanged; ``None`` before any count).
        """
        if not force and self._t - self._last_update < self.settings.update_interval - 1e-9:
            return self.estimate
        if force:
            self._flush()
        # the periodic grid guards against a wrong basin: an early fit to background fluctuations
        # near the start can look well determined (small std, significant) long after the true
        # source's basin has become far more likely, so it never stops
        grid = force or self._t - self._last_grid >= self.settings.grid_interval - 1e-9
        return self.solve(self._t, grid=grid) or self.estimate
