"""World geometry against answers computed by hand, and FCL against the exact planar geometry."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formplan.errors import ScenarioError
from formplan.world import Obstacle, World


def make_world():
    return World(np.array([[0.0, 20.0], [0.0, 20.0]]), [
        Obstacle.box([5, 5], [2, 4], 0.0, "axis-box"),             # x in [4, 6], y in [3, 7]
        Obstacle.box([15, 5], [2, 2], math.pi / 4, "diamond"),     # vertices at distance sqrt(2) from centre
        Obstacle.circle([5, 15], 2.0, "disc"),
        Obstacle.polygon([[12, 12], [16, 12], [14, 16]], "triangle"),
    ])


def test_signed_distance_hand_computed():
    w = make_world()
    pts = np.array([
        [7.0, 5.0],          # 1 m right of the axis box's right face
        [5.0, 5.0],          # box centre: 1 m inside (nearest face at x = 4 or 6)
        [7.0, 8.0],          # beyond the corner (6, 7): sqrt(2)
        [15.0 + 3.0, 5.0],   # diamond's right vertex at 15 + sqrt(2)
        [5.0, 18.0],         # 3 m from disc centre -> 1 m
        [14.0, 11.0],        # 1 m below the triangle's base
    ])
    expected = [1.0, -1.0, math.sqrt(2), 3.0 - math.sqrt(2), 1.0, 1.0]
    np.testing.assert_allclose(w.signed_distance(pts), expected, atol=1e-12)
    near = w.nearest(pts)
    np.testing.assert_allclose(near.distance, expected, atol=1e-12)
    assert near.obstacle.tolist() == [0, 0, 0, 1, 2, 3]
    np.testing.assert_allclose(near.point[0], [6, 5])
    np.testing.assert_allclose(near.point[2], [6, 7])
    np.testing.assert_allclose(near.direction[0], [1, 0])       # away from the box
    np.testing.assert_allclose(near.direction[4], [0, 1])       # away from the disc
    np.testing.assert_allclose(near.direction[5], [0, -1])      # away from the triangle
    assert abs(near.direction[1] @ [1, 0]) == pytest.approx(1.0)  # from inside: out through a side face


def test_disc_touching_box_edge():
    w = make_world()
    r = 0.5
    assert w.collides_disc([6.0 + r - 1e-6, 5.0], r) == 0
    assert w.collides_disc([6.0 + r + 1e-6, 5.0], r) == -1
    assert w.fcl_distance([6.0 + r + 0.25, 5.0], r) == pytest.approx(0.25, abs=1e-6)


def test_rotated_box_and_polygon_collisions():
    w = make_world()
    v = 15 + math.sqrt(2)  # diamond's right vertex
    assert w.collides_disc([v + 0.29, 5.0], 0.3) == 1
    assert w.collides_disc([v + 0.31, 5.0], 0.3) == -1
    assert w.collides_disc([14.0, 11.75], 0.3) == 3
    assert w.collides_disc([14.0, 11.65], 0.3) == -1


@given(st.floats(0.0, 20.0), st.floats(0.0, 20.0), st.floats(0.05, 1.5))
def test_fcl_agrees_with_exact_geometry(x, y, r):
    w = make_world()
    d = float(w.signed_distance(np.array([[x, y]]))[0])
    if abs(d - r) < 1e-6:
        return  # on the boundary either answer is right
    assert (w.collides_disc([x, y], r) >= 0) == (d < r)
    if d > r + 1e-3:
        assert w.fcl_distance([x, y], r) == pytest.approx(d - r, abs=1e-4)


@given(st.lists(st.tuples(st.floats(-5, 25), st.floats(-5, 25)), min_size=1, max_size=30),
       st.floats(0.0, 3.0))
def test_cutoff_is_exact_below_and_a_bound_above(points, cutoff):
    w = make_world()
    p = np.array(points)
    exact = w.nearest(p).distance
    fast = w.signed_distance(p, cutoff=cutoff)
    below = exact < cutoff
    np.testing.assert_allclose(fast[below], exact[below], atol=1e-12)
    assert np.all(fast[~below] <= exact[~below] + 1e-12)
    assert np.all(fast[~below] >= cutoff - 1e-12)


def test_non_convex_polygon_rejected():
    with pytest.raises(ScenarioError, match="not convex"):
        Obstacle.polygon([[0, 0], [4, 0], [1, 1], [0, 4]], "arrow")
