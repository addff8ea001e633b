"""Convex free regions along a centre path, and the formation's affine transform that fits one.

A region is a convex polygon given by half-planes ``N x <= h`` (``N (m, 2)`` unit normals, ``h (m,)``
offsets [m]). :func:`segment_region` grows one around a segment the way a safe flight corridor
does (Liu et al. 2017): the obstacles are convex, so for the obstacle nearest the segment the line
through its nearest point, perpendicular to the nearest-pair vector, separates the whole obstacle
from the segment; that half-plane is kept, every obstacle it cuts away entirely is dropped, and the
next nearest is taken until none is left. A square box around the segment and the map bounds close
the region.

:func:`fit_formation` solves, for a fixed heading, the small QP placing robot ``i`` at
``R(theta) diag(s_x, s_y) r_i + b`` with every robot's disc inside the region by a margin ``m``
(linear in ``s_x, s_y, b, m``), the scales inside the scale range and far enough apart for the
robots' spacing, the margin as large as the target allows (a large linear weight) and then the
scales as close to the nominal as possible (a quadratic term).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import clarabel
from scipy import sparse

from formplan.geometry.world import World

#: Weight of the margin against the scales' squared deviation in :func:`fit_formation` [1/m].
MARGIN_WEIGHT = 100.0


@dataclass(frozen=True)
class Region:
    """A convex region ``{x : normals @ x <= offsets}``.

    Attributes
    ----------
    normals:
        ``(m, 2)`` unit outward normals.
    offsets:
        ``(m,)`` offsets [m].
    obstacles:
        Index (in ``world.obstacles``) of the obstacle each half-plane separates, -1 for the box and
        the map's bounds; ``(m,)``.
    """

    normals: np.ndarray
    offsets: np.ndarray
    obstacles: np.ndarray

    def contains(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """``(k,)`` True where the points ``(k, 2)`` lie inside by at least ``margin`` [m]."""
        p = np.atleast_2d(np.asarray(points, float))
        return np.all(p @ self.normals.T <= self.offsets - margin + 1e-12, axis=1)

    def depth(self, points: np.ndarray) -> np.ndarray:
        """``(k,)`` distance [m] of each point ``(k, 2)`` inside the nearest half-plane's boundary
        (negative outside)."""
        p = np.atleast_2d(np.asarray(points, float))
        return np.min(self.offsets - p @ self.normals.T, axis=1)

    def __and__(self, other: Region) -> Region:
        return Region(np.vstack([self.normals, other.normals]), np.r_[self.offsets, other.offsets],
                      np.r_[self.obstacles, other.obstacles])


class ConvexObstacles:
    """The world's obstacles packed for segment queries (polygons padded to one vertex count).

    Parameters
    ----------
    world:
        The obstacles (boxes and polygons as convex vertex lists, circles as discs).
    """

    def __init__(self, world: World) -> None:
        self.world = world
        polys = [(i, o.vertices) for i, o in enumerate(world.obstacles) if o.kind != "circle"]
        circs = [(i, o.center, o.radius) for i, o in enumerate(world.obstacles) if o.kind == "circle"]
        m = max([len(v) for _, v in polys], default=3)
        self.poly_ids = np.array([i for i, _ in polys], np.int64)
        # pad by repeating the last vertex: a zero-length edge changes no distance
        padded = [np.vstack([v, np.repeat(v[-1:], m - len(v), axis=0)]) for _, v in polys]
        self.poly = np.array(padded).reshape(-1, m, 2)
        self.circ_ids = np.array([i for i, _, _ in circs], np.int64)
        self.circ = np.array([[*c, r] for _, c, r in circs], float).reshape(-1, 3)
        # bounding boxes (lo (2,), hi (2,)) per obstacle: a segment farther than a query's range from
        # a box is farther from the obstacle in it
        self._poly_lo, self._poly_hi = self.poly.min(axis=1), self.poly.max(axis=1)
        self._circ_lo, self._circ_hi = self.circ[:, :2] - self.circ[:, 2:], self.circ[:, :2] + self.circ[:, 2:]

    @staticmethod
    def _near_boxes(lo: np.ndarray, hi: np.ndarray, a: np.ndarray, b: np.ndarray, within: float) -> np.ndarray:
        """Indices of the boxes ``[lo, hi]`` within ``within`` [m] of the segment's own box."""
        if not math.isfinite(within):
            return np.arange(len(lo))
        gap = np.maximum(np.maximum(lo - np.maximum(a, b), np.minimum(a, b) - hi), 0.0)   # (k, 2)
        return np.flatnonzero(np.einsum("ki,ki->k", gap, gap) <= within * within)

    def nearest_to_segment(self, a: np.ndarray, b: np.ndarray, within: float = math.inf
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Nearest pair between the segment ``a -> b`` and every obstacle (every one whose bounding box
        lies within ``within`` [m] of the segment's: the others are farther than that).

        Returns
        -------
        ids:
            ``(k,)`` obstacle indices (polygons first, then circles).
        distance:
            ``(k,)`` distance [m]; 0 when the segment touches or crosses the obstacle.
        on_segment, on_obstacle:
            ``(k, 2)`` the nearest points [m].
        """
        a, b = np.asarray(a, float), np.asarray(b, float)
        ids, dist, ps, po = [], [], [], []
        sel_p = self._near_boxes(self._poly_lo, self._poly_hi, a, b, within)
        sel_c = self._near_boxes(self._circ_lo, self._circ_hi, a, b, within)
        if len(sel_p):
            v = self.poly[sel_p]                                      # (P, M, 2)
            e = np.roll(v, -1, axis=1) - v
            # polygon vertices to the segment
            ab = b - a
            L2 = max(float(ab @ ab), 1e-300)
            t = np.clip(((v - a) @ ab) / L2, 0.0, 1.0)                # (P, M)
            q = a + t[..., None] * ab
            d_v = np.linalg.norm(v - q, axis=-1)
            # segment ends to the polygon edges
            ee = np.maximum(np.sum(e * e, axis=-1), 1e-300)
            best_d = d_v.min(axis=1)
            k = d_v.argmin(axis=1)
            rows = np.arange(len(v))
            best_s, best_o = q[rows, k], v[rows, k]
            for end in (a, b):
                u = np.clip(np.sum((end - v) * e, axis=-1) / ee, 0.0, 1.0)
                w = v + u[..., None] * e                              # (P, M, 2)
                d = np.linalg.norm(end - w, axis=-1)
                j = d.argmin(axis=1)
                dj = d[rows, j]
                take = dj < best_d
                best_d = np.where(take, dj, best_d)
                best_s = np.where(take[:, None], end, best_s)
                best_o = np.where(take[:, None], w[rows, j], best_o)
            # crossing: an edge crosses the segment, or the segment lies inside
            def cross(p, q_):
                return p[..., 0] * q_[..., 1] - p[..., 1] * q_[..., 0]
            s1 = cross(ab, v - a)
            s2 = cross(ab, v + e - a)
            s3 = cross(e, a - v)
            s4 = cross(e, b - v)
            hit = np.any((s1 * s2 <= 0) & (s3 * s4 <= 0) & (ee > 1e-18), axis=1)
            nrm = np.stack([e[..., 1], -e[..., 0]], axis=-1)          # outward for counter-clockwise
            inside = np.all(np.sum((a - v) * nrm, axis=-1) <= 0, axis=1)
            best_d = np.where(hit | inside, 0.0, best_d)
            ids.append(self.poly_ids[sel_p])
            dist.append(best_d)
            ps.append(best_s)
            po.append(best_o)
        if len(sel_c):
            c, r = self.circ[sel_c, :2], self.circ[sel_c, 2]
            ab = b - a
            L2 = max(float(ab @ ab), 1e-300)
            t = np.clip(((c - a) @ ab) / L2, 0.0, 1.0)
            q = a + t[:, None] * ab
            vec = c - q
            n = np.linalg.norm(vec, axis=1)
            u = np.where(n[:, None] > 1e-12, vec / np.maximum(n, 1e-300)[:, None], 0.0)
            ids.append(self.circ_ids[sel_c])
            dist.append(np.maximum(n - r, 0.0))
            ps.append(q)
            po.append(c - u * r[:, None])
        if not ids:
            z = np.zeros((0, 2))
            return np.zeros(0, np.int64), np.zeros(0), z, z
        return np.concatenate(ids), np.concatenate(dist), np.vstack(ps), np.vstack(po)

    def beyond(self, ids: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
        """``(k,)`` True for the obstacles ``ids`` lying entirely in ``normal @ x >= offset``."""
        out = np.zeros(len(ids), bool)
        obs = self.world.obstacles
        for k, i in enumerate(ids):
            o = obs[int(i)]
            if o.kind == "circle":
                out[k] = float(normal @ o.center) - o.radius >= offset - 1e-12
            else:
                out[k] = bool(np.all(o.vertices @ normal >= offset - 1e-12))
        return out


def box_halfplanes(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The four half-planes of the axis-aligned box ``[lo, hi]``: ``(4, 2)`` normals, ``(4,)`` offsets."""
    n = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    return n, np.array([hi[0], -lo[0], hi[1], -lo[1]], float)


def segment_region(obstacles: ConvexObstacles, a: np.ndarray, b: np.ndarray, half_size: float,
                   bounds: np.ndarray) -> Region:
    """A convex obstacle-free region containing the segment ``a -> b`` (module docstring).

    Obstacles the segment touches are left out (the formation's centre may sit inside an obstacle
    the formation surrounds); the footprint checker judges those poses.

    Parameters
    ----------
    obstacles:
        The world's packed obstacles.
    a, b:
        ``(2,)`` segment ends [m].
    half_size:
        The region lies within this distance [m] of the segment's bounding box.
    bounds:
        ``(2, 2)`` map bounds ``[[xmin, xmax], [ymin, ymax]]`` [m].
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    lo = np.maximum(np.minimum(a, b) - half_size, bounds[:, 0])
    hi = np.minimum(np.maximum(a, b) + half_size, bounds[:, 1])
    N, h = box_halfplanes(lo, hi)
    normals, offsets, owners = list(N), list(h), [-1] * 4
    reach = half_size * math.sqrt(2.0) + 1e-9   # the farthest an obstacle that can shape the region is
    ids, dist, ps, po = obstacles.nearest_to_segment(a, b, within=reach)
    keep = (dist > 1e-9) & (dist < reach)
    ids, dist, ps, po = ids[keep], dist[keep], ps[keep], po[keep]
    order = np.argsort(dist, kind="stable")
    ids, dist, ps, po = ids[order], dist[order], ps[order], po[order]
    alive = np.ones(len(ids), bool)
    for k in range(len(ids)):
        if not alive[k]:
            continue
        n = (po[k] - ps[k]) / dist[k]
        off = float(n @ po[k])
        normals.append(n)
        offsets.append(off)
        owners.append(int(ids[k]))
        rest = np.flatnonzero(alive)
        alive[rest[obstacles.beyond(ids[rest], n, off)]] = False
        alive[k] = False
    return Region(np.array(normals), np.array(offsets), np.array(owners, np.int64))


@dataclass(frozen=True)
class Fit:
    """The affine transform :func:`fit_formation` found.

    Attributes
    ----------
    ok:
        The solver reported an optimal solution.
    position:
        ``(2,)`` formation centre ``b`` [m].
    heading:
        The fixed heading [rad].
    scale:
        ``(2,)`` ``(s_x, s_y)`` (equal when isotropic) [-].
    margin:
        Smallest distance [m] from a robot's disc to the region's boundary (negative: outside).
    objective:
        The QP's objective value.
    """

    ok: bool
    position: np.ndarray
    heading: float
    scale: np.ndarray
    margin: float
    objective: float

    def pose(self, anisotropic: bool) -> np.ndarray:
        """``[x, y, heading, s_x(, s_y)]``."""
        v = [*self.position, self.heading, self.scale[0]]
        if anisotropic:
            v.append(self.scale[1])
        return np.array(v, float)


def objective_floor(nominal: float, centre: np.ndarray, target_margin: float, centre_weight: float = 1e-3) -> float:
    """The least objective :func:`fit_formation` can report for these arguments, at any heading and in any
    region: its value at the unconstrained optimum (nominal scales, the centre where asked, the whole
    target margin), constants dropped as the solver drops them."""
    c = np.asarray(centre, float)
    return -2.0 * nominal * nominal - centre_weight * float(c @ c) - MARGIN_WEIGHT * float(target_margin)


@functools.lru_cache(maxsize=8)
def _objective_matrix(cw: float) -> sparse.csc_matrix:
    """The upper triangle of :func:`fit_formation`'s ``P`` (``(s_x - s0)^2 + (s_y - s0)^2 + (s_x - s_y)^2
    + cw |b|^2``, doubled), built once per centre weight."""
    return sparse.csc_matrix(np.triu(np.diag([4.0, 4.0, 2 * cw, 2 * cw, 0.0]) + np.diag([-2.0, 0, 0, 0], 1)))


def fit_formation(region: Region, r: np.ndarray, radius: float, heading: float, centre: np.ndarray,
                  scale_range: tuple[float, float], nominal: float, target_margin: float,
                  min_separation: float, anisotropic: bool = False, centre_weight: float = 1e-3,
                  max_shift: float | None = None) -> Fit:
    """The QP of the module docstring for one heading (solved with Clarabel).

    Minimises ``-W m + (s_x - s0)^2 + (s_y - s0)^2 + (s_x - s_y)^2 + c |b - centre|^2`` over
    ``(s_x, s_y, b, m)`` subject to ``n_j . (R diag(s_x, s_y) r_i + b) + radius + m <= h_j`` for every
    robot ``i`` and half-plane ``j``, ``m <= target_margin``, the scale range, and the spacing
    ``s_x |dx| cos a + s_y |dy| sin a >= min_separation`` for every robot pair (``(cos a, sin a)`` the
    pair's nominal direction of ``(|dx|, |dy|)``: a linear lower bound of the pair's distance).
    Isotropic: ``s_x = s_y``.

    Parameters
    ----------
    region:
        The convex region.
    r:
        ``(n, 2)`` nominal shape centred on its centroid [m].
    radius:
        Robot radius [m].
    heading:
        The formation's heading [rad] (fixed).
    centre:
        ``(2,)`` where the centre should stay near [m].
    scale_range:
        ``(low, high)`` allowed scales.
    nominal:
        The scale ``s0`` to stay close to.
    target_margin:
        The margin [m] sought; more is not rewarded.
    min_separation:
        Smallest centre distance [m] between two robots (``2 radius + robot_margin``).
    anisotropic:
        Let ``s_x`` and ``s_y`` differ.
    centre_weight:
        ``c`` [1/m²].
    max_shift:
        Bound [m] on each coordinate of ``b - centre`` (``None``: none).
    """
    r = np.asarray(r, float)
    N, h = region.normals, region.offsets
    c, s = math.cos(heading), math.sin(heading)
    u, v = np.array([c, s]), np.array([-s, c])
    nu, nv = N @ u, N @ v                                             # (m,)
    # rows: every (half-plane j, robot i): coefficients of (sx, sy, bx, by, m)
    ax = (nu[:, None] * r[None, :, 0]).ravel()
    ay = (nv[:, None] * r[None, :, 1]).ravel()
    bxy = np.repeat(N, len(r), axis=0)
    ub = np.repeat(h, len(r)) - radius
    rows = [np.c_[ax, ay, bxy, np.ones(len(ax))]]
    lows = [np.full(len(ax), -np.inf)]
    ups = [ub]
    lo_s, hi_s = float(scale_range[0]), float(scale_range[1])
    i, j = np.triu_indices(len(r), 1)
    dx, dy = np.abs(r[i, 0] - r[j, 0]), np.abs(r[i, 1] - r[j, 1])
    nrm = np.hypot(dx, dy)
    tight = nrm * lo_s < min_separation
    if anisotropic:
        ca, sa = dx[tight] / nrm[tight], dy[tight] / nrm[tight]
        rows.append(np.c_[dx[tight] * ca, dy[tight] * sa, np.zeros((tight.sum(), 3))])
        lows.append(np.full(int(tight.sum()), float(min_separation)))
        ups.append(np.full(int(tight.sum()), np.inf))
    else:
        lo_s = max(lo_s, float(min_separation / nrm.min()) if len(nrm) else lo_s)
        rows.append(np.array([[1.0, -1.0, 0, 0, 0]]))                 # s_x = s_y
        lows.append(np.zeros(1))
        ups.append(np.zeros(1))
    cx = np.asarray(centre, float)
    cw = float(centre_weight)
    # the unconstrained optimum: nominal scales, the centre where asked, the whole target margin. When it
    # is feasible it is the QP's unique minimiser (every other term is a square, zero there), so no solver
    # is needed: the common case in open space
    s0 = float(nominal)
    if lo_s <= s0 <= hi_s and (not anisotropic or bool(np.all(nrm[tight] * s0 >= min_separation))):
        margin = float(np.min(region.depth((r * s0) @ np.array([u, v]) + cx))) - radius
        if margin >= target_margin:
            return Fit(True, cx.copy(), float(heading), np.array([s0, s0]), margin,
                       objective_floor(s0, cx, target_margin, cw))
    bl = np.array([lo_s, lo_s, -np.inf, -np.inf, -np.inf])
    bu = np.array([hi_s, hi_s, np.inf, np.inf, float(target_margin)])
    if max_shift is not None:
        bl[2:4] = np.asarray(centre, float) - max_shift
        bu[2:4] = np.asarray(centre, float) + max_shift
    rows.append(np.eye(5))
    lows.append(bl)
    ups.append(bu)
    lo_c, up_c = np.concatenate(lows), np.concatenate(ups)
    q = np.array([-2.0 * nominal, -2.0 * nominal, -2 * cw * cx[0], -2 * cw * cx[1], -MARGIN_WEIGHT])
    # Clarabel's form: A x + s = b, s in cones; two-sided rows split, equal ends are equalities
    Ad = np.vstack(rows)
    eq = np.isfinite(lo_c) & np.isfinite(up_c) & (np.abs(up_c - lo_c) < 1e-15)
    hi_rows = np.isfinite(up_c) & ~eq
    lo_rows = np.isfinite(lo_c) & ~eq
    Ac = sparse.csc_matrix(np.vstack([Ad[eq], Ad[hi_rows], -Ad[lo_rows]]))
    bc = np.r_[up_c[eq], up_c[hi_rows], -lo_c[lo_rows]]
    cones = [clarabel.ZeroConeT(int(eq.sum())), clarabel.NonnegativeConeT(int(hi_rows.sum() + lo_rows.sum()))]
    opts = clarabel.DefaultSettings()
    opts.verbose = False
    sol = clarabel.DefaultSolver(_objective_matrix(cw), q, Ac, bc, cones, opts).solve()
    ok = str(sol.status) == "Solved" and np.all(np.isfinite(sol.x))
    if not ok:
        return Fit(False, cx.copy(), float(heading), np.array([lo_s, lo_s]), -np.inf, np.inf)
    x = np.asarray(sol.x)
    sx, sy = float(x[0]), float(x[1])
    if not anisotropic:
        sx = sy = 0.5 * (sx + sy)
    sx, sy = min(max(sx, lo_s), hi_s), min(max(sy, lo_s), hi_s)
    b = x[2:4]
    p = (r * [sx, sy]) @ np.array([u, v]) + b
    margin = float(np.min(region.depth(p))) - radius
    return Fit(True, b.copy(), float(heading), np.array([sx, sy]), margin, float(sol.obj_val))
