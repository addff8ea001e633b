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
    vertices used), discs ``circ (C, 3)``. The arithmetic of the numpy formula it replaces, obstacle by
    obstacle (the rows of its window in parallel), without its per-obstacle temporaries (what a map of
    hundreds of obstacles paid for)."""
    nx, ny = xs.shape[0], ys.shape[0]
    h = xs[1] - xs[0] if nx > 1 else 1.0
    x0, y0 = xs[0], ys[0]
    P = verts.shape[0]
    M = verts.shape[1]
    edge = np.empty((M, 7))   # per edge: ax, ay, ex, ey, n_x, n_y, |e|^2 as the numpy formula rounds it
    for k in range(P + circ.shape[0]):
        m = 0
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
                edge[v, 0], edge[v, 1], edge[v, 2], edge[v, 3] = verts[k, v, 0], verts[k, v, 1], ex, ey
                edge[v, 4], edge[v, 5], edge[v, 6] = ey / L, -ex / L, L * L
            cx = cy = cr = 0.0
        else:
            cx, cy, cr = circ[k - P, 0], circ[k - P, 1], circ[k - P, 2]
            lx, hx, ly, hy = cx - cr, cx + cr, cy - cr, cy + cr
        j0 = max(0, int(np.floor((lx - cap - x0) / h)))
        j1 = min(nx, int(np.ceil((hx + cap - x0) / h)) + 1)
        i0 = max(0, int(np.floor((ly - cap - y0) / h)))
        i1 = min(ny, int(np.ceil((hy + cap - y0) / h)) + 1)
        for i in prange(i0, i1):
            Y = ys[i]
            for j in range(j0, j1):
                X = xs[j]
                if m == 0:
                    sd = np.hypot(X - cx, Y - cy) - cr
                else:
                    deep, d2 = -np.inf, np.inf
                    for v in range(m):
                        ax, ay, ex, ey = edge[v, 0], edge[v, 1], edge[v, 2], edge[v, 3]
                        deep = max(deep, edge[v, 4] * (X - ax) + edge[v, 5] * (Y - ay))
                        t = min(max(((X - ax) * ex + (Y - ay) * ey) / edge[v, 6], 0.0), 1.0)
                        qx, qy = X - ax - t * ex, Y - ay - t * ey
                        d2 = min(d2, qx * qx + qy * qy)
                    sd = deep if deep < 0.0 else np.sqrt(d2)
                if sd < D[i, j]:
                    D[i, j] = sd
