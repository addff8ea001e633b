"""A scenario as an OMPL problem: the pose space, the (inflated) footprint checker, start, goal and its
turned-in-place twins, and a path-length objective.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from ompl import base as ob
from ompl import geometric as og

from formplan.formation import Formation
from formplan.geometry import FootprintChecker, PointChecker
from formplan.planning.adapters import HeadingLimitedChecker
from formplan.scenario.loader import Scenario
from ompl_planners.apfrrtstar.planar import warm_up as warm_up_planar
from ompl_planners import (
    PoseSpaceSettings,
    SpaceMetric,
    alloc_state,
    install_checker,
    make_point_space,
    make_pose_space,
)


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

    Parameters
    ----------
    scenario:
        A loaded scenario: its world, formation (or point robot) and true checker.
    inflate:
        Growth of every robot's radius [m]; 0 or less returns the scenario's own checker.
    """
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

    Parameters
    ----------
    checker:
        The checker the twins must satisfy (``is_valid``, ``motion_valid``).
    goal:
        ``(d,)`` goal pose ``[x, y, heading, scale(, scale_y)]``.
    n:
        Number of equal turns the full circle is divided into (``n - 1`` candidates).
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
    if mv.planar_obstacles() is not None:
        warm_up_planar()  # motions are checked compiled: compile (or load) the kernels here, not in a timed solve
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
