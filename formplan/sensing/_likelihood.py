"""The estimator's local refinement compiled (numba): Fisher scoring on ``(x, y, log S)`` in one call.

The numpy version took per iteration one Fisher information, one 3x3 solve and a step-halving line
search, each a handful of numpy calls over the data (a few thousand bins), ~10 ms a refinement of which
most was per-call overhead. The likelihood, its gradient and the information here are
:meth:`SourceEstimator._nll`'s and :meth:`SourceEstimator.fisher`'s formulas per bin (tested equal to
rounding: the sums over bins run in order, numpy's pairwise); the 3x3 system is solved by Gaussian
elimination with partial pivoting. The refinement is tested against scipy's bounded L-BFGS-B on the
same likelihood; the grid search against the numpy search it replaced.

Imported (and compiled, or loaded from numba's cache) at the first refinement.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_FOUR_PI = 4.0 * math.pi


@njit(cache=True, nogil=True)
def nll_and_gradient(th, p, c, t, r_d, eff, mu, bg):
    """Negative log-likelihood and its gradient in ``th = (x, y, log S)`` (SourceEstimator._nll)."""
    s = math.exp(th[2])
    ll = 0.0
    gx = 0.0
    gy = 0.0
    gs = 0.0
    for i in range(c.shape[0]):
        dx, dy = p[i, 0] - th[0], p[i, 1] - th[1]
        r = math.sqrt(dx * dx + dy * dy)
        d = max(r, r_d)
        g = eff * math.exp(-mu * d) / (_FOUR_PI * d * d)
        lam = max(t[i] * (s * g + bg), 1e-300)
        w = c[i] / lam - 1.0
        dg_dd = 0.0 if r < r_d else -g * (2.0 / d + mu)
        coef = w * t[i] * s * dg_dd / d
        gx -= coef * dx
        gy -= coef * dy
        gs += w * t[i] * s * g
        ll += c[i] * math.log(lam) - lam
    out = np.empty(3)
    out[0], out[1], out[2] = -gx, -gy, -gs
    return -ll, out


@njit(cache=True, nogil=True)
def fisher(x, y, s, p, t, r_d, eff, mu, bg):
    """``(3, 3)`` Fisher information of ``(x, y, S)`` at a source (SourceEstimator.fisher)."""
    info = np.zeros((3, 3))
    jac = np.empty(3)
    for i in range(t.shape[0]):
        dx, dy = p[i, 0] - x, p[i, 1] - y
        r = math.sqrt(dx * dx + dy * dy)
        d = max(r, r_d)
        g = eff * math.exp(-mu * d) / (_FOUR_PI * d * d)
        lam = s * g + bg
        dg_dd = 0.0 if r < r_d else -g * (2.0 / d + mu)
        k = s * dg_dd / d
        jac[0], jac[1], jac[2] = -k * dx, -k * dy, g
        wt = t[i] / lam
        for a in range(3):
            for b in range(3):
                info[a, b] += jac[a] * wt * jac[b]
    return info


@njit(cache=True, nogil=True)
def _solve3(h, g):
    """``h x = g`` for a 3x3 ``h`` (partial pivoting); ``ok`` False when a pivot is zero."""
    a = h.copy()
    b = g.copy()
    for col in range(3):
        piv = col
        for r in range(col + 1, 3):
            if abs(a[r, col]) > abs(a[piv, col]):
                piv = r
        if a[piv, col] == 0.0:
            return b, False
        if piv != col:
            for k in range(3):
                a[col, k], a[piv, k] = a[piv, k], a[col, k]
            b[col], b[piv] = b[piv], b[col]
        for r in range(col + 1, 3):
            f = a[r, col] / a[col, col]
            for k in range(col, 3):
                a[r, k] -= f * a[col, k]
            b[r] -= f * b[col]
    x = np.empty(3)
    for r in range(2, -1, -1):
        acc = b[r]
        for k in range(r + 1, 3):
            acc -= a[r, k] * x[k]
        x[r] = acc / a[r, r]
    return x, True


@njit(cache=True, nogil=True)
def refine(th0, lo, hi, iters, p, c, t, r_d, eff, mu, bg):
    """Fisher scoring from ``th0`` with step halving inside ``[lo, hi]``: ``(theta, nll)``
    (SourceEstimator._refine)."""
    th = np.minimum(np.maximum(th0, lo), hi)
    f, g = nll_and_gradient(th, p, c, t, r_d, eff, mu, bg)
    for _ in range(iters):
        s = math.exp(th[2])
        info = fisher(th[0], th[1], s, p, t, r_d, eff, mu, bg)
        jd = np.array([1.0, 1.0, s])                             # chain rule to log S
        h = np.empty((3, 3))
        for a in range(3):
            for b in range(3):
                h[a, b] = jd[a] * info[a, b] * jd[b] + (1e-9 if a == b else 0.0)
        step, ok = _solve3(h, g)
        if ok:
            step = -step
        else:
            step = -g / max(np.abs(g).max(), 1.0)
        slope = max(-(g[0] * step[0] + g[1] * step[1] + g[2] * step[2]), 0.0)
        alpha, moved = 1.0, False
        cand = th
        fc, gc = f, g
        for _ in range(20):
            cand = np.minimum(np.maximum(th + alpha * step, lo), hi)
            fc, gc = nll_and_gradient(cand, p, c, t, r_d, eff, mu, bg)
            if fc <= f - 1e-4 * alpha * slope:
                moved = True
                break
            alpha *= 0.5
        if not moved:
            break
        done = f - fc < 1e-9 * max(1.0, abs(f)) and np.all(np.abs(cand - th) < 1e-7 * (1 + np.abs(th)))
        th, f, g = cand, fc, gc
        if done:
            break
    return th, f


@njit(cache=True, nogil=True)
def grid_search(grid, p, c, t, r_d, eff, mu, bg, min_strength):
    """Profile likelihood over ``grid`` ``(G, 2)``: ``(best cell, its strength)``
    (SourceEstimator._grid_search_numpy: the same damped Newton steps in ``S``, all cells stepping
    until every one has converged, then the largest log-likelihood)."""
    G, m = grid.shape[0], c.shape[0]
    a = np.empty((G, m))
    sa = np.zeros(G)
    csum = 0.0
    btsum = 0.0
    for j in range(m):
        csum += c[j]
        btsum += t[j] * bg
    for k in range(G):
        for j in range(m):
            dx, dy = grid[k, 0] - p[j, 0], grid[k, 1] - p[j, 1]
            d = max(math.sqrt(dx * dx + dy * dy), r_d)
            a[k, j] = t[j] * (eff * math.exp(-mu * d) / (_FOUR_PI * d * d))
            sa[k] += a[k, j]
    s = np.empty(G)
    for k in range(G):
        s[k] = max((csum - btsum) / max(sa[k], 1e-300), min_strength)
    s_new = np.empty(G)
    for _ in range(5):
        converged = True
        for k in range(G):
            g1 = 0.0
            g2 = 0.0
            for j in range(m):
                lam = s[k] * a[k, j] + t[j] * bg
                g1 += c[j] * a[k, j] / lam
                g2 -= c[j] * a[k, j] * a[k, j] / (lam * lam)
            g1 -= sa[k]
            step = g1 / min(g2, -1e-300)
            s_new[k] = max(max(s[k] - step, 0.5 * s[k]), min_strength)
            if not abs(s_new[k] - s[k]) <= 1e-6 * s[k]:
                converged = False
        s[:] = s_new
        if converged:
            break
    best, best_ll = 0, -math.inf
    for k in range(G):
        ll = 0.0
        for j in range(m):
            lam = s[k] * a[k, j] + t[j] * bg
            ll += c[j] * math.log(lam) - lam
        if ll > best_ll:
            best, best_ll = k, ll
    return best, s[best]
