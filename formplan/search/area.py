"""Where a search can send the formation: the search region on a coarse grid of reachable centres.

The corridor planner's centre map (:func:`~formplan.planning.centre_map`) says where the formation's
centre can stand at its smallest footprint. :class:`SearchArea` samples it every ``spacing`` metres,
keeps the cells inside the search region, joins 8-neighbours whose straight segment stays free, and
answers the two questions a search policy asks about a target: can the formation get there, and how
far does it drive (the geodesic distance on that graph, one Dijkstra per leg).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from formplan.errors import SearchError


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """``(k,)`` True where ``points`` ``(k, 2)`` lie inside ``polygon`` ``(m, 2)`` (even-odd rule, any
    orientation; points on an edge may fall either way)."""
    p = np.atleast_2d(np.asarray(points, float))
    poly = np.asarray(polygon, float)
    x, y = p[:, 0:1], p[:, 1:2]
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    crosses = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xi = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return np.count_nonzero(crosses & (x < xi), axis=1) % 2 == 1


class SearchArea:
    """The search region's reachable centres on a grid of ``spacing`` [m].

    Parameters
    ----------
    cmap:
        The scenario's :class:`~formplan.planning.cspace.CentreMap`.
    region:
        ``(m, 2)`` polygon [m], or None for the whole map.
    spacing:
        Grid step [m], at least the map's cell.

    Attributes
    ----------
    centres:
        ``(M, 2)`` the free centres inside the region [m].
    graph:
        ``(M, M)`` sparse 8-neighbour graph, edge weights the distances [m].
    polygon:
        ``(m, 2)`` the region (the map's rectangle when none was given).
    """

    def __init__(self, cmap, region: np.ndarray | None = None, spacing: float = 1.0) -> None:
        self.cmap = cmap
        (x0, x1), (y0, y1) = cmap.world.bounds
        self.polygon = (np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float) if region is None
                        else np.asarray(region, float))
        k = max(1, int(round(float(spacing) / cmap.h)))
        self.spacing = k * cmap.h
        rows = np.arange(k // 2, cmap.ny, k)
        cols = np.arange(k // 2, cmap.nx, k)
        rr, cc = np.meshgrid(rows, cols, indexing="ij")
        xy = cmap.cell_centre(rr.ravel(), cc.ravel())
        ok = (cmap.clearance[rr, cc].ravel() > 0) & points_in_polygon(xy, self.polygon)
        if not ok.any():
            raise SearchError("search.region: no place in the region where the formation's centre can stand "
                              "at its smallest footprint")
        grid = np.full(rr.shape, -1, np.int64)
        grid.ravel()[np.flatnonzero(ok)] = np.arange(int(ok.sum()))
        self.centres = xy[ok]
        gi, gj = np.nonzero(grid >= 0)
        src, dst, w = [], [], []
        for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
            ni, nj = gi + di, gj + dj
            inside = (ni < grid.shape[0]) & (nj >= 0) & (nj < grid.shape[1])
            a = grid[gi[inside], gj[inside]]
            b = grid[ni[inside], nj[inside]]
            keep = b >= 0
            a, b = a[keep], b[keep]
            pa, pb = self.centres[a], self.centres[b]
            free = np.ones(len(a), bool)
            for s in (0.25, 0.5, 0.75):   # the segment between two free centres stays free
                free &= cmap.clearance_at(pa + s * (pb - pa)) > 0
            src.append(a[free])
            dst.append(b[free])
            w.append(np.full(int(free.sum()), self.spacing * math.hypot(di, dj)))
        m = len(self.centres)
        s_, d_, w_ = np.concatenate(src), np.concatenate(dst), np.concatenate(w)
        self.graph = sparse.csr_array((np.r_[w_, w_], (np.r_[s_, d_], np.r_[d_, s_])), shape=(m, m))
        self._tree = cKDTree(self.centres)

    def __len__(self) -> int:
        return len(self.centres)

    def nearest(self, xy: np.ndarray) -> np.ndarray:
        """``(k,)`` index of the centre nearest each point ``(k, 2)``."""
        return self._tree.query(np.atleast_2d(np.asarray(xy, float)))[1]

    def distances_from(self, xy: np.ndarray) -> np.ndarray:
        """``(M,)`` driving distance [m] from ``xy`` ``(2,)`` to every centre on the graph (inf where
        none joins them), the straight step to the nearest centre included."""
        xy = np.asarray(xy, float)[:2]
        i = int(self.nearest(xy)[0])
        d = csgraph.dijkstra(self.graph, indices=i)
        return d + float(np.linalg.norm(self.centres[i] - xy))

    def contains(self, points: np.ndarray) -> np.ndarray:
        """``(k,)`` True where ``points`` ``(k, 2)`` lie in the search region."""
        return points_in_polygon(points, self.polygon)
