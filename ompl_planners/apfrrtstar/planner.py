"""Goal-biased APF-RRT*: the improved RRT* of the paper (Algorithm 1, eqs. (6)-(8)) as an OMPL planner.

Use it like any OMPL planner::

    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(is_valid)
    ss.setStartAndGoalStates(start, goal)
    ss.setPlanner(APFRRTstar(ss.getSpaceInformation(), goal_bias=0.3, range=3.0, obstacle_info=checker))
    if ss.solve(1.0):
        path = ss.getSolutionPath()

This module holds the planner's loop. The tree it grows is a
:class:`~ompl_planners.apfrrtstar.tree.NodeStore` (nearest and near-neighbour queries are one
vectorised distance computation over all nodes); the steering of eqs. (6)-(8) and the field's
clearance queries are in :mod:`ompl_planners.apfrrtstar.steering`; edges are checked with the space
information's motion validator. Python owns every state this planner allocates.

On the plane with a path-length objective, one goal state and obstacles that describe themselves
as polygons and discs (:mod:`ompl_planners.apfrrtstar.planar`), the loop runs compiled, growing the
same tree. Elsewhere an iteration's cost is mostly Python's per-call overhead, so the loop keeps
settings and bound methods in locals and takes shortcuts that do not change the tree
(``APFRRTstar._shortcuts``; the tests compare both ways):

- on the plane ``R^2`` a step is steered with floats, and distances use libm's ``hypot`` (as the
  compiled loop does);
- random numbers come from the generator in blocks, the same sequence as one call each (with a
  single goal; with several, the goal is drawn with ``rng.integers`` between the uniforms, one by one);
- with a single goal state, a goal sample extends the node nearest the goal, which the loop tracks
  anyway (approximate solutions), and the nodes whose goal step failed are remembered: that step
  is deterministic (same node, same goal, the node's field is cached), so it would fail again
  (a blocked motion stays blocked, and more nodes only bring a neighbour closer for the
  minimum-separation rule). Steps changed by an extension adapter are never remembered;
- ``clearance_within`` (when the obstacle information has it) answers the field's question with
  one query that ignores what lies beyond the influence range.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
import traceback
from typing import Any

import numpy as np
from ompl import base as ob
from ompl import geometric as og

from ompl_planners.apfrrtstar.settings import APFRRTstarSettings, ExtensionAdapter, ObstacleInfo, resolve_scale
from ompl_planners.apfrrtstar.steering import CheckerClearance, PotentialField, Steer, make_steering
from ompl_planners.apfrrtstar.tree import NodeStore, Tree, unit_ball_volume
from ompl_planners.spaces import SpaceMetric

log = logging.getLogger(__name__)

_OPTIONS = tuple(f.name for f in dataclasses.fields(APFRRTstarSettings))


def _replace(settings: APFRRTstarSettings, options: dict[str, Any]) -> APFRRTstarSettings:
    """``settings`` with ``options`` changed (checked again); an unknown name is a TypeError."""
    unknown = sorted(set(options) - set(_OPTIONS))
    if unknown:
        raise TypeError(f"APFRRTstar: unknown option {unknown[0]!r}; its options (the fields of "
                        f"APFRRTstarSettings): {', '.join(_OPTIONS)}")
    return dataclasses.replace(settings, **options) if options else settings


def _setting(name: str, doc: str) -> property:
    """A read/write view of ``settings.<name>``; assigning checks the value like the settings do."""
    return property(lambda self: getattr(self.settings, name), lambda self, v: self.configure(**{name: v}),
                    doc=f"{doc} (``settings.{name}``).")


class APFRRTstar(ob.Planner):
    """Goal-biased RRT* whose extension is steered by an artificial potential field.

    Each iteration (Algorithm 1 of the paper): with probability ``goal_bias`` the sample is the
    goal, otherwise uniform in the bounds; the nearest node ``x_near`` is found; the new node is
    ``x_near + F`` with ``F = U_att + U_rep`` (eq. (6)) limited to one step ``rho``:

    - eq. (7): ``U_att = rho k_att (x_rand - x_near) / |x_rand - x_near|`` in all coordinates (when the
      sample lies within ``rho`` the step is the distance to it, so the tree lands on it);
    - eq. (8): ``U_rep = rho k_rep (1/d - 1/R) / d^3 * u_away`` for ``d = d(x_near) <= R``, in the
      position coordinates only, ``u_away`` the unit vector from the nearest obstacle *toward*
      ``x_near``. The paper prints ``(x_obstacle - x_near)/|...|``, which points toward the obstacle
      and would pull the tree into it; repulsion must push away, so we use the opposite sign.
    - A goal sample within one step is taken as is (no repulsion), so goals beside obstacles are
      reachable exactly.
    - Where the field dominates, the step points the same way whatever the sample; a repelled point
      that would land on top of an existing node (``min_separation``) is dropped instead of stacking
      duplicates (without this rule the field fills the tree with copies of obstacle-side nodes).
    - Optional departures from eq. (8), off by default: ``max_repulsion`` saturates the field (the
      ``1/d^3`` law explodes where a formation threads a passage with centimetres to spare), and
      ``repulsion="sideways"`` drops the part of the field that opposes the attraction.

    ``d(x)`` is queried lazily, once per node, and only for nodes that become ``x_near``; with
    ``clearance_lipschitz`` a node provably farther than ``R`` from every obstacle is never queried,
    and an ``obstacle_info`` that also has a cheap ``clearance(v)`` is asked for the direction only
    within ``R``. Neither changes the result.

    Then RRT*: the new node chooses the parent minimising cost-to-come among its near neighbours
    (candidates checked lazily in cost order) and rewires neighbours through itself when that is
    cheaper, propagating the cost change to their descendants. It is anytime: it keeps improving
    until the termination condition, unless the objective's cost threshold is satisfied (then it
    stops at that solution, the rule OMPL's RRT* follows). It optimises the problem definition's own
    objective (path length when there is none, as OMPL's RRT* does), any objective whose costs add
    along a path, smaller being better (OMPL's path length, state-cost integrals, weighted sums of
    those, a Python ``OptimizationObjective`` with its own ``motionCost``; another kind makes ``solve``
    return ``CRASH`` with the reason logged); ``first_cost`` and ``final_cost`` are in its units.

    Where the field's obstacle information comes from: ``obstacle_info`` when given; else, in plain
    OMPL code, the space information's validity checker when it implements ``clearance(state)`` (the
    standard OMPL method; :class:`~ompl_planners.apfrrtstar.steering.CheckerClearance`: the distance is
    that clearance, the direction its finite-difference gradient in the position plane). Without
    either (or with ``k_rep = 0``, or ``checker_clearance=False``) it is a goal-biased RRT*.

    It takes every call OMPL makes of a planner: ``solve(ptc)`` and ``solve(seconds)`` (OMPL's demos
    pass a number), ``SimpleSetup.solve``, ``clear``, ``setProblemDefinition`` + ``setup``.

    Parameters
    ----------
    si:
        The OMPL space information (any RealVector / SO2 / SE2 / compound space).
    settings:
        The planner's parameters (default: :class:`APFRRTstarSettings`'s defaults).
    obstacle_info:
        An object with ``clearance_and_direction(v)`` (:class:`ObstacleInfo`), or ``None``.
    extension_adapter:
        An object with ``alternatives(x_near, x_new)`` (:class:`ExtensionAdapter`) tried when the
        motion ``x_near -> x_new`` is blocked, or ``None`` (plain RRT* extension). This is how a
        formation turns and shrinks into a narrow passage without waiting for a lucky sample.
    checker_clearance:
        Without ``obstacle_info``, use the validity checker's ``clearance(state)`` for the field
        when it has one (default). ``False``: no field unless ``obstacle_info`` is given.
    name:
        Planner name reported to OMPL (benchmarks use it).
    **options:
        Fields of :class:`APFRRTstarSettings` that replace those of ``settings`` (``goal_bias``,
        ``range``, ``k_att``, ``k_rep``, ``influence_range``, ``seed``, ...). An unknown name is a
        ``TypeError``, a bad value a ``ValueError`` naming the field.

    Attributes (after ``solve``)
    ----------------------------
    iterations:
        Iterations of the last ``solve`` call.
    goal_samples:
        How many of those iterations sampled the goal (``goal_bias`` in expectation).
    adapted_extensions:
        How many blocked extensions the ``extension_adapter`` rescued.
    tree_size:
        Number of nodes in the tree.
    time_to_first_solution:
        Wall time [s] from the start of ``solve`` to the first exact solution (``None`` if none).
    iterations_to_first_solution:
        Iteration count at the first exact solution.
    first_cost, final_cost:
        Cost of the first and of the final exact solution (``None`` if none).
    best_cost:
        Cost of the best exact solution so far, updated during ``solve`` (``inf`` before the first):
        what a progress sampler reads, as OMPL's planners' ``bestCost()``.
    solve_time:
        Wall time of the last ``solve`` call [s].
    loop:
        Which loop the last ``solve`` ran: ``"compiled"`` (:mod:`ompl_planners.apfrrtstar.planar`) or
        ``"python"``.
    status:
        Name of the last returned status (``"EXACT_SOLUTION"``, ...).
    last_error:
        Traceback text of an internal error that made ``solve`` return ``CRASH``, else ``None``.

    Notes
    -----
    The random generator is seeded once, at construction (and by :meth:`reseed`, or a new ``seed``
    given to :meth:`configure`); ``clear`` does not reseed, so repeated runs of one instance differ
    while two instances built with the same seed behave identically. The tree persists between
    ``solve`` calls until ``clear``.
    """

    #: The loop's shortcuts: float steering on the plane, the tracked
    #: nearest node and remembered failures for goal samples, ``clearance_within``. Each gives the
    #: same tree as the plain loop; the tests switch them off to check exactly that.
    _shortcuts = True
    #: Run the loop compiled (:mod:`ompl_planners.apfrrtstar.planar`) where it applies: the plane, one goal
    #: state, path length, no extension adapter, and obstacles the motion validator's checker and the
    #: field's obstacle information describe as :class:`~ompl_planners.apfrrtstar.planar.PlanarObstacles`.
    #: The same tree as the Python loop; the tests switch it off to compare.
    _compiled = True
    #: Iterations per compiled call: the termination condition is checked between two calls.
    _CHUNK = 64

    def __init__(self, si: ob.SpaceInformation, settings: APFRRTstarSettings | None = None, *,
                 obstacle_info: ObstacleInfo | None = None, extension_adapter: ExtensionAdapter | None = None,
                 checker_clearance: bool = True, name: str = "APFRRTstar", **options: Any) -> None:
        super().__init__(si, name)
        self._si = si
        self.settings = _replace(settings if settings is not None else APFRRTstarSettings(), options)
        if obstacle_info is not None and not callable(getattr(obstacle_info, "clearance_and_direction", None)):
            raise TypeError("obstacle_info: needs a clearance_and_direction(state_vector) method")
        self.obstacle_info = obstacle_info
        if extension_adapter is not None and not callable(getattr(extension_adapter, "alternatives", None)):
            raise TypeError("extension_adapter: needs an alternatives(x_near, x_new) method")
        self.extension_adapter = extension_adapter
        self.checker_clearance = bool(checker_clearance)
        self._field_info: ObstacleInfo | None = obstacle_info
        self.adapted_extensions = 0
        self.rng = np.random.default_rng(self.settings.seed)
        self._ustream = None
        self._ustream_rng = None
        self._cbuf: np.ndarray | None = None  # the compiled loop's uniforms (the same sequence, in bigger blocks)
        self._cpos = 0
        self._cbuf_rng = None
        self._metric: SpaceMetric | None = None
        self._resolved_key: tuple[APFRRTstarSettings, float] | None = None
        self._resolved: APFRRTstarSettings | None = None
        self._reset_tree()
        self._reset_stats()

    # ------------------------------------------------------------------ parameters
    def configure(self, **options: Any) -> None:
        """Change settings (fields of :class:`APFRRTstarSettings`), checked again; the tree is kept.

        A new ``seed`` also restarts the random generator from it.
        """
        self.settings = _replace(self.settings, options)
        if "seed" in options:
            self.rng = np.random.default_rng(self.settings.seed)
            self._ustream = None
            self._cbuf = None

    goal_bias = _setting("goal_bias", "Probability of sampling the goal (p_threshold)")
    range = _setting("range", "Step size rho [metre-equivalents]; None: 20 % of the space's maximum extent")
    k_att = _setting("k_att", "Attraction gain of eq. (7)")
    k_rep = _setting("k_rep", "Repulsion gain of eq. (8); None: (range / 3)^4")
    influence_range = _setting("influence_range", "Influence range R of eq. (8) [m]; None: 5/3 of the step")
    max_iterations = _setting("max_iterations", "Iteration cap per solve call (None: none)")

    def reseed(self, seed: int | None) -> None:
        """Restart the random generator from ``seed``."""
        self.configure(seed=seed)

    def _uniform_stream(self):
        """Uniform doubles in ``[0, 1)`` from ``rng``, drawn in blocks of 256 (one numpy call each):
        the same sequence as calling ``rng.random()`` each time, without a call per number. Kept
        across ``solve`` calls, so a second call continues the sequence."""
        if self._ustream is None or self._ustream_rng is not self.rng:  # rng replaced from outside: follow it
            rng = self.rng

            def blocks():
                while True:
                    yield from rng.random(256).tolist()

            self._ustream = blocks()
            self._ustream_rng = rng
        return self._ustream

    # ------------------------------------------------------------------ OMPL interface
    def setup(self) -> None:
        """OMPL ``setup``: build the numpy metric of the space and default the objective to path length."""
        ob.Planner.setup(self)
        self._metric = SpaceMetric(self._si.getStateSpace())
        pdef = self.getProblemDefinition()
        if pdef is not None and not pdef.hasOptimizationObjective():
            pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(self._si))

    def clear(self) -> None:
        """OMPL ``clear``: forget the tree and the statistics (the random generator continues)."""
        ob.Planner.clear(self)
        self._reset_tree()
        self._reset_stats()

    def solve(self, ptc: ob.PlannerTerminationCondition | float) -> ob.PlannerStatus:
        """OMPL ``solve``: grow the tree until ``ptc()`` (checked every iteration) or ``max_iterations``.

        ``ptc`` is a termination condition or a number of seconds, as in OMPL's ``Planner::solve(double)``
        (``solve(1.0)`` is ``solve(ob.timedPlannerTerminationCondition(1.0))``; zero or a negative number
        returns at once). Returns ``EXACT_SOLUTION`` (a start that satisfies the goal is a solution of one
        state), ``APPROXIMATE_SOLUTION`` (best partial path, flagged approximate), ``TIMEOUT`` (nothing to
        report), ``INVALID_START``, ``INVALID_GOAL``, or ``CRASH`` when an internal error occurred, a
        validity checker's exception included (logged, traceback in ``last_error``; never raised, so a
        host program or an ``ompl.tools.Benchmark`` run survives it).

        Raises
        ------
        ValueError
            For a NaN number of seconds.
        """
        t0 = time.perf_counter()
        if not isinstance(ptc, ob.PlannerTerminationCondition):
            if isinstance(ptc, bool) or not isinstance(ptc, (int, float, np.integer, np.floating)):
                raise TypeError(f"solve: expected a PlannerTerminationCondition or a number of seconds, got "
                                f"{type(ptc).__name__}")
            seconds = float(ptc)
            if math.isnan(seconds):
                raise ValueError("solve: the time limit is NaN; give a number of seconds")
            ptc = ob.timedPlannerTerminationCondition(max(0.0, seconds)) if seconds < math.inf else \
                ob.plannerNonTerminatingCondition()
        try:
            status = self._solve(ptc, t0)
        except Exception:  # noqa: BLE001 -- an exception escaping into OMPL aborts the host process
            self.last_error = traceback.format_exc()
            log.error("APFRRTstar.solve crashed:\n%s", self.last_error)
            status = ob.PlannerStatus.CRASH
        self.solve_time = time.perf_counter() - t0
        self.status = status.name
        return ob.PlannerStatus(status)

    # ------------------------------------------------------------------ tree access
    def tree(self) -> Tree:
        """A copy of the search tree (states, parents, costs, clearances, goal nodes)."""
        return self._nodes.snapshot(clearances=self._field_info is not None)

    def best_path_indices(self) -> np.ndarray:
        """Node indices root -> best goal node of the current best exact solution (empty if none)."""
        return self._nodes.best_goal_path()

    # ------------------------------------------------------------------ internals
    def _reset_tree(self) -> None:
        self._nodes = NodeStore(self._metric.dim if self._metric is not None else int(self._si.getStateDimension()))

    def _reset_stats(self) -> None:
        self.iterations = 0
        self.goal_samples = 0
        self.tree_size = self._nodes.n
        self.time_to_first_solution: float | None = None
        self.iterations_to_first_solution: int | None = None
        self.first_cost: float | None = None
        self.final_cost: float | None = None
        self.best_cost = math.inf
        self.solve_time = 0.0
        self.status = "UNKNOWN"
        self.loop = "python"
        self.last_error: str | None = None

    def effective_settings(self) -> APFRRTstarSettings:
        """The settings a ``solve`` runs with: every ``None`` of a scale-dependent field replaced by its
        rule for this space (:func:`~ompl_planners.apfrrtstar.settings.resolve_scale`)."""
        extent = float(self._si.getMaximumExtent())
        key = self._resolved_key
        if key is None or key[0] is not self.settings or key[1] != extent:
            # resolving re-validates every field; the settings are frozen, so one answer serves them
            self._resolved = resolve_scale(self.settings, extent)
            self._resolved_key = (self.settings, extent)
        return self._resolved

    def _steering(self, plane: bool = False, settings: APFRRTstarSettings | None = None) -> Steer:
        """The steering rule of eqs. (6)-(8) over the current tree and ``settings`` (default: the effective
        settings; see :func:`~ompl_planners.apfrrtstar.steering.make_steering`); ``plane``: the float
        version for ``R^2``."""
        s = settings if settings is not None else self.effective_settings()
        field = None
        if self._field_info is not None and s.k_rep > 0.0:
            field = PotentialField(self._field_info, self._nodes, s.influence_range, cutoff_query=self._shortcuts)
        return make_steering(s, self._metric, field, plane)

    def _obstacle_source(self, si: ob.SpaceInformation, metric: SpaceMetric) -> ObstacleInfo | None:
        """The field's obstacle information: ``obstacle_info``, else the validity checker's clearance."""
        if self.obstacle_info is not None:
            return self.obstacle_info
        if self.checker_clearance:
            svc = si.getStateValidityChecker()
            if CheckerClearance.available(svc):
                return CheckerClearance(svc, si, metric)
        return None

    def _solve(self, ptc: ob.PlannerTerminationCondition, t0: float) -> Any:
        S = ob.PlannerStatus
        self.checkValidity()
        si = self._si
        if self._metric is None:
            self._metric = SpaceMetric(si.getStateSpace())
        m = self._metric
        if self._field_info is None or self._field_info is not self.obstacle_info:
            self._field_info = self._obstacle_source(si, m)
        if self._nodes.dim != m.dim:
            self._reset_tree()
        nodes = self._nodes
        pdef = self.getProblemDefinition()
        if not pdef.hasOptimizationObjective():
            pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
        obj = pdef.getOptimizationObjective()
        path_length = isinstance(obj, ob.PathLengthOptimizationObjective)
        if not path_length:
            _check_additive(obj)
        goal = pdef.getGoal()
        pis = self.getPlannerInputStates()
        s = self.effective_settings()

        self.iterations = 0
        self.goal_samples = 0
        self.adapted_extensions = 0
        self.time_to_first_solution = None
        self.iterations_to_first_solution = None
        self.first_cost = None
        self.last_error = None

        st = pis.nextStart()
        while st is not None:
            nodes.add(m.to_array(st), -1, 0.0)
            st = pis.nextStart()
        if nodes.n == 0:
            log.error("%s: no valid start state", self.getName())
            return S.INVALID_START

        # the goal: a vector (GoalState), a few valid samples (sampleable region), or a predicate
        goal_vec = None
        goal_threshold = 0.0
        goal_samples: list[np.ndarray] = []
        if isinstance(goal, ob.GoalState):
            goal_vec = m.to_array(goal.getState())
            goal_threshold = float(goal.getThreshold())
            if not si.isValid(goal.getState()) or not si.satisfiesBounds(goal.getState()):
                log.error("%s: the goal state is invalid", self.getName())
                return S.INVALID_GOAL
            goal_samples.append(goal_vec)
        elif isinstance(goal, ob.GoalSampleableRegion):
            while len(goal_samples) < 16 and pis.haveMoreGoalStates():
                g = pis.nextGoal()
                if g is None:
                    break
                goal_samples.append(m.to_array(g))
            if not goal_samples and goal.maxSampleCount() > 0:
                log.error("%s: no valid goal state could be sampled", self.getName())
                return S.INVALID_GOAL
        scratch_a, scratch_b = si.allocState(), si.allocState()

        def satisfied(x: np.ndarray) -> tuple[bool, float]:
            if goal_vec is not None:
                dg = float(m.distance(x, goal_vec))
                return dg <= goal_threshold, dg
            m.to_state(x, scratch_a)
            return bool(goal.isSatisfied(scratch_a)), float(goal.distanceGoal(scratch_a))

        mv = si.getMotionValidator()
        check_vectors = getattr(mv, "check_vectors", None)

        def motion_ok(a: np.ndarray, b: np.ndarray) -> bool:
            return bool(si.checkMotion(m.to_state(a, scratch_a), m.to_state(b, scratch_b)))

        if check_vectors is not None:
            motion_ok = check_vectors  # noqa: F811 (returns a bool; no wrapper call per edge)

        def edge_costs(sources: np.ndarray, x: np.ndarray) -> np.ndarray:
            if path_length:
                return m.distance(sources, x)
            m.to_state(x, scratch_b)
            return np.array([obj.motionCost(m.to_state(a, scratch_a), scratch_b).value() for a in sources])

        def edge_costs_from(x: np.ndarray, targets: np.ndarray) -> list[float]:
            # the rewiring direction, x -> target: an objective need not be symmetric
            m.to_state(x, scratch_b)
            return [obj.motionCost(scratch_b, m.to_state(b, scratch_a)).value() for b in targets]

        # approximate-solution bookkeeping over the nodes already in the tree
        goal_nodes = nodes.goal_nodes
        best_dist, best_approx = math.inf, -1
        for i in range(nodes.n):
            ok, dg = satisfied(nodes.states[i])
            if ok:
                goal_nodes.add(i)
            if dg < best_dist:
                best_dist, best_approx = dg, i

        dim = m.dim
        k_rrt = s.rewire_factor * (math.e + math.e / dim)
        r_rrt = s.rewire_factor * (2.0 * (1.0 + 1.0 / dim) * (si.getSpaceMeasure() / unit_ball_volume(dim))) \
            ** (1.0 / dim)
        goal_p = s.goal_bias if goal_samples else 0.0
        costs = nodes.cost
        best_cost = min((costs[g] for g in goal_nodes), default=math.inf)
        self.best_cost = float(best_cost)
        if goal_nodes:
            self.first_cost = float(best_cost)
            if self.time_to_first_solution is None:
                self.time_to_first_solution = time.perf_counter() - t0
                self.iterations_to_first_solution = 0
        max_it = s.max_iterations
        if goal_nodes and (obj.isSatisfied(ob.Cost(best_cost)) or best_cost <= obj.identityCost().value()):
            max_it = 0  # the start satisfies the goal, at a cost nothing can better (the identity): done

        # the loop below is the planner's cost: settings, the tree's lists and bound methods live in
        # locals (the tree's lists are only appended to; its states array is replaced as it grows, so
        # it is read through ``nodes``). On the plane (R^2, unit weight) a step is steered with floats
        # (the same eqs. (6)-(8)) and distances are libm's hypot, the compiled loop's
        rng = self.rng
        # several goal states: draw one by one (rng.integers picks the goal between the uniforms)
        uniform = self._uniform_stream().__next__ if len(goal_samples) <= 1 else rng.random
        plane = self._shortcuts and m.euclidean and dim == 2
        lo0, lo1 = float(m.low[0]), float(m.low[1] if dim > 1 else 0.0)
        w0 = float(m.high[0] - m.low[0])
        w1 = float(m.high[1] - m.low[1]) if dim > 1 else 0.0
        # a single goal state: the nearest node to it is tracked (best_approx), and the nodes whose
        # step to it failed are remembered (the step from a node to the goal is deterministic)
        one_goal = self._shortcuts and goal_vec is not None and len(goal_samples) == 1
        goal_failed: set[int] = set()
        rho = s.range
        min_sep = s.min_separation * s.range
        knearest = s.rewire == "knearest"
        lipschitz = s.clearance_lipschitz if self.obstacle_info is not None else None  # known for obstacle_info only
        adapter = self.extension_adapter
        steer = self._steering(plane, s)
        add_node, reparent = nodes.add, nodes.reparent
        clr_lb = nodes.clearance_lb
        umin = np.minimum.reduce  # ndarray.min without its Python wrapper
        if plane and goal_vec is not None and goal_threshold >= 0.0:
            g0, g1 = float(goal_vec[0]), float(goal_vec[1])

            def satisfied(x: np.ndarray) -> tuple[bool, float]:  # noqa: F811 (the same test, with floats)
                x0, x1 = x.tolist()
                dg = abs(complex(x0 - g0, x1 - g1))  # hypot, bit for bit as dist_all's
                return dg <= goal_threshold, dg

        if plane:
            def dist_all(n: int, x: np.ndarray) -> np.ndarray:
                S = nodes.states
                return np.hypot(S[:n, 0] - x[0], S[:n, 1] - x[1])  # libm's hypot, as the compiled loop's
        else:
            def dist_all(n: int, x: np.ndarray) -> np.ndarray:
                return m.distance(nodes.states[:n], x)

        planar = self._planar_geometry(si, m, s, plane and one_goal and goal_threshold >= 0.0 and path_length
                                       and type(obj) is ob.PathLengthOptimizationObjective and adapter is None)
        self.loop = "python" if planar is None else "compiled"
        if planar is not None:  # the same loop, compiled; then the Python loop below does not run
            best_dist, best_approx, best_cost = self._grow_planar(
                ptc, t0, planar, s, goal_vec, goal_threshold, goal_p, lipschitz, k_rrt, r_rrt, max_it, best_dist,
                best_approx, best_cost, obj)

        while planar is None and not ptc():
            if max_it is not None and self.iterations >= max_it:
                break
            self.iterations += 1
            n = nodes.n
            goal_sample = goal_p > 0.0 and uniform() < goal_p
            if goal_sample:
                self.goal_samples += 1
                if one_goal:
                    # the node nearest the goal is the one tracked for approximate solutions (same
                    # distance, same first-index ties as an argmin), and a step from it that failed
                    # fails again (module notes): skip the repeat
                    i_near = best_approx
                    if i_near in goal_failed:
                        continue
                    x_rand = goal_vec
                else:
                    x_rand = goal_samples[int(rng.integers(len(goal_samples)))] if len(goal_samples) > 1 \
                        else goal_samples[0]
                    i_near = int(dist_all(n, x_rand).argmin())
            else:
                if plane:
                    x_rand = (lo0 + uniform() * w0, lo1 + uniform() * w1)
                else:
                    x_rand = m.low + np.array([uniform() for _ in range(dim)]) * (m.high - m.low)
                i_near = int(dist_all(n, x_rand).argmin())
            x_near = nodes.states[i_near]
            x_new, repelled, step = steer(x_near, i_near, x_rand, goal_sample)
            if step <= 1e-12:
                if goal_sample and one_goal:
                    goal_failed.add(i_near)
                continue
            d_new = None
            if repelled:
                d_new = dist_all(n, x_new)
                if umin(d_new) < min_sep:
                    if goal_sample and one_goal:
                        goal_failed.add(i_near)  # more nodes only bring a neighbour closer
                    continue  # a strong field points the same way whatever the sample: no duplicate nodes
            adapted = False
            if not motion_ok(x_near, x_new):
                if adapter is None:
                    if goal_sample and one_goal:
                        goal_failed.add(i_near)
                    continue
                for cand in np.atleast_2d(adapter.alternatives(x_near, x_new)):
                    if motion_ok(x_near, cand):
                        x_new = m.wrap(cand)
                        self.adapted_extensions += 1
                        adapted = True
                        break
                else:
                    continue
            if d_new is None or adapted:
                d_new = dist_all(n, x_new)  # only for steps that survived: most failures never need it

            # near neighbours of x_new (RRT*'s k-nearest or shrinking-ball rule)
            card = n + 1
            if knearest:
                # the k nearest, of those closer than one step (as OMPL's RRT*: no longer edge)
                k = min(n, int(math.ceil(k_rrt * math.log(card))))
                near = (d_new < rho).nonzero()[0]
                if len(near) > k:
                    near = np.sort(near[np.argpartition(d_new[near], k - 1)[:k]])  # index order, as compiled
            else:
                r = min(rho, r_rrt * (math.log(card) / card) ** (1.0 / dim))
                near = (d_new <= r).nonzero()[0]
            near = near.tolist()
            if len(near) <= 1 and (not near or near[0] == i_near) and path_length:
                # only the node it grew from (the common case): no parent to choose, nothing to rewire
                e = float(d_new[i_near])
                c_new = costs[i_near] + e
                lb = clr_lb[i_near] - lipschitz * e if lipschitz is not None else -math.inf
                i_new = add_node(x_new, i_near, c_new, lb)
            else:
                if i_near not in near:
                    near.append(i_near)
                d_near = d_new[near].tolist()
                c_edge = d_near if path_length else edge_costs(nodes.states[near], x_new).tolist()

                # choose parent: cheapest cost-to-come whose edge is free (checked lazily in cost order)
                through = [costs[j] + e for j, e in zip(near, c_edge)]
                checked: dict[int, bool] = {}
                parent_pos = -1
                for pos in sorted(range(len(near)), key=through.__getitem__):  # stable, as argsort(kind="stable")
                    j = near[pos]
                    ok = True if j == i_near else motion_ok(nodes.states[j], x_new)
                    checked[j] = ok
                    if ok:
                        parent_pos = pos
                        break
                parent = near[parent_pos]
                lb = -math.inf
                if lipschitz is not None:
                    # best bound from the neighbours' known clearances (within one step: the bound from a
                    # farther node is rarely better, and a pass over every node costs more than it saves)
                    lb = max([clr_lb[j] - lipschitz * e for j, e in zip(near, d_near)])
                i_new = add_node(x_new, parent, through[parent_pos], lb)
                c_new = through[parent_pos]

                # rewire: route neighbours through x_new when cheaper; shift their subtrees' costs
                c_out = c_edge if path_length else edge_costs_from(x_new, nodes.states[near])
                for pos, j in enumerate(near):
                    if j == parent:
                        continue
                    c_via = c_new + c_out[pos]
                    if c_via < costs[j] - 1e-12:  # the cost re-read: an earlier rewire may have lowered it
                        ok = checked.get(j)
                        if ok is None:
                            ok = motion_ok(x_new, nodes.states[j])
                        if ok:
                            reparent(j, i_new, c_via)

            ok, dg = satisfied(x_new)
            if ok:
                goal_nodes.add(i_new)
            if dg < best_dist:
                best_dist, best_approx = dg, i_new
            if goal_nodes:
                c = min(costs[g] for g in goal_nodes)
                if self.time_to_first_solution is None:
                    self.time_to_first_solution = time.perf_counter() - t0
                    self.iterations_to_first_solution = self.iterations
                    self.first_cost = c
                if c < best_cost:
                    best_cost = c
                    self.best_cost = c
                    if obj.isSatisfied(ob.Cost(best_cost)):
                        break

        self.tree_size = nodes.n
        if goal_nodes:
            idx = nodes.best_goal_path()
            self.final_cost = float(costs[idx[-1]])
            self._publish(idx, approximate=False, difference=0.0)
            return S.EXACT_SOLUTION
        self.final_cost = None
        if best_approx >= 0 and nodes.n > 1 and best_approx != 0:
            self._publish(nodes.trace(best_approx), approximate=True, difference=best_dist)
            return S.APPROXIMATE_SOLUTION
        return S.TIMEOUT

    def _planar_geometry(self, si: ob.SpaceInformation, m: SpaceMetric, s: APFRRTstarSettings, applies: bool):
        """``(motion geometry, field geometry or None)`` for the compiled loop, or ``None`` when it does not
        apply: the motion validator's checker and (with a field) the obstacle information must both answer
        ``planar_obstacles()`` with a :class:`~ompl_planners.apfrrtstar.planar.PlanarObstacles`."""
        if not (applies and self._compiled and self._shortcuts and m.euclidean and m.dim == 2):
            return None
        fn = getattr(si.getMotionValidator(), "planar_obstacles", None)
        motion = fn() if callable(fn) else None
        if motion is None:
            return None
        field = None
        if self._field_info is not None and s.k_rep > 0.0:
            fn = getattr(self._field_info, "planar_obstacles", None)
            field = fn() if callable(fn) else None
            if field is None:
                return None
        return motion, field

    def _grow_planar(self, ptc, t0: float, planar, s: APFRRTstarSettings, goal_vec: np.ndarray,
                     goal_threshold: float, goal_p: float, lipschitz: float | None, k_rrt: float, r_rrt: float,
                     max_it: int | None, best_dist: float, best_approx: int, best_cost: float,
                     obj: ob.OptimizationObjective) -> tuple[float, int, float]:
        """The loop of :meth:`_solve`, compiled (:func:`ompl_planners.apfrrtstar.planar.grow`), on the tree
        copied into arrays and back; returns the new ``(best_dist, best_approx, best_cost)``."""
        from ompl_planners.apfrrtstar import planar as pl

        grow = pl.kernels()[0]
        motion, field = planar
        nodes = self._nodes
        n = nodes.n
        cap = max(1024, 2 * n + 2)
        xs, ys = np.empty(cap), np.empty(cap)
        xs[:n], ys[:n] = nodes.states[:n, 0], nodes.states[:n, 1]
        parent = np.full(cap, -1, dtype=np.int64)
        parent[:n] = nodes.parent
        cost, clr, clr_lb = np.empty(cap), np.empty(cap), np.empty(cap)
        cost[:n], clr[:n], clr_lb[:n] = nodes.cost, nodes.clearance, nodes.clearance_lb
        awx, awy = np.empty(cap), np.empty(cap)
        if n:
            awx[:n], awy[:n] = np.array(nodes.away, dtype=float).T
        first_child, next_sib = np.full(cap, -1, dtype=np.int64), np.full(cap, -1, dtype=np.int64)
        for i, kids in enumerate(nodes.children):
            for c in reversed(kids):
                next_sib[c] = first_child[i]
                first_child[i] = c
        goal_list = np.zeros(cap, dtype=np.int64)
        goal_list[:len(nodes.goal_nodes)] = sorted(nodes.goal_nodes)
        buffers = [np.zeros(cap, dtype=np.bool_), np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64),
                   np.empty(cap)]  # goal_failed, stack, near_buf, dnew
        ist = np.array([n, len(nodes.goal_nodes), best_approx, self.iterations, self.goal_samples, 0, 0,
                        int(self.time_to_first_solution is not None)], dtype=np.int64)
        fst = np.array([best_dist, best_cost])
        cap_rep = math.inf if s.max_repulsion is None else s.max_repulsion * s.range * s.k_att
        lo, hi = self._metric.low, self._metric.high
        prm = np.array([s.range, s.k_att, s.range * s.k_rep, s.influence_range, 1.0 / s.influence_range,
                        s.min_distance, cap_rep, s.min_separation * s.range,
                        lipschitz if lipschitz is not None else 0.0, k_rrt, r_rrt, goal_p,
                        goal_vec[0], goal_vec[1], goal_threshold, lo[0], hi[0] - lo[0], lo[1], hi[1] - lo[1],
                        hi[0], hi[1], obj.getCostThreshold().value(), float(field is not None),
                        float(s.repulsion == "sideways"), float(s.rewire == "knearest"),
                        float(lipschitz is not None)])
        mflat = motion.packed
        fflat = field.packed if field is not None else mflat  # (unread without a field)
        if self._cbuf is None or self._cbuf_rng is not self.rng:
            self._cbuf, self._cpos, self._cbuf_rng = np.zeros(0), 0, self.rng
        ist[5] = self._cpos
        arrays = [xs, ys, parent, cost, clr, clr_lb, awx, awy, first_child, next_sib, goal_list]
        while not ptc():
            if max_it is not None and ist[3] >= max_it:
                break
            ist[6] = self._CHUNK if max_it is None else min(self._CHUNK, max_it - int(ist[3]))
            code = grow(*arrays, *buffers, ist, fst, self._cbuf, prm, mflat, fflat)
            self.iterations, self.goal_samples = int(ist[3]), int(ist[4])
            self.best_cost = float(fst[1])
            if ist[7] and self.time_to_first_solution is None:
                self.time_to_first_solution = time.perf_counter() - t0
                self.iterations_to_first_solution = self.iterations
                self.first_cost = float(min(cost[goal_list[:ist[1]]]))
            if code == pl.STOP:
                break
            if code == pl.FULL:  # twice the room; the copies keep every node
                size = 2 * len(xs)
                arrays = [np.concatenate([a, np.full(len(a), -1 if a.dtype == np.int64 else 0.0, a.dtype)])
                          for a in arrays]
                buffers = [np.resize(b, size) for b in buffers]
                xs, ys, parent, cost, clr, clr_lb, awx, awy, first_child, next_sib, goal_list = arrays
            elif code == pl.RANDOM:  # the rng's next numbers: blocks of 256, as the Python loop draws them
                self._cbuf = np.concatenate([self._cbuf[int(ist[5]):], self.rng.random(16 * 256)])
                ist[5] = 0
        self._cpos = int(ist[5])

        # the tree back into the node store, in place (the caller holds its lists)
        n = int(ist[0])
        if nodes.states.shape[0] < n:
            nodes.states = np.empty((max(n, 2 * nodes.states.shape[0]), 2))
        nodes.states[:n, 0], nodes.states[:n, 1] = xs[:n], ys[:n]
        nodes.parent[:] = parent[:n].tolist()
        nodes.cost[:] = cost[:n].tolist()
        nodes.clearance[:] = clr[:n].tolist()
        nodes.clearance_lb[:] = clr_lb[:n].tolist()
        nodes.away[:] = list(zip(awx[:n].tolist(), awy[:n].tolist()))
        kids: list[list[int]] = [[] for _ in range(n)]
        for i, p in enumerate(nodes.parent):
            if p >= 0:
                kids[p].append(i)
        nodes.children[:] = kids
        nodes.goal_nodes.clear()
        nodes.goal_nodes.update(goal_list[:int(ist[1])].tolist())
        nodes.n = n
        return float(fst[0]), int(ist[2]), float(fst[1])

    def _publish(self, idx: np.ndarray, approximate: bool, difference: float) -> None:
        si = self._si
        path = og.PathGeometric(si)
        state = si.allocState()
        states = self._nodes.states
        for i in idx:
            path.append(self._metric.to_state(states[i], state))  # PathGeometric copies the state
        self.getProblemDefinition().addSolutionPath(path, approximate, float(difference), self.getName())


def _check_additive(obj: ob.OptimizationObjective) -> None:
    """Refuse an objective whose costs do not add along a path, smaller being better (the tree's
    cost-to-come and rewiring assume it); OMPL's path length, state-cost integrals and weighted sums
    of those pass."""
    one, two = ob.Cost(1.0), ob.Cost(2.0)
    if not (abs(obj.combineCosts(one, two).value() - 3.0) < 1e-12 and obj.isCostBetterThan(one, two)
            and abs(obj.identityCost().value()) < 1e-12):
        raise ValueError(f"objective {type(obj).__name__}: APFRRTstar needs costs that add along a path, smaller "
                         "being better (path length, state-cost integrals, weighted sums of those)")
