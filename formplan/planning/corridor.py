"""Corridor first, then shape: the formation planner that uses the formation's affine freedom.

1. **The centre's map.** :func:`centre_map` builds a :class:`~formplan.planning.cspace.CentreMap`:
   where the formation's centre can stand with the formation at its smallest allowed footprint
   (every heading of the mission's range, the smallest scales its spacing allows), plus the start's
   and goal's own footprints near them. If no chain of free cells joins start and goal, no pose path
   does: :func:`reachability_message` says so and where the goal is.
2. **The centre's path.** APF-RRT* (:class:`ompl_planners.APFRRTstar`) plans the centre in the plane,
   a centre being valid where the map's clearance is positive, with a clearance-aware cost: a
   motion costs its length times ``1 + w (1 - d / d_want)_+^2``, ``d`` the centre's distance to the
   nearest obstacle along it and ``d_want`` the distance the nominal formation needs. When the tree
   finds no path within ``centre_iterations``, an A* over the map's free cells under the same cost does
   (:func:`grid_centre_path`). The path is then shortcut wherever the straight segment is valid and
   costs no more. The map's queries are compiled (:mod:`formplan.planning._centre`).
3. **Convex regions.** The path is cut into pieces no longer than ``segment_length`` and each
   piece gets a convex obstacle-free region (:func:`~formplan.planning.regions.segment_region`).
4. **The shape.** At each waypoint the formation's affine transform is the QP
   :func:`~formplan.planning.regions.fit_formation` over the intersection of the regions of the two
   pieces it joins (so that both ends of every piece lie in the piece's region), its heading the
   best of the path's incoming, outgoing and mean tangents: every robot keeps ``mission.clearance``
   from the region's boundary where the region allows it, else the formation shrinks and centres
   in it. The places where ``mission.clearance`` could not be kept are reported.
5. **Verification.** The start and goal poses are joined to the farthest waypoints they reach by a
   straight motion; every motion is checked with the footprint checker, a failing one is split at
   a re-fitted midpoint, and the whole path is re-checked at fine resolution. When a motion stays
   blocked along the tree's centre path, steps 3-5 run again along the grid's (A*) centre path; when
   that fails too the planner says so (and :func:`plan_corridor` falls back to the pose-space APF-RRT*).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from scipy.spatial import ConvexHull, QhullError

from formplan.planning.adapters import HeadingLimitedChecker
from formplan.planning.problem import turn_in_place_twins
from formplan.planning.cspace import CentreMap, Footprint, Reachability, heading_set, smallest_footprints
from formplan.planning.regions import ConvexObstacles, Fit, Region, fit_formation, objective_floor, segment_region
from formplan.scenario.loader import Scenario
from ompl_planners import (
    APFRRTstar,
    PoseSpaceSettings,
    SpaceMetric,
    alloc_state,
    install_checker,
    make_point_space,
    make_pose_space,
    path_to_array,
    planner_tree,
    seed_ompl,
)


#: Weight [1/rad] of a heading's turn away from the path's tangent when the fits of several headings compare.
HEADING_WEIGHT = 0.5


@dataclass(frozen=True)
class CorridorSettings:
    """Settings of the corridor planner.

    Attributes
    ----------
    heading_step:
        Largest gap between two headings of the centre map's footprints [rad].
    resolution:
        Centre map cell size [m] (``None``: chosen from the map's area).
    centre_iterations:
        Most iterations the centre's APF-RRT* runs (it stops earlier at the first solution when asked).
        A budget in iterations, not seconds, so that a seeded plan is the same on a fast machine and a
        loaded one (with a 0.5 s budget paper-plant's tree found its path at iteration 4,589 when the
        machine was idle and not when it was busy, and the two runs planned different missions). The
        default, 3,000, takes ~0.35-0.45 s on this project's machine; the tree finds the generated
        suite's centre paths within 280-2,900 iterations where it finds them at all, and the grid's
        search answers the rest in about 0.1 s. At 4,000 one plant's tree finished at 3,602 with a
        path 1.32x its lower bound where the grid's is 1.10x (``python benchmarks/bench_plants.py``).
    centre_time:
        Most seconds the centre's APF-RRT* runs: a safety cap for slow machines, well above what
        ``centre_iterations`` take (a plan that hits it depends on the machine's speed again).
    clearance_weight:
        ``w`` of the centre's cost [-].
    segment_length:
        Longest piece of the centre path with one convex region [m] (``None``: the formation's
        reach at its nominal scale, at least 1 m).
    max_splits:
        How many times a motion that fails the footprint check is split at a re-fitted midpoint.
    fallback:
        When the corridor path fails verification, plan the pose space with APF-RRT* in the time left.
    slack:
        The fits seek ``mission.clearance + slack`` [m]: headroom for the smoother, whose corner cuts
        and blended turns bring robots a little closer than the waypoints do.
    centre_planner:
        ``"apfrrtstar"``: APF-RRT* in the plane; ``"grid"``: A* over the centre map's free cells
        under the same cost; ``"auto"``: APF-RRT*, and the grid search when it finds no path in
        ``centre_iterations`` or when the corridor along its path stays blocked.
    extra_cost:
        A further penalty of the centre's cost, ``f(points (k, 2)) -> (k,)`` [-], added to the clearance
        term (a search's predicted dose rate, say); None: none.
    """

    heading_step: float = math.radians(10.0)
    resolution: float | None = None
    centre_iterations: int = 3000
    centre_time: float = 2.0
    clearance_weight: float = 4.0
    segment_length: float | None = None
    max_splits: int = 3
    fallback: bool = True
    centre_planner: str = "auto"
    slack: float = 0.05
    extra_cost: Any = None

    def __post_init__(self) -> None:
        if self.centre_planner not in ("apfrrtstar", "grid", "auto"):
            raise ValueError(f"centre_planner: expected 'apfrrtstar', 'grid' or 'auto', got {self.centre_planner!r}")
        for k in ("heading_step", "centre_time", "clearance_weight"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{k}: must be a positive number, got {v!r}")
        for k in ("resolution", "segment_length"):
            v = getattr(self, k)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{k}: must be a positive number or None, got {v!r}")
        if not (isinstance(self.centre_iterations, int) and self.centre_iterations >= 1):
            raise ValueError(f"centre_iterations: must be a positive integer, got {self.centre_iterations!r}")
        if not (isinstance(self.slack, (int, float)) and math.isfinite(self.slack) and self.slack >= 0):
            raise ValueError(f"slack: must be a number >= 0, got {self.slack!r}")
        if not (isinstance(self.max_splits, int) and self.max_splits >= 0):
            raise ValueError(f"max_splits: must be an integer >= 0, got {self.max_splits!r}")
        if self.extra_cost is not None and not callable(self.extra_cost):
            raise ValueError(f"extra_cost: must be a function of (k, 2) points or None, got {self.extra_cost!r}")


#: The names :func:`plan_corridor` takes as keyword overrides.
CORRIDOR_OPTIONS = tuple(f.name for f in dataclasses.fields(CorridorSettings))


@dataclass(frozen=True)
class NarrowPlace:
    """A stretch of the path where ``mission.clearance`` could not be kept.

    Attributes
    ----------
    position:
        ``(2,)`` the formation's centre at the tightest pose there [m].
    clearance:
        The robots' smallest clearance [m] at that pose (the footprint checker's).
    obstacles:
        Names of the obstacles nearest the robots there (closest first).
    """

    position: np.ndarray
    clearance: float
    obstacles: tuple[str, ...]

    def describe(self, target: float) -> str:
        """One line: where, between what, and the clearance possible against ``target`` [m]."""
        between = " and ".join(f"'{n}'" for n in self.obstacles[:2]) or "the map's edge"
        return (f"narrow place at ({self.position[0]:.1f}, {self.position[1]:.1f}) by {between}: "
                f"clearance {self.clearance:.3f} m possible (mission.clearance {target:g} m)")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {"position": [float(v) for v in self.position], "clearance": float(self.clearance),
                "obstacles": list(self.obstacles)}


# ------------------------------------------------------------------------------------------ the centre's map
def verification_checker(scenario: Scenario) -> Any:
    """The scenario's footprint checker, heading-limited when the mission limits the heading."""
    lo, hi = scenario.mission.heading_range
    if hi - lo < 2 * math.pi - 1e-9:
        return HeadingLimitedChecker(scenario.checker, lo, hi)
    return scenario.checker


def centre_map(scenario: Scenario, heading_step: float = math.radians(10.0), resolution: float | None = None,
               cap: float | None = None) -> CentreMap:
    """The scenario's :class:`CentreMap`: smallest footprints over the mission's headings, and the
    start's and goal's own footprints in a window around each.

    Parameters
    ----------
    scenario:
        A formation-mode scenario.
    heading_step:
        Largest gap between two footprint headings [rad].
    resolution:
        Cell size [m] (``None``: from the map's area).
    cap:
        Clearance the map resolves [m] (``None``: ``mission.clearance + 0.5``).
    """
    m, f = scenario.mission, scenario.formation
    r = f.r_centered
    pairs = smallest_footprints(r, f.robot_radius, m.robot_margin, tuple(m.scale_range), m.anisotropic_scale)
    start, goal = scenario.pose("start"), scenario.pose("goal")
    heads = heading_set(tuple(m.heading_range), heading_step, extra=(start[2], goal[2]))
    fps = [Footprint(float(h), a, b) for h in heads for a, b in pairs]
    reach = float(np.max(np.linalg.norm(r, axis=1)))
    asked_cap = cap
    cap = float(m.clearance + 0.5) if cap is None else float(cap)
    windows = []
    for q in (start, goal):
        s_big = float(max(q[3:]))
        windows.append(([Footprint(float(q[2]), float(q[3]), float(q[-1]))], q[:2],
                        reach * s_big + f.robot_radius + cap + 1.0))
    cmap = CentreMap(scenario.world, r, f.robot_radius, fps, resolution=resolution, cap=cap, windows=windows)
    cmap.request = (heading_step, resolution, asked_cap)
    return cmap


def reachability_message(scenario: Scenario, reach: Reachability) -> str:
    """One line saying that (and where) the goal cannot be reached at the smallest footprint.

    Parameters
    ----------
    scenario:
        The scenario (its obstacle names).
    reach:
        The centre map's :class:`Reachability` answer.
    """
    (x0, x1), (y0, y1) = reach.goal_extent
    names = [scenario.obstacle_names[i] if i >= 0 else "the map's edge" for i in reach.boundary_obstacles[:3]]
    m = scenario.mission
    if reach.start_cell is None:
        return (f"mission.start: the formation cannot stand near its start {list(m.start.position)} even at its "
                f"smallest footprint")
    where = (f"the goal {list(m.goal.position)} lies in a region x [{x0:.1f}, {x1:.1f}] y [{y0:.1f}, {y1:.1f}] m"
             + (f" enclosed by {', '.join(repr(n) for n in names)}" if names else ""))
    if reach.goal_cell is None:
        return f"goal unreachable: the formation cannot stand at the goal even at its smallest footprint; {where}"
    return (f"goal unreachable: no corridor joins start and goal even at the formation's smallest footprint "
            f"(scale {min(m.scale_range):g}); {where}")


# ------------------------------------------------------------------------------------------ the centre's path
class CentreChecker:
    """Validity of a formation centre: the centre map's clearance above ``threshold`` (the checker
    protocol of :mod:`ompl_planners`, on ``(2,)`` centres).

    Parameters
    ----------
    cmap:
        The centre map.
    threshold:
        Clearance [m] a valid centre must exceed.
    """

    def __init__(self, cmap: CentreMap, threshold: float = 0.0) -> None:
        self.cmap = cmap
        self.threshold = float(threshold)
        b = cmap.world.bounds
        self._lo, self._hi = b[:, 0], b[:, 1]
        # the compiled queries' fixed arguments: grid, its origin and cell, the bounds, the threshold
        self._k = cmap.kernels
        self._grid = (cmap.clearance, float(b[0, 0]), float(b[1, 0]), float(cmap.h))
        self._box = (float(b[0, 0]), float(b[1, 0]), float(b[0, 1]), float(b[1, 1]), self.threshold)

    def is_valid_batch(self, v: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(np.asarray(v, float))[:, :2]
        inside = np.all((p >= self._lo) & (p <= self._hi), axis=1)
        return inside & (self.cmap.clearance_at(p) > self.threshold)

    def is_valid(self, v: np.ndarray) -> bool:
        return bool(self._k.point_valid(*self._grid, *self._box, float(v[0]), float(v[1])))

    def motion_states(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        a, b = np.asarray(a, float)[:2], np.asarray(b, float)[:2]
        n = max(1, int(math.ceil(float(np.linalg.norm(b - a)) / (0.5 * self.cmap.h))))
        return a + np.linspace(0.0, 1.0, n + 1)[:, None] * (b - a)

    def scan(self, a: np.ndarray, b: np.ndarray) -> tuple[bool, float]:
        """``(motion_valid(a, b), smallest map clearance over motion_states(a, b))``, in one compiled pass."""
        ok, low = self._k.motion_scan(*self._grid, *self._box, float(a[0]), float(a[1]), float(b[0]),
                                      float(b[1]), 0.5 * self.cmap.h)
        return bool(ok), float(low)

    def motion_valid(self, a: np.ndarray, b: np.ndarray) -> bool:
        return self.scan(a, b)[0]

    def clearance(self, v: np.ndarray) -> float:
        return float(self._k.bilinear(*self._grid, float(v[0]), float(v[1])))

    def clearance_and_direction(self, v: np.ndarray) -> tuple[float, np.ndarray]:
        c, d = self.cmap.clearance_and_direction(v)
        # at the map's cap the clearance is unresolved: far from everything, for the field
        return (math.inf if c >= self.cmap.cap - 1e-6 else c), d


class CentreCost:
    """The centre's clearance-aware motion cost (module docstring), on numpy arrays.

    Parameters
    ----------
    cmap:
        The centre map (its point distance grid).
    want:
        ``d_want`` [m].
    weight:
        ``w`` [-].
    extra:
        A further penalty ``f(points (k, 2)) -> (k,)`` [-] added to the clearance term, or None.
    """

    def __init__(self, cmap: CentreMap, want: float, weight: float, extra=None) -> None:
        self.cmap, self.want, self.weight = cmap, max(float(want), 1e-9), float(weight)
        self.extra = extra
        (x0, _), (y0, _) = cmap.world.bounds
        self._k = cmap.kernels
        self._args = (cmap.D, float(x0), float(y0), float(cmap.h), self.want, self.weight)

    def penalty(self, points: np.ndarray) -> np.ndarray:
        """``(k,)`` ``w (1 - d / d_want)_+^2`` (plus the extra penalty) at ``points`` ``(k, 2)``."""
        d = self.cmap.distance_at(points)
        pen = self.weight * np.clip(1.0 - d / self.want, 0.0, 1.0) ** 2
        return pen if self.extra is None else pen + np.asarray(self.extra(np.atleast_2d(points)), float)

    def segment(self, a: np.ndarray, b: np.ndarray) -> float:
        """Cost of the straight motion ``a -> b`` (trapezoid rule, samples a cell apart)."""
        if self.extra is None:   # compiled: the clearance term only
            return float(self._k.segment_cost(*self._args, float(a[0]), float(a[1]), float(b[0]), float(b[1])))
        a, b = np.asarray(a, float)[:2], np.asarray(b, float)[:2]
        L = float(np.linalg.norm(b - a))
        n = max(1, int(math.ceil(L / self.cmap.h)))
        pen = self.penalty(a + np.linspace(0.0, 1.0, n + 1)[:, None] * (b - a))
        return L * (1.0 + float(np.mean(0.5 * (pen[1:] + pen[:-1]))))


class _CentreObjective(ob.OptimizationObjective):
    """:class:`CentreCost` as an OMPL objective (additive, path length when the penalty is 0)."""

    def __init__(self, si: ob.SpaceInformation, cost: CentreCost, metric: SpaceMetric) -> None:
        super().__init__(si)
        self.cost, self.metric = cost, metric

    def stateCost(self, s):  # noqa: N802 (OMPL's name)
        return ob.Cost(0.0)

    def motionCost(self, s1, s2):  # noqa: N802 (OMPL's name)
        return ob.Cost(self.cost.segment(self.metric.to_array(s1), self.metric.to_array(s2)))

    def motionCostHeuristic(self, s1, s2):  # noqa: N802 (OMPL's name)
        return ob.Cost(float(np.linalg.norm(self.metric.to_array(s1) - self.metric.to_array(s2))))


@dataclass
class CentrePath:
    """The centre planner's output.

    Attributes
    ----------
    path:
        ``(k, 2)`` centre waypoints [m] (shortcut), empty when none was found.
    raw:
        ``(k0, 2)`` the planner's own waypoints [m].
    solved:
        An exact solution was found.
    status:
        OMPL's status name.
    time_to_first_solution:
        Seconds to the planner's first solution (``None`` when none).
    iterations:
        Planner iterations.
    tree:
        The centre's search tree.
    method:
        What found the path: ``"apfrrtstar"`` or ``"grid"``.
    """

    path: np.ndarray
    raw: np.ndarray
    solved: bool
    status: str
    time_to_first_solution: float | None
    iterations: int | None
    tree: Any
    method: str = "apfrrtstar"


def plan_centre(scenario: Scenario, cmap: CentreMap, cost: CentreCost, time_limit: float, seed: int,
                stop_at_first: bool, method: str = "apfrrtstar", start: np.ndarray | None = None,
                goal: np.ndarray | None = None, max_iterations: int | None = None) -> CentrePath:
    """APF-RRT* on the plane for the formation's centre, then shortcut (module docstring, step 2).

    Parameters
    ----------
    scenario:
        The scenario (start, goal, its planner section's APF options).
    cmap:
        Its centre map.
    cost:
        The clearance-aware cost.
    time_limit:
        Seconds for ``solve``.
    seed:
        Random seed.
    stop_at_first:
        Stop at the first solution.
    method:
        ``"apfrrtstar"``, ``"grid"`` or ``"auto"`` (:attr:`CorridorSettings.centre_planner`).
    start, goal:
        ``(2,)`` centres [m] (default: the mission's).
    max_iterations:
        The tree's iteration budget (:attr:`CorridorSettings.centre_iterations`; the scenario's
        ``planner.max_iterations`` too, the smaller of the two when both are set).
    """
    start = scenario.pose("start")[:2] if start is None else np.asarray(start, float)[:2]
    goal = scenario.pose("goal")[:2] if goal is None else np.asarray(goal, float)[:2]
    checker = CentreChecker(cmap)
    if method == "grid":
        t0 = time.perf_counter()
        raw = grid_centre_path(cmap, cost, start, goal)
        ok = len(raw) > 0
        path = shortcut(raw, checker, cost) if ok else raw
        return CentrePath(path, raw, ok, "EXACT_SOLUTION" if ok else "INFEASIBLE",
                          time.perf_counter() - t0 if ok else None, None, None, "grid")
    b = scenario.bounds
    space = make_point_space((float(b[0, 0]), float(b[1, 0])), (float(b[0, 1]), float(b[1, 1])))
    metric = SpaceMetric(space)
    ss = og.SimpleSetup(space)
    si = ss.getSpaceInformation()
    keep = install_checker(si, checker, None, metric)
    s0, s1 = alloc_state(space, start, metric), alloc_state(space, goal, metric)
    ss.setStartAndGoalStates(s0, s1, float(cmap.h))
    obj = _CentreObjective(si, cost, metric)
    obj.setCostThreshold(ob.Cost(math.inf if stop_at_first else 0.0))
    ss.setOptimizationObjective(obj)
    seed_ompl(seed)
    opts = scenario.planner.apf_options()
    opts["clearance_lipschitz"] = 1.0
    if opts["max_repulsion"] is None:
        opts["max_repulsion"] = 1.0
    if max_iterations is not None:
        given = opts.get("max_iterations")
        opts["max_iterations"] = int(max_iterations if given is None else min(given, max_iterations))
    p = APFRRTstar(si, seed=seed, obstacle_info=checker, **opts)
    ss.setPlanner(p)
    ss.setup()
    status = ss.solve(float(time_limit))
    exact = bool(ss.haveExactSolutionPath())
    raw = path_to_array(ss.getSolutionPath(), metric) if exact else np.zeros((0, 2))
    tree = planner_tree(p, si, metric)
    del keep, s0, s1
    path = shortcut(raw, checker, cost) if len(raw) else raw
    if len(path) and np.linalg.norm(path[-1] - goal) > 1e-9:
        path = np.vstack([path, goal])
    if not exact and method == "auto":
        grid = plan_centre(scenario, cmap, cost, time_limit, seed, stop_at_first, "grid", start, goal)
        grid.tree, grid.iterations = tree, p.iterations
        grid.status = f"{grid.status} (grid search; APF-RRT*: {status.getStatus().name})"
        return grid
    return CentrePath(path, raw, exact, status.getStatus().name, p.time_to_first_solution, p.iterations, tree)


def grid_centre_path(cmap: CentreMap, cost: CentreCost, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """The cheapest 8-connected chain of free cells from ``start`` to ``goal`` under ``cost`` (A*, compiled:
    an edge between neighbours costs the mean of their cells' ``1 + penalty`` times its length); ``(k, 2)``
    centres [m] from ``start`` to ``goal``, empty when none.

    Parameters
    ----------
    cmap:
        The centre map.
    cost:
        The clearance-aware cost (each cell's penalty).
    start, goal:
        ``(2,)`` centres [m].
    """
    free = cmap.free()
    sc = cmap.nearest_free_cell(start, free, 2 * cmap.h)
    gc = cmap.nearest_free_cell(goal, free, 2 * cmap.h)
    if sc is None or gc is None:
        return np.zeros((0, 2))
    rr, cc = np.nonzero(free)
    pen = np.full(free.shape, np.inf)
    pen[rr, cc] = 1.0 + cost.penalty(cmap.cell_centre(rr, cc))
    rows, cols = cmap.kernels.grid_astar(free, pen, float(cmap.h), sc[0], sc[1], gc[0], gc[1])
    if len(rows) == 0:
        return np.zeros((0, 2))
    pts = cmap.cell_centre(rows, cols)
    return np.vstack([np.asarray(start, float)[None, :2], pts, np.asarray(goal, float)[None, :2]])


def densify(path: np.ndarray, step: float) -> np.ndarray:
    """``(m, 2)`` the polyline ``path`` with points inserted so no two are more than ``step`` [m] apart."""
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(math.ceil(float(np.linalg.norm(b - a)) / step)))
        out.append(a + (np.arange(1, n + 1) / n)[:, None] * (b - a))
    return np.concatenate(out)


def shortcut(path: np.ndarray, checker: CentreChecker, cost: CentreCost, patience: int = 8) -> np.ndarray:
    """Greedy shortcutting: from each kept point, the farthest later point whose straight segment is
    valid, costs no more than the path it replaces and keeps at least the smallest map clearance of
    that path (so a path centred in a door stays centred), trying up to ``patience`` points past a
    failure.

    Parameters
    ----------
    path:
        ``(k, 2)`` centre waypoints [m].
    checker:
        Centre validity.
    cost:
        The clearance-aware cost.
    patience:
        Further points tried after a rejected one.
    """
    p = densify(np.asarray(path, float), max(1.0, 4 * checker.cmap.h))
    seg = np.array([cost.segment(a, b) for a, b in zip(p[:-1], p[1:])])
    cum = np.r_[0.0, np.cumsum(seg)]
    cmap = checker.cmap
    low = np.array([checker.scan(a, b)[1] for a, b in zip(p[:-1], p[1:])])
    out = [0]
    i = 0
    n = len(p)
    while i < n - 1:
        best, miss, j = i + 1, 0, i + 2
        floor = low[i]
        while j < n and miss <= patience:
            floor = min(floor, low[j - 1])
            keeps = min(floor, cmap.cap) - 0.25 * cmap.h
            ok, lowest = checker.scan(p[i], p[j])
            if ok and lowest >= keeps and cost.segment(p[i], p[j]) <= cum[j] - cum[i] + 1e-9:
                best, miss = j, 0
            else:
                miss += 1
            j += 1
        out.append(best)
        i = best
    return p[out]


# ------------------------------------------------------------------------------------------ regions and shape
def _angle(v: np.ndarray) -> float:
    return float(math.atan2(v[1], v[0]))


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _clip_heading(h: float, lo: float, hi: float) -> float:
    if hi - lo >= 2 * math.pi - 1e-9:
        return _wrap(h)
    h = _wrap(h)
    if lo <= h <= hi:
        return h
    return lo if abs(_wrap(h - lo)) < abs(_wrap(h - hi)) else hi


@dataclass
class ShapedPath:
    """Waypoint poses fitted into the corridor.

    Attributes
    ----------
    centres:
        ``(k, 2)`` the centre path's waypoints [m] (resampled).
    regions:
        One region per piece (``k - 1``).
    fits:
        One :class:`Fit` per interior waypoint (``k - 2``).
    """

    centres: np.ndarray
    regions: list[Region]
    fits: list[Fit]


def shape_corridor(scenario: Scenario, centres: np.ndarray, clearance: float,
                   segment_length: float | None = None) -> ShapedPath:
    """Regions along the centre path and the formation fitted at each interior waypoint (steps 3-4).

    Parameters
    ----------
    scenario:
        The scenario (world, formation, mission).
    centres:
        ``(k, 2)`` centre path [m], start to goal.
    clearance:
        The margin sought [m] (``mission.clearance``).
    segment_length:
        Longest piece [m] (``None``: the formation's reach at its nominal scale, at least 1 m).
    """
    m, f = scenario.mission, scenario.formation
    r = f.r_centered
    reach = float(np.max(np.linalg.norm(r, axis=1)))
    s_start, s_goal = float(m.start.scale), float(m.goal.scale)
    if segment_length is None:
        segment_length = max(1.0, reach * max(s_start, s_goal))
    c = densify(np.asarray(centres, float), float(segment_length))
    obstacles = ConvexObstacles(scenario.world)
    half = reach * float(m.scale_range[1]) + f.robot_radius + clearance + 1.0
    regions = [segment_region(obstacles, a, b, half, scenario.bounds) for a, b in zip(c[:-1], c[1:])]
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))]
    total = max(float(arc[-1]), 1e-9)
    lo_h, hi_h = m.heading_range
    sep = 2.0 * f.robot_radius + m.robot_margin
    fits = []
    for k in range(1, len(c) - 1):
        t_in, t_out = c[k] - c[k - 1], c[k + 1] - c[k]
        a_in, a_out = _angle(t_in), _angle(t_out)
        a_mid = a_in + 0.5 * _wrap(a_out - a_in)
        region = regions[k - 1] & regions[k]
        # a door's walls: line up with the half-planes the obstacles give, the way the path goes
        walls = region.normals[region.obstacles >= 0]
        along = [_angle(np.array([-n[1], n[0]])) for n in walls]
        along = [a if abs(_wrap(a - a_mid)) <= math.pi / 2 else _wrap(a + math.pi) for a in along]
        along = [a for a in along if abs(_wrap(a - a_mid)) <= math.radians(45.0)]
        cands = {round(_clip_heading(h, lo_h, hi_h), 9) for h in (a_in, a_out, a_mid, *along)}
        nominal = float(np.clip(s_start + (s_goal - s_start) * arc[k] / total, *m.scale_range))
        best, best_score = None, math.inf
        # nearest the path's tangent first; a heading whose score cannot beat the best even at the QP's
        # least objective is not solved (the answer is the same: branch and bound)
        floor = objective_floor(nominal, c[k], clearance)
        for h in sorted(cands, key=lambda h: (abs(_wrap(h - a_mid)), h)):
            turn = HEADING_WEIGHT * abs(_wrap(h - a_mid))   # ties go to the path's tangent
            if best is not None and floor + turn >= best_score:
                break
            fit = fit_formation(region, r, f.robot_radius, h, c[k], tuple(m.scale_range), nominal, clearance, sep,
                                anisotropic=m.anisotropic_scale, max_shift=0.5 * float(segment_length))
            score = fit.objective + turn
            if fit.ok and (best is None or score < best_score or (score == best_score and h < best.heading)):
                best, best_score = fit, score
        if best is None:
            best = Fit(False, c[k].copy(), _clip_heading(a_out, lo_h, hi_h), np.full(2, nominal), -math.inf, math.inf)
        fits.append(best)
    return ShapedPath(c, regions, fits)


# ------------------------------------------------------------------------------------------ verification
def encloses_obstacle(scenario: Scenario, checker: Any, pose: np.ndarray) -> bool:
    """True when an obstacle's centre (or a vertex) lies inside the convex hull of the robots at ``pose``
    (a formation surrounding a tank: it can only slide onto that pose through a gap).

    Parameters
    ----------
    scenario:
        The scenario (its obstacles).
    checker:
        The footprint checker (``positions``).
    pose:
        ``(d,)`` pose.
    """
    pts = checker.positions(pose)
    try:
        eq = ConvexHull(pts).equations
    except QhullError:
        return False
    for o in scenario.world.obstacles:
        probe = o.center[None] if o.kind == "circle" else np.vstack([o.center, o.vertices])
        if np.any(np.all(probe @ eq[:, :2].T + eq[:, 2] <= 0.0, axis=1)):
            return True
    return False


def approach(scenario: Scenario, checker: Any, centre_ok: CentreChecker, pose: np.ndarray, towards: np.ndarray,
             n_dirs: int = 32) -> list[np.ndarray] | None:
    """A way onto a pose that surrounds an obstacle: ``[pre, (twin,) pose]`` with ``pre`` the pose moved
    back along one of ``n_dirs`` directions by the formation's reach plus a metre, the straight slide
    ``pre -> pose`` (or ``pre -> twin``, then the turn in place onto ``pose``) free, ``pre``'s centre
    free in the centre map; the one nearest ``towards`` (``(2,)`` [m]), or ``None``.

    Parameters
    ----------
    scenario:
        The scenario (its formation).
    checker:
        The footprint checker.
    centre_ok:
        The centre map's validity.
    pose:
        ``(d,)`` the start or goal pose.
    towards:
        ``(2,)`` where the path comes from or goes to [m].
    n_dirs:
        Directions tried.
    """
    f = scenario.formation
    reach = float(np.max(np.linalg.norm(f.r_centered, axis=1)))
    dist = reach * float(np.max(pose[3:])) + f.robot_radius + 1.0
    ends = [pose, *turn_in_place_twins(checker, pose, 4)]
    best, best_d = None, math.inf
    for k, q in enumerate(ends):
        for phi in 2 * math.pi * np.arange(n_dirs) / n_dirs:
            pre = q.copy()
            pre[:2] = q[:2] + dist * np.array([math.cos(phi), math.sin(phi)])
            d = float(np.linalg.norm(pre[:2] - towards)) + (0.0 if k == 0 else 4.0 * dist)  # turns last
            if d >= best_d or not centre_ok.is_valid(pre[:2]) or not checker.is_valid(pre):
                continue
            if checker.motion_valid(pre, q):
                best, best_d = ([pre, q] if k == 0 else [pre, q, pose]), d
    return best


def _midpoint_fit(scenario: Scenario, a: np.ndarray, b: np.ndarray, region: Region | None,
                  clearance: float) -> np.ndarray:
    """A pose between ``a`` and ``b``: fitted into ``region`` at the mean heading when there is one."""
    m, f = scenario.mission, scenario.formation
    mid = 0.5 * (a + b)
    mid[2] = _wrap(a[2] + 0.5 * _wrap(b[2] - a[2]))
    if region is None:
        return mid
    fit = fit_formation(region, f.r_centered, f.robot_radius, float(mid[2]), mid[:2], tuple(m.scale_range),
                        float(np.mean(mid[3:])), clearance, 2.0 * f.robot_radius + m.robot_margin,
                        anisotropic=m.anisotropic_scale)
    return fit.pose(m.anisotropic_scale) if fit.ok else mid


def connect_ends(checker: Any, start: np.ndarray, goal: np.ndarray, poses: list[np.ndarray],
                 window: int = 12) -> list[np.ndarray]:
    """``[start, ..., goal]``: the start joined by a straight motion to the first waypoint it reaches
    among the first ``window``, the goal from the last one among the last ``window`` that reaches it
    (the waypoints skipped are those the straight motion is blocked to).

    Parameters
    ----------
    checker:
        The footprint checker (``motion_valid``).
    start, goal:
        ``(d,)`` poses.
    poses:
        The interior waypoint poses.
    window:
        How many waypoints at each end are tried.
    """
    inner = list(poses)
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    for k in range(min(window, len(inner))):
        if checker.motion_valid(start, inner[k]):
            inner = inner[k:]
            break
    for k in range(len(inner) - 1, max(-1, len(inner) - 1 - window), -1):
        if checker.motion_valid(inner[k], goal):
            inner = inner[:k + 1]
            break
    return [start, *inner, goal]


def _motion_clearance(checker: Any, x: np.ndarray, y: np.ndarray, keep: float) -> float:
    """The smallest clearance [m] along the motion ``x -> y``, exact below ``keep`` (``keep`` above it)."""
    return min(float(np.min(checker.clearance_batch(checker.motion_states(x, y), cutoff=keep))), keep)


def _split_thin(scenario: Scenario, checker: Any, x: np.ndarray, y: np.ndarray, region: Region | None,
                clearance: float, keep: float) -> np.ndarray | None:
    """A re-fitted midpoint for the valid motion ``x -> y`` when the motion comes closer to an obstacle
    than ``keep`` [m] (or than its ends, where they are closer) by more than a millimetre, as a straight
    interpolation of heading and scale does that cuts into a door's entry before the formation has
    shrunk; ``None`` when the motion keeps its distance or no midpoint makes both halves keep more."""
    if keep <= 0.0 or region is None or getattr(checker, "clearance_batch", None) is None:
        return None
    want = min(keep, float(np.min(checker.clearance_batch(np.array([x, y]), cutoff=keep))))
    low = _motion_clearance(checker, x, y, keep)
    if low >= want - 1e-3:
        return None
    mid = _midpoint_fit(scenario, x, y, region, clearance)
    if not (checker.is_valid(mid) and checker.motion_valid(x, mid) and checker.motion_valid(mid, y)):
        return None
    better = min(_motion_clearance(checker, x, mid, keep), _motion_clearance(checker, mid, y, keep))
    return mid if better > low + 1e-3 else None


def repair(scenario: Scenario, checker: Any, poses: list[np.ndarray], regions_of: list[Region | None],
           clearance: float, depth: int, keep: float = 0.0) -> tuple[list[np.ndarray], list[int]]:
    """Split every motion that fails ``checker.motion_valid`` at a re-fitted midpoint, up to ``depth``
    times; returns the poses and the indices of motions still blocked. A valid motion that comes closer
    to an obstacle than ``keep`` [m] (and than its ends) is split the same way where the split lets both
    halves keep more (:func:`_split_thin`), up to the same depth.

    Parameters
    ----------
    scenario:
        The scenario.
    checker:
        The footprint checker.
    poses:
        ``(d,)`` poses, start to goal.
    regions_of:
        The region of each motion (``len(poses) - 1``; ``None``: none).
    clearance:
        The margin sought [m].
    depth:
        Most splits of one motion.
    keep:
        The clearance [m] a valid motion should keep (``mission.clearance``; 0: none).
    """
    out = [poses[0]]
    blocked = []
    for k, (a, b) in enumerate(zip(poses[:-1], poses[1:])):
        stack = [(a, b, 0)]
        while stack:
            x, y, d = stack.pop()
            if checker.motion_valid(x, y):
                mid = _split_thin(scenario, checker, x, y, regions_of[k], clearance, keep) if d < depth else None
                if mid is not None:
                    stack.append((mid, y, d + 1))
                    stack.append((x, mid, d + 1))
                    continue
                out.append(y)
                continue
            if d >= depth:
                blocked.append(len(out) - 1)
                out.append(y)
                continue
            mid = _midpoint_fit(scenario, x, y, regions_of[k], clearance)
            stack.append((mid, y, d + 1))
            stack.append((x, mid, d + 1))
    return out, blocked


def drop_collinear(poses: np.ndarray, tol: float = 1e-3) -> np.ndarray:
    """Remove waypoints that lie on the straight interpolation of their neighbours (position within
    ``tol`` [m], heading and scales within ``tol``)."""
    if len(poses) < 3:
        return poses
    keep = [0]
    for k in range(1, len(poses) - 1):
        a, p, b = poses[keep[-1]], poses[k], poses[k + 1]
        ab = b[:2] - a[:2]
        L2 = float(ab @ ab)
        t = float((p[:2] - a[:2]) @ ab / L2) if L2 > 1e-18 else 0.5
        q = a + t * (b - a)
        q[2] = _wrap(a[2] + t * _wrap(b[2] - a[2]))
        if not (0.0 < t < 1.0 and np.linalg.norm(p[:2] - q[:2]) < tol and abs(_wrap(p[2] - q[2])) < tol
                and np.all(np.abs(p[3:] - q[3:]) < tol)):
            keep.append(k)
    keep.append(len(poses) - 1)
    return poses[keep]


def narrow_places(scenario: Scenario, checker: Any, fits: list[Fit], target: float) -> list[NarrowPlace]:
    """The stretches of consecutive waypoints whose fit kept less than ``target`` [m], each at its
    tightest pose (the footprint checker's clearance there and the obstacles nearest its robots).

    Parameters
    ----------
    scenario:
        The scenario (obstacle names).
    checker:
        The footprint checker.
    fits:
        The waypoint fits.
    target:
        ``mission.clearance`` [m].
    """
    aniso = scenario.mission.anisotropic_scale
    out = []
    k = 0
    while k < len(fits):
        if not (fits[k].ok and fits[k].margin < target - 1e-3):
            k += 1
            continue
        j = k
        while j + 1 < len(fits) and fits[j + 1].ok and fits[j + 1].margin < target - 1e-3:
            j += 1
        poses = np.array([fits[i].pose(aniso) for i in range(k, j + 1)])
        clr = np.asarray(checker.clearance_batch(poses))
        i = int(np.argmin(clr))
        pos = checker.positions(poses[i])
        near = scenario.world.nearest(pos)
        order = np.argsort(near.distance)
        names = []
        for o in near.obstacle[order]:
            if o >= 0 and scenario.obstacle_names[int(o)] not in names:
                names.append(scenario.obstacle_names[int(o)])
        out.append(NarrowPlace(poses[i][:2].copy(), float(clr[i]), tuple(names[:3])))
        k = j + 1
    return out


@dataclass
class CorridorOutcome:
    """Everything :func:`corridor_path` found, for :func:`formplan.planning.plan` to report.

    Attributes
    ----------
    path:
        ``(k, d)`` pose waypoints (empty when none).
    verified:
        Every motion passed the footprint checker.
    reachability:
        The centre map's answer.
    centre:
        The centre planner's output (``None`` when the goal is unreachable).
    shaped:
        The regions and fits (``None`` when no centre path).
    narrow:
        The narrow places.
    message:
        What went wrong, one line (empty on success).
    blocked:
        ``(x, y)`` where motions stayed blocked after the splits [m].
    checker:
        The footprint checker the motions were checked with.
    """

    path: np.ndarray
    verified: bool
    reachability: Reachability
    centre: CentrePath | None = None
    shaped: ShapedPath | None = None
    narrow: list[NarrowPlace] = dataclasses.field(default_factory=list)
    message: str = ""
    blocked: list[tuple[float, float]] = dataclasses.field(default_factory=list)
    checker: Any = None


def corridor_path(scenario: Scenario, settings: CorridorSettings, time_limit: float, seed: int,
                  stop_at_first: bool, cmap: CentreMap | None = None) -> CorridorOutcome:
    """Steps 1-5 of the module docstring; the pose path and how it was found.

    Parameters
    ----------
    scenario:
        A formation-mode scenario.
    settings:
        The planner's settings.
    time_limit:
        Seconds the centre planner may use at most (with ``settings.centre_time``).
    seed:
        Random seed.
    stop_at_first:
        The centre planner stops at its first solution.
    cmap:
        A centre map to reuse when :func:`centre_map` built it with the settings' heading step and
        resolution (otherwise, and by default, built here).
    """
    m, f = scenario.mission, scenario.formation
    if cmap is None or cmap.request != (settings.heading_step, settings.resolution, None):
        cmap = centre_map(scenario, settings.heading_step, settings.resolution)  # none given, or built otherwise
    start, goal = scenario.pose("start"), scenario.pose("goal")
    reach = cmap.reachability(start[:2], goal[:2])
    empty = np.zeros((0, scenario.pose_dim))
    if not reach.reachable:
        return CorridorOutcome(empty, False, reach, message=reachability_message(scenario, reach))
    r = f.r_centered
    nominal = max(float(m.start.scale), float(m.goal.scale))
    want = float(np.max(np.linalg.norm(r, axis=1))) * nominal + f.robot_radius + float(m.clearance)
    cost = CentreCost(cmap, min(want, cmap.band), settings.clearance_weight, settings.extra_cost)
    checker = verification_checker(scenario)
    ok = CentreChecker(cmap)
    head, tail = [start], [goal]   # the poses before and after the corridor
    if encloses_obstacle(scenario, checker, goal):
        tail = approach(scenario, checker, ok, goal, start[:2]) or tail
    if encloses_obstacle(scenario, checker, start):
        way = approach(scenario, checker, ok, start, tail[0][:2])
        head = way[::-1] if way else head
    centre = plan_centre(scenario, cmap, cost, min(float(time_limit), settings.centre_time), seed, stop_at_first,
                         settings.centre_planner, start=head[-1][:2], goal=tail[0][:2],
                         max_iterations=settings.centre_iterations)
    if not centre.solved:
        return CorridorOutcome(empty, False, reach, centre,
                               message=f"the centre planner found no path ({centre.status})")
    out = _corridor_along(scenario, settings, checker, reach, centre, head, tail)
    if out.blocked and settings.centre_planner == "auto" and centre.method == "apfrrtstar":
        # the tree's path leads the formation where its shape cannot follow: the grid's cheapest chain
        grid = plan_centre(scenario, cmap, cost, 0.0, seed, stop_at_first, "grid", start=head[-1][:2],
                           goal=tail[0][:2])
        if grid.solved:
            grid.tree, grid.iterations = centre.tree, centre.iterations
            grid.status = f"{grid.status} (grid search; the APF-RRT* path's corridor stayed blocked)"
            again = _corridor_along(scenario, settings, checker, reach, grid, head, tail)
            out = again if not again.blocked else out
    return out


def _corridor_along(scenario: Scenario, settings: CorridorSettings, checker: Any, reach: Reachability,
                    centre: CentrePath, head: list[np.ndarray], tail: list[np.ndarray]) -> CorridorOutcome:
    """Steps 3-5 of the module docstring along one centre path: regions, shapes, the poses joined to
    ``head`` and ``tail`` (the poses before and after the corridor), their motions checked and repaired
    (the fine re-check of the whole path is the caller's)."""
    m = scenario.mission
    shaped = shape_corridor(scenario, centre.path, float(m.clearance) + settings.slack, settings.segment_length)
    aniso = m.anisotropic_scale
    inner = [fit.pose(aniso) for fit in shaped.fits]
    poses = head[:-1] + connect_ends(checker, head[-1], tail[0], inner) + tail[1:]
    # the region of each motion: a waypoint's pose lies in the regions of both pieces it joins
    idx = {id(p): k for k, p in enumerate(inner)}
    regions_of = []
    for a, b in zip(poses[:-1], poses[1:]):
        kb = idx.get(id(b))
        regions_of.append(shaped.regions[kb] if kb is not None else
                          (shaped.regions[idx[id(a)] + 1] if id(a) in idx else None))
    poses, blocked = repair(scenario, checker, poses, regions_of, float(m.clearance) + settings.slack,
                            settings.max_splits, keep=float(m.clearance))
    path = drop_collinear(np.array(poses))
    narrow = narrow_places(scenario, checker, shaped.fits, float(m.clearance))
    where = [tuple(float(v) for v in poses[k][:2]) for k in blocked]
    msg = "" if not blocked else (f"the corridor path stays blocked near ({where[0][0]:.1f}, {where[0][1]:.1f})"
                                  f" after {settings.max_splits} splits")
    return CorridorOutcome(path, not blocked, reach, centre, shaped, narrow, msg, where, checker)


def pose_metric(scenario: Scenario) -> SpaceMetric:
    """The pose space's numpy metric (the objective's metre-equivalents)."""
    m = scenario.mission
    b = scenario.bounds
    reach = float(np.max(np.linalg.norm(scenario.formation.r_centered, axis=1)))
    space = make_pose_space(PoseSpaceSettings(low=(float(b[0, 0]), float(b[1, 0])),
                                              high=(float(b[0, 1]), float(b[1, 1])),
                                              scale_range=tuple(m.scale_range), formation_radius=reach,
                                              anisotropic=m.anisotropic_scale))
    return SpaceMetric(space)



def unreachable_reason(scenario: Scenario, cmap: CentreMap | None = None) -> str | None:
    """``None`` when a chain of free centre cells joins start and goal at the formation's smallest
    footprint (or in point mode), else the one-line :func:`reachability_message`.

    Parameters
    ----------
    scenario:
        A loaded scenario.
    cmap:
        Its centre map to reuse (default: built here).
    """
    if scenario.mission.mode != "formation":
        return None
    cmap = cmap or centre_map(scenario)
    reach = cmap.reachability(scenario.pose("start")[:2], scenario.pose("goal")[:2])
    return None if reach.reachable else reachability_message(scenario, reach)
