"""The Table 1 point-robot problem, pinned by facts computed by hand from table1.yaml, and the planner
benchmark's rule that it measures the planner's own first path (not the shortcut ``plan`` returns).

A change to the bounds, the checker (radius, inflation, resolution), the start, the goal or the objective
fails here by name; the seeded rows below fail when the problem changes in a way the facts miss.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ompl import util as ou

from benchmarks.bench_planner import parser, run_planner, settings_for
from formplan.planning import build_problem
from formplan.planning.plan import verify_path
from formplan.scenario import load_scenario
from ompl_planners import alloc_state

RADIUS = 0.3      # formation.robot_radius of table1.yaml [m]
INFLATE = 0.02    # build_problem's planning margin [m]


@pytest.fixture(scope="module")
def table1():
    ou.setLogLevel(ou.LOG_NONE)
    sc = load_scenario("table1")
    return sc, build_problem(sc)


def test_space_start_goal_and_objective(table1):
    _, prob = table1
    b = prob.space.getBounds()
    assert prob.space.getDimension() == 2
    assert [b.low[0], b.low[1], b.high[0], b.high[1]] == [0.0, 0.0, 100.0, 100.0]
    assert prob.space.getMaximumExtent() == pytest.approx(100 * math.sqrt(2), abs=1e-12)
    np.testing.assert_array_equal(prob.start, [1.0, 1.0])
    np.testing.assert_array_equal(prob.goal, [99.0, 99.0])
    assert prob.ss.getGoal().getThreshold() == 1.0
    assert type(prob.objective).__name__ == "PathLengthOptimizationObjective"
    assert prob.reach == 0.0 and len(prob.twins) == 0


def test_checkers_radius_and_resolution(table1):
    _, prob = table1
    assert prob.checker.radius == RADIUS
    assert prob.plan_checker.radius == pytest.approx(RADIUS + INFLATE, abs=1e-15)
    # PointChecker's resolution: max(radius / 2, 0.1) of the true robot, for both checkers
    assert prob.checker.resolution == prob.plan_checker.resolution == 0.15
    # a 10 m motion is checked at ceil(10 / 0.15) = 67 steps, 68 states
    assert len(prob.checker.motion_states(np.array([25.0, 35.0]), np.array([25.0, 45.0]))) == 68


@pytest.mark.parametrize("q, distance", [
    ((25.0, 35.0), 5.0),                    # 5 m above the box [20, 30] x [0, 30]
    ((1.0, 1.0), 19.0),                     # the start: 19 m left of that box (the map's edge is no obstacle)
    ((99.0, 99.0), math.hypot(19.0, 9.0)),  # the goal: the corner (80, 90) of the box [70, 80] x [60, 90]
    ((50.0, 50.0), -11.0),                  # the centre of the 22 m box [39, 61]^2: 11 m deep
    ((19.69, 15.0), 0.31),                  # 0.31 m left of the first box: free for 0.3 m, not for 0.32 m
])
def test_clearance_of_given_states(table1, q, distance):
    _, prob = table1
    q = np.array(q)
    assert prob.checker.clearance(q) == pytest.approx(distance - RADIUS, abs=1e-9)
    assert prob.plan_checker.clearance(q) == pytest.approx(distance - RADIUS - INFLATE, abs=1e-9)
    assert prob.checker.is_valid(q) == (distance > RADIUS)
    assert prob.plan_checker.is_valid(q) == (distance > RADIUS + INFLATE)


def test_ompl_sees_the_planning_checker(table1):
    _, prob = table1
    si, svc = prob.si, prob.si.getStateValidityChecker()
    s = alloc_state(prob.space, np.array([25.0, 35.0]), prob.metric)
    assert si.isValid(s) and svc.clearance(s) == pytest.approx(5.0 - RADIUS - INFLATE, abs=1e-9)
    a, b = (alloc_state(prob.space, np.array([x, y]), prob.metric) for x, y in ((19.69, 5.0), (19.69, 25.0)))
    assert not si.checkMotion(a, b)  # 0.31 m from the box: too close for the planning radius 0.32 m
    a, b = (alloc_state(prob.space, np.array([x, y]), prob.metric) for x, y in ((19.6, 5.0), (19.6, 25.0)))
    assert si.checkMotion(a, b)


#: Stock C++ RRT* at the paper's settings (step 3, goal bias 0.3), seeds 1-3, OMPL 2.0.1's generator:
#: iterations to the first exact path, its waypoints, and its minimum clearance [m] with the true checker.
STOCK_FIRST_PATHS = {1: (690, 72, 0.20998631559581243), 2: (269, 62, 0.024079466647656755),
                     3: (204, 60, 0.032343949165062724)}


@pytest.mark.parametrize("seed", sorted(STOCK_FIRST_PATHS))
def test_benchmark_measures_the_planners_own_first_path(table1, seed):
    sc, prob = table1
    args = parser().parse_args([])
    assert args.shortcut == "none"  # the command line measures the planner's own path unless told
    opts = settings_for("paper", 0.0, args)
    assert opts == {"range": 3.0, "goal_bias": 0.3}
    r = run_planner(sc, "rrtstar", prob, seed, 5.0, True, **opts)
    assert r.solved and r.shortcut == "none" and r.raw_path is None
    iterations, waypoints, clearance = STOCK_FIRST_PATHS[seed]
    assert (r.iterations, len(r.path)) == (iterations, waypoints)
    _, fine, _ = verify_path(prob.checker, r.path, prob.reach, r.check_step)
    assert r.min_clearance == fine == pytest.approx(clearance, abs=1e-9)
    np.testing.assert_array_equal(r.path[0], prob.start)
    assert np.linalg.norm(r.path[-1] - prob.goal) <= 1.0
    # plan's default shortcut (string pulling that keeps up to mission.clearance) measures a different path
    s = run_planner(sc, "rrtstar", prob, seed, 5.0, True, "pull", **opts)
    assert s.shortcut == "pull" and s.iterations == iterations and s.raw_length == pytest.approx(r.length)
    assert s.length < r.length
