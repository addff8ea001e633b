"""Plan a scenario's formation pose (or point robot) with APF-RRT* or any stock OMPL planner.

:func:`build_problem` turns a :class:`~formplan.scenario.Scenario` into an OMPL problem: the pose
space ``R^2 x SO(2) x R^1`` (or ``R^2`` in point mode, ``x R^2`` with an anisotropic scale) with the
scenario's bounds, the shared footprint checker installed as the validity checker and a batched
motion validator, start and goal states, and a path-length objective in metre-equivalents.
:func:`plan` runs a planner by name on it and returns a :class:`PlanResult` whose path has been
re-checked state by state at a fine resolution.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from ompl_planners import (APFRRTstar, PoseSpaceSettings, SpaceMetric, Tree, alloc_state, install_checker,
                           make_planner, make_point_space, make_pose_space, path_to_array, planner_names)
from formplan.errors import FormplanError
from formplan.scenario import Scenario


class PlannerNameError(FormplanError, ValueError):
    """An unknown planner name; the message lists the valid names."""


class HeadingLimitedChecker:
    """A checker that also rejects poses whose heading leaves ``[low, high]`` [rad].

    Wraps any checker with the protocol (``is_valid``, ``is_valid_batch``, ``clearance``,
    ``clearance_and_direction``, ``motion_valid``); headings are compared after wrapping to
    ``[-pi, pi)``.
    """

    def __init__(self, checker: Any, low: float, high: float) -> None:
        self.inner = checker
        self.low, self.high = float(low), float(high)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def _ok(self, q: np.ndarray) -> np.ndarray:
        h = (np.atleast_2d(q)[:, 2] + np.pi) % (2 * np.pi) - np.pi
        return (h >= self.low) & (h <= self.high)

    def is_valid(self, pose: np.ndarray) -> bool:
        return bool(self._ok(np.asarray(pose, float))[0]) and bool(self.inner.is_valid(pose))

    def is_valid_batch(self, poses: np.ndarray) -> np.ndarray:
        q = np.atleast_2d(np.asarray(poses, float))
        return self._ok(q) & np.asarray(self.inner.is_valid_batch(q), bool)

    def motion_valid(self, a: np.ndarray, b: np.ndarray) -> bool:
        return bool(np.all(self.is_valid_batch(self.inner.motion_states(a, b))))


class FormationAdapter:
    """Turn, shrink and slide a blocked formation step (the planner's ``extension_adapter``).

    When the step ``x_near -> x_new`` collides, propose poses at the same centre position: the shape
    of ``x_near`` (a pure translation), or the heading of ``x_new`` kept or turned so the
    formation's long axis points along the step (both ways), combined with the scale kept or shrunk
    geometrically down to the smallest allowed. Candidates
    that still collide are slid out of the nearest obstacle along ``clearance_and_direction``
    (up to ``slides`` times, the best ``retract`` of them). Valid candidates are returned closest to
    ``x_new`` first (pose metric). This is the formation's own way through a narrow passage: line
    up with it, shrink, and centre in it.

    Parameters
    ----------
    checker:
        The footprint checker (``is_valid_batch``, ``clearance_and_direction``).
    formation_r:
        ``(n, 2)`` centred nominal shape [m] (its principal axis defines "long").
    scale_range:
        ``(min, max)`` allowed scale.
    metric:
        The pose space's metric (ranks the candidates).
    shrink:
        Factors applied to the current scale.
    max_candidates:
        At most this many valid candidates are returned.
    retract, slides, slack:
        How many colliding candidates are slid, how many slides each, and the clearance [m] a
        slide aims for.
    """

    def __init__(self, checker: Any, formation_r: np.ndarray, scale_range: tuple[float, float],
                 metric: SpaceMetric, shrink: tuple[float, ...] = (1.0, 0.8, 0.6, 0.45),
                 max_candidates: int = 3, retract: int = 2, slides: int = 3, slack: float = 0.05) -> None:
        self.checker = checker
        r = np.asarray(formation_r, float)
        w, v = np.linalg.eigh(r.T @ r)
        major = v[:, int(np.argmax(w))]
        self.axis_angle = float(np.arctan2(major[1], major[0]))
        self.scale_range = (float(scale_range[0]), float(scale_range[1]))
        self.metric = metric
        self.shrink = np.asarray(shrink, float)
        self.max_candidates = int(max_candidates)
        self.retract = int(retract)
        self.slides = int(slides)
        self.slack = float(slack)

    def _slide(self, q: np.ndarray) -> np.ndarray | None:
        q = q.copy()
        for _ in range(self.slides):
            d, u = self.checker.clearance_and_direction(q)
            q[:2] += (self.slack - float(d)) * np.asarray(u, float)[:2]
            if self.checker.is_valid(q):
                return q
        return None

    def alternatives(self, x_near: np.ndarray, x_new: np.ndarray) -> np.ndarray:
        """``(k, d)`` valid candidate poses, best first (see the class docstring)."""
        step = x_new[:2] - x_near[:2]
        along = float(np.arctan2(step[1], step[0])) - self.axis_angle if np.any(step) else float(x_new[2])
        headings = np.array([x_new[2], along, along + np.pi])
        lo, hi = self.scale_range
        scales = np.unique(np.clip(x_new[3] * self.shrink, lo, hi))
        hh, ss = np.meshgrid(np.arange(3), scales, indexing="ij")
        cand = np.repeat(x_new[None, :], hh.size, axis=0)
        cand[:, 2] = headings[hh.ravel()]
        cand[:, 3] = ss.ravel()
        if cand.shape[1] > 4:
            cand[:, 4] = np.clip(x_new[4] * ss.ravel() / max(x_new[3], 1e-12), lo, hi)
        # pure translation with the shape of x_near (e.g. sliding onto a tank the formation surrounds)
        cand = self.metric.wrap(np.vstack([np.r_[x_new[:2], x_near[2:]], cand]))
        hh = np.r_[0, hh.ravel()]
        # the most compact: lined up with the step, smallest scale first
        compact = np.flatnonzero(hh > 0)
        compact = compact[np.argsort(cand[compact, 3], kind="stable")]
        ok = np.asarray(self.checker.is_valid_batch(cand), bool)
        ok &= self.metric.distance(cand, x_new) > 1e-9  # x_new itself is the blocked step
        good = list(cand[ok])
        for i in [i for i in compact if not ok[i]][: self.retract]:
            slid = self._slide(cand[i])
            if slid is not None:
                good.append(slid)
        if not good:
            return np.zeros((0, len(x_new)))
        good = np.array(good)
        good = good[np.argsort(self.metric.distance(good, x_new), kind="stable")]
        return good[: self.max_candidates]


@dataclass
class PlanningProblem:
    """An OMPL problem for a scenario; holds every object OMPL keeps a raw pointer to.

    Attributes
    ----------
    scenario:
        The scenario planned.
    space:
        The OMPL state space; ``metric`` its numpy twin.
    ss:
        The ``og.SimpleSetup`` (start, goal, objective, validity checker, motion validator set).
    checker:
        The scenario's true checker (heading-limited when the mission limits the heading): the final
        path is verified with it.
    plan_checker:
        The slightly inflated checker installed on the space information (:func:`planning_checker`).
    start, goal:
        ``(d,)`` start and goal states.
    reach:
        Largest robot distance from the formation centre at scale 1 [m] (0 in point mode); used for
        the fine re-check's displacement bound.
    objective:
        The path-length objective (metre-equivalents).
    twins:
        ``(k, d)`` goal twins: the goal pose turned in place by multiples of ``2 pi / n_twins``, each
        one a turn in place away from the goal without collision (see :func:`turn_in_place_twins`).
        The planner may end at any of them; :func:`plan` then appends the turn onto the goal.
    """

    scenario: Scenario
    space: ob.StateSpace
    metric: SpaceMetric
    ss: og.SimpleSetup
    checker: Any
    plan_checker: Any
    start: np.ndarray
    goal: np.ndarray
    reach: float
    objective: ob.OptimizationObjective
    twins: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    _keep: tuple = field(default=(), repr=False)

    @property
    def si(self) -> ob.SpaceInformation:
        return self.ss.getSpaceInformation()


def planning_checker(scenario: Scenario, inflate: float) -> Any:
    """The scenario's checker with every robot's radius grown by ``inflate`` [m] (robot-robot spacing unchanged).

    The planner checks an edge at discrete states (no robot moving more than half its radius between
    two); between them a robot passing an obstacle's corner can dip in by up to about
    ``(resolution / 2)^2 / (2 radius)`` (1 cm for 0.3 m robots). Planning with robots a little larger,
    and verifying with the true size, makes the fine re-check pass.
    """
    from formplan.footprint import FootprintChecker, PointChecker
    from formplan.formation import Formation

    base = scenario.checker
    if inflate <= 0:
        return base
    if scenario.mission.mode == "point":
        return PointChecker(scenario.world, base.radius + inflate, resolution=base.resolution)
    f = scenario.formation
    fat = Formation(r=f.r, edges=f.edges, leaders=f.leaders, robot_radius=f.robot_radius + inflate)
    return FootprintChecker(scenario.world, fat, margin=max(0.0, scenario.mission.robot_margin - 2 * inflate),
                            resolution=base.resolution)


def turn_in_place_twins(checker: Any, goal: np.ndarray, n: int) -> np.ndarray:
    """Goal poses turned in place by ``2 pi k / n`` (``k = 1 .. n-1``) from which the turn back is free.

    A goal can be easy to turn on and hard to drive onto: a formation that surrounds a tank at its
    goal can rotate freely around it but can only slide onto it along its one wide gap. Offering the
    turned twins as goal states lets the planner arrive along that gap, then turn. Returns
    ``(k, d)`` twins whose state is valid and whose in-place turn to ``goal`` passes
    ``checker.motion_valid``.
    """
    goal = np.asarray(goal, float)
    out = []
    for k in range(1, n):
        q = goal.copy()
        q[2] = (goal[2] + 2 * np.pi * k / n + np.pi) % (2 * np.pi) - np.pi
        if checker.is_valid(q) and checker.motion_valid(q, goal):
            out.append(q)
    return np.array(out).reshape(-1, len(goal))


def build_problem(scenario: Scenario, motion_resolution: float | None = None,
                  inflate: float = 0.02, n_twins: int = 4) -> PlanningProblem:
    """Build the OMPL problem for ``scenario`` (see the module docstring).

    Parameters
    ----------
    scenario:
        A loaded scenario.
    motion_resolution:
        Metric step [metre-equivalents] between checked states of an edge; ``None`` uses the
        checker's own ``motion_valid`` (no robot moves more than half its radius between checks).
    inflate:
        Safety margin [m] added to the robots' radius for planning only (:func:`planning_checker`);
        the final path is verified with the true checker (``PlanningProblem.checker``).
    n_twins:
        Formation mode: offer the goal turned in place by multiples of ``2 pi / n_twins`` as further
        goal states (``ob.GoalStates``) when the turn back onto the goal is collision-free; 0 or 1
        plans to the goal pose alone (``ob.GoalState``).
    """
    m = scenario.mission
    checker = scenario.checker
    plan_checker = planning_checker(scenario, inflate)
    b = scenario.bounds
    low, high = (float(b[0, 0]), float(b[1, 0])), (float(b[0, 1]), float(b[1, 1]))
    if scenario.pose_dim == 2:
        space = make_point_space(low, high)
        reach = 0.0
    else:
        reach = float(np.max(np.linalg.norm(scenario.formation.r_centered, axis=1)))
        space = make_pose_space(PoseSpaceSettings(low=low, high=high, scale_range=tuple(m.scale_range),
                                                  formation_radius=reach, anisotropic=m.anisotropic_scale))
        lo_h, hi_h = m.heading_range
        if hi_h - lo_h < 2 * math.pi - 1e-9:
            checker = HeadingLimitedChecker(checker, lo_h, hi_h)
            plan_checker = HeadingLimitedChecker(plan_checker, lo_h, hi_h)
    metric = SpaceMetric(space)
    ss = og.SimpleSetup(space)
    si = ss.getSpaceInformation()
    svc, mv = install_checker(si, plan_checker, motion_resolution, metric)
    start, goal = scenario.pose("start"), scenario.pose("goal")
    s_start, s_goal = alloc_state(space, start, metric), alloc_state(space, goal, metric)
    twins = turn_in_place_twins(plan_checker, goal, n_twins) if (scenario.pose_dim > 2 and n_twins > 1) else \
        np.zeros((0, len(goal)))
    goal_obj = None
    if len(twins):
        # the goal, plus the same pose turned: from any of them the formation turns in place onto the goal
        ss.setStartState(s_start)
        goal_obj = ob.GoalStates(si)
        goal_obj.setThreshold(float(m.goal_tolerance))
        for q in (goal, *twins):
            goal_obj.addState(alloc_state(space, q, metric))
        ss.setGoal(goal_obj)
    else:
        ss.setStartAndGoalStates(s_start, s_goal, float(m.goal_tolerance))
    objective = ob.PathLengthOptimizationObjective(si)
    ss.setOptimizationObjective(objective)
    return PlanningProblem(scenario, space, metric, ss, checker, plan_checker, start, goal, reach, objective,
                           twins=twins, _keep=(svc, mv, s_start, s_goal, goal_obj))


@dataclass(frozen=True)
class PlanResult:
    """The outcome of one planner run.

    Attributes
    ----------
    planner:
        The planner's name.
    status:
        OMPL's status name (``EXACT_SOLUTION``, ``APPROXIMATE_SOLUTION``, ``TIMEOUT``, ...).
    solved:
        True for an exact solution that passed the fine re-check.
    path:
        ``(k, d)`` waypoints ``[x, y, heading, scale(, scale_y)]`` (``[x, y]`` in point mode); empty when
        nothing was found.
    cost:
        Path length in metre-equivalents (the objective), or ``None``.
    length:
        Length of the centre's path in the plane [m].
    time_to_first_solution:
        Seconds from ``solve`` to the first exact solution (APF-RRT*: measured inside the planner;
        stock planners: the solve time when they stop at the first solution, else ``None``).
    iterations:
        Planner iterations (``None`` when the planner does not report them).
    solve_time:
        Wall time of ``solve`` [s].
    verified:
        True when every state along the path, sampled so that no robot moves more than
        ``check_step`` between samples, is valid.
    min_clearance:
        Smallest signed robot-obstacle clearance [m] along the finely sampled path.
    check_step:
        The fine re-check's displacement bound [m].
    tree:
        The search tree (APF-RRT*) or the planner data's vertices and edges (stock planners), or ``None``.
    first_cost, final_cost:
        First and final solution cost (APF-RRT*), else ``None``.
    seed:
        The seed used.
    cpu_time:
        Process CPU time of ``solve`` [s] (less sensitive than wall time to other load on the machine).
    """

    planner: str
    status: str
    solved: bool
    path: np.ndarray
    cost: float | None
    length: float
    time_to_first_solution: float | None
    iterations: int | None
    solve_time: float
    verified: bool
    min_clearance: float
    check_step: float
    tree: Tree | None = None
    first_cost: float | None = None
    final_cost: float | None = None
    seed: int | None = None
    cpu_time: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary with the waypoints (no tree)."""
        return {"planner": self.planner, "status": self.status, "solved": self.solved,
                "waypoints": self.path.tolist(), "cost": self.cost, "length": self.length,
                "time_to_first_solution": self.time_to_first_solution, "iterations": self.iterations,
                "solve_time": self.solve_time, "verified": self.verified,
                "min_clearance": _finite_or_none(self.min_clearance), "check_step": self.check_step,
                "first_cost": self.first_cost, "final_cost": self.final_cost, "seed": self.seed,
                "cpu_time": self.cpu_time,
                "tree_size": None if self.tree is None else int(len(self.tree.states))}


def _finite_or_none(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def fine_samples(path: np.ndarray, reach: float, step: float) -> np.ndarray:
    """States along a waypoint path with no robot moving more than ``step`` [m] between two.

    Parameters
    ----------
    path:
        ``(k, d)`` waypoints; headings interpolated the short way, position and scales linearly.
    reach:
        Largest robot distance from the centre at scale 1 [m] (0 for a point).
    step:
        Displacement bound [m], positive.

    Returns
    -------
    ``(m, d)`` samples including every waypoint.
    """
    path = np.atleast_2d(np.asarray(path, float))
    if len(path) < 2:
        return path.copy()
    out = [path[:1]]
    d = path.shape[1]
    for a, b in zip(path[:-1], path[1:]):
        diff = b - a
        travel = float(np.linalg.norm(diff[:2]))
        if d > 2:
            diff[2] = (diff[2] + np.pi) % (2 * np.pi) - np.pi
            smax = float(np.max(np.abs(np.r_[a[3:], b[3:]])))
            travel += reach * (smax * abs(diff[2]) + float(np.max(np.abs(diff[3:]))))
        n = max(1, int(math.ceil(travel / step)))
        t = np.arange(1, n + 1) / n
        seg = a + t[:, None] * diff
        if d > 2:
            seg[:, 2] = (seg[:, 2] + np.pi) % (2 * np.pi) - np.pi
        out.append(seg)
    return np.concatenate(out)


def verify_path(checker: Any, path: np.ndarray, reach: float, step: float) -> tuple[bool, float, np.ndarray]:
    """Re-check a path at fine resolution.

    Returns
    -------
    valid:
        Every fine sample (see :func:`fine_samples`) is valid for ``checker``.
    min_clearance:
        Smallest clearance [m] over the samples (``checker.clearance_batch`` or ``clearance``).
    samples:
        ``(m, d)`` the samples checked.
    """
    samples = fine_samples(path, reach, step)
    if len(samples) == 0:
        return False, float("nan"), samples
    valid = bool(np.all(checker.is_valid_batch(samples)))
    batch = getattr(checker, "clearance_batch", None)
    if batch is not None:
        clr = np.asarray(batch(samples), float)
    else:
        clr = np.array([checker.clearance(q) for q in samples])
    return valid, float(np.min(clr)), samples


def _planner_data_tree(planner: ob.Planner, si: ob.SpaceInformation, metric: SpaceMetric) -> Tree | None:
    try:
        pd = ob.PlannerData(si)
        planner.getPlannerData(pd)
        n = pd.numVertices()
        states = np.array([metric.to_array(pd.getVertex(i).getState()) for i in range(n)]).reshape(-1, metric.dim)
        parents = np.full(n, -1, dtype=np.int64)
        for i in range(n):
            for j in pd.getEdges(i):
                if parents[j] < 0:
                    parents[j] = i
        return Tree(states, parents, np.full(n, np.nan), None, np.zeros(0, dtype=np.int64))
    except Exception:  # noqa: BLE001 -- the tree is decoration for plots; never fail a plan over it
        return None


def _seed_ompl(seed: int) -> None:
    # OMPL complains (harmlessly) when its generator has already started; stock planners are then
    # seeded only by the first call in the process
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(max(1, int(seed)))
    finally:
        ou.setLogLevel(level)


def apf_options(scenario: Scenario, problem: "PlanningProblem", adapt: bool = True) -> dict[str, Any]:
    """Options APF-RRT* gets on a scenario's problem beyond the scenario's ``planner`` section.

    Used by :func:`plan` and by the benchmark factory, so both give our planner the same help.

    * ``clearance_lipschitz``: clearance is 1-Lipschitz in the robots' displacement, which is at most
      ``max(1, max scale)`` times the pose metric (see ``ompl_planners.spaces``): lets APF-RRT* skip
      provably far-away clearance queries.
    * ``max_repulsion``: the scenario's ``planner.max_repulsion``; unset, 1 for a formation (it threads
      passages with decimetres of clearance, where eq. (8)'s ``1/d^3`` explodes) and none (eq. (8) as
      printed) for a point robot.
    * ``extension_adapter`` (when ``adapt``): a :class:`FormationAdapter` that retries a blocked step
      turned, shrunk or slid.
    """
    cap = scenario.planner.max_repulsion
    if problem.reach <= 0:
        return {"clearance_lipschitz": 1.0} if cap is None else {"clearance_lipschitz": 1.0, "max_repulsion": cap}
    m = scenario.mission
    opts: dict[str, Any] = {"clearance_lipschitz": max(1.0, float(m.scale_range[1])),
                            "max_repulsion": 1.0 if cap is None else cap}
    if adapt:
        opts["extension_adapter"] = FormationAdapter(problem.plan_checker, scenario.formation.r_centered,
                                                     tuple(m.scale_range), problem.metric)
    return opts


def plan(scenario: Scenario, planner: str | None = None, time_limit: float | None = None,
         seed: int | None = None, stop_at_first: bool = False, check_step: float | None = None,
         problem: PlanningProblem | None = None, adapt: bool = True, **planner_options: Any) -> PlanResult:
    """Plan ``scenario`` with the named planner.

    Parameters
    ----------
    scenario:
        A loaded scenario; its ``planner`` section gives the defaults.
    planner:
        A name from :func:`ompl_planners.planner_names` (default: the scenario's).
    time_limit:
        Seconds for ``solve`` (default: the scenario's ``planner.time_limit``).
    seed:
        Random seed (default: the scenario's); seeds APF-RRT* and OMPL's global generator.
    stop_at_first:
        Set the objective's cost threshold to infinity so every planner returns at its first solution.
    check_step:
        Displacement bound [m] of the final re-check (default: a tenth of the robot radius, at least 1 cm).
    problem:
        A problem from :func:`build_problem` to reuse (default: built here).
    adapt:
        Give APF-RRT* the :class:`FormationAdapter` (formation mode only): a blocked step is retried
        with the formation turned and shrunk. Stock planners have no such hook.
    **planner_options:
        Overrides of the planner section (``range``, ``goal_bias``, ``k_att``, ``k_rep``,
        ``influence_range``, ``max_iterations``).

    Raises
    ------
    PlannerNameError
        For an unknown planner name.
    """
    ps = scenario.planner
    name = (planner or ps.name).lower()
    if name.replace("-", "").replace("_", "") not in planner_names():
        raise PlannerNameError(f"unknown planner '{name}'; valid names: {', '.join(planner_names())}")
    time_limit = float(time_limit if time_limit is not None else ps.time_limit)
    seed = ps.seed if seed is None else int(seed)
    opts = {k: getattr(ps, k) for k in ("range", "goal_bias", "k_att", "k_rep", "influence_range", "max_iterations")}
    opts.update(planner_options)
    prob = problem or build_problem(scenario)
    ss, si = prob.ss, prob.si
    ss.clear()
    ss.getProblemDefinition().clearSolutionPaths()
    prob.objective.setCostThreshold(ob.Cost(math.inf if stop_at_first else 0.0))
    _seed_ompl(seed)
    apf_kw = {k: opts[k] for k in ("k_att", "k_rep", "influence_range", "max_iterations")}
    apf_kw.update({k: v for k, v in opts.items() if k not in apf_kw and k not in ("range", "goal_bias")})
    for k, v in apf_options(scenario, prob, adapt=adapt).items():
        apf_kw.setdefault(k, v)
    p = make_planner(name, si, range=opts["range"], goal_bias=opts["goal_bias"], seed=seed,
                     obstacle_info=prob.checker, **apf_kw)
    ss.setPlanner(p)
    t0, c0 = time.perf_counter(), time.process_time()
    status = ss.solve(time_limit)
    solve_time = time.perf_counter() - t0
    cpu_time = time.process_time() - c0
    status_name = status.getStatus().name
    exact = bool(ss.haveExactSolutionPath())
    path = path_to_array(ss.getSolutionPath(), prob.metric) if ss.haveSolutionPath() else np.zeros((0, prob.metric.dim))
    if len(path) and exact and len(prob.twins) and \
            float(prob.metric.distance(path[-1], prob.goal)) > float(scenario.mission.goal_tolerance):
        path = np.vstack([path, prob.goal])  # arrived at a twin: turn in place onto the goal
    ours = isinstance(p, APFRRTstar)
    step = check_step if check_step is not None else max(0.01, 0.1 * scenario.formation.robot_radius)
    verified, min_clr = False, float("nan")
    if len(path):
        verified, min_clr, _ = verify_path(prob.checker, path, prob.reach, step)
    cost = float(np.sum(prob.metric.distance(path[:-1], path[1:]))) if len(path) else None
    length = float(np.sum(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1))) if len(path) > 1 else 0.0
    if ours:
        ttfs, iters, tree = p.time_to_first_solution, p.iterations, p.tree()
        first, final = p.first_cost, p.final_cost
    else:
        ttfs = solve_time if (exact and stop_at_first) else None
        iters = int(p.numIterations()) if hasattr(p, "numIterations") else None
        tree = _planner_data_tree(p, si, prob.metric)
        first, final = None, cost if exact else None
    return PlanResult(planner=p.getName(), status=status_name, solved=exact and verified, path=path, cost=cost,
                      length=length, time_to_first_solution=ttfs, iterations=iters, solve_time=solve_time,
                      verified=verified, min_clearance=min_clr, check_step=step, tree=tree, first_cost=first,
                      final_cost=final, seed=seed, cpu_time=cpu_time)
