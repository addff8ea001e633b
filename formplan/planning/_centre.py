"""The centre map's per-query work compiled (numba): one point's clearance, a straight motion's scan and
its clearance-aware cost, without numpy temporaries; and the grid's cheapest chain of free cells (A*).

The centre's planner asks these thousands of times per plan with one or two points each, where numpy's
per-call overhead (~30 µs a query) was most of the work. The arithmetic follows the numpy versions in
:mod:`formplan.planning.cspace` and :mod:`formplan.planning.corridor`: the same bilinear formula in float64
on the float32 grids, the same sample points (``numpy.linspace``'s ``i * (1 / n)``, its last point exact);
only the trapezoid's mean is summed in order rather than pairwise, so a segment's cost can differ from the
numpy formula in its last bits.

Imported (and compiled, or loaded from numba's cache) when the first centre map answers a query.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def bilinear(g, x0, y0, h, px, py):
    """The cell-centred grid ``g`` at ``(px, py)``, bilinear, clamped to the edge cells
    (:meth:`CentreMap.interpolate`)."""
    ny, nx = g.shape
    gx = (px - x0) / h - 0.5
    gy = (py - y0) / h - 0.5
    jx = min(max(int(math.floor(gx)), 0), nx - 2)
    iy = min(max(int(math.floor(gy)), 0), ny - 2)
    fx = min(max(gx - jx, 0.0), 1.0)
    fy = min(max(gy - iy, 0.0), 1.0)
    a = (1.0 - fx) * g[iy, jx] + fx * g[iy, jx + 1]
    c = (1.0 - fx) * g[iy + 1, jx] + fx * g[iy + 1, jx + 1]
    return (1.0 - fy) * a + fy * c


@njit(cache=True, nogil=True)
def point_valid(g, x0, y0, h, lo_x, lo_y, hi_x, hi_y, threshold, px, py):
    """``(px, py)`` inside the bounds with the grid's value above ``threshold``
    (:meth:`CentreChecker.is_valid`)."""
    if not (lo_x <= px <= hi_x and lo_y <= py <= hi_y):
        return False
    return bilinear(g, x0, y0, h, px, py) > threshold


@njit(cache=True, nogil=True)
def value_and_gradient(g, x0, y0, h, px, py):
    """The grid's value at ``(px, py)`` and its central difference over half a cell ``(gx, gy)``
    (unnormalised; :meth:`CentreMap.clearance_and_direction`)."""
    e = 0.5 * h
    c = bilinear(g, x0, y0, h, px, py)
    gx = bilinear(g, x0, y0, h, px + e, py) - bilinear(g, x0, y0, h, px - e, py)
    gy = bilinear(g, x0, y0, h, px, py + e) - bilinear(g, x0, y0, h, px, py - e)
    return c, gx, gy


@njit(cache=True, nogil=True)
def motion_scan(g, x0, y0, h, lo_x, lo_y, hi_x, hi_y, threshold, ax, ay, bx, by, step):
    """Scan the straight motion ``a -> b`` at ``n + 1`` points ``step`` [m] apart at most (both ends
    included): ``(valid, smallest value)``, *valid* when every point is inside the bounds with a value
    above ``threshold`` (:meth:`CentreChecker.motion_valid`)."""
    dx, dy = bx - ax, by - ay
    n = max(1, int(math.ceil(math.sqrt(dx * dx + dy * dy) / step)))
    dt = 1.0 / n
    ok = True
    low = math.inf
    for i in range(n + 1):
        t = 1.0 if i == n else i * dt
        px, py = ax + t * dx, ay + t * dy
        v = bilinear(g, x0, y0, h, px, py)
        if v < low:
            low = v
        if not (lo_x <= px <= hi_x and lo_y <= py <= hi_y and v > threshold):
            ok = False
    return ok, low


@njit(cache=True, nogil=True)
def segment_cost(d, x0, y0, h, want, weight, ax, ay, bx, by):
    """``L (1 + mean trapezoid of w (1 - d / d_want)_+^2)`` along ``a -> b``, samples a cell apart
    (:meth:`CentreCost.segment` without an extra penalty)."""
    dx, dy = bx - ax, by - ay
    L = math.sqrt(dx * dx + dy * dy)
    n = max(1, int(math.ceil(L / h)))
    dt = 1.0 / n
    acc = 0.0
    prev = 0.0
    for i in range(n + 1):
        t = 1.0 if i == n else i * dt
        u = min(max(1.0 - bilinear(d, x0, y0, h, ax + t * dx, ay + t * dy) / want, 0.0), 1.0)
        pen = weight * (u * u)
        if i > 0:
            acc += 0.5 * (pen + prev)
        prev = pen
    return L * (1.0 + acc / n)


@njit(cache=True, nogil=True)
def grid_astar(free, pen, h, s_row, s_col, g_row, g_col):
    """The cheapest 8-connected chain of ``free`` cells from ``(s_row, s_col)`` to ``(g_row, g_col)``: A*
    with the octile distance (admissible and consistent: every cell's ``pen >= 1``), an edge between
    neighbours costing ``(pen_a + pen_b) / 2`` times its length (``h`` or ``h sqrt 2``). The chain's
    ``(rows, cols)`` from start to goal, empty when none joins them
    (:func:`~formplan.planning.corridor.grid_centre_path`)."""
    ny, nx = free.shape
    size = ny * nx
    dist = np.full(size, np.inf)
    pred = np.full(size, -1, np.int64)
    closed = np.zeros(size, np.bool_)
    s, g = s_row * nx + s_col, g_row * nx + g_col
    diag = math.sqrt(2.0)
    dist[s] = 0.0
    heap = [(0.0, s)]
    while len(heap):
        _, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = True
        if u == g:
            break
        ur, uc = u // nx, u % nx
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                vr, vc = ur + dr, uc + dc
                if (dr == 0 and dc == 0) or vr < 0 or vr >= ny or vc < 0 or vc >= nx or not free[vr, vc]:
                    continue
                v = vr * nx + vc
                if closed[v]:
                    continue
                nd = dist[u] + 0.5 * (pen[ur, uc] + pen[vr, vc]) * h * (diag if dr != 0 and dc != 0 else 1.0)
                if nd < dist[v]:
                    dist[v] = nd
                    pred[v] = u
                    ar, ac = abs(g_row - vr), abs(g_col - vc)
                    heapq.heappush(heap, (nd + h * (max(ar, ac) + (diag - 1.0) * min(ar, ac)), v))
    if not closed[g]:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    n = 1
    v = g
    while v != s:
        v = pred[v]
        n += 1
    rows, cols = np.empty(n, np.int64), np.empty(n, np.int64)
    v = g
    for k in range(n - 1, -1, -1):
        rows[k], cols[k] = v // nx, v % nx
        v = pred[v]
    return rows, cols
