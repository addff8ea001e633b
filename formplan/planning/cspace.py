"""The formation centre's free space on a grid: where the formation, at its smallest footprint, fits.

A formation pose places robot ``i`` at ``R(theta) diag(s_x, s_y) r_i + b``. Planning the centre
``b`` in the plane first needs a test of a centre alone: *some* heading lets the formation stand
there at its smallest allowed size. :class:`CentreMap` answers it for every cell of a grid at once:

1. ``D``: the exact signed distance from every cell centre to the nearest obstacle or the map's
   edge, computed obstacle by obstacle over the cells near it (exact up to the band ``band``, the
   band's value beyond: a lower bound there, which is all the tests below need);
2. for each footprint ``f`` (a heading and the smallest scales) the formation's clearance with its
   centre at each cell: ``c_f(x) = min_i D(x + A_f r_i) - radius``, with ``D`` interpolated
   bilinearly at the robots' offsets (one shifted, weighted copy of the grid per robot: an
   erosion of the free space by the footprint);
3. ``clearance = max_f c_f``: the best clearance a centre allows at the smallest footprint,
   ``footprint`` the ``f`` that attains it.

``clearance > 0`` is the centre's validity for the centre planner; the clearance itself is its
cost's clearance term. Connected components of that set tell whether a goal is reachable at all
(:meth:`CentreMap.reachability`): if no chain of cells joins start and goal even at the smallest
footprint, no pose path does.

The map is a guide, not the verdict: every pose the corridor planner produces is checked with the
exact footprint checker.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from formplan.geometry.world import World

#: Most grid cells a centre map uses when its resolution is chosen automatically.
AUTO_MAX_CELLS = 250_000


@dataclass(frozen=True)
class Footprint:
    """One footprint of the centre map: a heading and the scales ``(s_x, s_y)``.

    Attributes
    ----------
    heading:
        Heading [rad].
    scale, scale_y:
        Scales along the shape's own x and y axes [-] (equal when isotropic).
    """

    heading: float
    scale: float
    scale_y: float

    def pose(self, xy, anisotropic: bool) -> np.ndarray:
        """The pose ``[x, y, heading, scale(, scale_y)]`` of this footprint centred at ``xy``.

        Parameters
        ----------
        xy:
            ``(2,)`` centre [m].
        anisotropic:
            Return the 5-vector with ``scale_y``.
        """
        v = [float(xy[0]), float(xy[1]), self.heading, self.scale]
        if anisotropic:
            v.append(self.scale_y)
        return np.array(v)


def separation_scale(r: np.ndarray, radius: float, margin: float) -> float:
    """Smallest isotropic scale at which no two robots are closer than ``2 radius + margin``.

    Parameters
    ----------
    r:
        ``(n, 2)`` nominal shape [m].
    radius:
        Robot radius [m].
    margin:
        Gap kept between two robots beyond touching [m].
    """
    d = np.linalg.norm(r[:, None, :] - r[None, :, :], axis=-1)
    d[np.diag_indices(len(r))] = np.inf
    return float((2.0 * radius + margin) / np.min(d))


def smallest_footprints(r: np.ndarray, radius: float, margin: float, scale_range: tuple[float, float],
                        anisotropic: bool) -> list[tuple[float, float]]:
    """The smallest allowed ``(s_x, s_y)`` pairs: robots no closer than ``2 radius + margin``.

    Isotropic: one pair, ``s = max(low, separation scale)``. Anisotropic: that pair plus the most
    compressed ones, ``s_y`` at the low end of the range with the smallest ``s_x`` keeping every
    pair apart, and the same with the axes exchanged (when they differ from the first).

    Parameters
    ----------
    r:
        ``(n, 2)`` nominal shape [m].
    radius, margin:
        Robot radius and the gap kept between robots [m].
    scale_range:
        ``(low, high)`` allowed scales.
    anisotropic:
        Whether ``s_x`` and ``s_y`` may differ.
    """
    lo, hi = float(scale_range[0]), float(scale_range[1])
    need = 2.0 * radius + margin
    s_iso = max(lo, separation_scale(r, radius, margin)) * (1.0 + 1e-9)
    out = [(s_iso, s_iso)]
    if not anisotropic:
        return out
    i, j = np.triu_indices(len(r), 1)
    dx, dy = np.abs(r[i, 0] - r[j, 0]), np.abs(r[i, 1] - r[j, 1])

    def other(fixed: float, a: np.ndarray, b: np.ndarray) -> float | None:
        # smallest t with (fixed a)^2 + (t b)^2 >= need^2 for every pair
        rest = need ** 2 - (fixed * a) ** 2
        if np.any((rest > 0) & (b <= 1e-12)):
            return None
        t = np.sqrt(np.maximum(rest, 0.0)) / np.maximum(b, 1e-12)
        v = max(lo, float(np.max(np.where(rest > 0, t, 0.0)))) * (1.0 + 1e-9)
        return v if v <= hi else None

    sx = other(lo, dy, dx)           # s_y = lo, smallest s_x
    if sx is not None and abs(sx - s_iso) > 1e-6:
        out.append((sx, lo))
    sy = other(lo, dx, dy)           # s_x = lo, smallest s_y
    if sy is not None and abs(sy - s_iso) > 1e-6:
        out.append((lo, sy))
    return out


def heading_set(heading_range: tuple[float, float], step: float, extra=()) -> np.ndarray:
    """Headings [rad] covering ``heading_range`` at most ``step`` apart, plus ``extra`` ones inside it.

    Parameters
    ----------
    heading_range:
        ``(low, high)`` [rad]; a range of ``2 pi`` or more is the whole circle.
    step:
        Largest gap between two headings [rad].
    extra:
        Further headings to include (wrapped; kept when inside the range).
    """
    lo, hi = float(heading_range[0]), float(heading_range[1])
    if hi - lo >= 2 * math.pi - 1e-9:
        n = int(math.ceil(2 * math.pi / step))
        base = -math.pi + 2 * math.pi * np.arange(n) / n
    else:
        n = int(math.ceil((hi - lo) / step)) + 1
        base = np.linspace(lo, hi, n)
    e = (np.asarray(list(extra), float) + np.pi) % (2 * np.pi) - np.pi
    if hi - lo < 2 * math.pi - 1e-9:
        e = e[(e >= lo - 1e-12) & (e <= hi + 1e-12)]
    allh = np.concatenate([base, e])
    # drop near-duplicates (extra headings on the grid)
    order = np.argsort(allh, kind="stable")
    keep = [order[0]]
    for k in order[1:]:
        if abs(allh[k] - allh[keep[-1]]) > 1e-6:
            keep.append(k)
    return allh[np.sort(keep)]


def distance_grid(world: World, xs: np.ndarray, ys: np.ndarray, cap: float) -> np.ndarray:
    """``(ny, nx)`` signed distance [m] from the grid points ``(xs[j], ys[i])`` to the nearest obstacle
    or the map's edge, exact where below ``cap`` and ``cap`` elsewhere (float32).

    Each obstacle is evaluated only over the cells within ``cap`` of its bounding box, so the cost
    is the area near obstacles, not the map's area times the number of obstacles (compiled:
    :func:`formplan.planning._erode.distance_cells`).

    Parameters
    ----------
    world:
        The obstacles and map bounds.
    xs, ys:
        ``(nx,)`` and ``(ny,)`` grid coordinates [m], increasing and evenly spaced.
    cap:
        Distances at or beyond this [m] are reported as ``cap``.
    """
    from formplan.planning._erode import distance_cells  # numba: loaded with the first map

    D = np.full((len(ys), len(xs)), cap, dtype=np.float64)
    polys = [o.vertices for o in world.obstacles if o.kind != "circle"]
    m = max((len(v) for v in polys), default=1)
    verts, counts = np.zeros((len(polys), m, 2)), np.array([len(v) for v in polys], np.int64)
    for k, v in enumerate(polys):
        verts[k, :len(v)] = v
    circ = np.array([[*o.center, o.radius] for o in world.obstacles if o.kind == "circle"], float).reshape(-1, 3)
    distance_cells(np.asarray(xs, float), np.asarray(ys, float), float(cap), verts, counts, circ, D)
    (bx0, bx1), (by0, by1) = world.bounds
    edge = np.minimum(np.minimum(xs[None, :] - bx0, bx1 - xs[None, :]),
                      np.minimum(ys[:, None] - by0, by1 - ys[:, None]))
    np.minimum(D, edge, out=D)
    return D.astype(np.float32)


@dataclass(frozen=True)
class Reachability:
    """Whether a goal can be reached from a start through the centre map's free cells.

    Attributes
    ----------
    reachable:
        Start and goal lie in one connected set of free cells.
    start_cell, goal_cell:
        ``(row, col)`` of the free cell used for each, or ``None`` when no free cell is near it.
    start_component, goal_component:
        Labels of their components (0: none).
    goal_area:
        Area [m²] of the goal's component.
    goal_extent:
        ``[[xmin, xmax], [ymin, ymax]]`` of the goal's component [m].
    boundary_obstacles:
        Indices of the obstacles that bound the goal's component (most cells first); -1 stands for
        the map's edge. Found only when the goal is unreachable (empty otherwise).
    """

    reachable: bool
    start_cell: tuple[int, int] | None
    goal_cell: tuple[int, int] | None
    start_component: int
    goal_component: int
    goal_area: float
    goal_extent: np.ndarray
    boundary_obstacles: tuple[int, ...]


class CentreMap:
    """Where the formation's centre can stand at its smallest footprint, on a grid (module docstring).

    Parameters
    ----------
    world:
        The obstacles and map bounds.
    r:
        ``(n, 2)`` nominal shape centred on its centroid [m].
    radius:
        Robot radius [m].
    footprints:
        The footprints tried at every cell (:class:`Footprint`).
    resolution:
        Cell size [m]; ``None`` chooses it so the map has at most :data:`AUTO_MAX_CELLS` cells
        (between 0.1 and 0.5 m).
    cap:
        Clearances at or above this [m] are not resolved (the map reports ``cap``); the band of the
        distance grid follows from it.
    windows:
        Further ``(footprints, centre (2,), half-size [m])`` evaluated only in a square window
        around ``centre`` (the start's and goal's own footprints).
    """

    #: ``(heading_step, resolution, cap)`` as asked of :func:`~formplan.planning.corridor.centre_map`
    #: (``None`` for a map built directly), so a caller can tell whether the map fits its settings.
    request: tuple[float, float | None, float | None] | None = None

    def __init__(self, world: World, r: np.ndarray, radius: float, footprints: list[Footprint],
                 resolution: float | None = None, cap: float = 1.0,
                 windows: list[tuple[list[Footprint], np.ndarray, float]] = ()) -> None:
        self.world = world
        self.r = np.asarray(r, float)
        self.radius = float(radius)
        self.footprints = list(footprints)
        (x0, x1), (y0, y1) = world.bounds
        area = (x1 - x0) * (y1 - y0)
        h = float(resolution) if resolution is not None else \
            float(np.clip(math.sqrt(area / AUTO_MAX_CELLS), 0.1, 0.5))
        self.h = h
        self.nx = max(2, int(math.ceil((x1 - x0) / h)))
        self.ny = max(2, int(math.ceil((y1 - y0) / h)))
        self.xs = x0 + (np.arange(self.nx) + 0.5) * h
        self.ys = y0 + (np.arange(self.ny) + 0.5) * h
        self.cap = float(cap)
        reach = float(np.max(np.linalg.norm(self.r, axis=1)))
        smax = max([max(f.scale, f.scale_y) for f in self.footprints] +
                   [max(f.scale, f.scale_y) for fs, _, _ in windows for f in fs] + [1e-9])
        self.reach = reach
        # a robot is at most reach * scale from the centre: beyond this band every footprint has cap
        self.band = reach * smax + self.radius + self.cap + 2 * h
        self.D = distance_grid(world, self.xs, self.ys, self.band)
        self._pad = int(math.ceil((reach * smax) / h)) + 2
        self._Dp = np.pad(self.D, self._pad, constant_values=-self.radius - 1.0)
        self.clearance, self.footprint = self._erode(self.footprints, 0, self.ny, 0, self.nx)
        for fs, centre, half in windows:
            j0, i0 = self.cell_index(np.asarray(centre, float) - half)
            j1, i1 = self.cell_index(np.asarray(centre, float) + half)
            i1, j1 = min(self.ny, i1 + 1), min(self.nx, j1 + 1)
            i0, j0 = max(0, i0), max(0, j0)
            if i1 <= i0 or j1 <= j0:
                continue
            base = len(self.footprints)
            self.footprints.extend(fs)
            c, f = self._erode(fs, i0, i1, j0, j1)
            sub = self.clearance[i0:i1, j0:j1]
            better = c > sub
            sub[better] = c[better]
            self.footprint[i0:i1, j0:j1][better] = f[better] + base

    # ------------------------------------------------------------------------------ construction
    def _erode(self, footprints: list[Footprint], i0: int, i1: int, j0: int, j1: int) -> tuple[np.ndarray, np.ndarray]:
        """Best clearance and footprint index over ``footprints`` for the cells ``[i0:i1, j0:j1]``.

        Only cells in the band where the answer is open are computed: a centre farther than
        ``reach * scale + radius + cap`` from every obstacle has ``cap`` whatever the footprint, and
        one deeper than ``radius - reach * scale`` puts every robot inside an obstacle.
        """
        ny, nx = i1 - i0, j1 - j0
        best = np.full((ny, nx), np.float32(self.cap))
        arg = np.zeros((ny, nx), np.int16)
        if not footprints:
            return best, arg
        reach_s = self.reach * max(max(f.scale, f.scale_y) for f in footprints)
        Dsub = self.D[i0:i1, j0:j1]
        blocked = Dsub < self.radius - reach_s - self.h
        best[blocked] = -np.float32(self.cap)
        rows, cols = np.nonzero(~blocked & (Dsub < reach_s + self.radius + self.cap + self.h))
        if len(rows) == 0:
            return best, arg
        Dp, pad, h = self._Dp, self._pad, self.h
        width = Dp.shape[1]
        flat = Dp.ravel()
        base = (rows + i0 + pad) * width + (cols + j0 + pad)
        out = np.full(len(rows), -np.inf, np.float32)
        which = np.zeros(len(rows), np.int16)
        # offsets of every robot of every footprint, in cells: (F, n, 2)
        heads = np.array([f.heading for f in footprints])
        sx = np.array([f.scale for f in footprints])
        sy = np.array([f.scale_y for f in footprints])
        c, s = np.cos(heads)[:, None], np.sin(heads)[:, None]
        ox = (c * sx[:, None] * self.r[None, :, 0] - s * sy[:, None] * self.r[None, :, 1]) / h
        oy = (s * sx[:, None] * self.r[None, :, 0] + c * sy[:, None] * self.r[None, :, 1]) / h
        jx, iy = np.floor(ox).astype(np.int64), np.floor(oy).astype(np.int64)
        fx, fy = (ox - jx).astype(np.float32), (oy - iy).astype(np.float32)
        shift = iy * width + jx                                             # (F, n)
        from formplan.planning._erode import erode_cells  # numba: loaded with the first map

        erode_cells(flat, base, np.ascontiguousarray(shift), np.ascontiguousarray(fx), np.ascontiguousarray(fy),
                    width, np.float32(self.radius), out, which)
        best[rows, cols] = np.minimum(out, np.float32(self.cap))
        arg[rows, cols] = which
        return best, arg

    # ------------------------------------------------------------------------------ queries
    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)`` cells."""
        return self.ny, self.nx

    def cell_index(self, xy: np.ndarray) -> tuple[int, int]:
        """``(col, row)`` of the cell containing the point ``xy`` (not clipped to the map)."""
        (x0, _), (y0, _) = self.world.bounds
        return int(math.floor((xy[0] - x0) / self.h)), int(math.floor((xy[1] - y0) / self.h))

    def cell_centre(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """``(k, 2)`` centres [m] of the cells ``(rows, cols)``."""
        return np.c_[self.xs[np.asarray(cols)], self.ys[np.asarray(rows)]]

    def interpolate(self, grid: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Bilinear interpolation of a cell-centred ``grid`` at ``points`` ``(k, 2)``; ``(k,)``.

        Points outside the grid take the nearest edge cells' values.
        """
        p = np.atleast_2d(np.asarray(points, float))
        (x0, _), (y0, _) = self.world.bounds
        gx = (p[:, 0] - x0) / self.h - 0.5
        gy = (p[:, 1] - y0) / self.h - 0.5
        jx = np.clip(np.floor(gx).astype(np.int64), 0, self.nx - 2)
        iy = np.clip(np.floor(gy).astype(np.int64), 0, self.ny - 2)
        fx = np.clip(gx - jx, 0.0, 1.0)
        fy = np.clip(gy - iy, 0.0, 1.0)
        g = grid
        return ((1 - fy) * ((1 - fx) * g[iy, jx] + fx * g[iy, jx + 1])
                + fy * ((1 - fx) * g[iy + 1, jx] + fx * g[iy + 1, jx + 1]))

    def clearance_at(self, points: np.ndarray) -> np.ndarray:
        """``(k,)`` best clearance [m] at the smallest footprint for centres ``points`` ``(k, 2)``
        (bilinear in the map)."""
        return self.interpolate(self.clearance, points)

    def distance_at(self, points: np.ndarray) -> np.ndarray:
        """``(k,)`` signed distance [m] of ``points`` ``(k, 2)`` to the nearest obstacle (bilinear, capped)."""
        return self.interpolate(self.D, points)

    def clearance_and_direction(self, v: np.ndarray) -> tuple[float, np.ndarray]:
        """The centre's clearance [m] and the ``(2,)`` unit direction in which it grows fastest.

        The obstacle-information protocol of :class:`ompl_planners.APFRRTstar`: its potential field
        then pushes the centre's tree toward the middle of passages, where the formation fits best.

        Parameters
        ----------
        v:
            ``(2,)`` centre [m].
        """
        (x0, _), (y0, _) = self.world.bounds
        c, gx, gy = self.kernels.value_and_gradient(self.clearance, x0, y0, self.h, float(v[0]), float(v[1]))
        n = math.hypot(gx, gy)
        return c, (np.array([gx / n, gy / n]) if n > 1e-12 else np.array([1.0, 0.0]))

    @property
    def kernels(self):
        """The compiled per-query kernels (:mod:`formplan.planning._centre`, numba: loaded at first use)."""
        from formplan.planning import _centre

        return _centre

    def segment_min_clearance(self, a: np.ndarray, b: np.ndarray, step: float | None = None) -> float:
        """Smallest map clearance [m] along the segment ``a -> b`` sampled every ``step`` (default
        half a cell)."""
        (x0, x1), (y0, y1) = self.world.bounds
        _, low = self.kernels.motion_scan(self.clearance, x0, y0, self.h, x0, y0, x1, y1, -math.inf,
                                          float(a[0]), float(a[1]), float(b[0]), float(b[1]),
                                          float(step or 0.5 * self.h))
        return low

    def free(self, threshold: float = 0.0) -> np.ndarray:
        """``(ny, nx)`` cells whose clearance exceeds ``threshold`` [m]."""
        return self.clearance > threshold

    def nearest_free_cell(self, xy: np.ndarray, free: np.ndarray, within: float) -> tuple[int, int] | None:
        """``(row, col)`` of the free cell nearest ``xy`` within ``within`` [m] (the freest among
        equally near ones), or ``None``."""
        j, i = self.cell_index(np.asarray(xy, float))
        k = int(math.ceil(within / self.h)) + 1
        i0, i1 = max(0, i - k), min(self.ny, i + k + 1)
        j0, j1 = max(0, j - k), min(self.nx, j + k + 1)
        if i1 <= i0 or j1 <= j0:
            return None
        sub = free[i0:i1, j0:j1]
        if not sub.any():
            return None
        rr, cc = np.nonzero(sub)
        rr, cc = rr + i0, cc + j0
        d = np.hypot(self.xs[cc] - xy[0], self.ys[rr] - xy[1])
        ok = d <= within + 1e-9
        if not ok.any():
            return None
        rr, cc, d = rr[ok], cc[ok], d[ok]
        best = np.lexsort((-self.clearance[rr, cc], np.round(d / self.h)))[0]
        return int(rr[best]), int(cc[best])

    def reachability(self, start: np.ndarray, goal: np.ndarray, threshold: float = 0.0,
                     within: float | None = None) -> Reachability:
        """Are ``start`` and ``goal`` (``(2,)`` centres) joined by free cells (clearance above
        ``threshold`` [m], 8-connected)?

        Parameters
        ----------
        start, goal:
            ``(2,)`` centres [m].
        threshold:
            Clearance [m] a free cell must exceed (negative: a tolerant test).
        within:
            How far [m] from each point its free cell may be (default: two cells).
        """
        within = 2.0 * self.h if within is None else float(within)
        free = self.free(threshold)
        labels, _ = ndimage.label(free, structure=np.ones((3, 3), bool))
        sc = self.nearest_free_cell(start, free, within)
        gc = self.nearest_free_cell(goal, free, within)
        ls = int(labels[sc]) if sc is not None else 0
        lg = int(labels[gc]) if gc is not None else 0
        if lg:
            comp = labels == lg
        else:
            # the goal stands in no free cell: describe the connected free space around it instead
            open_ = self.D > self.radius
            lab2, _ = ndimage.label(open_, structure=np.ones((3, 3), bool))
            j, i = self.cell_index(np.asarray(goal, float))
            i, j = min(max(i, 0), self.ny - 1), min(max(j, 0), self.nx - 1)
            comp = lab2 == lab2[i, j] if lab2[i, j] else np.zeros_like(open_)
        area = float(comp.sum()) * self.h ** 2
        if comp.any():
            rows, cols = np.nonzero(comp)
            extent = np.array([[self.xs[cols.min()] - self.h / 2, self.xs[cols.max()] + self.h / 2],
                               [self.ys[rows.min()] - self.h / 2, self.ys[rows.max()] + self.h / 2]])
            reachable = bool(ls and ls == lg)
            bounding = () if reachable else self._bounding_obstacles(comp)   # for the message only
        else:
            extent = np.array([[goal[0], goal[0]], [goal[1], goal[1]]], float)
            bounding = ()
        return Reachability(bool(ls and ls == lg), sc, gc, ls, lg, area, extent, bounding)

    def _bounding_obstacles(self, comp: np.ndarray, samples: int = 4000) -> tuple[int, ...]:
        """Obstacles nearest the boundary cells of the component ``comp`` (most cells first; -1 the map's edge)."""
        edge = comp & ~ndimage.binary_erosion(comp, structure=np.ones((3, 3), bool), border_value=0)
        rows, cols = np.nonzero(edge)
        if len(rows) == 0:
            return ()
        if len(rows) > samples:
            pick = np.linspace(0, len(rows) - 1, samples).astype(np.int64)
            rows, cols = rows[pick], cols[pick]
        pts = self.cell_centre(rows, cols)
        ids = np.full(len(pts), -1, np.int64)
        if self.world.obstacles:
            (bx0, bx1), (by0, by1) = self.world.bounds
            edge_d = np.minimum(np.minimum(pts[:, 0] - bx0, bx1 - pts[:, 0]),
                                np.minimum(pts[:, 1] - by0, by1 - pts[:, 1]))
            ids = np.where(self.world.signed_distance(pts) <= edge_d, self.world.nearest_obstacle(pts), -1)
        uniq, counts = np.unique(ids, return_counts=True)
        order = np.argsort(-counts, kind="stable")
        return tuple(int(u) for u in uniq[order])
