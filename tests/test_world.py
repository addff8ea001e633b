"""World geometry against answers computed by hand, and FCL against the exact planar geometry."""

import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from formplan.errors import ScenarioError
from formplan.geometry import Obstacle, World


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


def overlapping_world():
    """make_world plus obstacles that overlap it and each other (points inside two at once)."""
    w = make_world()
    return World(w.bounds, [*w.obstacles, Obstacle.box([6, 6], [3, 1], 0.3, "crossbar"),
                            Obstacle.circle([6.5, 4.0], 1.0, "disc-on-box"),
                            Obstacle.polygon([[11, 11], [14, 10], [13, 13]], "triangle-overlap")])


# points anywhere on and around the map, and points within a few cm of some obstacle's vertex
_coords = st.floats(-3.0, 23.0, allow_nan=False)
_near_vertex = st.tuples(st.integers(0, 40), st.floats(-0.05, 0.05), st.floats(-0.05, 0.05))


def _points(world, free, near):
    verts = np.vstack([o.vertices if o.kind != "circle" else o.center + [o.radius, 0.0] for o in world.obstacles])
    out = [(x, y) for x, y in free]
    out += [tuple(verts[i % len(verts)] + [dx, dy]) for i, dx, dy in near]
    return np.array(out, dtype=float).reshape(-1, 2)


@pytest.mark.slow
@given(st.lists(st.tuples(_coords, _coords), max_size=25), st.lists(_near_vertex, max_size=15),
       st.floats(0.0, 3.0), st.booleans())
def test_one_point_float_queries_agree_with_the_vectorised_ones(free, near, cutoff, overlap):
    w = overlapping_world() if overlap else make_world()
    p = _points(w, free, near)
    if not len(p):
        return
    exact = w.nearest(p)
    batch = w.signed_distance(p, cutoff=cutoff)
    for k, (x, y) in enumerate(p):
        d, q, u, i = w.nearest_one(x, y)
        assert d == pytest.approx(exact.distance[k], abs=1e-12)
        assert w.distance_one(x, y) == pytest.approx(exact.distance[k], abs=1e-12)
        assert i == exact.obstacle[k]
        # always a consistent answer: a unit direction from a boundary point q with p = q + d u ...
        assert math.hypot(*u) == pytest.approx(1.0)
        np.testing.assert_allclose(np.add(q, d * np.array(u)), [x, y], atol=1e-9)
        # ... on obstacle i's boundary. Outside every obstacle that is the world's zero set; inside, the
        # signed distance is the deepest obstacle's own (the minimum over obstacles), so where obstacles
        # overlap q may lie inside a neighbour: in the closed union, not necessarily on its boundary
        sd_q = w.signed_distance(np.array([q]))[0]
        assert abs(sd_q) < 1e-9 if d >= 0 else sd_q < 1e-9
        # ... and the same one for generic points (the near-vertex ones include symmetric ties such as
        # a box's diagonal, where rounding picks the face and either answer is right)
        if k < len(free) and abs(d) > 1e-6:
            np.testing.assert_allclose(q, exact.point[k], atol=1e-9)
            np.testing.assert_allclose(u, exact.direction[k], atol=1e-9)
        c = w.distance_one(x, y, cutoff=cutoff)
        if exact.distance[k] < cutoff - 1e-12:
            assert c == pytest.approx(exact.distance[k], abs=1e-12)  # exact below the cutoff ...
        else:
            assert cutoff - 1e-12 <= c <= exact.distance[k] + 1e-12  # ... a bound at least cutoff above
        assert (c < cutoff) == (batch[k] < cutoff) or abs(exact.distance[k] - cutoff) < 1e-12


def test_float_queries_inside_overlapping_obstacles():
    """Inside two obstacles at once the deeper one counts, even when a shallower one comes first."""
    w = overlapping_world()
    pts = np.array([[5.9, 6.0], [6.2, 6.1], [5.8, 4.1], [6.4, 4.0], [12.6, 11.8], [13.0, 12.1]])
    exact = w.nearest(pts)
    assert np.all(exact.distance < 0)
    for k, (x, y) in enumerate(pts):
        d, _, _, i = w.nearest_one(x, y)
        assert d == pytest.approx(exact.distance[k], abs=1e-12) and i == exact.obstacle[k]
        assert w.distance_one(x, y) == pytest.approx(exact.distance[k], abs=1e-12)
        assert w.distance_one(x, y, cutoff=0.3) == pytest.approx(exact.distance[k], abs=1e-12)
    assert exact.obstacle[0] == 4  # the crossbar, deeper than the axis box listed before it


def test_many_obstacles_leave_the_float_queries_to_numpy():
    obs = [Obstacle.circle([2.0 * i + 1, 5.0], 0.5, f"c{i}") for i in range(70)]
    w = World(np.array([[0.0, 150.0], [0.0, 10.0]]), obs)
    assert not w.scalar_queries
    assert make_world().scalar_queries
