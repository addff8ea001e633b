"""The formation footprint checker: placement (eq. 4), validity, clearance, motions, batches."""

import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from formplan.formation import Formation, zhao_seven_agent
from formplan.geometry import FootprintChecker, Obstacle, PointChecker, World, interpolate_poses, pose_matrix
from formplan.scenario import load_scenario


def square_formation(radius=0.25):
    r = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    return Formation(r=r, edges=[(0, 1), (1, 2), (2, 3), (3, 0), (0, 2)], leaders=(0, 1, 2), robot_radius=radius)


def test_positions_follow_eq4():
    f = square_formation()
    ch = FootprintChecker(World(np.array([[-10, 10], [-10, 10]]), []), f)
    pose = np.array([2.0, -1.0, math.pi / 2, 2.0, 0.5])
    a, b = pose_matrix(pose)
    np.testing.assert_allclose(a, [[0, -0.5], [2, 0]], atol=1e-15)
    expected = f.r_centered @ a.T + b
    np.testing.assert_allclose(ch.positions(pose), expected)
    np.testing.assert_allclose(ch.positions(pose)[0], [2 - 0.5, -1 + 2])
    np.testing.assert_allclose(ch.positions_batch(np.stack([pose, pose]))[1], expected)


def test_robot_touching_box_edge():
    f = square_formation(radius=0.25)
    w = World(np.array([[-10, 10], [-10, 10]]), [Obstacle.box([3.0, 0.0], [2.0, 10.0], 0.0, "wall")])  # x >= 2
    ch = FootprintChecker(w, f, margin=0.0)
    # rightmost robots at x = 1 + 0.25 = 1.25 when the centre is at x = 0: clearance 0.75
    assert ch.clearance(np.array([0.0, 0.0, 0.0, 1.0])) == pytest.approx(0.75)
    touching = np.array([0.75 - 1e-9, 0.0, 0.0, 1.0])
    assert ch.is_valid(touching) and ch.is_valid_batch(touching[None])[0]
    hit = np.array([0.75 + 1e-6, 0.0, 0.0, 1.0])
    assert not ch.is_valid(hit) and not ch.is_valid_batch(hit[None])[0]
    c = ch.clearance_details(np.array([0.0, 0.0, 0.0, 1.0]))
    assert c.robot in (0, 3) and c.obstacle == 0
    np.testing.assert_allclose(c.direction, [-1, 0])
    # rotating by 45 degrees brings a corner robot to x = sqrt(2)
    assert ch.clearance(np.array([0.0, 0.0, math.pi / 4, 1.0])) == pytest.approx(2 - math.sqrt(2) - 0.25)


def test_scaling_down_makes_robots_collide():
    f = square_formation(radius=0.25)            # closest pair 2 m apart at scale 1
    ch = FootprintChecker(World(np.array([[-10, 10], [-10, 10]]), []), f, margin=0.1)
    assert ch.is_valid(np.array([0, 0, 0, 0.31]))        # 0.62 >= 0.6
    assert not ch.is_valid(np.array([0, 0, 0, 0.29]))    # 0.58 < 0.6
    assert not ch.is_valid(np.array([0, 0, 0, 1.0, 0.29]))  # squeezed in y only
    np.testing.assert_allclose(ch.min_robot_distance(np.array([[0, 0, 1.0, 1.0, 0.3]])), [0.6])


def test_leaving_the_map_is_invalid():
    f = square_formation(radius=0.25)
    ch = FootprintChecker(World(np.array([[0, 10], [0, 10]]), []), f)
    assert ch.is_valid(np.array([1.26, 5, 0, 1]))
    assert not ch.is_valid(np.array([1.2, 5, 0, 1]))
    assert not ch.is_valid_batch(np.array([[1.2, 5, 0, 1]]))[0]


def test_motion_resolution_and_interpolation():
    f = square_formation()
    ch = FootprintChecker(World(np.array([[-10, 10], [-10, 10]]), []), f)
    a = np.array([0.0, 0.0, 3.0, 1.0])
    b = np.array([1.0, 0.0, -3.0, 1.2])
    states = ch.motion_states(a, b)
    # heading goes the short way round through pi
    assert np.all(np.abs(states[:, 2]) >= 3.0 - 1e-12)
    steps = np.linalg.norm(np.diff(ch.positions_batch(states), axis=0), axis=2)
    assert steps.max() <= ch.resolution + 1e-12
    np.testing.assert_allclose(interpolate_poses(a, b, np.array([0.0, 1.0]))[1, 2], -3.0)


def test_motion_through_a_wall_is_invalid_even_if_ends_are_free():
    f = square_formation()
    w = World(np.array([[-10, 10], [-10, 10]]), [Obstacle.box([0.0, 0.0], [0.2, 20.0], 0.0, "thin-wall")])
    ch = FootprintChecker(w, f)
    a, b = np.array([-4.0, 0, 0, 1]), np.array([4.0, 0, 0, 1])
    assert ch.is_valid(a) and ch.is_valid(b)
    assert not ch.motion_valid(a, b)


def test_paper_plant_passage_needs_scaling():
    sc = load_scenario("paper-plant")
    ch = sc.checker
    in_gap = np.array([60.3, 50.0, math.pi / 2, 1.0])
    assert not ch.is_valid(in_gap)
    assert ch.is_valid(in_gap * [1, 1, 1, 0.5])
    assert ch.clearance(in_gap * [1, 1, 1, 0.5]) == pytest.approx((3.4 - 2.0 - 0.6) / 2)


@pytest.mark.slow
@given(st.lists(st.tuples(st.floats(-1, 101), st.floats(-1, 101), st.floats(-math.pi, math.pi),
                          st.floats(0.4, 1.2)), min_size=1, max_size=40))
def test_fcl_and_numpy_agree_on_random_poses(poses):
    sc = load_scenario("paper-plant")
    q = np.array(poses)
    fcl_answers = np.array([sc.checker.is_valid(p) for p in q])
    batch = sc.checker.is_valid_batch(q)
    clear = sc.checker.clearance_batch(q)
    decided = np.abs(clear) > 1e-6  # poses exactly touching may go either way
    assert np.array_equal(fcl_answers[decided], batch[decided])


def test_point_checker_protocol():
    w = World(np.array([[0, 10], [0, 10]]), [Obstacle.circle([5, 5], 1.0, "c")])
    ch = PointChecker(w, radius=0.5)
    assert ch.is_valid(np.array([5.0, 6.6])) and not ch.is_valid(np.array([5.0, 6.4]))
    assert not ch.is_valid(np.array([0.4, 2.0]))
    assert not ch.motion_valid(np.array([2.0, 5.0]), np.array([8.0, 5.0]))
    d, u = ch.clearance_and_direction(np.array([5.0, 8.0]))
    assert d == pytest.approx(1.5) and np.allclose(u, [0, 1])


@pytest.mark.parametrize("n", [7, 50])
def test_many_robots_batch_matches_single(n):
    rng = np.random.default_rng(n)
    base = zhao_seven_agent()
    r = rng.uniform(-10, 10, (n, 2)) if n > 7 else base.r
    f = Formation(r=r, edges=[(0, 1), (1, 2), (0, 2)], leaders=(0, 1, 2), robot_radius=0.05)
    w = World(np.array([[-50, 50], [-50, 50]]),
              [Obstacle.circle([0, 0], 3.0, "c"), Obstacle.box([20, 0], [4, 30], 0.3, "b")])
    ch = FootprintChecker(w, f, margin=0.0)
    q = np.c_[rng.uniform(-30, 30, (50, 2)), rng.uniform(-3, 3, 50), rng.uniform(0.5, 1.5, 50)]
    single = np.array([ch.is_valid(p) for p in q])
    assert np.array_equal(single, ch.is_valid_batch(q))


def _grazing_world():
    return World(np.array([[0.0, 20.0], [0.0, 20.0]]), [
        Obstacle.box([5, 5], [2, 4], 0.0, "axis-box"), Obstacle.box([15, 5], [2, 2], math.pi / 4, "diamond"),
        Obstacle.circle([5, 15], 2.0, "disc"), Obstacle.polygon([[12, 12], [16, 12], [14, 16]], "triangle"),
        Obstacle.box([6, 6], [3, 1], 0.3, "crossbar")])


@pytest.mark.slow
@given(st.lists(st.tuples(st.floats(-1.0, 21.0), st.floats(-1.0, 21.0), st.floats(0.0, 2 * math.pi),
                          st.floats(0.0, 4.0)), min_size=1, max_size=25),
       st.sampled_from([0.0, 0.3, 0.32]), st.booleans())
def test_point_checker_float_paths_agree_with_the_batched_checks(motions, radius, table1):
    """is_valid, motion_valid and the clearance queries give the batched numpy answers exactly."""
    w = load_scenario("table1").world if table1 else _grazing_world()
    scale = 5.0 if table1 else 1.0  # table1 is 100 m wide: stretch the motions to reach its obstacles
    ch = PointChecker(w, radius=radius, resolution=0.15)
    assert w.scalar_queries
    a = np.array([m[:2] for m in motions]) * scale
    heading = np.array([m[2] for m in motions])
    b = a + np.array([m[3] for m in motions])[:, None] * np.c_[np.cos(heading), np.sin(heading)]
    for pts in (a, b):
        assert [ch.is_valid(p) for p in pts] == ch.is_valid_batch(pts).tolist()
    for p, q in zip(a, b):
        assert ch.motion_valid(p, q) == bool(np.all(ch.is_valid_batch(ch.motion_states(p, q))))
    near = w.nearest(a)
    for k, p in enumerate(a):
        assert ch.clearance(p) == pytest.approx(near.distance[k] - radius, abs=1e-12)
        d, u = ch.clearance_and_direction(p)
        assert d == pytest.approx(near.distance[k] - radius, abs=1e-12)
        np.testing.assert_allclose(u, near.direction[k], atol=1e-9)
        c = ch.clearance_details(p)
        assert c.obstacle == near.obstacle[k] and c.distance == pytest.approx(d, abs=1e-12)
        for cutoff in (0.0, 0.5, 2.0, 5.0):
            dw, uw = ch.clearance_within(p, cutoff)
            if d <= cutoff:  # within the cutoff: the same answer ...
                assert dw == pytest.approx(d, abs=1e-12)
                np.testing.assert_allclose(uw, u, atol=1e-12)
            else:            # ... beyond it a lower bound above the cutoff, and no direction
                assert uw is None and cutoff < dw <= d + 1e-12


def _boundary_towards(w, obstacle: int, heading: float):
    """Where a walk from 10 m away along ``heading`` toward an obstacle's centre meets its boundary."""
    o = w.obstacles[obstacle]
    toward = np.array([math.cos(heading), math.sin(heading)])
    far = o.center - 10.0 * toward
    t = np.linspace(0.0, 10.0, 4001)
    return far + t[int(np.argmax(w.signed_distance(far + t[:, None] * toward) <= 0.0))] * toward, toward


@pytest.mark.slow
@given(st.integers(0, 4), st.floats(0.0, 2 * math.pi), st.floats(-0.02, 0.02), st.floats(0.0, 2.0))
def test_point_checker_motions_grazing_obstacles(obstacle, heading, offset, length):
    """Motions that start exactly one radius (give or take 2 cm) from an obstacle's boundary."""
    w = _grazing_world()
    ch = PointChecker(w, radius=0.3, resolution=0.15)
    hit, toward = _boundary_towards(w, obstacle, heading)
    a = hit - (0.3 + offset) * toward              # stand back radius + offset from the boundary
    for turn in (0.0, 0.5 * math.pi, 0.9 * math.pi):
        c, s = math.cos(turn), math.sin(turn)
        d = np.array([c * toward[0] - s * toward[1], s * toward[0] + c * toward[1]])
        b = a + length * d
        assert ch.motion_valid(a, b) == bool(np.all(ch.is_valid_batch(ch.motion_states(a, b))))
        assert ch.is_valid(a) == bool(ch.is_valid_batch(a[None])[0])


def test_point_checker_with_many_obstacles_uses_the_batched_path():
    obs = [Obstacle.circle([2.0 * i + 1, 5.0], 0.5, f"c{i}") for i in range(70)]
    ch = PointChecker(World(np.array([[0.0, 150.0], [0.0, 10.0]]), obs), radius=0.2)
    assert not ch.world.scalar_queries
    assert ch.is_valid(np.array([2.0, 5.0])) and not ch.is_valid(np.array([1.0, 5.4]))
    assert not ch.motion_valid(np.array([0.5, 3.0]), np.array([0.5, 7.0]))
    assert ch.motion_valid(np.array([0.5, 3.0]), np.array([10.0, 3.0]))
    assert ch.clearance(np.array([1.0, 7.0])) == pytest.approx(2.0 - 0.5 - 0.2)


@pytest.mark.slow
def test_compiled_motions_agree_with_the_batch():
    """Long motions whose ends are free but whose middle may not be: the compiled verdict (where it
    gives one; the checker asks the batch where it does not) equals checking every state of motion_states."""
    w = _grazing_world()
    ch = PointChecker(w, radius=0.3, resolution=0.15)
    rng = np.random.default_rng(7)
    outcomes = {1: 0, -1: 0, 0: 0}
    motions = []
    for _ in range(1000):  # anywhere: long ones cross obstacles with both ends free
        a = rng.uniform(0.0, 20.0, 2)
        h = rng.uniform(0.0, 2 * math.pi)
        motions.append((a, a + rng.uniform(0.5, 12.0) * np.array([math.cos(h), math.sin(h)])))
    for _ in range(1000):  # beside an obstacle, roughly along it: free or grazing
        o = w.obstacles[int(rng.integers(len(w.obstacles)))]
        h = rng.uniform(0.0, 2 * math.pi)
        u = np.array([math.cos(h), math.sin(h)])
        t = np.linspace(0.0, 10.0, 2001)
        far = o.center - 10.0 * u
        hit = far + t[int(np.argmax(w.signed_distance(far + t[:, None] * u) <= 0.0))] * u
        a = hit - rng.uniform(0.3, 0.6) * u
        g = h + math.pi / 2 + rng.uniform(-0.3, 0.3)
        motions.append((a, a + rng.uniform(1.0, 8.0) * np.array([math.cos(g), math.sin(g)])))
    polys = [o.vertices for o in w.obstacles if o.kind != "circle"]
    for _ in range(1000):  # ending just off a polygon's corner: free, but no single axis shows it
        v = polys[int(rng.integers(len(polys)))]
        m = int(rng.integers(len(v)))
        e_in, e_out = v[m] - v[m - 1], v[(m + 1) % len(v)] - v[m]
        n_in, n_out = np.array([e_in[1], -e_in[0]]), np.array([e_out[1], -e_out[0]])
        bis = n_in / np.linalg.norm(n_in) + n_out / np.linalg.norm(n_out)
        h = math.atan2(bis[1], bis[0]) + rng.uniform(-0.4, 0.4)
        b = v[m] + (0.3 + rng.uniform(0.02, 0.3)) * np.array([math.cos(h), math.sin(h)])
        g = rng.uniform(0.0, 2 * math.pi)
        motions.append((b + rng.uniform(1.0, 6.0) * np.array([math.cos(g), math.sin(g)]), b))
    planar = ch.planar_obstacles()
    for a, b in motions:
        batch = bool(np.all(ch.is_valid_batch(ch.motion_states(a, b))))
        v = planar.motion_verdict(a, b)
        outcomes[v] += 1
        if v:
            assert (v > 0) == batch
        assert ch.motion_valid(a, b) == batch
    assert outcomes[1] >= 500 and outcomes[-1] > 500  # both answers given by the kernel


@pytest.mark.slow
@given(st.integers(0, 4), st.floats(0.0, 2 * math.pi), st.floats(0.3, 0.45), st.floats(2.0, 12.0))
def test_compiled_motions_past_an_obstacle(obstacle, heading, offset, length):
    """Motions that start beside an obstacle and run along it, just clear of it or just not."""
    w = _grazing_world()
    ch = PointChecker(w, radius=0.3, resolution=0.15)
    hit, toward = _boundary_towards(w, obstacle, heading)
    a = hit - offset * toward
    along = np.array([-toward[1], toward[0]])
    for b in (a + length * along, a - length * along, a + length * (along + 0.2 * toward) / math.hypot(1, 0.2)):
        assert ch.motion_valid(a, b) == bool(np.all(ch.is_valid_batch(ch.motion_states(a, b))))
