"""The formation footprint checker: is a formation pose free, how much clearance does it have.

A formation pose is a vector ``[x, y, heading, scale]`` or ``[x, y, heading, scale, scale_y]``.
It places robot ``i`` at ``A r_i + b`` (eq. 4) with ``A = R(heading) diag(scale, scale_y)``,
``b = (x, y)`` and ``r_i`` the nominal shape centred on its centroid. Every robot is a sphere of
``robot_radius``; scaling moves the robots, it does not shrink them.

The planner, the smoother and the simulation share one checker. It implements the small protocol
the engines in :mod:`ompl_planners` expect (``is_valid``, ``is_valid_batch``, ``motion_valid``,
``clearance``, ``clearance_and_direction``, and for the point robot ``clearance_within``) without
them importing formplan.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import fcl
import numpy as np

from formplan.formation.formation import Formation
from formplan.geometry.world import MAX_COORDINATE, World


def pose_matrix(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Affine map of a pose: ``A (2, 2) = R(heading) diag(scale, scale_y)`` and ``b (2,)`` (eq. 4).

    Parameters
    ----------
    pose:
        ``(4,)`` ``[x, y, heading, scale]`` or ``(5,)`` ``[x, y, heading, scale, scale_y]`` [m, m, rad, -, -];
        without ``scale_y`` the scale is isotropic.
    """
    q = np.asarray(pose, float)
    sy = q[4] if q.shape[0] > 4 else q[3]
    c, s = np.cos(q[2]), np.sin(q[2])
    return np.array([[c * q[3], -s * sy], [s * q[3], c * sy]]), q[:2]


def interpolate_poses(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Poses between ``a`` and ``b`` at fractions ``t`` ``(k,)``: position and scales linear,
    heading along the shorter arc. Returns ``(k, d)``."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    d = b - a
    d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
    out = a + np.asarray(t, float)[:, None] * d
    out[:, 2] = (out[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return out


@dataclass(frozen=True)
class Clearance:
    """The closest robot-obstacle pair of a pose.

    Attributes
    ----------
    distance:
        Signed distance [m] from the robot's sphere to the obstacle (negative = penetration).
    robot:
        Index of the robot.
    obstacle:
        Index of the obstacle in ``world.obstacles`` (-1 when the map has none).
    robot_point, obstacle_point:
        ``(2,)`` robot centre and the nearest point on the obstacle [m].
    direction:
        ``(2,)`` unit vector from the obstacle towards the robot (the way to gain clearance).
    """

    distance: float
    robot: int
    obstacle: int
    robot_point: np.ndarray
    obstacle_point: np.ndarray
    direction: np.ndarray


class Checker(Protocol):
    """What the planner, the smoother and the simulation ask of a checker (both checkers below implement it).

    States are ``(d,)`` vectors: ``[x, y]`` for one robot, ``[x, y, heading, scale(, scale_y)]`` for a
    formation pose. ``radius`` [m] is the robots' radius, ``resolution`` [m] the largest distance a robot
    moves between two checked states of a motion, ``reach`` [m] the farthest robot from the pose's centre at
    scale 1 (0 for one robot), ``bounds`` the ``(2, 2)`` map bounds [m].
    """

    world: World
    radius: float
    resolution: float
    reach: float

    @property
    def bounds(self) -> np.ndarray: ...

    def positions(self, pose: np.ndarray) -> np.ndarray: ...

    def positions_batch(self, poses: np.ndarray) -> np.ndarray: ...

    def min_robot_distance(self, poses: np.ndarray) -> np.ndarray: ...

    def is_valid(self, pose: np.ndarray) -> bool: ...

    def is_valid_batch(self, poses: np.ndarray) -> np.ndarray: ...

    def motion_states(self, a: np.ndarray, b: np.ndarray) -> np.ndarray: ...

    def motion_valid(self, a: np.ndarray, b: np.ndarray) -> bool: ...

    def clearance(self, pose: np.ndarray) -> float: ...

    def clearance_batch(self, poses: np.ndarray, cutoff: float = ...) -> np.ndarray: ...

    def clearance_details(self, pose: np.ndarray) -> Clearance: ...

    def clearance_and_direction(self, pose: np.ndarray) -> tuple[float, np.ndarray]: ...


class _DiscRobots:
    """What both checkers share: robots are discs of ``radius`` placed by ``positions`` / ``positions_batch``,
    their clearance measured with the world's exact planar geometry.

    Parameters
    ----------
    world:
        The obstacles and map bounds.
    radius:
        The robots' radius [m] (0 for a point).
    resolution:
        Largest distance [m] any robot may move between two checked states of a motion.
    reach:
        Farthest robot from the pose's centre at scale 1 [m].
    """

    def __init__(self, world: World, radius: float, resolution: float, reach: float) -> None:
        if not 0 <= radius <= MAX_COORDINATE:
            raise ValueError(f"radius: must be >= 0 and at most {MAX_COORDINATE:g} m, got {radius}")
        if not 0 < resolution <= MAX_COORDINATE:
            raise ValueError(f"resolution: must be positive and at most {MAX_COORDINATE:g} m, got {resolution}")
        self.world = world
        self.radius = float(radius)
        self.resolution = float(resolution)
        self.reach = float(reach)

    @property
    def bounds(self) -> np.ndarray:
        """``(2, 2)`` map bounds [m]."""
        return self.world.bounds

    def clearance_details(self, pose: np.ndarray) -> Clearance:
        """The closest robot-obstacle pair at ``pose`` (exact planar geometry)."""
        p = self.positions(pose)
        near = self.world.nearest(p)
        i = int(np.argmin(near.distance))
        return Clearance(float(near.distance[i] - self.radius), i, int(near.obstacle[i]), p[i],
                         near.point[i], near.direction[i])

    def clearance(self, pose: np.ndarray) -> float:
        """Smallest signed distance [m] from any robot's sphere to any obstacle at ``pose``."""
        return float(np.min(self.world.signed_distance(self.positions(pose))) - self.radius)

    def clearance_batch(self, poses: np.ndarray, cutoff: float = np.inf) -> np.ndarray:
        """``(k,)`` :meth:`clearance` for poses ``(k, d)``.

        Exact wherever the result is below ``cutoff`` [m]; beyond it a lower bound that is at least
        ``cutoff`` (far obstacles are not measured closely: the minimum over a path is found faster).
        """
        p = self.positions_batch(poses)
        sd = self.world.signed_distance(p.reshape(-1, 2), cutoff=cutoff + self.radius)
        return np.min(sd.reshape(p.shape[:2]), axis=1) - self.radius

    def clearance_and_direction(self, pose: np.ndarray) -> tuple[float, np.ndarray]:
        """Clearance [m] and ``(2,)`` unit direction pushing the robots away from the nearest
        obstacle: the protocol the APF steering of :class:`ompl_planners.APFRRTstar` uses."""
        c = self.clearance_details(pose)
        return c.distance, c.direction


class FootprintChecker(_DiscRobots):
    """Validity and clearance of formation poses against a world.

    Parameters
    ----------
    world:
        The obstacles and map bounds.
    formation:
        The nominal shape and robot radius.
    margin:
        Extra distance [m] required between two robots beyond touching (``2 radius + margin``).
    backend:
        ``"fcl"`` (default) answers :meth:`is_valid` with FCL's broad phase; ``"numpy"`` with the
        exact planar signed distance. Batched checks always use numpy.
    resolution:
        Largest distance [m] any robot may move between two checked states of a motion; defaults to
        half the robot radius.
    """

    def __init__(self, world: World, formation: Formation, margin: float = 0.1,
                 backend: str = "fcl", resolution: float | None = None) -> None:
        if backend not in ("fcl", "numpy"):
            raise ValueError(f"backend: expected 'fcl' or 'numpy', got {backend!r}")
        if not 0 <= margin <= MAX_COORDINATE:
            raise ValueError(f"margin: must be >= 0 and at most {MAX_COORDINATE:g} m, got {margin}")
        radius = formation.robot_radius
        self.r = formation.r_centered
        super().__init__(world, radius, float(resolution) if resolution is not None else 0.5 * radius,
                         reach=float(np.max(np.linalg.norm(self.r, axis=1))))
        self.formation = formation
        self.margin = float(margin)
        self.backend = backend
        i, j = np.triu_indices(formation.n, 1)
        d = self.r[i] - self.r[j]
        self._pair = (i, j)
        self._dx2, self._dy2 = d[:, 0] ** 2, d[:, 1] ** 2
        self._min_sep = 2.0 * self.radius + self.margin
        self._dmin = float(np.sqrt(np.min(self._dx2 + self._dy2))) if len(self._dx2) else np.inf
        self._lo = self.world.bounds[:, 0] + self.radius
        self._hi = self.world.bounds[:, 1] - self.radius
        self._p3 = np.zeros((formation.n, 3))
        self._spheres = [fcl.CollisionObject(fcl.Sphere(self.radius), fcl.Transform()) for _ in range(formation.n)]
        self._robots = fcl.DynamicAABBTreeCollisionManager()
        self._robots.registerObjects(self._spheres)
        self._robots.setup()
        self._request = fcl.CollisionRequest()

    # ------------------------------------------------------------------------------- placement
    def positions(self, pose: np.ndarray) -> np.ndarray:
        """``(n, 2)`` robot positions [m] at ``pose`` (eq. 4)."""
        a, b = pose_matrix(pose)
        return self.r @ a.T + b

    def positions_batch(self, poses: np.ndarray) -> np.ndarray:
        """``(k, n, 2)`` robot positions [m] for poses ``(k, d)``."""
        q = np.atleast_2d(np.asarray(poses, float))
        sy = q[:, 4] if q.shape[1] > 4 else q[:, 3]
        c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
        x = self.r[None, :, 0] * q[:, 3, None]
        y = self.r[None, :, 1] * sy[:, None]
        return np.stack([c[:, None] * x - s[:, None] * y + q[:, 0, None],
                         s[:, None] * x + c[:, None] * y + q[:, 1, None]], axis=-1)

    def min_robot_distance(self, poses: np.ndarray) -> np.ndarray:
        """``(k,)`` smallest centre distance [m] between two robots at each pose (rotation-invariant)."""
        q = np.atleast_2d(np.asarray(poses, float))
        if len(self._dx2) == 0:
            return np.full(len(q), np.inf)
        if q.shape[1] <= 4:  # uniform scale: the closest pair stays the closest
            return q[:, 3] * self._dmin
        sy = q[:, 4]
        return np.sqrt(np.min(q[:, 3, None] ** 2 * self._dx2 + sy[:, None] ** 2 * self._dy2, axis=1))

    # ------------------------------------------------------------------------------- validity
    def is_valid(self, pose: np.ndarray) -> bool:
        """True when no robot hits an obstacle or leaves the map and no two robots are too close."""
        q = np.asarray(pose, float)
        if q.shape[0] > 4 and q[4] != q[3]:
            if self.min_robot_distance(q[None])[0] < self._min_sep:
                return False
        elif q[3] * self._dmin < self._min_sep:  # uniform scale: the closest pair stays the closest
            return False
        p = self.positions(q)
        if not ((p >= self._lo).all() and (p <= self._hi).all()):
            return False  # a robot off the map, or a non-finite pose: FCL sees only robots on the map
        if self.backend == "numpy":
            return bool(np.min(self.world.signed_distance(p, cutoff=self.radius + 1e-9)) > self.radius)
        p3 = self._p3
        p3[:, :2] = p
        for sphere, c in zip(self._spheres, p3):  # FCL moves objects one by one: its API has no batch
            sphere.setTranslation(c)
        self._robots.update()
        data = fcl.CollisionData(request=self._request)
        self.world.border.collide(self._robots, data, fcl.defaultCollisionCallback)
        if data.result.is_collision:
            return False
        self.world.manager.collide(self._robots, data, fcl.defaultCollisionCallback)
        return not data.result.is_collision

    def is_valid_batch(self, poses: np.ndarray) -> np.ndarray:
        """``(k,)`` validity of poses ``(k, d)``, all robots and obstacles in one numpy pass."""
        q = np.atleast_2d(np.asarray(poses, float))
        p = self.positions_batch(q)                                   # (k, n, 2)
        ok = self.min_robot_distance(q) >= self._min_sep
        ok &= np.all((p >= self._lo) & (p <= self._hi), axis=(1, 2))
        if self.world.obstacles and ok.any():
            live = np.flatnonzero(ok)                                  # only poses still in question
            sd = self.world.signed_distance(p[live].reshape(-1, 2), cutoff=self.radius + 1e-9)
            ok[live] = np.min(sd.reshape(len(live), -1), axis=1) > self.radius
        return ok

    def motion_states(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Poses checked along the motion ``a -> b``: no robot moves more than ``resolution`` between
        two of them. Returns ``(k, d)`` including both ends."""
        a = np.asarray(a, float)
        b = np.asarray(b, float)
        dth = abs((b[2] - a[2] + np.pi) % (2 * np.pi) - np.pi)
        ds = np.max(np.abs(b[3:] - a[3:]))
        smax = max(float(np.max(np.abs(np.r_[a[3:], b[3:]]))), 1e-12)
        # bound on the farthest robot's displacement: translation + rotation arc + scale change
        travel = np.linalg.norm(b[:2] - a[:2]) + self.reach * (smax * dth + ds)
        k = max(1, int(np.ceil(travel / self.resolution)))
        return interpolate_poses(a, b, np.linspace(0.0, 1.0, k + 1))

    def motion_valid(self, a: np.ndarray, b: np.ndarray) -> bool:
        """True when every state along ``a -> b`` (see :meth:`motion_states`) is valid."""
        return bool(np.all(self.is_valid_batch(self.motion_states(a, b))))


class PointChecker(_DiscRobots):
    """The same protocol for one disc robot planned on R² (the paper's point-leader mode, Table 1).

    States are ``[x, y]`` [m].

    Parameters
    ----------
    world:
        The obstacles and map bounds.
    radius:
        The robot's radius [m]; 0 for a true point.
    resolution:
        Largest distance [m] the robot may move between two checked states of a motion (default: half
        the radius, at least 0.1 m).
    """

    def __init__(self, world: World, radius: float = 0.0, resolution: float | None = None) -> None:
        super().__init__(world, radius, float(resolution) if resolution is not None else max(0.5 * radius, 0.1),
                         reach=0.0)
        self._bounds_f = tuple((float(lo), float(hi)) for lo, hi in world.bounds)
        self._planar = None  # planar_obstacles(), built when first asked

    def positions(self, pose: np.ndarray) -> np.ndarray:
        return np.asarray(pose, float)[None, :2]

    def positions_batch(self, poses: np.ndarray) -> np.ndarray:
        return np.atleast_2d(np.asarray(poses, float))[:, None, :2]

    def min_robot_distance(self, poses: np.ndarray) -> np.ndarray:
        return np.full(len(np.atleast_2d(poses)), np.inf)

    def _ends_inside(self, x: float, y: float) -> int:
        """1 when a disc at ``(x, y)`` is inside the map by more than the world's tolerance, -1 when
        it is outside by more than that, 0 on the boundary (let the exact test decide)."""
        r, tol = self.radius, self.world.tolerance
        (x0, x1), (y0, y1) = self._bounds_f
        if x0 + r + tol < x < x1 - r - tol and y0 + r + tol < y < y1 - r - tol:
            return 1
        if x < x0 + r - tol or x > x1 - r + tol or y < y0 + r - tol or y > y1 - r + tol:
            return -1
        return 0

    def _point_verdict(self, x: float, y: float) -> int:
        """1 valid, -1 invalid, 0 too close to the boundary to tell with floats (see :meth:`is_valid`)."""
        side = self._ends_inside(x, y)
        if side <= 0:
            return side
        if not self.world.obstacles:
            return 1
        r, tol = self.radius, self.world.tolerance
        d = self.world.distance_one(x, y, cutoff=r + 2.0 * tol)
        return 1 if d > r + tol else (-1 if d < r - tol else 0)

    def is_valid(self, pose: np.ndarray) -> bool:
        """Validity of one ``[x, y]``: the float loop of :meth:`World.distance_one` decides whenever
        the disc is clear of the map's boundary and every obstacle by more than the world's
        tolerance (then its answer is the batched one); :meth:`is_valid_batch` decides otherwise."""
        if self.world.scalar_queries:
            v = self._point_verdict(float(pose[0]), float(pose[1]))
            if v:
                return v > 0
        return bool(self.is_valid_batch(np.asarray(pose, float)[None])[0])

    def motion_valid(self, a: np.ndarray, b: np.ndarray) -> bool:
        """True when every state of :meth:`motion_states` along ``a -> b`` is valid.

        The same answer as checking those states with :meth:`is_valid_batch`, found in one compiled call
        wherever floats settle it (:meth:`ompl_planners.apfrrtstar.planar.PlanarObstacles.motion_verdict`:
        each obstacle tested against the whole segment, then the states against those that may come
        near); a motion that comes within the world's tolerance of a boundary is checked state by state.
        APF-RRT*'s compiled loop asks the same kernel, so stock OMPL planners and ours see the same checker.
        """
        verdict = self.planar_obstacles().motion_verdict(a, b)
        if verdict:
            return verdict > 0
        return bool(np.all(self.is_valid_batch(self.motion_states(a, b))))

    def clearance(self, pose: np.ndarray) -> float:
        if self.world.scalar_queries:
            return self.world.distance_one(float(pose[0]), float(pose[1])) - self.radius
        return super().clearance(pose)

    def clearance_details(self, pose: np.ndarray) -> Clearance:
        if not self.world.scalar_queries:
            return super().clearance_details(pose)
        x, y = float(pose[0]), float(pose[1])
        d, q, u, i = self.world.nearest_one(x, y)
        return Clearance(d - self.radius, 0, i, np.array([x, y]), np.array(q), np.array(u))

    def clearance_and_direction(self, pose: np.ndarray) -> tuple[float, np.ndarray]:
        if not self.world.scalar_queries:
            return super().clearance_and_direction(pose)
        d, _, u, _ = self.world.nearest_one(float(pose[0]), float(pose[1]))
        return d - self.radius, np.array(u)

    def planar_obstacles(self):
        """This checker (the world's polygons and discs, its bounds and tolerance, the robot's radius and
        the motion resolution) as the compiled loop reads it, the very numbers of the float loops
        (:class:`ompl_planners.apfrrtstar.planar.PlanarObstacles`): what lets APF-RRT* check motions
        and measure the field in its compiled loop."""
        if self._planar is None:
            from ompl_planners.apfrrtstar.planar import PlanarObstacles  # asked by the planner: OMPL is loaded

            w = self.world
            (x0, x1), (y0, y1) = w.bounds
            self._planar = PlanarObstacles(*w._k_polys[:3], w._k_verts, w._circ, np.array([x0, x1, y0, y1], float),
                                           float(self.radius), float(self.resolution), float(w.tolerance))
        return self._planar

    def clearance_within(self, pose: np.ndarray, cutoff: float) -> tuple[float, np.ndarray | None]:
        """:meth:`clearance_and_direction` where the clearance is at most ``cutoff`` [m]; beyond it
        ``(lower bound > cutoff, None)``, found without looking closely at far obstacles (the APF
        steering needs the direction only inside its influence range)."""
        if not self.world.scalar_queries:
            d, u = self.clearance_and_direction(pose)
            return (d, u) if d <= cutoff else (d, None)
        d, _, u, _ = self.world.nearest_one(float(pose[0]), float(pose[1]), cutoff + self.radius)
        return d - self.radius, (np.array(u) if u is not None else None)

    def is_valid_batch(self, poses: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(np.asarray(poses, float))[:, :2]
        ok = self.world.inside_bounds(p, self.radius)
        if self.world.obstacles:
            ok &= self.world.signed_distance(p, cutoff=self.radius + 1e-9) > self.radius
        return ok

    def _motion_steps(self, a: np.ndarray, b: np.ndarray) -> int:
        """Number of steps ``k`` of the motion ``a -> b``: no state moves more than ``resolution``."""
        d = np.asarray(b, float)[:2] - np.asarray(a, float)[:2]
        return max(1, int(np.ceil(np.linalg.norm(d) / self.resolution)))

    def motion_states(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        a = np.asarray(a, float)[:2]
        b = np.asarray(b, float)[:2]
        k = self._motion_steps(a, b)
        return a + np.linspace(0.0, 1.0, k + 1)[:, None] * (b - a)
