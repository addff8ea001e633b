"""The centre map's construction compiled (numba): the distance grid obstacle by obstacle
(:func:`distance_cells`), and the erosion, parallel over the cells: for each open cell, the best
footprint's clearance, with no ``(footprints, robots, cells)`` temporaries (:func:`erode_cells`).

This module imports numba at its top, so :class:`~formplan.planning.cspace.CentreMap` imports it when it
builds its first map. The arithmetic is that of the numpy versions it replaces: the erosion in float32 and
in the same order (each robot's bilinear interpolation of the distance grid at its sub-cell offset, the
smallest over the robots minus the radius, the largest over the footprints, the first footprint winning a
tie); the distance grid's per-cell formula the same, operation for operation.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, nogil=True, parallel=True)
def erode_cells(flat, base, shift, fx, fy, width, radius, out, which):
    """``out[k]`` = max over footprints ``f`` of min over robots ``i`` of the bilinearly interpolated distance
    at cell ``base[k]`` shifted by ``shift[f, i]`` (weights ``fx[f, i]``, ``fy[f, i]``), minus ``radius``;
    ``which[k]`` the first ``f`` reaching it. ``flat`` is the padded distance grid (float32, row width
    ``width``), ``radius`` a float32."""
    F, n = shift.shape
    for k in prange(base.shape[0]):
        best = np.float32(-np.inf)
        arg = 0
        for f in range(F):
            lo = np.float32(np.inf)
            for i in range(n):
                idx = base[k] + shift[f, i]
                wx, wy = fx[f, i], fy[f, i]
                a = flat[idx]
                a = a + wx * (flat[idx + 1] - a)
                c = flat[idx + width]
                c = c + wx * (flat[idx + width + 1] - c)
                a = a + wy * (c - a)
                if a < lo:
                    lo = a
            v = lo - radius
            if v > best:
                best, arg = v, f
        out[k] = best
        which[k] = arg


@njit(cache=True, nogil=True, parallel=True)
def distance_cells(xs, ys, cap, verts, counts, circ, D):
    """Lower ``D[i, j]`` to the signed distance from ``(xs[j], ys[i])`` to each obstacle over the cells
    within ``cap`` of its bounding box: polygons ``verts (P, M, 2)`` (counter-clockwise, ``counts (P,)``
    vertices used), discs ``circ (C, 3)``. The arithmetic of the numpy formula it replaces, without its
    per-obstacle temporaries (what a map of hundreds of obstacles paid for): each obstacle's window and
    edge constants first, then the rows in parallel, each visiting the obstacles whose window holds it."""
    nx, ny = xs.shape[0], ys.shape[0]
    h = xs[1] - xs[0] if nx > 1 else 1.0
    x0, y0 = xs[0], ys[0]
    P, M = verts.shape[0], verts.shape[1]
    K = P + circ.shape[0]
    win = np.zeros((K, 4), np.int64)    # j0, j1, i0, i1
    edge = np.zeros((P, M, 7))          # per edge: ax, ay, ex, ey, n_x, n_y, |e|^2 as the numpy formula rounds it
    for k in range(K):
        if k < P:
            m = counts[k]
            lx, hx = verts[k, 0, 0], verts[k, 0, 0]
            ly, hy = verts[k, 0, 1], verts[k, 0, 1]
            for v in range(m):
                lx, hx = min(lx, verts[k, v, 0]), max(hx, verts[k, v, 0])
                ly, hy = min(ly, verts[k, v, 1]), max(hy, verts[k, v, 1])
                w = v + 1 if v + 1 < m else 0
                ex, ey = verts[k, w, 0] - verts[k, v, 0], verts[k, w, 1] - verts[k, v, 1]
                L = np.sqrt(ex * ex + ey * ey)
                edge[k, v, 0], edge[k, v, 1], edge[k, v, 2], edge[k, v, 3] = verts[k, v, 0], verts[k, v, 1], ex, ey
                edge[k, v, 4], edge[k, v, 5], edge[k, v, 6] = ey / L, -ex / L, L * L
        else:
            cx, cy, cr = circ[k - P, 0], circ[k - P, 1], circ[k - P, 2]
            lx, hx, ly, hy = cx - cr, cx + cr, cy - cr, cy + cr
        win[k, 0] = max(0, int(np.floor((lx - cap - x0) / h)))
        win[k, 1] = min(nx, int(np.ceil((hx + cap - x0) / h)) + 1)
        win[k, 2] = max(0, int(np.floor((ly - cap - y0) / h)))
        win[k, 3] = min(ny, int(np.ceil((hy + cap - y0) / h)) + 1)
    for i in prange(ny):
        Y = ys[i]
        for k in range(K):
            if i < win[k, 2] or i >= win[k, 3]:
                continue
            for j in range(win[k, 0], win[k, 1]):
                X = xs[j]
                if k >= P:
                    c = k - P
                    sd = np.hypot(X - circ[c, 0], Y - circ[c, 1]) - circ[c, 2]
                else:
                    deep, d2 = -np.inf, np.inf
                    for v in range(counts[k]):
                        ax, ay, ex, ey = edge[k, v, 0], edge[k, v, 1], edge[k, v, 2], edge[k, v, 3]
                        deep = max(deep, edge[k, v, 4] * (X - ax) + edge[k, v, 5] * (Y - ay))
                        t = min(max(((X - ax) * ex + (Y - ay) * ey) / edge[k, v, 6], 0.0), 1.0)
                        qx, qy = X - ax - t * ex, Y - ay - t * ey
                        d2 = min(d2, qx * qx + qy * qy)
                    sd = deep if deep < 0.0 else np.sqrt(d2)
                if sd < D[i, j]:
                    D[i, j] = sd
