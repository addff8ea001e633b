"""The world: the plant's obstacles as FCL collision objects, plus exact planar geometry.

Obstacles live on the ground plane. Each becomes an FCL object extruded to a prism of height
:attr:`World.height` centred on ``z = 0`` (boxes as ``fcl.Box``, circles as ``fcl.Cylinder``,
convex polygons as ``fcl.Convex``), registered once in a dynamic-AABB broad-phase manager. A robot
is an ``fcl.Sphere`` centred on ``z = 0``, so sphere-versus-prism in 3-D is exactly disc-versus-shape
in the plane.

Beside the FCL objects the world keeps every obstacle as exact planar geometry in padded numpy
arrays (convex polygons and discs). That representation answers signed distances, nearest obstacle
points and push-away directions for many points at once; it is what the APF steering and the
batched edge checks use, and the tests check it against FCL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import fcl
import numpy as np

from formplan.errors import ScenarioError
from formplan.formation.formation import MAX_COORDINATE

#: Height [m] of the prisms obstacles are extruded to; robots are spheres centred on z = 0.
EXTRUSION_HEIGHT = 4.0


# MAX_COORDINATE (the nominal shape's limit, 1e6 m) is also the largest magnitude [m] of a coordinate
# or a size the world takes. FCL gets no input it has not checked: beyond about 1e150 its
# bounding-volume arithmetic overflows to inf and NaN, and a non-finite number crashes its broad phase
# (a segmentation fault, not an exception). A plant is far smaller than this limit, and the border
# slabs (ten map widths thick) stay far inside the range.


def _check_finite(values: np.ndarray, what: str, name: str, positive: bool = False, unit: str = "m") -> None:
    """Raise :class:`ScenarioError` unless every value is finite, at most :data:`MAX_COORDINATE` in
    magnitude (and positive, if asked)."""
    v = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(v)):
        raise ScenarioError(f"{what} must be finite numbers", name)
    if np.any(np.abs(v) > MAX_COORDINATE):
        raise ScenarioError(f"{what} must be at most {MAX_COORDINATE:g} {unit} in magnitude", name)
    if positive and np.any(v <= 0):
        raise ScenarioError(f"{what} must be positive", name)


#: Up to this many obstacles the one-point / one-segment queries loop over floats
#: (:meth:`World.nearest_one`, :meth:`World.distance_one`); beyond it
#: callers should use the vectorised queries.
SCALAR_MAX_OBSTACLES = 64


@dataclass(frozen=True)
class Obstacle:
    """One obstacle in the plane.

    Parameters
    ----------
    kind:
        ``"box"``, ``"circle"`` or ``"polygon"``.
    name:
        A name for messages (``"obstacles[3]"`` when the scenario gives none).
    vertices:
        ``(m, 2)`` counter-clockwise vertices [m] of a box or convex polygon; empty for a circle.
    center:
        ``(2,)`` centre [m] (box centre, circle centre, polygon centroid).
    radius:
        Circle radius [m]; 0 for polygons.
    """

    kind: str
    name: str
    vertices: np.ndarray
    center: np.ndarray
    radius: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("box", "circle", "polygon"):
            raise ScenarioError(f"unknown obstacle kind {self.kind!r}; expected box, circle or polygon", self.name)
        _check_finite(self.center, "the centre's coordinates", self.name)
        if self.kind == "circle":
            _check_finite(self.radius, "the radius", self.name, positive=True)
        else:
            _check_finite(self.vertices, "the vertices' coordinates", self.name)
            v = np.asarray(self.vertices, float)
            if np.any(np.all(np.roll(v, -1, axis=0) == v, axis=1)):  # its edge normal would be 0 / 0
                raise ScenarioError("has an edge of zero length (a point repeated, or a size that vanishes in "
                                    "rounding at this position)", self.name)

    @staticmethod
    def box(center, size, angle: float = 0.0, name: str = "box") -> Obstacle:
        """A rectangle of ``size = (width, height)`` [m] centred at ``center``, rotated by ``angle`` [rad].

        Raises
        ------
        ScenarioError
            When a number is not finite, a size not positive, or a magnitude beyond :data:`MAX_COORDINATE`.
        """
        c = np.asarray(center, float)
        _check_finite(c, "the centre's coordinates", name)
        _check_finite(size, "the size", name, positive=True)
        _check_finite(angle, "the angle", name, unit="rad")
        w, h = (float(v) for v in size)
        local = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2.0
        ca, sa = np.cos(angle), np.sin(angle)
        rot = np.array([[ca, -sa], [sa, ca]])
        return Obstacle("box", name, local @ rot.T + c, c, 0.0)

    @staticmethod
    def circle(center, radius: float, name: str = "circle") -> Obstacle:
        """A disc of ``radius`` [m] centred at ``center`` (finite, positive, within :data:`MAX_COORDINATE`)."""
        return Obstacle("circle", name, np.zeros((0, 2)), np.asarray(center, float), float(radius))

    @staticmethod
    def polygon(points, name: str = "polygon") -> Obstacle:
        """A convex polygon through ``points`` ``(m, 2)``; orientation is made counter-clockwise.

        Raises
        ------
        ScenarioError
            When the points are fewer than 3, not finite, beyond :data:`MAX_COORDINATE`, degenerate, or
            not convex.
        """
        v = np.asarray(points, float)
        if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3:
            raise ScenarioError("a polygon needs at least 3 points [x, y]", name)
        _check_finite(v, "the points' coordinates", name)
        area2 = np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
        if abs(area2) < 1e-12:
            raise ScenarioError("polygon has zero area", name)
        if area2 < 0:
            v = v[::-1]
        e = np.roll(v, -1, axis=0) - v
        cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
        if np.any(cross < -1e-9 * max(1.0, float(np.max(np.abs(v))) ** 2)):
            raise ScenarioError("polygon is not convex (split it into convex pieces)", name)
        return Obstacle("polygon", name, v, v.mean(axis=0), 0.0)


@dataclass(frozen=True)
class Nearest:
    """Nearest-obstacle answer for ``k`` query points.

    Attributes
    ----------
    distance:
        ``(k,)`` signed distance [m] from each point to the nearest obstacle (negative inside).
    point:
        ``(k, 2)`` nearest point on that obstacle's boundary [m].
    direction:
        ``(k, 2)`` unit vector pointing away from the obstacle (the way to move to gain clearance).
    obstacle:
        ``(k,)`` index of the nearest obstacle in :attr:`World.obstacles` (-1 when there are none).
    """

    distance: np.ndarray
    point: np.ndarray
    direction: np.ndarray
    obstacle: np.ndarray


@dataclass
class World:
    """Map bounds and obstacles, as FCL objects and as exact planar geometry (built once).

    Parameters
    ----------
    bounds:
        ``(2, 2)`` array ``[[xmin, xmax], [ymin, ymax]]`` [m].
    obstacles:
        The obstacles.
    height:
        Height [m] of the prisms FCL extrudes the planar obstacles to (robots are spheres centred on
        z = 0, so any height above their diameter gives the planar answer).
    """

    bounds: np.ndarray
    obstacles: list[Obstacle]
    height: float = EXTRUSION_HEIGHT
    manager: fcl.DynamicAABBTreeCollisionManager = field(init=False, repr=False)
    fcl_objects: list[fcl.CollisionObject] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        b = np.asarray(self.bounds, float)
        if b.shape != (2, 2):
            raise ScenarioError(f"expected [[xmin, xmax], [ymin, ymax]], got shape {b.shape}", "bounds")
        _check_finite(b, "the bounds", "bounds")
        if not (b[0, 1] > b[0, 0] and b[1, 1] > b[1, 0]):
            raise ScenarioError("must be [[xmin, xmax], [ymin, ymax]] with min < max", "bounds")
        for o in self.obstacles:
            if not isinstance(o, Obstacle):
                raise ScenarioError(f"expected an Obstacle, got {type(o).__name__}", "obstacles")
        self.bounds = b
        self._geoms = [self._geometry(o) for o in self.obstacles]
        self.fcl_objects = [fcl.CollisionObject(g, tf) for g, tf in self._geoms]
        self._index = {id(g): i for i, (g, _) in enumerate(self._geoms)}
        self.manager = fcl.DynamicAABBTreeCollisionManager()
        if self.fcl_objects:
            self.manager.registerObjects(self.fcl_objects)
        self.manager.setup()
        self.border = self._border_manager()
        self._pack()

    # ----------------------------------------------------------------------------- construction
    def _geometry(self, o: Obstacle) -> tuple[fcl.CollisionGeometry, fcl.Transform]:
        h = self.height
        if o.kind == "circle":
            return fcl.Cylinder(o.radius, h), fcl.Transform(np.r_[o.center, 0.0])
        if o.kind == "box":
            v = o.vertices
            w = np.linalg.norm(v[1] - v[0])
            hh = np.linalg.norm(v[2] - v[1])
            ang = np.arctan2(v[1, 1] - v[0, 1], v[1, 0] - v[0, 0])
            ca, sa = np.cos(ang), np.sin(ang)
            rot = np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]])
            return fcl.Box(w, hh, h), fcl.Transform(rot, np.r_[o.center, 0.0])
        v = o.vertices
        m = len(v)
        verts = np.vstack([np.c_[v, np.full(m, -h / 2)], np.c_[v, np.full(m, h / 2)]])
        faces = [m, *range(m - 1, -1, -1), m, *range(m, 2 * m)]  # bottom (outward -z), top (+z)
        for i in range(m):
            j = (i + 1) % m
            faces += [4, i, j, m + j, m + i]
        return fcl.Convex(verts, m + 2, np.asarray(faces, dtype=np.int32)), fcl.Transform()

    def _border_manager(self) -> fcl.DynamicAABBTreeCollisionManager:
        """Four thick slabs just outside the map, so FCL alone can tell a robot left the map."""
        (x0, x1), (y0, y1) = self.bounds
        t = 10.0 * float(max(x1 - x0, y1 - y0))  # thicker than anything a pose can reach outside
        w, h = x1 - x0 + 2 * t, y1 - y0 + 2 * t
        slabs = [((x0 - t / 2, (y0 + y1) / 2), (t, h)), ((x1 + t / 2, (y0 + y1) / 2), (t, h)),
                 (((x0 + x1) / 2, y0 - t / 2), (w, t)), (((x0 + x1) / 2, y1 + t / 2), (w, t))]
        self._border_objects = [fcl.CollisionObject(fcl.Box(sx, sy, self.height),
                                                    fcl.Transform(np.array([cx, cy, 0.0])))
                                for (cx, cy), (sx, sy) in slabs]
        m = fcl.DynamicAABBTreeCollisionManager()
        m.registerObjects(self._border_objects)
        m.setup()
        return m

    def _pack(self) -> None:
        polys = [o.vertices for o in self.obstacles if o.kind != "circle"]
        self._poly_ids = np.array([i for i, o in enumerate(self.obstacles) if o.kind != "circle"], dtype=np.int64)
        self._circ_ids = np.array([i for i, o in enumerate(self.obstacles) if o.kind == "circle"], dtype=np.int64)
        mmax = max((len(p) for p in polys), default=3)
        packed = np.zeros((len(polys), mmax, 2))
        for k, p in enumerate(polys):  # pad by repeating the last vertex: a zero-length edge
            packed[k, : len(p)] = p
            packed[k, len(p):] = p[-1]
        self._poly_a = packed                                   # (P, M, 2) edge starts
        self._poly_e = np.roll(packed, -1, axis=1) - packed     # (P, M, 2) edge vectors
        # the closing edge of a padded polygon goes from its last real vertex back to vertex 0
        for k, p in enumerate(polys):
            self._poly_e[k, len(p) - 1] = p[0] - p[-1]
            self._poly_e[k, len(p):] = 0.0
        self._poly_ee = np.maximum(np.einsum("pmi,pmi->pm", self._poly_e, self._poly_e), 1e-300)
        self._circ = np.array([[*o.center, o.radius] for o in self.obstacles if o.kind == "circle"]).reshape(-1, 3)
        # outward unit normals and offsets of every edge line: max_m (n_m . p - c_m) is the exact
        # signed distance inside a convex polygon and a lower bound outside, so exact point-to-edge
        # work is needed only for points just outside (0 <= bound < cutoff)
        normals = np.zeros_like(packed)
        offsets = np.zeros(packed.shape[:2])
        for k, p in enumerate(polys):
            e = np.roll(p, -1, axis=0) - p
            nrm = np.c_[e[:, 1], -e[:, 0]] / np.linalg.norm(e, axis=1, keepdims=True)
            normals[k, : len(p)] = nrm
            normals[k, len(p):] = nrm[0]          # padding repeats a real edge line
            offsets[k, : len(p)] = np.einsum("mi,mi->m", nrm, p)
            offsets[k, len(p):] = offsets[k, 0]
        # edge-major columns (m * P + p) so the max over edges is M contiguous (k, P) slices
        self._poly_n = normals.transpose(1, 0, 2).reshape(-1, 2).T   # (2, M*P)
        self._poly_off = offsets.T.reshape(-1)                       # (M*P,)
        self._pack_scalar(polys, normals, offsets)

    def _pack_scalar(self, polys: list[np.ndarray], normals: np.ndarray, offsets: np.ndarray) -> None:
        """The same geometry as plain Python floats, for the one-point and one-segment queries.

        A numpy call costs about a microsecond whatever its size, so for one point and a few
        obstacles a loop over floats with a bounding-box cull beats the padded arrays several times.
        """
        self._s_polys = []  # (index, xmin, xmax, ymin, ymax, vertices, edges)
        for k, p in enumerate(polys):
            edges = []
            for m in range(len(p)):
                a, e = p[m], p[(m + 1) % len(p)] - p[m]
                edges.append((float(a[0]), float(a[1]), float(e[0]), float(e[1]), float(max(e @ e, 1e-300)),
                              float(normals[k, m, 0]), float(normals[k, m, 1]), float(offsets[k, m])))
            self._s_polys.append((int(self._poly_ids[k]), float(p[:, 0].min()), float(p[:, 0].max()),
                                  float(p[:, 1].min()), float(p[:, 1].max()),
                                  tuple((float(x), float(y)) for x, y in p), tuple(edges)))
        self._s_circs = [(int(i), float(c[0]), float(c[1]), float(c[2])) for i, c in zip(self._circ_ids, self._circ)]
        # the same numbers as arrays, for the compiled kernels (signed_distance here, and APF-RRT*'s loop
        # through PointChecker.planar_obstacles): boxes, edges, edge counts, vertices
        mmax = max((len(q[6]) for q in self._s_polys), default=1)
        pbox, pedge = np.zeros((len(polys), 4)), np.zeros((len(polys), mmax, 8))
        pcount, pverts = np.zeros(len(polys), np.int64), np.zeros((len(polys), mmax, 2))
        for k, (_, x0, x1, y0, y1, verts, edges) in enumerate(self._s_polys):
            pbox[k] = x0, x1, y0, y1
            pedge[k, :len(edges)] = edges
            pcount[k] = len(edges)
            pverts[k, :len(verts)] = verts
        self._k_polys = (pbox, pedge, pcount)
        self._k_verts = pverts
        self._k_buckets = None   # signed_distance's buckets, built with its first batch
        self._scalar_ok = len(self.obstacles) <= SCALAR_MAX_OBSTACLES
        # slack for rounding: coordinates of the map's size carry errors far below this
        self.tolerance = 1e-9 * max(1.0, float(np.max(np.abs(self.bounds))))

    # ----------------------------------------------------------------------------- queries
    @property
    def size(self) -> np.ndarray:
        """``(2,)`` width and height of the map [m]."""
        return self.bounds[:, 1] - self.bounds[:, 0]

    def inside_bounds(self, points: np.ndarray, margin: float | np.ndarray = 0.0) -> np.ndarray:
        """``(k,)`` True where a disc of radius ``margin`` at each point lies inside the map."""
        p = np.asarray(points, float).reshape(-1, 2)
        lo = self.bounds[:, 0] + np.reshape(margin, (-1, 1))
        hi = self.bounds[:, 1] - np.reshape(margin, (-1, 1))
        return np.all((p >= lo) & (p <= hi), axis=1)

    def nearest(self, points: np.ndarray) -> Nearest:
        """Exact signed distance, nearest point and push-away direction for ``points`` ``(k, 2)``.

        Vectorised over points and obstacles: ``O(k · (P·M + C))`` for ``P`` polygons of up to ``M``
        vertices and ``C`` discs.
        """
        p = np.asarray(points, float).reshape(-1, 2)
        k = len(p)
        best_d = np.full(k, np.inf)
        best_q = np.zeros((k, 2))
        best_dir = np.tile([1.0, 0.0], (k, 1))
        best_i = np.full(k, -1, dtype=np.int64)
        if len(self._poly_ids):
            npoly, m_max = self._poly_a.shape[:2]
            hp = (p @ self._poly_n - self._poly_off).reshape(k, m_max, npoly)      # (k, M, P) edge lines
            h_edge = np.argmax(hp, axis=1)                                          # (k, P)
            h = np.take_along_axis(hp, h_edge[:, None, :], axis=1)[:, 0]            # (k, P); < 0 inside
            rel = p[:, None, None, :] - self._poly_a[None]                          # (k, P, M, 2)
            t = np.clip((rel * self._poly_e).sum(-1) / self._poly_ee, 0.0, 1.0)
            diff = rel - t[..., None] * self._poly_e                                # p - nearest edge point
            dist2 = (diff * diff).sum(-1)                                           # (k, P, M)
            m = np.argmin(dist2, axis=2)                                            # (k, P)
            inside = h < 0.0
            # inside a convex polygon the distance to the boundary is the deepest edge line's
            sd = np.where(inside, h, np.sqrt(np.take_along_axis(dist2, m[..., None], axis=2)[..., 0]))
            j = np.argmin(sd, axis=1)                                               # (k,)
            rows = np.arange(k)
            dj = sd[rows, j]
            normal = self._poly_n.T.reshape(m_max, npoly, 2)[h_edge[rows, j], j]    # (k, 2) outward
            vec = diff[rows, j, m[rows, j]]
            norm = np.sqrt((vec * vec).sum(-1))
            outside_dir = vec / np.maximum(norm, 1e-300)[:, None]
            ins = inside[rows, j] | (norm < 1e-12)
            dirj = np.where(ins[:, None], normal, outside_dir)
            qj = np.where(inside[rows, j][:, None], p - dj[:, None] * normal, p - vec)
            best_d, best_q, best_dir, best_i = dj, qj, dirj, self._poly_ids[j]
        if len(self._circ_ids):
            vec = p[:, None, :] - self._circ[None, :, :2]                           # (k, C, 2)
            norm = np.linalg.norm(vec, axis=2)
            sd = norm - self._circ[None, :, 2]
            j = np.argmin(sd, axis=1)
            rows = np.arange(k)
            dj = sd[rows, j]
            u = np.where(norm[rows, j, None] > 1e-12, vec[rows, j] / np.maximum(norm[rows, j], 1e-300)[:, None],
                         np.array([1.0, 0.0]))
            qj = self._circ[j, :2] + u * self._circ[j, 2:3]
            take = dj < best_d
            best_d = np.where(take, dj, best_d)
            best_q = np.where(take[:, None], qj, best_q)
            best_dir = np.where(take[:, None], u, best_dir)
            best_i = np.where(take, self._circ_ids[j], best_i)
        return Nearest(best_d, best_q, best_dir, best_i)

    def signed_distance(self, points: np.ndarray, cutoff: float = np.inf) -> np.ndarray:
        """``(k,)`` signed distance [m] from each point to the nearest obstacle (inf if none).

        Exact wherever the result is below ``cutoff``. Beyond it the value may be a lower bound
        (at least ``cutoff``), which is all a collision test with a disc of radius below ``cutoff``
        needs: such tests skip the exact work for far obstacles. Compiled
        (:mod:`formplan.geometry._distance`): each point culls the obstacles by their boxes and edge
        lines, and with a finite ``cutoff`` visits only those listed in the grid buckets near it, so
        hundreds of obstacles cost little more than a few.
        """
        from formplan.geometry import _distance  # numba: loaded with the first batch

        if self._k_buckets is None:
            self._k_buckets = _distance.buckets(self._k_polys[0], self.bounds)
        p = np.asarray(points, float).reshape(-1, 2)
        out = np.empty(len(p))
        _distance.signed_distance(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]), float(cutoff),
                                  *self._k_polys, self._circ, *self._k_buckets, out)
        return out

    def nearest_obstacle(self, points: np.ndarray) -> np.ndarray:
        """``(k,)`` index (in :attr:`obstacles`) of the obstacle nearest each point ``(k, 2)`` (-1 with none);
        compiled, as :meth:`signed_distance`."""
        from formplan.geometry import _distance

        p = np.asarray(points, float).reshape(-1, 2)
        out = np.empty(len(p), np.int64)
        _distance.nearest_index(np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]), *self._k_polys,
                                self._circ, out)
        ids = np.r_[self._poly_ids, self._circ_ids, -1]
        return ids[out]        # out = -1 reads the appended -1

    # ----------------------------------------------------------------------------- one point, floats
    @property
    def scalar_queries(self) -> bool:
        """True when the one-point / one-segment float queries are the fast choice (few obstacles)."""
        return self._scalar_ok

    def distance_one(self, x: float, y: float, cutoff: float = math.inf) -> float:
        """Signed distance [m] from the point ``(x, y)`` to the nearest obstacle (inf if none).

        The float-loop twin of :meth:`signed_distance` for one point, with the same contract: exact
        wherever the result is below ``cutoff``; beyond it a lower bound that is at least ``cutoff``
        (obstacles whose bounding box or deepest edge line is that far are not looked at closely).
        """
        best = math.inf
        lim = cutoff      # an obstacle whose lower bound reaches this cannot change the answer
        skipped = False
        for _, x0, x1, y0, y1, _, edges in self._s_polys:
            gx = x0 - x if x < x0 else (x - x1 if x > x1 else 0.0)
            gy = y0 - y if y < y0 else (y - y1 if y > y1 else 0.0)
            if (gx > 0.0 or gy > 0.0) and (lim <= 0.0 or gx * gx + gy * gy >= lim * lim):
                skipped = True  # outside the polygon's box: the box gap is a lower bound
                continue
            h = max(nx * x + ny * y - c for _, _, _, _, _, nx, ny, c in edges)
            if h >= lim:
                skipped = True  # the deepest edge line is a lower bound everywhere (exact inside)
                continue
            if h < 0.0:
                d = h
            else:
                d2 = math.inf
                for ax, ay, ex, ey, ee, _, _, _ in edges:
                    rx, ry = x - ax, y - ay
                    t = (rx * ex + ry * ey) / ee
                    t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
                    dx, dy = rx - t * ex, ry - t * ey
                    q = dx * dx + dy * dy
                    if q < d2:
                        d2 = q
                d = math.sqrt(d2)
            if d < best:
                best = d
                if d < lim:
                    lim = d
        for _, cx, cy, r in self._s_circs:
            d = math.hypot(x - cx, y - cy) - r
            if d < best:
                best = d
        if skipped and best > cutoff:
            return float(cutoff)  # something skipped may be nearer than best, but not nearer than cutoff
        return best

    def nearest_one(self, x: float, y: float, cutoff: float = math.inf
                    ) -> tuple[float, tuple[float, float] | None, tuple[float, float] | None, int]:
        """:meth:`nearest` for the one point ``(x, y)``, with floats.

        Returns ``(distance, nearest boundary point, unit direction away from the obstacle, obstacle
        index)``, the same answer (to rounding) and the same ties as :meth:`nearest`: the first
        polygon, edge or disc wins among equals, polygons before discs.

        With a finite ``cutoff`` [m], obstacles provably farther than it are not looked at closely.
        The answer is the same whenever the distance is at most ``cutoff``; otherwise it is
        ``(lower bound > cutoff, None, None, -1)``.
        """
        best_d, best_q, best_u, best_i = math.inf, None, None, -1
        lim = cutoff     # an obstacle whose lower bound exceeds this cannot win (ties go to the earlier)
        lb = math.inf    # smallest lower bound of the obstacles set aside
        for i, x0, x1, y0, y1, _, edges in self._s_polys:
            gx = x0 - x if x < x0 else (x - x1 if x > x1 else 0.0)
            gy = y0 - y if y < y0 else (y - y1 if y > y1 else 0.0)
            if gx > 0.0 or gy > 0.0:
                g2 = gx * gx + gy * gy
                if lim < 0.0 or g2 > lim * lim:
                    lb = min(lb, math.sqrt(g2))  # outside the box: its distance is a lower bound
                    continue
            h, hn = -math.inf, None
            for _, _, _, _, _, nx, ny, c in edges:
                v = nx * x + ny * y - c
                if v > h:
                    h, hn = v, (nx, ny)
            if h > lim:
                lb = min(lb, h)  # the deepest edge line bounds the distance from below
                continue
            if h < 0.0:
                d, u, q = h, hn, (x - h * hn[0], y - h * hn[1])
            else:
                d2, vec = math.inf, (0.0, 0.0)
                for ax, ay, ex, ey, ee, _, _, _ in edges:
                    rx, ry = x - ax, y - ay
                    t = (rx * ex + ry * ey) / ee
                    t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
                    dx, dy = rx - t * ex, ry - t * ey
                    s2 = dx * dx + dy * dy
                    if s2 < d2:
                        d2, vec = s2, (dx, dy)
                d = math.sqrt(d2)
                norm = math.sqrt(vec[0] * vec[0] + vec[1] * vec[1])
                u = hn if norm < 1e-12 else (vec[0] / norm, vec[1] / norm)
                q = (x - vec[0], y - vec[1])
            if d < best_d:
                best_d, best_q, best_u, best_i = d, q, u, i
                if d < lim:
                    lim = d
        for i, cx, cy, r in self._s_circs:
            vx, vy = x - cx, y - cy
            norm = abs(complex(vx, vy))  # libm's hypot, as APF-RRT*'s compiled loop measures the field
            d = norm - r
            if d < best_d:
                u = (vx / norm, vy / norm) if norm > 1e-12 else (1.0, 0.0)
                best_d, best_q, best_u, best_i = d, (cx + u[0] * r, cy + u[1] * r), u, i
        if best_d > cutoff:
            return min(lb, best_d), None, None, -1
        if best_i < 0:  # no obstacles at all
            return math.inf, (0.0, 0.0), (1.0, 0.0), -1
        return best_d, best_q, best_u, best_i

    def collides_disc(self, center, radius: float) -> int:
        """FCL answer: index of an obstacle a disc (sphere) of ``radius`` at ``center`` hits, or -1."""
        _check_finite(center, "the centre's coordinates", "center")
        _check_finite(radius, "the radius", "radius", positive=True)
        obj = fcl.CollisionObject(fcl.Sphere(float(radius)), fcl.Transform(np.r_[np.asarray(center, float), 0.0]))
        data = fcl.CollisionData(request=fcl.CollisionRequest(num_max_contacts=1, enable_contact=True))
        self.manager.collide(obj, data, fcl.defaultCollisionCallback)
        if not data.result.is_collision:
            return -1
        c = data.result.contacts[0]
        for g in (c.o1, c.o2):
            if id(g) in self._index:
                return self._index[id(g)]
        return -2  # collided with something FCL did not tell apart

    def fcl_distance(self, center, radius: float = 0.0) -> float:
        """FCL answer: distance [m] from a sphere at ``center`` to the nearest obstacle (0 when touching)."""
        _check_finite(center, "the centre's coordinates", "center")
        _check_finite(radius, "the radius", "radius")
        obj = fcl.CollisionObject(fcl.Sphere(max(float(radius), 1e-9)),
                                  fcl.Transform(np.r_[np.asarray(center, float), 0.0]))
        data = fcl.DistanceData(request=fcl.DistanceRequest(enable_nearest_points=False))
        self.manager.distance(obj, data, fcl.defaultDistanceCallback)
        return float(data.result.min_distance)
