"""Plan a scenario's formation pose (or point robot) with APF-RRT* or any stock OMPL planner.

:func:`build_problem` turns a :class:`~formplan.scenario.Scenario` into an OMPL problem: the pose
space ``R^2 x SO(2) x R^1`` (or ``R^2`` in point mode, ``x R^2`` with an anisotropic scale) with the
scenario's bounds, the shared footprint checker installed as the validity checker and a batched
motion validator, start and goal states, and a path-length objective in metre-equivalents.
:func:`plan` runs a planner by name on it, shortcuts the path (:mod:`formplan.planning.shortcut`)
and returns a :class:`PlanResult` whose path has been re-checked state by state at a fine resolution.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from ompl import base as ob

from formplan.errors import FormplanError
from formplan.planning.adapters import FormationAdapter
from formplan.planning.corridor import (
    CORRIDOR_OPTIONS,
    CentreMap,
    CorridorSettings,
    centre_map,
    corridor_path,
    pose_metric,
    reachability_message,
)
from formplan.planning.problem import PlanningProblem, build_problem
from formplan.planning.shortcut import SHORTCUT_METHODS, shortcut_path
from formplan.scenario.loader import Scenario
from ompl_planners import (
    APFRRTstar,
    Tree,
    clearances,
    make_planner,
    path_to_array,
    planner_key,
    planner_names,
    planner_tree,
    prepare_planner,
    prime_planner,
    seed_ompl,
)


class PlannerNameError(FormplanError, ValueError):
    """An unknown planner name; the message lists the valid names."""


#: Formation planners of formplan's own, beside the OMPL planners of :func:`ompl_planners.planner_names`.
FORMATION_PLANNERS = ("corridor",)


def all_planner_names() -> list[str]:
    """Every planner name :func:`plan` takes: the corridor planner and the OMPL planners."""
    return [*FORMATION_PLANNERS, *planner_names()]


def check_planner_name(name: str) -> str:
    """``name`` lower-cased when :func:`plan` knows it, else :class:`PlannerNameError` listing the names.

    Parameters
    ----------
    name:
        A planner name.
    """
    key = name.lower()
    if key not in FORMATION_PLANNERS and planner_key(key) not in planner_names():
        raise PlannerNameError(f"unknown planner '{name}'; valid names: {', '.join(all_planner_names())}")
    return key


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
        ``(k, d)`` waypoints ``[x, y, heading, scale(, scale_y)]`` (``[x, y]`` in point mode), shortcut;
        empty when nothing was found.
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
    ran_with:
        What :func:`ompl_planners.prepare_planner` changed for this problem (e.g. rejection sampling for
        Informed RRT* on the pose space), empty when nothing.
    message:
        One line on why no path was found (an unreachable goal, a path that failed verification),
        empty otherwise.
    narrow:
        The places where ``mission.clearance`` could not be kept (corridor planner):
        :class:`~formplan.planning.corridor.NarrowPlace` objects.
    raw_path:
        ``(k0, d)`` the planner's own path before shortcutting (None: the same as ``path``).
    raw_length:
        Length of the raw path's centre in the plane [m] (None when nothing was found).
    shortcut:
        The shortcut method that shortened ``path`` (``"pull"``, ``"ompl"``), or ``"none"``.
    shortcut_time:
        Wall time of shortcutting and its re-check [s].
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
    ran_with: str = ""
    message: str = ""
    narrow: tuple = ()
    raw_path: np.ndarray | None = None
    raw_length: float | None = None
    shortcut: str = "none"
    shortcut_time: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary with the waypoints (no tree)."""
        return {"planner": self.planner, "status": self.status, "solved": self.solved,
                "waypoints": self.path.tolist(), "cost": self.cost, "length": self.length,
                "time_to_first_solution": self.time_to_first_solution, "iterations": self.iterations,
                "solve_time": self.solve_time, "verified": self.verified,
                "min_clearance": _finite_or_none(self.min_clearance), "check_step": self.check_step,
                "first_cost": self.first_cost, "final_cost": self.final_cost, "seed": self.seed,
                "cpu_time": self.cpu_time, "ran_with": self.ran_with, "message": self.message,
                "narrow": [p.to_dict() for p in self.narrow],
                "raw_waypoints": None if self.raw_path is None else self.raw_path.tolist(),
                "raw_length": self.raw_length, "shortcut": self.shortcut, "shortcut_time": self.shortcut_time,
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

    Parameters
    ----------
    checker:
        The checker to verify with (the true robot size, not the planning one).
    path, reach, step:
        As for :func:`fine_samples`: ``(k, d)`` waypoints, the formation's reach at scale 1 [m] and the
        displacement bound between two samples [m].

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
    return valid, smallest_clearance(checker, samples), samples


def smallest_clearance(checker: Any, states: np.ndarray, near: float = 1.0) -> float:
    """The smallest clearance [m] over ``(k, d)`` states, exact.

    A checker whose ``clearance_batch`` takes a ``cutoff`` measures only what lies within ``near`` [m]
    exactly (far obstacles cost a bound, not a distance): the minimum is exact when it is below
    ``near``, and only a path that keeps farther from everything is measured again in full.
    """
    batch = getattr(checker, "clearance_batch", None)
    if batch is None or "cutoff" not in inspect.signature(batch).parameters:
        return float(np.min(clearances(checker, states)))
    low = float(np.min(batch(states, cutoff=near)))
    return low if low < near else float(np.min(batch(states)))


def mission_clearance(scenario: Scenario) -> float:
    """The distance [m] every robot keeps from obstacles where the map allows it: ``mission.clearance``.

    Parameters
    ----------
    scenario:
        A loaded scenario.
    """
    return float(scenario.mission.clearance)


def apf_options(scenario: Scenario, problem: PlanningProblem, adapt: bool = True) -> dict[str, Any]:
    """APF-RRT*'s options on a scenario's problem: the ``planner`` section's own and the help only our
    planner can use.

    Used by :func:`plan` and by the benchmark factory, so both give our planner the same options.

    * the section's :attr:`~formplan.scenario.PlannerSpec.APF_OPTIONS` (``range``, ``goal_bias``, gains,
      ``max_iterations``, ...), with ``max_repulsion`` unset meaning 1 for a formation (it threads
      passages with decimetres of clearance, where eq. (8)'s ``1/d^3`` explodes) and none (eq. (8) as
      printed) for a point robot;
    * ``clearance_lipschitz``: clearance is 1-Lipschitz in the robots' displacement, which is at most
      ``max(1, max scale)`` times the pose metric (see ``ompl_planners.spaces``): lets APF-RRT* skip
      provably far-away clearance queries;
    * ``extension_adapter`` (formation mode, when ``adapt``): a :class:`FormationAdapter` that retries a
      blocked step turned, shrunk or slid.

    Parameters
    ----------
    scenario:
        A loaded scenario: its ``planner`` section and its mission's scale range.
    problem:
        The problem built from it (:func:`build_problem`): its reach, planning checker and metric.
    adapt:
        Add the ``extension_adapter`` (formation mode only).

    Returns
    -------
    dict
        Keyword arguments of :class:`ompl_planners.APFRRTstar`.
    """
    opts = scenario.planner.apf_options()
    if problem.reach <= 0:
        opts["clearance_lipschitz"] = 1.0
        return opts
    m = scenario.mission
    opts["clearance_lipschitz"] = max(1.0, float(m.scale_range[1]))
    if opts["max_repulsion"] is None:
        opts["max_repulsion"] = 1.0
    if adapt:
        opts["extension_adapter"] = FormationAdapter(problem.plan_checker, scenario.formation.r_centered,
                                                     tuple(m.scale_range), problem.metric)
    return opts


def plan(scenario: Scenario, planner: str | None = None, time_limit: float | None = None,
         seed: int | None = None, stop_at_first: bool = False, check_step: float | None = None,
         problem: PlanningProblem | None = None, adapt: bool = True, check_reachable: bool = False,
         shortcut: str = "pull", clearance: float | None = None, centre: CentreMap | None = None,
         **planner_options: Any) -> PlanResult:
    """Plan ``scenario`` with the named planner.

    Parameters
    ----------
    scenario:
        A loaded scenario; its ``planner`` section gives the defaults.
    planner:
        ``"corridor"`` (corridor first, then shape: :mod:`formplan.planning.corridor`; in point mode
        APF-RRT*) or a name from :func:`ompl_planners.planner_names` (default: the scenario's).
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
    check_reachable:
        Formation mode: first ask the centre map whether any corridor joins start and goal at the
        smallest footprint, and return at once (status ``UNREACHABLE``, the reason in ``message``) when
        none does. The corridor planner always asks.
    shortcut:
        Shortcut an exact, verified path of a sampling planner before returning it: ``"pull"`` (batched
        string pulling), ``"ompl"`` (``og.PathSimplifier.reduceVertices``) or ``"none"``; see
        :mod:`formplan.planning.shortcut`. The result is verified like the planner's path; a shortcut
        that fails the re-check is dropped. The corridor planner shortcuts its centre path itself.
    clearance:
        Clearance [m] a shortcut keeps wherever the planner's path had it (default:
        :func:`mission_clearance`).
    centre:
        The scenario's centre map (:func:`~formplan.planning.corridor.centre_map`) when the caller has
        built it already, for a reachability check of its own say: the check and the corridor planner
        reuse it instead of building it again (the corridor planner only when the map was built with its
        heading step and resolution).
    **planner_options:
        Overrides of the options :func:`apf_options` gives: any field of
        :class:`ompl_planners.APFRRTstarSettings` (``range``, ``goal_bias``, ``k_rep``, ``max_iterations``,
        ...). Stock planners take ``range`` and ``goal_bias`` and ignore the rest. The corridor
        planner takes the fields of :class:`~formplan.planning.corridor.CorridorSettings`.

    Raises
    ------
    PlannerNameError
        For an unknown planner name.
    ValueError
        For an unknown ``shortcut`` method.
    TypeError
        For a keyword in ``planner_options`` that no planner takes (the message names it).
    """
    ps = scenario.planner
    name = check_planner_name(planner or ps.name)
    if shortcut not in SHORTCUT_METHODS:
        raise ValueError(f"shortcut: unknown method {shortcut!r}; valid: {', '.join(SHORTCUT_METHODS)}")
    time_limit = float(time_limit if time_limit is not None else ps.time_limit)
    seed = ps.seed if seed is None else int(seed)
    step = check_step if check_step is not None else max(0.01, 0.1 * scenario.formation.robot_radius)
    if name in FORMATION_PLANNERS and scenario.mission.mode != "formation":
        name = "apfrrtstar"  # a point robot's corridor is its own path: APF-RRT* plans it directly
    if name in FORMATION_PLANNERS:
        return _plan_corridor(scenario, time_limit, seed, stop_at_first, step, problem, adapt, planner_options,
                              centre)
    if check_reachable and scenario.mission.mode == "formation":
        t0 = time.perf_counter()
        cm = centre or centre_map(scenario)
        reach = cm.reachability(scenario.pose("start")[:2], scenario.pose("goal")[:2])
        if not reach.reachable:
            return _unreachable(name, reachability_message(scenario, reach), time.perf_counter() - t0, seed, step,
                                scenario.pose_dim)
    prob = problem or build_problem(scenario)
    ss, si = prob.ss, prob.si
    ss.clear()
    ss.getProblemDefinition().clearSolutionPaths()
    prob.objective.setCostThreshold(ob.Cost(math.inf if stop_at_first else 0.0))
    ss.setOptimizationObjective(prob.objective)  # a previous planner's prepare_planner may have replaced it
    seed_ompl(seed)
    opts = apf_options(scenario, prob, adapt=adapt)
    opts.update(planner_options)
    step_size, goal_bias = opts.pop("range"), opts.pop("goal_bias")  # every planner's; the rest are ours
    p = make_planner(name, si, range=step_size, goal_bias=goal_bias, seed=seed, obstacle_info=prob.checker, **opts)
    ss.setPlanner(p)
    ran_with = prepare_planner(p, ss.getProblemDefinition())  # the settings a stock planner needs on this space
    ss.setup()
    prime_planner(p)  # PRM / PRM*: goal milestones added here, not by its solution thread (see ompl_planners)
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
    verified, min_clr = False, float("nan")
    if len(path):
        verified, min_clr, _ = verify_path(prob.checker, path, prob.reach, step)
    raw, raw_length, used, t_short = None, None, "none", 0.0
    if len(path) > 1:
        raw_length = float(np.sum(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1)))
    if exact and verified and shortcut != "none" and len(path) > 2:
        keep = clearance if clearance is not None else mission_clearance(scenario)
        seen: dict[str, float] = {}

        def fine_check(q: np.ndarray) -> bool:
            ok, seen["clearance"], _ = verify_path(prob.checker, q, prob.reach, step)
            return ok

        cut = shortcut_path(path, prob, shortcut, clearance=keep, seed=seed, verify=fine_check)
        t_short = cut.time
        if cut.method != "none":
            raw, path, used, min_clr = path, cut.path, cut.method, seen["clearance"]
    cost = float(np.sum(prob.metric.distance(path[:-1], path[1:]))) if len(path) else None
    length = float(np.sum(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1))) if len(path) > 1 else 0.0
    tree = planner_tree(p, si, prob.metric)
    if ours:
        ttfs, iters = p.time_to_first_solution, p.iterations
        first, final = p.first_cost, p.final_cost
    else:
        ttfs = solve_time if (exact and stop_at_first) else None
        iters = int(p.numIterations()) if hasattr(p, "numIterations") else None
        first, final = None, cost if exact else None
    return PlanResult(planner=p.getName(), status=status_name, solved=exact and verified, path=path, cost=cost,
                      length=length, time_to_first_solution=ttfs, iterations=iters, solve_time=solve_time,
                      verified=verified, min_clearance=min_clr, check_step=step, tree=tree, first_cost=first,
                      final_cost=final, seed=seed, cpu_time=cpu_time, ran_with=ran_with, raw_path=raw,
                      raw_length=raw_length, shortcut=used, shortcut_time=t_short)


def _unreachable(name: str, message: str, seconds: float, seed: int, step: float, dim: int) -> PlanResult:
    return PlanResult(planner=name, status="UNREACHABLE", solved=False, path=np.zeros((0, dim)), cost=None,
                      length=0.0, time_to_first_solution=None, iterations=None, solve_time=seconds,
                      verified=False, min_clearance=float("nan"), check_step=step, seed=seed, message=message)


def _plan_corridor(scenario: Scenario, time_limit: float, seed: int, stop_at_first: bool, step: float,
                   problem: PlanningProblem | None, adapt: bool, options: dict[str, Any],
                   centre: CentreMap | None = None) -> PlanResult:
    """The corridor planner (:mod:`formplan.planning.corridor`) as a :class:`PlanResult`; when its path
    fails verification and ``fallback`` is set, the pose-space APF-RRT* in the time left."""
    unknown = sorted(set(options) - set(CORRIDOR_OPTIONS))
    if unknown:
        raise TypeError(f"plan: unknown option {unknown[0]!r} for the corridor planner; its options: "
                        f"{', '.join(CORRIDOR_OPTIONS)}")
    settings = CorridorSettings(**options)
    t0, c0 = time.perf_counter(), time.process_time()
    out = corridor_path(scenario, settings, time_limit, seed, stop_at_first, cmap=centre)
    solve_time = time.perf_counter() - t0
    if not out.reachability.reachable:
        return _unreachable("corridor", out.message, solve_time, seed, step, scenario.pose_dim)
    path = out.path
    reach = float(np.max(np.linalg.norm(scenario.formation.r_centered, axis=1)))
    checker = problem.checker if problem is not None else out.checker
    verified, min_clr = False, float("nan")
    if len(path):
        verified, min_clr, _ = verify_path(checker, path, reach, step)
    solve_time = time.perf_counter() - t0
    centre = out.centre
    message = out.message or ("" if verified or not len(path) else "the corridor path failed the fine re-check")
    if not verified and settings.fallback and time_limit - solve_time > 0.1:
        res = plan(scenario, "apfrrtstar", time_limit=time_limit - solve_time, seed=seed, stop_at_first=stop_at_first,
                   check_step=step, problem=problem, adapt=adapt)
        return dataclasses.replace(res, ran_with=(res.ran_with + "; " if res.ran_with else "") +
                                   f"corridor planner: {message or 'no path'}; fell back to apfrrtstar")
    metric = pose_metric(scenario)
    cost = float(np.sum(metric.distance(path[:-1], path[1:]))) if len(path) > 1 else None
    length = float(np.sum(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1))) if len(path) > 1 else 0.0
    return PlanResult(planner="corridor", status="EXACT_SOLUTION" if verified else "CORRIDOR_FAILED",
                      solved=verified, path=path, cost=cost, length=length,
                      time_to_first_solution=solve_time if verified else None,
                      iterations=None if centre is None else centre.iterations, solve_time=solve_time,
                      verified=verified, min_clearance=min_clr, check_step=step,
                      tree=None if centre is None else centre.tree, first_cost=cost, final_cost=cost, seed=seed,
                      cpu_time=time.process_time() - c0, message=message, narrow=tuple(out.narrow))
