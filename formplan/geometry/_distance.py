"""The world's batched signed distance compiled (numba, parallel over the points): each point visits the
obstacles one by one with the float loop's culls, so a map of hundreds of obstacles (a rasterised ROS
map) costs a few bounding-box tests per obstacle, not an ``(points, edges)`` matrix.

The arithmetic per point is :meth:`~formplan.geometry.world.World.distance_one`'s, on the same edge
numbers, with one difference: a disc's distance is ``sqrt(dx^2 + dy^2) - r`` (Python's ``math.hypot`` has
no compiled twin), so a disc's answer can differ from it in the last bit. With a finite cutoff, each
point visits only the polygons listed in the uniform-grid buckets that its cutoff square meets
(:func:`buckets`). Imported (compiled, or loaded from numba's cache) when a world first measures a batch.

The per-polygon formula is also written out in :mod:`ompl_planners.apfrrtstar.planar` (the engine's
kernels, which cannot import this package). It is not shared on purpose: numba's disk cache is keyed on
the caller's own file, so a kernel here calling a jitted helper defined there would keep running a stale
compiled copy after that file changed.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

#: Batches at least this long run on all threads; shorter ones on one (a parallel call costs more than
#: a few hundred points).
PARALLEL_FROM = 2048


@njit(cache=True, nogil=True, inline="always")
def _polygon(x, y, k, lim, pbox, pedge, pcount):
    """The signed distance from ``(x, y)`` to polygon ``k`` when it may be below ``lim``; ``inf`` when its
    box or its deepest edge line proves it is not."""
    gx = pbox[k, 0] - x if x < pbox[k, 0] else (x - pbox[k, 1] if x > pbox[k, 1] else 0.0)
    gy = pbox[k, 2] - y if y < pbox[k, 2] else (y - pbox[k, 3] if y > pbox[k, 3] else 0.0)
    if (gx > 0.0 or gy > 0.0) and (lim <= 0.0 or gx * gx + gy * gy >= lim * lim):
        return math.inf          # outside the box: its gap is a lower bound
    h = -math.inf
    for e in range(pcount[k]):
        h = max(h, pedge[k, e, 5] * x + pedge[k, e, 6] * y - pedge[k, e, 7])
    if h >= lim:
        return math.inf          # the deepest edge line is a lower bound everywhere (exact inside)
    if h < 0.0:
        return h
    d2 = math.inf
    for e in range(pcount[k]):
        rx, ry = x - pedge[k, e, 0], y - pedge[k, e, 1]
        ex, ey = pedge[k, e, 2], pedge[k, e, 3]
        t = (rx * ex + ry * ey) / pedge[k, e, 4]
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        dx, dy = rx - t * ex, ry - t * ey
        d2 = min(d2, dx * dx + dy * dy)
    return math.sqrt(d2)


@njit(cache=True, nogil=True, inline="always")
def _one(x, y, cutoff, pbox, pedge, pcount, circ, grid, start, items):
    best = math.inf
    lim = cutoff
    P = pbox.shape[0]
    # the buckets of the square within the cutoff: a polygon whose box misses it is farther than cutoff
    gx0, gy0, cell, nbx, nby = grid[0], grid[1], grid[2], int(grid[3]), int(grid[4])
    bx0 = bx1 = by0 = by1 = 0
    bucketed = P > 0 and cutoff < math.inf
    if bucketed:
        half = max(cutoff, 0.0)  # a polygon the point is inside has its box over the point's own cell
        bx0 = min(max(int(math.floor((x - half - gx0) / cell)), 0), nbx - 1)
        bx1 = min(max(int(math.floor((x + half - gx0) / cell)), 0), nbx - 1)
        by0 = min(max(int(math.floor((y - half - gy0) / cell)), 0), nby - 1)
        by1 = min(max(int(math.floor((y + half - gy0) / cell)), 0), nby - 1)
        bucketed = (bx1 - bx0 + 1) * (by1 - by0 + 1) * 4 < P   # else every polygon is as cheap
    if bucketed:
        for by in range(by0, by1 + 1):
            for bx in range(bx0, bx1 + 1):
                b = by * nbx + bx
                for q in range(start[b], start[b + 1]):
                    d = _polygon(x, y, items[q], lim, pbox, pedge, pcount)
                    if d < best:
                        best = d
                        lim = min(lim, d)
    else:
        for k in range(P):
            d = _polygon(x, y, k, lim, pbox, pedge, pcount)
            if d < best:
                best = d
                lim = min(lim, d)
    for k in range(circ.shape[0]):
        dx, dy = x - circ[k, 0], y - circ[k, 1]
        best = min(best, math.sqrt(dx * dx + dy * dy) - circ[k, 2])
    if P > 0 and best > cutoff:
        return cutoff            # what was skipped may be nearer than best, but not nearer than cutoff
    return best


@njit(cache=True, nogil=True, parallel=True)
def _many(px, py, cutoff, pbox, pedge, pcount, circ, grid, start, items, out):
    for i in prange(px.shape[0]):
        out[i] = _one(px[i], py[i], cutoff, pbox, pedge, pcount, circ, grid, start, items)


@njit(cache=True, nogil=True)
def _few(px, py, cutoff, pbox, pedge, pcount, circ, grid, start, items, out):
    for i in range(px.shape[0]):
        out[i] = _one(px[i], py[i], cutoff, pbox, pedge, pcount, circ, grid, start, items)


def buckets(pbox: np.ndarray, bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A uniform grid over the map listing the polygons whose bounding box meets each cell, about one
    cell per polygon: ``(grid, start, items)`` with ``grid = (x0, y0, cell, nx, ny)`` and cell ``b``'s
    polygons ``items[start[b]:start[b + 1]]`` (cells ``b = row * nx + col``; boxes beyond the map fall in
    its edge cells)."""
    (x0, x1), (y0, y1) = np.asarray(bounds, float)
    P = len(pbox)
    cell = max(math.sqrt((x1 - x0) * (y1 - y0) / max(P, 1)), 1e-3 * max(x1 - x0, y1 - y0, 1e-9))
    nbx, nby = max(1, int(math.ceil((x1 - x0) / cell))), max(1, int(math.ceil((y1 - y0) / cell)))
    if P == 0:
        return np.array([x0, y0, cell, nbx, nby]), np.zeros(nbx * nby + 1, np.int64), np.zeros(0, np.int64)
    c0 = np.clip(np.floor((pbox[:, 0] - x0) / cell).astype(np.int64), 0, nbx - 1)
    c1 = np.clip(np.floor((pbox[:, 1] - x0) / cell).astype(np.int64), 0, nbx - 1)
    r0 = np.clip(np.floor((pbox[:, 2] - y0) / cell).astype(np.int64), 0, nby - 1)
    r1 = np.clip(np.floor((pbox[:, 3] - y0) / cell).astype(np.int64), 0, nby - 1)
    cells, polys = [], []
    for k in range(P):
        rr, cc = np.meshgrid(np.arange(r0[k], r1[k] + 1), np.arange(c0[k], c1[k] + 1), indexing="ij")
        cells.append((rr * nbx + cc).ravel())
        polys.append(np.full(rr.size, k, np.int64))
    cells, polys = np.concatenate(cells), np.concatenate(polys)
    order = np.argsort(cells, kind="stable")
    start = np.searchsorted(cells[order], np.arange(nbx * nby + 1))
    return np.array([x0, y0, cell, nbx, nby], float), start.astype(np.int64), polys[order]


def signed_distance(px, py, cutoff, pbox, pedge, pcount, circ, grid, start, items, out):
    """``out[i]``: the signed distance [m] from ``(px[i], py[i])`` to the nearest obstacle (``inf`` with
    none), exact wherever below ``cutoff`` and at least ``cutoff`` elsewhere. Polygons are ``pbox (P, 4)``
    boxes ``(xmin, xmax, ymin, ymax)``, ``pedge (P, M, 8)`` edges ``(ax, ay, ex, ey, |e|^2, nx, ny, c)``
    (``pcount (P,)`` of them used), discs ``circ (C, 3)``; ``grid, start, items`` their :func:`buckets`,
    which a finite cutoff uses to visit only the polygons near each point."""
    (_many if px.shape[0] >= PARALLEL_FROM else _few)(px, py, cutoff, pbox, pedge, pcount, circ, grid, start,
                                                      items, out)


@njit(cache=True, nogil=True, parallel=True)
def nearest_index(px, py, pbox, pedge, pcount, circ, out):
    """``out[i]``: which obstacle is nearest ``(px[i], py[i])``: ``k < P`` the polygon ``k``, ``P + k`` the
    disc ``k``, -1 with none (the first of equally near ones, polygons before discs)."""
    P = pbox.shape[0]
    for i in prange(px.shape[0]):
        x, y = px[i], py[i]
        best, arg = math.inf, -1
        for k in range(P):
            d = _polygon(x, y, k, best, pbox, pedge, pcount)   # inf unless it is nearer than best
            if d < best:
                best, arg = d, k
        for k in range(circ.shape[0]):
            dx, dy = x - circ[k, 0], y - circ[k, 1]
            d = math.sqrt(dx * dx + dy * dy) - circ[k, 2]
            if d < best:
                best, arg = d, P + k
        out[i] = arg
