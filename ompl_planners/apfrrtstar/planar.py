"""APF-RRT*'s loop compiled for a disc robot on the plane: the same tree, without Python's per-call cost.

On the plane ``R^2`` with a path-length objective, one goal state and obstacles that are convex
polygons and discs, the whole iteration of :class:`~ompl_planners.APFRRTstar` (sample, nearest node,
the steering of eqs. (6)-(8) with its clearance queries, the motion checks, choose-parent and rewire)
runs here in one numba call per block of iterations. The planner uses it when the motion validator's
checker and the field's obstacle information both describe themselves as :class:`PlanarObstacles`
(``planar_obstacles()``); otherwise it runs its Python loop. Both loops grow the same tree from the
same seed (the tests compare them node by node), with one difference: a motion whose verdict floats
cannot settle (some state within the obstacles' ``tolerance`` of a boundary, or a step count that
rounding could change) is refused here, where the Python loop asks the checker's exact batch.

The obstacle arithmetic is that of a float-loop checker, step by step:

- a motion ``a -> b`` checks the states ``a + (i / k) (b - a)``, ``i = 0 .. k``, ``k`` the fewest equal
  steps no longer than ``resolution``; a state is valid when the disc of ``radius`` around it is inside
  the bounds and farther than ``radius`` from every obstacle. Each obstacle is first tested against the
  whole segment (bounding boxes, then separating axes); the states are then checked against the
  obstacles left, and a state clear by a margin proves the states closer than that margin clear;
- the field's clearance ``d(x)`` is the signed distance to the nearest obstacle minus ``radius``, with
  the unit vector pushing away from it, found without looking closely at obstacles provably farther
  than the influence range.

numba is imported when the first planar solve runs (:func:`kernels`), and the compiled code is cached
on disk; a planar problem pays the compile once (seconds) or the cache load (about a second) before its
first solve; :func:`warm_up` does it on purpose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

#: Return codes of :func:`grow`.
DONE, STOP, FIRST, FULL, RANDOM = 0, 1, 2, 3, 4


@dataclass(frozen=True, eq=False)
class PlanarObstacles:
    """Convex polygons and discs on the plane, the map's bounds and a disc robot: what the compiled loop
    checks motions against and measures the field from.

    Build it with :meth:`from_polygons` (any convex polygons) or :meth:`from_edges` (a checker that
    already holds its edge lines, so that the numbers are its own bit for bit).

    Attributes
    ----------
    pbox:
        ``(P, 4)`` bounding boxes ``(xmin, xmax, ymin, ymax)`` [m].
    pedge:
        ``(P, M, 8)`` per edge ``(ax, ay, ex, ey, |e|^2, nx, ny, c)``: start, edge vector, its squared
        length, the outward unit normal and the line's offset ``n . a`` [m]; rows past ``pcount`` unused.
    pcount:
        ``(P,)`` edge counts.
    pverts:
        ``(P, M, 2)`` vertices [m].
    circ:
        ``(C, 3)`` discs ``(cx, cy, radius)`` [m].
    bounds:
        ``(4,)`` ``(xmin, xmax, ymin, ymax)`` [m] of the map.
    radius:
        The robot's radius [m] (0 for a point).
    resolution:
        Largest distance [m] between two checked states of a motion.
    tolerance:
        Rounding slack [m]: a state within it of a boundary is one floats cannot settle.
    """

    pbox: np.ndarray
    pedge: np.ndarray
    pcount: np.ndarray
    pverts: np.ndarray
    circ: np.ndarray
    bounds: np.ndarray
    radius: float
    resolution: float
    tolerance: float

    @classmethod
    def from_edges(cls, polygons: list[tuple], circles, bounds, radius: float, resolution: float,
                   tolerance: float) -> PlanarObstacles:
        """From per-polygon ``(xmin, xmax, ymin, ymax, vertices, edges)``, ``edges`` the tuples
        ``(ax, ay, ex, ey, |e|^2, nx, ny, c)`` (see the attributes), discs ``(C, 3)`` and bounds
        ``[[xmin, xmax], [ymin, ymax]]``."""
        mmax = max((len(p[5]) for p in polygons), default=1)
        P = len(polygons)
        pbox, pedge = np.zeros((P, 4)), np.zeros((P, mmax, 8))
        pcount, pverts = np.zeros(P, dtype=np.int64), np.zeros((P, mmax, 2))
        for k, (x0, x1, y0, y1, verts, edges) in enumerate(polygons):
            pbox[k] = x0, x1, y0, y1
            pedge[k, :len(edges)] = edges
            pcount[k] = len(edges)
            pverts[k, :len(verts)] = verts
        b = np.asarray(bounds, float).reshape(2, 2)
        if not (radius >= 0.0 and resolution > 0.0 and tolerance >= 0.0):
            raise ValueError(f"PlanarObstacles: radius {radius}, resolution {resolution} and tolerance {tolerance} "
                             "must be non-negative (resolution positive)")
        return cls(pbox, pedge, pcount, pverts, np.asarray(circles, float).reshape(-1, 3),
                   np.array([b[0, 0], b[0, 1], b[1, 0], b[1, 1]]), float(radius), float(resolution), float(tolerance))

    @classmethod
    def from_polygons(cls, polygons, circles, bounds, radius: float = 0.0, resolution: float = 0.1,
                      tolerance: float | None = None) -> PlanarObstacles:
        """From convex polygons (``(V, 2)`` vertex arrays in either orientation), discs ``(C, 3)`` and bounds
        ``[[xmin, xmax], [ymin, ymax]]``; ``tolerance`` defaults to ``1e-9`` of the map's largest coordinate."""
        b = np.asarray(bounds, float).reshape(2, 2)
        tol = 1e-9 * max(1.0, float(np.max(np.abs(b)))) if tolerance is None else float(tolerance)
        out = []
        for p in polygons:
            p = np.asarray(p, float).reshape(-1, 2)
            area2 = float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))
            if area2 < 0.0:
                p = p[::-1]  # counter-clockwise: the normal (ey, -ex) points out
            edges = []
            for m in range(len(p)):
                a, e = p[m], p[(m + 1) % len(p)] - p[m]
                n = np.array([e[1], -e[0]]) / np.hypot(e[0], e[1])
                edges.append((a[0], a[1], e[0], e[1], max(float(e @ e), 1e-300), n[0], n[1], float(n @ a)))
            out.append((p[:, 0].min(), p[:, 0].max(), p[:, 1].min(), p[:, 1].max(), p, edges))
        return cls.from_edges(out, circles, b, radius, resolution, tol)

    @cached_property
    def packed(self) -> np.ndarray:
        """Everything in one flat float array, as the kernels read it (one array argument costs a numba call
        a fraction of what a tuple of arrays does): ``P, M, C``, ``xmin, xmax, ymin, ymax, radius,
        resolution, tolerance``, then ``pbox``, ``pedge``, ``pverts``, ``pcount`` and ``circ`` raveled."""
        P, M, C = self.pedge.shape[0], self.pedge.shape[1], self.circ.shape[0]
        return np.concatenate([[P, M, C], self.bounds, [self.radius, self.resolution, self.tolerance],
                               self.pbox.ravel(), self.pedge.ravel(), self.pverts.ravel(), self.pcount.astype(float),
                               self.circ.ravel()])

    def motion_verdict(self, a, b) -> int:
        """1 when every state of the motion ``a -> b`` is valid, -1 when one is not, 0 when floats cannot
        tell (module docstring); compiled."""
        return int(kernels()[1](float(a[0]), float(a[1]), float(b[0]), float(b[1]), self.packed))

    def clearance_within(self, x, cutoff: float) -> tuple[float, tuple[float, float] | None]:
        """The disc's clearance [m] at ``x`` and the unit vector away from the nearest obstacle when it is at
        most ``cutoff``; beyond, ``(a lower bound above cutoff, None)``; compiled."""
        d, ux, uy, known = kernels()[2](float(x[0]), float(x[1]), float(cutoff), self.packed)
        return float(d), ((float(ux), float(uy)) if known else None)


# --------------------------------------------------------------------------- obstacle kernels
def _near_segment(ax, ay, bx, by, R, pbox, pedge, pcount, pverts, circ, near_p, near_c):
    """Mark the polygons and discs that may come within ``R`` of the segment ``a -> b`` (the others
    provably do not); returns how many are marked."""
    sx, sy = bx - ax, by - ay
    lx0, lx1 = min(ax, bx), max(ax, bx)
    ly0, ly1 = min(ay, by), max(ay, by)
    L2 = sx * sx + sy * sy
    L = math.sqrt(L2)
    count = 0
    for k in range(pbox.shape[0]):
        near_p[k] = False
        if pbox[k, 0] - lx1 > R or lx0 - pbox[k, 1] > R or pbox[k, 2] - ly1 > R or ly0 - pbox[k, 3] > R:
            continue
        beyond = False
        for e in range(pcount[k]):
            nx, ny, c = pedge[k, e, 5], pedge[k, e, 6], pedge[k, e, 7]
            if nx * ax + ny * ay - c > R and nx * bx + ny * by - c > R:
                beyond = True  # both ends beyond one edge line: so is the whole segment
                break
        if beyond:
            continue
        if L == 0.0:
            near_p[k] = True
            count += 1
            continue
        ux, uy = sx / L, sy / L
        lo_n, hi_n, lo_t, hi_t = math.inf, -math.inf, math.inf, -math.inf
        for v in range(pcount[k]):
            rx, ry = pverts[k, v, 0] - ax, pverts[k, v, 1] - ay
            n_ = ux * ry - uy * rx   # side of the segment's line
            t_ = ux * rx + uy * ry   # along the segment
            lo_n, hi_n = min(lo_n, n_), max(hi_n, n_)
            lo_t, hi_t = min(lo_t, t_), max(hi_t, t_)
        if not (lo_n > R or hi_n < -R or lo_t > L + R or hi_t < -R):
            near_p[k] = True
            count += 1
    for k in range(circ.shape[0]):
        rr = circ[k, 2] + R
        rx, ry = circ[k, 0] - ax, circ[k, 1] - ay
        t = (rx * sx + ry * sy) / L2 if L2 > 0.0 else 0.0
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        dx, dy = rx - t * sx, ry - t * sy
        near_c[k] = dx * dx + dy * dy <= rr * rr
        if near_c[k]:
            count += 1
    return count


def _inside(x, y, r, tol, prm):
    """1: the disc of radius ``r`` at ``(x, y)`` is inside the bounds by more than ``tol``; -1: outside by
    more than ``tol``; 0: on the boundary, give or take ``tol``."""
    if prm[0] + r + tol < x < prm[1] - r - tol and prm[2] + r + tol < y < prm[3] - r - tol:
        return 1
    if x < prm[0] + r - tol or x > prm[1] - r + tol or y < prm[2] + r - tol or y > prm[3] - r + tol:
        return -1
    return 0


def _distance(x, y, cap, pbox, pedge, pcount, circ, near_p, near_c):
    """A lower bound on the signed distance [m] from ``(x, y)`` to the marked obstacles, exact wherever it
    is below ``cap``."""
    best = cap
    for k in range(pbox.shape[0]):
        if not near_p[k]:
            continue
        gx = pbox[k, 0] - x if x < pbox[k, 0] else (x - pbox[k, 1] if x > pbox[k, 1] else 0.0)
        gy = pbox[k, 2] - y if y < pbox[k, 2] else (y - pbox[k, 3] if y > pbox[k, 3] else 0.0)
        if (gx > 0.0 or gy > 0.0) and (best <= 0.0 or gx * gx + gy * gy >= best * best):
            continue             # the box's gap bounds the distance from below
        h = -math.inf
        for e in range(pcount[k]):
            h = max(h, pedge[k, e, 5] * x + pedge[k, e, 6] * y - pedge[k, e, 7])
        if h >= best:
            continue             # so does the deepest edge line (exact inside the polygon)
        if h < 0.0:
            d = h
        else:
            d2 = math.inf
            for e in range(pcount[k]):
                rx, ry = x - pedge[k, e, 0], y - pedge[k, e, 1]
                ex, ey = pedge[k, e, 2], pedge[k, e, 3]
                t = (rx * ex + ry * ey) / pedge[k, e, 4]
                t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
                dx, dy = rx - t * ex, ry - t * ey
                d2 = min(d2, dx * dx + dy * dy)
            d = math.sqrt(d2)
        best = min(best, d)
    for k in range(circ.shape[0]):
        if near_c[k]:
            best = min(best, np.hypot(x - circ[k, 0], y - circ[k, 1]) - circ[k, 2])
    return best


def _states_verdict(ax, ay, dx, dy, k, r, tol, pbox, pedge, pcount, circ, near_p, near_c):
    """The verdict of the states ``a + (i / k) d``, ``i = 0 .. k``, against the marked obstacles. A state
    clear by a margin ``m`` proves every state closer than ``m`` to it clear (a distance is 1-Lipschitz)."""
    step = math.sqrt(dx * dx + dy * dy) / k
    cap = step * k + r + 1.0     # a state this far proves the rest of the motion clear
    verdict = 1
    i = 0
    while i <= k:
        t = i / k
        d = _distance(ax + t * dx, ay + t * dy, cap, pbox, pedge, pcount, circ, near_p, near_c)
        if d < r - tol:
            return -1
        margin = d - r - tol
        if margin <= 0.0:
            verdict = 0          # within the tolerance of an obstacle: floats cannot tell
            i += 1
        elif step == 0.0:
            i += 1
        else:
            skip = int(margin / step)
            if skip * step >= margin:
                skip -= 1        # only the states strictly closer than the margin
            i += skip + 1
    return verdict


def _motion(ax, ay, bx, by, geo, near_p, near_c):
    """The verdict (1, -1 or 0; module docstring) of the motion ``a -> b`` in the geometry ``geo``
    (:meth:`PlanarObstacles.arrays`); ``near_p`` / ``near_c`` are scratch arrays."""
    pbox, pedge, pcount, pverts, circ, prm = geo
    r, res, tol = prm[4], prm[5], prm[6]
    ends = min(_inside(ax, ay, r, tol, prm), _inside(bx, by, r, tol, prm))
    if ends <= 0:
        return ends              # an end outside the map (one of the states), or too close to tell
    # both ends inside the map: so is every state between them (the map shrunk by r is convex)
    if _near_segment(ax, ay, bx, by, r + tol, pbox, pedge, pcount, pverts, circ, near_p, near_c) == 0:
        return 1
    dx, dy = bx - ax, by - ay
    q = math.sqrt(dx * dx + dy * dy) / res
    k = max(1, int(math.ceil(q)))
    verdict = _states_verdict(ax, ay, dx, dy, k, r, tol, pbox, pedge, pcount, circ, near_p, near_c)
    k0 = int(math.floor(q + 0.5))
    if k0 >= 1 and abs(q - k0) <= 1e-9 * max(1.0, q):
        # a step of (nearly) whole resolutions: a checker's step count may be k0 or k0 + 1
        other = k0 + 1 if k == k0 else k0
        if verdict == 0 or _states_verdict(ax, ay, dx, dy, other, r, tol, pbox, pedge, pcount, circ, near_p,
                                           near_c) != verdict:
            return 0
    return verdict


def _unpack(flat):
    """Views of :attr:`PlanarObstacles.packed`: ``(pbox, pedge, pcount, pverts, circ, params)``, ``params`` =
    ``(xmin, xmax, ymin, ymax, radius, resolution, tolerance)``."""
    P, M, C = int(flat[0]), int(flat[1]), int(flat[2])
    o = 10
    pbox = flat[o:o + 4 * P].reshape((P, 4))
    o += 4 * P
    pedge = flat[o:o + 8 * P * M].reshape((P, M, 8))
    o += 8 * P * M
    pverts = flat[o:o + 2 * P * M].reshape((P, M, 2))
    o += 2 * P * M
    pcount = flat[o:o + P].astype(np.int64)
    o += P
    circ = flat[o:o + 3 * C].reshape((C, 3))
    return pbox, pedge, pcount, pverts, circ, flat[3:10]


def _motion_one(ax, ay, bx, by, flat):
    """:func:`_motion` of one motion in the packed geometry ``flat``."""
    geo = _unpack(flat)
    near_p = np.empty(geo[0].shape[0], dtype=np.bool_)
    near_c = np.empty(geo[4].shape[0], dtype=np.bool_)
    return _motion(ax, ay, bx, by, geo, near_p, near_c)


def _clearance_one(x, y, cutoff, flat):
    """:func:`_clearance` in the packed geometry ``flat``."""
    return _clearance(x, y, cutoff, _unpack(flat))


def _clearance(x, y, cutoff, geo):
    """``(d, ux, uy, known)``: the clearance [m] (signed distance to the nearest obstacle minus the radius)
    of ``(x, y)`` and the unit vector away from that obstacle, ``known`` when ``d <= cutoff``; beyond it
    ``d`` is a lower bound above ``cutoff`` (with no obstacles at all: ``inf``, unknown). Ties go to the
    first polygon, edge or disc, polygons before discs."""
    pbox, pedge, pcount, _, circ, prm = geo
    r = prm[4]
    lim = cutoff + r
    cut = lim
    best_d, ux, uy, found = math.inf, 1.0, 0.0, False
    lb = math.inf
    for k in range(pbox.shape[0]):
        x0, x1, y0, y1 = pbox[k, 0], pbox[k, 1], pbox[k, 2], pbox[k, 3]
        gx = x0 - x if x < x0 else (x - x1 if x > x1 else 0.0)
        gy = y0 - y if y < y0 else (y - y1 if y > y1 else 0.0)
        if gx > 0.0 or gy > 0.0:
            g2 = gx * gx + gy * gy
            if lim < 0.0 or g2 > lim * lim:
                lb = min(lb, math.sqrt(g2))
                continue
        m = pcount[k]
        h, hx, hy = -math.inf, 0.0, 0.0
        for e in range(m):
            nx, ny = pedge[k, e, 5], pedge[k, e, 6]
            v = nx * x + ny * y - pedge[k, e, 7]
            if v > h:
                h, hx, hy = v, nx, ny
        if h > lim:
            lb = min(lb, h)
            continue
        if h < 0.0:
            d, vx, vy = h, hx, hy
        else:
            d2, wx, wy = math.inf, 0.0, 0.0
            for e in range(m):
                rx, ry = x - pedge[k, e, 0], y - pedge[k, e, 1]
                ex, ey = pedge[k, e, 2], pedge[k, e, 3]
                t = (rx * ex + ry * ey) / pedge[k, e, 4]
                t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
                dx, dy = rx - t * ex, ry - t * ey
                s2 = dx * dx + dy * dy
                if s2 < d2:
                    d2, wx, wy = s2, dx, dy
            d = math.sqrt(d2)
            norm = math.sqrt(wx * wx + wy * wy)
            if norm < 1e-12:
                vx, vy = hx, hy
            else:
                vx, vy = wx / norm, wy / norm
        if d < best_d:
            best_d, ux, uy, found = d, vx, vy, True
            if d < lim:
                lim = d
    for k in range(circ.shape[0]):
        vx, vy = x - circ[k, 0], y - circ[k, 1]
        norm = np.hypot(vx, vy)
        d = norm - circ[k, 2]
        if d < best_d:
            if norm > 1e-12:
                ux, uy = vx / norm, vy / norm
            else:
                ux, uy = 1.0, 0.0
            best_d, found = d, True
    if best_d > cut:
        return min(lb, best_d) - r, 1.0, 0.0, False
    if not found:
        return math.inf, 1.0, 0.0, True
    return best_d - r, ux, uy, True


# --------------------------------------------------------------------------- the loop
def plane_step(a0, a1, fx, fy, rho, lo0, hi0, lo1, hi1):
    """The end of a step: ``a + F`` with the force ``F = (fx, fy)`` limited to length ``rho`` and the point
    clipped to the bounds; returns ``(x0, x1, |x - a|)``. Shared by both loops (this one compiled), so the two
    steer bit for bit alike; ``abs(complex(...))`` is libm's ``hypot`` in Python and in numba."""
    norm = abs(complex(fx, fy))
    if norm > rho:
        fx, fy = fx * (rho / norm), fy * (rho / norm)
    x0 = a0 + fx
    x0 = lo0 if x0 < lo0 else (hi0 if x0 > hi0 else x0)
    x1 = a1 + fy
    x1 = lo1 if x1 < lo1 else (hi1 if x1 > hi1 else x1)
    return x0, x1, abs(complex(x0 - a0, x1 - a1))


_plane_step = plane_step  # the compiled version once kernels() ran


def grow(xs, ys, parent, cost, clr, clr_lb, awx, awy, first_child, next_sib, goal_list, goal_failed,
         stack, near_buf, dnew, ist, fst, u, prm, mflat, fflat):
    """Run APF-RRT* iterations on the tree held in the arrays (:class:`~ompl_planners.APFRRTstar`'s loop on
    the plane, one goal state, path length), until ``ist[6]`` iterations ran or a return code says why not.

    ``ist`` (int64) holds ``n, n_goal, best_approx, iterations, goal_samples, upos, chunk, first_seen``;
    ``fst`` (float64) ``best_dist, best_cost``; ``prm`` the settings and the problem's constants in the
    order :meth:`~ompl_planners.APFRRTstar._grow_planar` packs them; ``mflat`` / ``fflat`` the packed
    geometry of the motion checks and of the field (:attr:`PlanarObstacles.packed`). Returns :data:`DONE`
    (the block ran), :data:`STOP` (a solution satisfies the objective), :data:`FIRST` (the first exact
    solution was just found: the caller reads the clock), :data:`FULL` (the arrays are full) or
    :data:`RANDOM` (fewer than three uniforms left in ``u``).
    """
    rho, k_att, rho_k_rep, R, inv_R, d_min = prm[0], prm[1], prm[2], prm[3], prm[4], prm[5]
    cap, min_sep, lip, k_rrt, r_rrt, goal_p = prm[6], prm[7], prm[8], prm[9], prm[10], prm[11]
    g0, g1, gthr, lo0, w0, lo1, w1 = prm[12], prm[13], prm[14], prm[15], prm[16], prm[17], prm[18]
    hi0, hi1, threshold = prm[19], prm[20], prm[21]
    field, sideways, knearest, lipschitz = prm[22] > 0.0, prm[23] > 0.0, prm[24] > 0.0, prm[25] > 0.0
    capped = cap < math.inf
    mgeo, fgeo = _unpack(mflat), _unpack(fflat)
    near_p = np.empty(mgeo[0].shape[0], dtype=np.bool_)
    near_c = np.empty(mgeo[4].shape[0], dtype=np.bool_)
    capacity = xs.shape[0]
    through = np.empty(capacity)
    checked = np.empty(capacity, dtype=np.int64)
    n, n_goal, best_approx = ist[0], ist[1], ist[2]
    upos = ist[5]
    best_dist, best_cost = fst[0], fst[1]
    ran = 0
    code = DONE
    while ran < ist[6]:
        if n >= capacity - 1:
            code = FULL
            break
        if upos + 3 > u.shape[0]:
            code = RANDOM
            break
        ran += 1
        ist[3] += 1
        goal_sample = False
        if goal_p > 0.0:
            goal_sample = u[upos] < goal_p
            upos += 1
        if goal_sample:
            ist[4] += 1
            i_near = best_approx
            if goal_failed[i_near]:
                continue
            rx, ry = g0, g1
        else:
            rx = lo0 + u[upos] * w0
            ry = lo1 + u[upos + 1] * w1
            upos += 2
            i_near, dmin = 0, math.inf
            for i in range(n):
                d = np.hypot(xs[i] - rx, ys[i] - ry)
                if d < dmin:
                    dmin, i_near = d, i
        # steering, eqs. (6)-(8)
        a0, a1 = xs[i_near], ys[i_near]
        dx, dy = rx - a0, ry - a1
        dist = np.hypot(dx, dy)
        repelled = False
        if dist == 0.0:
            step = 0.0
            x0, x1 = a0, a1
        elif goal_sample and dist <= rho:
            x0, x1, step = rx, ry, dist
        else:
            f = k_att * (rho if rho < dist else dist) / dist  # eq. (7)
            fx, fy = f * dx, f * dy
            if field and clr_lb[i_near] <= R:
                d = clr[i_near]
                if d != d:  # not asked yet
                    d, ux, uy, known = _clearance(a0, a1, R, fgeo)
                    clr_lb[i_near] = d
                    if known:
                        clr[i_near] = d
                        awx[i_near], awy[i_near] = ux, uy
                if d <= R:
                    if d < d_min:
                        d = d_min
                    mag = rho_k_rep * (1.0 / d - inv_R) / d ** 3.0  # eq. (8), pushing away
                    qx, qy = mag * awx[i_near], mag * awy[i_near]
                    if sideways:
                        back = qx * fx + qy * fy
                        aa = fx * fx + fy * fy
                        if back < 0.0 and aa > 0.0:
                            qx, qy = qx - (back / aa) * fx, qy - (back / aa) * fy
                    if capped:
                        nrep = math.sqrt(qx * qx + qy * qy)
                        if nrep > cap:
                            qx, qy = qx * (cap / nrep), qy * (cap / nrep)
                    fx, fy = fx + qx, fy + qy
                    repelled = True
            x0, x1, step = _plane_step(a0, a1, fx, fy, rho, lo0, hi0, lo1, hi1)
        if step <= 1e-12:
            if goal_sample:
                goal_failed[i_near] = True
            continue
        have_d = False
        if repelled:
            closest = math.inf
            for i in range(n):
                dnew[i] = np.hypot(xs[i] - x0, ys[i] - x1)
                closest = min(closest, dnew[i])
            if closest < min_sep:
                if goal_sample:
                    goal_failed[i_near] = True  # more nodes only bring a neighbour closer
                continue
            have_d = True
        if _motion(a0, a1, x0, x1, mgeo, near_p, near_c) <= 0:
            if goal_sample:
                goal_failed[i_near] = True
            continue
        if not have_d:
            for i in range(n):
                dnew[i] = np.hypot(xs[i] - x0, ys[i] - x1)

        # near neighbours (RRT*'s k-nearest or shrinking-ball rule), in index order
        card = n + 1
        m = 0
        if knearest:
            k = min(n, int(math.ceil(k_rrt * math.log(card))))
            for i in range(n):
                if dnew[i] < rho:
                    near_buf[m] = i
                    m += 1
            if m > k:
                order = np.argsort(dnew[near_buf[:m]], kind="mergesort")[:k]
                chosen = np.sort(near_buf[:m][order])
                m = k
                near_buf[:m] = chosen
        else:
            r = min(rho, r_rrt * (math.log(card) / card) ** (1.0 / 2.0))
            for i in range(n):
                if dnew[i] <= r:
                    near_buf[m] = i
                    m += 1
        i_new = n
        simple = m == 0 or (m == 1 and near_buf[0] == i_near)
        if simple:
            e = dnew[i_near]
            par, c_new = i_near, cost[i_near] + e
            lb = clr_lb[i_near] - lip * e if lipschitz else -math.inf
        else:
            has = False
            for q in range(m):
                if near_buf[q] == i_near:
                    has = True
            if not has:
                near_buf[m] = i_near
                m += 1
            for q in range(m):
                through[q] = cost[near_buf[q]] + dnew[near_buf[q]]
                checked[q] = -1
            ppos = -1
            for q in np.argsort(through[:m], kind="mergesort"):
                j = near_buf[q]
                ok = True if j == i_near else _motion(xs[j], ys[j], x0, x1, mgeo, near_p, near_c) > 0
                checked[q] = 1 if ok else 0
                if ok:
                    ppos = q
                    break
            par, c_new = near_buf[ppos], through[ppos]
            lb = -math.inf
            if lipschitz:
                for q in range(m):
                    lb = max(lb, clr_lb[near_buf[q]] - lip * dnew[near_buf[q]])
        # add the node
        xs[i_new], ys[i_new] = x0, x1
        parent[i_new], cost[i_new] = par, c_new
        clr[i_new], clr_lb[i_new], awx[i_new], awy[i_new] = math.nan, lb, 1.0, 0.0
        first_child[i_new], goal_failed[i_new] = -1, False
        next_sib[i_new] = first_child[par]
        first_child[par] = i_new
        n += 1
        if not simple:
            # rewire: route neighbours through the new node when cheaper; shift their subtrees' costs
            for q in range(m):
                j = near_buf[q]
                if j == par:
                    continue
                c_via = c_new + dnew[j]
                if c_via < cost[j] - 1e-12:
                    ok = checked[q] > 0 if checked[q] >= 0 else _motion(x0, x1, xs[j], ys[j], mgeo, near_p,
                                                                        near_c) > 0
                    if ok:
                        old = parent[j]
                        if first_child[old] == j:
                            first_child[old] = next_sib[j]
                        else:
                            c = first_child[old]
                            while next_sib[c] != j:
                                c = next_sib[c]
                            next_sib[c] = next_sib[j]
                        next_sib[j] = first_child[i_new]
                        first_child[i_new] = j
                        parent[j] = i_new
                        delta = c_via - cost[j]
                        top = 0
                        stack[0] = j
                        top = 1
                        while top > 0:
                            top -= 1
                            s_ = stack[top]
                            cost[s_] += delta
                            c = first_child[s_]
                            while c >= 0:
                                stack[top] = c
                                top += 1
                                c = next_sib[c]
        dg = np.hypot(x0 - g0, x1 - g1)
        if dg <= gthr:
            goal_list[n_goal] = i_new
            n_goal += 1
        if dg < best_dist:
            best_dist, best_approx = dg, i_new
        if n_goal > 0:
            c = math.inf
            for q in range(n_goal):
                c = min(c, cost[goal_list[q]])
            first = ist[7] == 0
            if first:
                ist[7] = 1
            if c < best_cost:
                best_cost = c
                if c < threshold:
                    code = STOP
                    break
            if first:
                code = FIRST
                break
    ist[0], ist[1], ist[2], ist[5] = n, n_goal, best_approx, upos
    fst[0], fst[1] = best_dist, best_cost
    return code


_KERNELS: list = []


def kernels():
    """The compiled ``(grow, motion_verdict, clearance)`` (numba is imported here, at the first planar
    solve: importing the planner does not load it)."""
    if not _KERNELS:
        from numba import njit

        global _near_segment, _inside, _distance, _states_verdict, _motion, _clearance, _plane_step, _unpack
        jit = njit(cache=True, nogil=True, error_model="numpy")   # callees first: numba reads the globals
        _plane_step, _unpack = jit(plane_step), jit(_unpack)
        _near_segment, _inside, _distance = jit(_near_segment), jit(_inside), jit(_distance)
        _states_verdict, _motion, _clearance = jit(_states_verdict), jit(_motion), jit(_clearance)
        _KERNELS.extend((jit(grow), jit(_motion_one), jit(_clearance_one)))
    return _KERNELS[0], _KERNELS[1], _KERNELS[2]


def warm_up() -> None:
    """Compile the kernels now (or load them from numba's disk cache), so that no timed solve pays for it:
    the first planar solve of a process otherwise does (about a second from the cache)."""
    grow, motion, clearance = kernels()
    flat = PlanarObstacles.from_polygons([[[1.0, 1.0], [2.0, 1.0], [2.0, 2.0]]], [[3.0, 3.0, 0.5]],
                                         [[0.0, 4.0], [0.0, 4.0]], radius=0.1).packed
    motion(0.5, 0.5, 3.5, 0.5, flat)
    clearance(0.5, 0.5, 1.0, flat)
    cap = 4
    f, i = (lambda: np.zeros(cap)), (lambda: np.zeros(cap, dtype=np.int64))
    ist = np.array([1, 0, 0, 0, 0, 0, 0, 0], dtype=np.int64)  # one node, a block of no iterations
    grow(f(), f(), i(), f(), f(), f(), f(), f(), i(), i(), i(), np.zeros(cap, dtype=np.bool_), i(), i(), f(),
         ist, np.zeros(2), np.zeros(8), np.zeros(26), flat, flat)
