"""Compiled loops of the shielding and the particle filter (numba, parallel over the sources).

This module imports numba at its top, so it is itself imported lazily, at the first shielded estimate
or posterior update: loading a scenario builds a :class:`~formplan.sensing.Shielding`, and numba's
0.4 s import is no part of ``formplan check``.

Both loops run over the sources (a filter's particles) in parallel with ``prange``: each source's
work, every detector against every obstacle, is independent and writes its own outputs, so the
threads share nothing and the result does not depend on the thread count. The arithmetic is that of
:meth:`~formplan.sensing.Shielding.optical_depth` and of the count model in
:mod:`formplan.sensing.posterior`, in the same order per pair, so the sums agree with the numpy
arrays to rounding.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange


#: Slack of the wedge test, relative to the vectors' lengths: a ray this close to a wedge's edge is tested.
_WEDGE_SLACK = 1e-9
#: A detector this close to an obstacle [m] (or inside it) has no wedge: every ray from it is tested.
_TOUCH = 1e-9


@njit(cache=True, nogil=True, error_model="numpy")
def edge_values(p, nrm, off):
    """``(n, P*M)`` the edge-line values ``n_e . p_i - c_e`` (signed distances: the normals are unit)."""
    out = np.empty((p.shape[0], off.shape[0]))
    for i in range(p.shape[0]):
        for e in range(off.shape[0]):
            out[i, e] = nrm[0, e] * p[i, 0] + nrm[1, e] * p[i, 1] - off[e]
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def wedges(p, verts, hp, m, circ):
    """``(n, P + C, 5)`` each obstacle's wedge as seen from each detector ``p[i]``: the unit directions
    ``u``, ``v`` of its two extreme rays (clockwise, then counter-clockwise) and the square of a lower bound
    on its distance, ``-1`` when the detector is inside or on it (no wedge: always tested).

    A ray from the detector can cross a convex obstacle only between its extreme rays and beyond its
    distance, so a source ``a`` with ``w = a - p`` outside the wedge (``u x w < 0`` or ``w x v < 0``)
    or nearer than the obstacle is not tested. The polygons' distance bound is the largest of the
    detector's edge-line values (the normals are unit, so each is a signed distance to an edge line)."""
    n, npoly, nc = p.shape[0], verts.shape[0], circ.shape[0]
    out = np.zeros((n, npoly + nc, 5))
    for i in range(n):
        bx, by = p[i, 0], p[i, 1]
        for k in range(npoly):
            h = -1e300
            for e in range(k * m, (k + 1) * m):
                h = max(h, hp[i, e])
            if h <= _TOUCH:
                out[i, k, 4] = -1.0
                continue
            rx, ry = verts[k, 0, 0] - bx, verts[k, 0, 1] - by
            lo, hi = 0.0, 0.0
            ux, uy, vx, vy = rx, ry, rx, ry
            for e in range(1, verts.shape[1]):
                wx, wy = verts[k, e, 0] - bx, verts[k, e, 1] - by
                a = math.atan2(rx * wy - ry * wx, rx * wx + ry * wy)   # from the first vertex's ray, |a| < pi
                if a < lo:
                    lo, ux, uy = a, wx, wy
                if a > hi:
                    hi, vx, vy = a, wx, wy
            nu, nv = math.sqrt(ux * ux + uy * uy), math.sqrt(vx * vx + vy * vy)
            if nu <= _TOUCH or nv <= _TOUCH:
                out[i, k, 4] = -1.0
                continue
            out[i, k, 0], out[i, k, 1], out[i, k, 2], out[i, k, 3] = ux / nu, uy / nu, vx / nv, vy / nv
            out[i, k, 4] = h * h
        for k in range(nc):
            rx, ry, r = circ[k, 0] - bx, circ[k, 1] - by, circ[k, 2]
            d2 = rx * rx + ry * ry
            if math.sqrt(d2) <= r + _TOUCH:
                out[i, npoly + k, 4] = -1.0
                continue
            t = math.sqrt(d2 - r * r)            # tangent length; the tangent rays are the centre's ray
            c, s = t / d2, r / d2                # turned by +-asin(r / d), and divided by d
            out[i, npoly + k, 0], out[i, npoly + k, 1] = c * rx + s * ry, -s * rx + c * ry
            out[i, npoly + k, 2], out[i, npoly + k, 3] = c * rx - s * ry, s * rx + c * ry
            d = math.sqrt(d2) - r
            out[i, npoly + k, 4] = d * d
    return out


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _outside(wedge, i, k, wx, wy, ww, w):
    """True when the ray ``w`` (``ww = |w|²``, ``w = |w|``) from detector ``i`` misses obstacle ``k``'s
    wedge or stops short of it."""
    d2 = wedge[i, k, 4]
    if d2 < 0.0:
        return False
    if ww < d2:
        return True
    slack = -_WEDGE_SLACK * w
    return (wedge[i, k, 0] * wy - wedge[i, k, 1] * wx < slack
            or wx * wedge[i, k, 3] - wy * wedge[i, k, 2] < slack)


@njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _depth(i, ax, ay, bx, by, hp, nrm, off, m, box, mu_poly, circ, mu_circ, wedge):
    """Optical depth of the segment from source ``a`` to detector ``b`` (row ``i`` of ``hp``, its edge-line
    values; the source's come from the unit normals ``nrm`` ``(2, P*M)`` and offsets ``off``):
    Cyrus-Beck over each convex obstacle's ``m`` edge lines, an edge with both ends outside it ending
    that obstacle's test at once, a bounding-box and a wedge test (:func:`wedges`) first; the closed
    form for the discs."""
    dx, dy = bx - ax, by - ay
    dd = dx * dx + dy * dy
    if dd == 0.0:
        return 0.0
    length = math.sqrt(dd)
    x0, x1 = min(ax, bx), max(ax, bx)
    y0, y1 = min(ay, by), max(ay, by)
    npoly = box.shape[0]
    tau = 0.0
    for k in range(npoly):
        if x1 < box[k, 0] or x0 > box[k, 1] or y1 < box[k, 2] or y0 > box[k, 3]:
            continue
        if _outside(wedge, i, k, -dx, -dy, dd, length):
            continue
        t_lo, t_hi, crosses = 0.0, 1.0, True
        for e in range(k * m, (k + 1) * m):
            ha, hb = nrm[0, e] * ax + nrm[1, e] * ay - off[e], hp[i, e]
            if ha > 0.0 and hb > 0.0:
                crosses = False
                break
            den = ha - hb
            if den > 0.0:
                t_lo = max(t_lo, ha / den)
            elif den < 0.0:
                t_hi = min(t_hi, ha / den)
            elif ha > 0.0:          # parallel to the edge line and outside it
                crosses = False
                break
        if crosses and t_hi > t_lo:
            tau += mu_poly[k] * (t_hi - t_lo) * length
    for k in range(circ.shape[0]):
        if _outside(wedge, i, npoly + k, -dx, -dy, dd, length):
            continue
        rx, ry, r = circ[k, 0] - ax, circ[k, 1] - ay, circ[k, 2]
        tc = (rx * dx + ry * dy) / dd
        half2 = (r * r - (rx * rx + ry * ry - tc * tc * dd)) / dd
        if half2 > 0.0:
            half = math.sqrt(half2)
            f = min(tc + half, 1.0) - max(tc - half, 0.0)
            if f > 0.0:
                tau += mu_circ[k] * f * length
    return tau


@njit(cache=True, nogil=True, error_model="numpy", parallel=True)
def pairs_depth(p, q, nrm, off, m, box, verts, mu_poly, circ, mu_circ, out):
    """``out[i, j]`` = optical depth of the segment from source ``q[j]`` to detector ``p[i]``
    (the polygons' edge lines ``nrm . x = off`` ``m`` per polygon, their boxes, vertices and coefficients,
    the discs ``circ`` ``(C, 3)`` and theirs: :meth:`~formplan.sensing.Shielding.pair_terms`)."""
    hp = edge_values(p, nrm, off)
    wedge = wedges(p, verts, hp, m, circ)
    for j in prange(q.shape[0]):
        ax, ay = q[j, 0], q[j, 1]
        for i in range(p.shape[0]):
            out[i, j] = _depth(i, ax, ay, p[i, 0], p[i, 1], hp, nrm, off, m, box, mu_poly, circ, mu_circ, wedge)


@njit(cache=True, nogil=True, error_model="numpy", parallel=True)
def poisson_ll(p, c, dt, theta, efficiency, mu_air, r_d, shielded, nrm, off, m, box, verts, mu_poly, circ, mu_circ,
               out):
    """``out[j] = sum_i c_i log(lambda_ij dt) - lambda_ij dt`` for particles ``theta`` ``(N, 4)`` and
    readings ``c`` at ``p`` ``(n, 2)``, ``lambda`` the count model of :mod:`formplan.sensing.posterior`;
    when ``shielded``, each pair's optical depth computed in place (no ``(n, N)`` array)."""
    k = efficiency / (4.0 * math.pi)
    hp = edge_values(p, nrm, off)
    wedge = wedges(p, verts, hp, m, circ)
    for j in prange(theta.shape[0]):
        qx, qy, s, b = theta[j, 0], theta[j, 1], math.exp(theta[j, 2]), theta[j, 3]
        acc = 0.0
        for i in range(p.shape[0]):
            dx, dy = p[i, 0] - qx, p[i, 1] - qy
            d = max(math.sqrt(dx * dx + dy * dy), r_d)
            tau = mu_air * d
            if shielded:
                tau += _depth(i, qx, qy, p[i, 0], p[i, 1], hp, nrm, off, m, box, mu_poly, circ, mu_circ, wedge)
            g = k * math.exp(-tau) / (d * d)
            lam = max((s * g + b) * dt, 1e-300)
            acc += c[i] * math.log(lam) - lam if c[i] != 0.0 else -lam   # no log for a zero count
        out[j] = acc


@njit(cache=True, nogil=True, error_model="numpy")
def systematic_indices(w, u0, k):
    """``(k,)`` systematic resampling: row ``i`` is the first index whose cumulative weight exceeds
    ``(u0 + i) / k`` (``np.searchsorted(cumsum(w), u, side="right")``, clipped to the last row), by one
    merge of the two sorted sequences; the cumulative sum's last entry is taken as 1."""
    n = w.shape[0]
    out = np.empty(k, np.int64)
    j, cdf = 0, w[0] if n > 1 else 1.0
    for i in range(k):
        u = (u0 + i) / k
        while j < n - 1 and cdf <= u:
            j += 1
            cdf = cdf + w[j] if j < n - 1 else 1.0
        out[i] = j
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def regularised_resample(theta, w, idx, noise, h, floor, lo, hi):
    """``theta[idx]`` jittered by ``noise`` ``(N, d)`` (standard normal) times ``max(h sigma, floor)``,
    ``sigma`` the weighted standard deviation of each coordinate of ``theta`` under ``w``, reflected
    at the bounds ``[lo, hi]`` (then clipped, for a step longer than the interval); without jitter
    (``h = 0``) the rows as drawn. Reflection, not clipping: a clipped kernel piles particles onto the
    bounds, and a cloud on a corner of the map with the weakest strength explains "nothing seen"."""
    n, d = theta.shape
    out = np.empty((idx.shape[0], d))
    scale = np.zeros(d)
    if h > 0.0:
        for c in range(d):
            m = 0.0
            for j in range(n):
                m += w[j] * theta[j, c]
            v = 0.0
            for j in range(n):
                v += w[j] * (theta[j, c] - m) ** 2
            scale[c] = max(h * math.sqrt(max(v, 0.0)), floor[c])
    for r in range(idx.shape[0]):
        for c in range(d):
            x = theta[idx[r], c]
            if h > 0.0:
                x = x + noise[r, c] * scale[c]
                if x < lo[c]:
                    x = 2.0 * lo[c] - x
                elif x > hi[c]:
                    x = 2.0 * hi[c] - x
                x = min(max(x, lo[c]), hi[c])
            out[r, c] = x
    return out
