"""APF-RRT*'s compiled planar loop: the obstacle kernels against answers computed by hand, and the tree it
grows node for node against the Python loop's, on Table 1 and on seeded random worlds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from ompl import base as ob
from ompl import util as ou

from formplan.geometry import Obstacle, PointChecker, World
from formplan.planning import build_problem
from formplan.scenario import load_scenario
from ompl_planners import APFRRTstar, SpaceMetric, alloc_state, install_checker, make_point_space
from ompl_planners.apfrrtstar.planar import PlanarObstacles

SQUARE = np.array([[4.0, 4.0], [6.0, 4.0], [6.0, 6.0], [4.0, 6.0]])  # counter-clockwise


def _world(orientation: int = 1) -> PlanarObstacles:
    """A 2 x 2 m square at (4..6, 4..6) and a disc of radius 1 at (8, 2), in a 10 x 10 m map; robot radius 0.5."""
    return PlanarObstacles.from_polygons([SQUARE[::orientation]], [[8.0, 2.0, 1.0]], [[0.0, 10.0], [0.0, 10.0]],
                                         radius=0.5, resolution=0.1)


@pytest.mark.parametrize("orientation", [1, -1])
def test_motion_verdicts_by_hand(orientation):
    w = _world(orientation)
    assert w.motion_verdict([1.0, 5.0], [9.0, 5.0]) == -1     # straight through the square
    assert w.motion_verdict([1.0, 7.0], [9.0, 7.0]) == 1      # 1 m above it: clear by 0.5 m
    assert w.motion_verdict([1.0, 6.4], [9.0, 6.4]) == -1     # 0.4 m above it: the disc of 0.5 m touches
    assert w.motion_verdict([1.0, 6.6], [5.0, 6.6]) == 1
    assert w.motion_verdict([8.0, 3.4], [8.0, 3.6]) == -1     # 1.4 m from the disc's centre at the start
    assert w.motion_verdict([8.0, 3.6], [9.0, 3.6]) == 1
    assert w.motion_verdict([0.4, 1.0], [2.0, 1.0]) == -1     # starts 0.4 m from the map's edge
    assert w.motion_verdict([2.0, 1.0], [2.0, 1.0]) == 1      # a motion of no length: its one state
    # a corner: (6.4, 6.4) is sqrt(0.32) = 0.566 m from the corner (6, 6), clear of the 0.5 m disc
    assert w.motion_verdict([6.4, 6.4], [7.0, 7.0]) == 1
    assert w.motion_verdict([6.3, 6.3], [7.0, 7.0]) == -1     # 0.424 m from it


@pytest.mark.parametrize("orientation", [1, -1])
def test_clearance_by_hand(orientation):
    w = _world(orientation)
    d, u = w.clearance_within([5.0, 7.0], 5.0)                # 1 m above the top edge, minus the radius
    assert d == pytest.approx(0.5) and u == pytest.approx((0.0, 1.0))
    d, u = w.clearance_within([5.0, 5.5], 5.0)                # inside: 0.5 m deep, pushed up and out
    assert d == pytest.approx(-1.0) and u == pytest.approx((0.0, 1.0))
    d, u = w.clearance_within([7.0, 7.0], 5.0)                # the corner (6, 6), diagonally
    assert d == pytest.approx(math.sqrt(2) - 0.5) and u == pytest.approx((1 / math.sqrt(2), 1 / math.sqrt(2)))
    d, u = w.clearance_within([8.0, 0.0], 5.0)                # 2 m below the disc's centre
    assert d == pytest.approx(0.5) and u == pytest.approx((0.0, -1.0))
    d, u = w.clearance_within([1.0, 9.0], 1.0)                # the square is 3.6 m away: beyond the cutoff
    assert u is None and d > 1.0
    none = PlanarObstacles.from_polygons([], np.zeros((0, 3)), [[0.0, 10.0], [0.0, 10.0]])
    assert none.clearance_within([5.0, 5.0], 1.0) == (math.inf, None)  # nothing within the cutoff


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 10.0), st.floats(0.0, 10.0), st.floats(0.0, 10.0), st.floats(0.0, 10.0))
def test_motion_verdicts_agree_with_every_state_checked(ax, ay, bx, by):
    """The kernel's verdict (where it gives one) is the validity of every state a + (i/k)(b - a)."""
    w = World(bounds=np.array([[0.0, 10.0], [0.0, 10.0]]),
              obstacles=[Obstacle.polygon(SQUARE), Obstacle.circle([8.0, 2.0], 1.0)])
    ch = PointChecker(w, radius=0.5, resolution=0.1)
    v = ch.planar_obstacles().motion_verdict([ax, ay], [bx, by])
    batch = bool(np.all(ch.is_valid_batch(ch.motion_states(np.array([ax, ay]), np.array([bx, by])))))
    if v:
        assert (v > 0) == batch
    assert ch.motion_valid(np.array([ax, ay]), np.array([bx, by])) == batch


def _run(si, metric, checker, start, goal, seed, compiled, iterations, first, again=0, **options):
    pdef = ob.ProblemDefinition(si)
    s0, s1 = alloc_state(si.getStateSpace(), start, metric), alloc_state(si.getStateSpace(), goal, metric)
    pdef.setStartAndGoalStates(s0, s1, 0.0)
    obj = ob.PathLengthOptimizationObjective(si)
    obj.setCostThreshold(ob.Cost(math.inf if first else 0.0))
    pdef.setOptimizationObjective(obj)
    p = APFRRTstar(si, seed=seed, obstacle_info=checker, clearance_lipschitz=1.0, max_iterations=iterations,
                   **options)
    p._compiled = compiled
    p.setProblemDefinition(pdef)
    p.setup()
    p.solve(30.0)
    for _ in range(again):  # the tree persists between solve calls; the random stream continues
        p.solve(30.0)
    return p.tree(), p.iterations, p.goal_samples, p.status, p.loop, p.best_cost


def _assert_same(a, b):
    ta, tb = a[0], b[0]
    np.testing.assert_array_equal(ta.states, tb.states)
    np.testing.assert_array_equal(ta.parents, tb.parents)
    np.testing.assert_array_equal(ta.costs, tb.costs)
    np.testing.assert_array_equal(ta.clearances, tb.clearances)
    np.testing.assert_array_equal(ta.goal_nodes, tb.goal_nodes)
    assert a[1:4] == b[1:4] and a[5] == b[5]
    assert a[4] == "compiled" and b[4] == "python"


@pytest.fixture(scope="module")
def table1():
    ou.setLogLevel(ou.LOG_NONE)
    sc = load_scenario("table1")
    prob = build_problem(sc)
    return prob, prob.ss.getSpaceInformation()


@pytest.mark.parametrize("options", [
    {"range": 3.0, "goal_bias": 0.3},                                   # the paper's settings
    {"range": 3.0, "goal_bias": 0.3, "max_repulsion": 1.5},
    {"range": 3.0, "goal_bias": 0.3, "rewire": "radius", "repulsion": "sideways"},
    {"goal_bias": 0.05, "k_rep": 1.0, "influence_range": 5.0},          # OMPL's 28 m step, the paper's field
    {"goal_bias": 0.05},                                                # every default (a field of L^4)
    {"range": 8.0, "goal_bias": 0.05, "k_rep": 0.0},                    # no field
])
def test_compiled_loop_grows_the_python_loops_tree_on_table1(table1, options):
    prob, si = table1
    for seed, first, iterations in ((1, True, 3000), (2, False, 700), (3, False, 1500)):
        a = _run(si, prob.metric, prob.checker, prob.start, prob.goal, seed, True, iterations, first, **options)
        b = _run(si, prob.metric, prob.checker, prob.start, prob.goal, seed, False, iterations, first, **options)
        _assert_same(a, b)
        if first and options.get("range") == 3.0:
            assert a[3] == "EXACT_SOLUTION"


def test_compiled_loop_continues_the_tree_across_solve_calls(table1):
    prob, si = table1
    args = (si, prob.metric, prob.checker, prob.start, prob.goal, 4)
    a = _run(*args, True, 300, False, again=2, range=3.0, goal_bias=0.3)
    b = _run(*args, False, 300, False, again=2, range=3.0, goal_bias=0.3)
    _assert_same(a, b)
    assert a[1] == 300  # the last call's iterations
    assert len(a[0].states) > 400


@pytest.mark.parametrize("seed", range(4))
def test_compiled_loop_on_random_worlds(seed):
    """Seeded worlds of boxes and discs (several over 1,000 nodes, so the arrays grow): the same trees."""
    rng = np.random.default_rng(100 + seed)
    obstacles = []
    for _ in range(int(rng.integers(3, 12))):
        c = rng.uniform(5.0, 45.0, 2)
        if rng.random() < 0.5:
            obstacles.append(Obstacle.box(c, rng.uniform(1.0, 6.0, 2), float(rng.uniform(0, math.pi))))
        else:
            obstacles.append(Obstacle.circle(c, float(rng.uniform(0.5, 3.0))))
    world = World(bounds=np.array([[0.0, 50.0], [0.0, 50.0]]), obstacles=obstacles)
    checker = PointChecker(world, radius=0.3)
    space = make_point_space((0.0, 0.0), (50.0, 50.0))
    metric = SpaceMetric(space)
    si = ob.SpaceInformation(space)
    keep = install_checker(si, checker, None, metric)
    free = [q for q in rng.uniform(1.0, 49.0, (200, 2)) if checker.is_valid(q)]
    start, goal = free[0], free[-1]
    for first, iterations in ((True, 4000), (False, 1200)):
        a = _run(si, metric, checker, start, goal, seed, True, iterations, first, range=2.0, goal_bias=0.1)
        b = _run(si, metric, checker, start, goal, seed, False, iterations, first, range=2.0, goal_bias=0.1)
        _assert_same(a, b)
        for i in np.flatnonzero(a[0].parents >= 0):  # every edge of the tree is a valid motion
            assert checker.motion_valid(a[0].states[a[0].parents[i]], a[0].states[i])
    del keep


def test_compiled_loop_needs_the_geometry(table1):
    """Without obstacles that describe themselves (a plain validity checker), the Python loop runs; a
    zero time limit returns at once either way."""
    prob, si = table1
    a = _run(si, prob.metric, prob.checker, prob.start, prob.goal, 1, True, 50, False, range=3.0)
    assert a[4] == "compiled"
    space = make_point_space((0.0, 0.0), (10.0, 10.0))
    si2 = ob.SpaceInformation(space)
    si2.setStateValidityChecker(lambda s: True)
    si2.setup()
    b = _run(si2, SpaceMetric(space), None, np.array([1.0, 1.0]), np.array([9.0, 9.0]), 1, True, 50, False)
    assert b[4] == "python"
    p = APFRRTstar(si, seed=1, obstacle_info=prob.checker)
    p.setProblemDefinition(prob.ss.getProblemDefinition())
    p.setup()
    assert p.solve(0.0) == ob.PlannerStatus.TIMEOUT and p.iterations == 0
