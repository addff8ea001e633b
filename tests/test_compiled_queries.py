"""The compiled queries of the corridor planner against the numpy, scipy and cvxpy answers they replace:
the world's batched signed distance (with its buckets) and nearest obstacle, the distance grid, the
centre map's per-query kernels, the grid's A*, and the shape QP's closed-form optimum and branch and bound."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy import sparse
from scipy.sparse import csgraph

from formplan.geometry import Obstacle, World
from formplan.planning import _centre
from formplan.planning.corridor import CentreChecker, CentreCost, HEADING_WEIGHT, _wrap
from formplan.planning.cspace import CentreMap, Footprint, distance_grid
from formplan.planning.regions import MARGIN_WEIGHT, Region, box_halfplanes, fit_formation, objective_floor


def crowded_world(seed: int = 3, boxes: int = 300, discs: int = 12) -> World:
    """A 60 x 40 m map of small rotated boxes and discs, as a rasterised map has hundreds of: enough
    polygons that the batched distance visits its buckets."""
    rng = np.random.default_rng(seed)
    obs = [Obstacle.box(rng.uniform([0, 0], [60, 40]), rng.uniform(0.2, 1.5, 2), rng.uniform(0, math.pi), f"b{k}")
           for k in range(boxes)]
    obs += [Obstacle.circle(rng.uniform([0, 0], [60, 40]), rng.uniform(0.2, 1.0), f"c{k}") for k in range(discs)]
    return World(np.array([[0.0, 60.0], [0.0, 40.0]]), obs)


WORLD = crowded_world()
EXACT_POINTS = np.random.default_rng(0).uniform([-2, -2], [62, 42], (3000, 2))
EXACT = WORLD.nearest(EXACT_POINTS)


# ------------------------------------------------------------------------------------------ the world
@pytest.mark.parametrize("cutoff", [-0.4, 0.0, 0.05, 0.3, 1.0, 4.0, 50.0, math.inf])
def test_batched_distance_is_exact_below_the_cutoff_and_a_bound_above(cutoff):
    d = WORLD.signed_distance(EXACT_POINTS, cutoff=cutoff)
    below = d < cutoff
    np.testing.assert_allclose(d[below], EXACT.distance[below], atol=1e-12, rtol=0)
    assert np.all(EXACT.distance[~below] >= cutoff - 1e-12) and np.all(d[~below] >= cutoff)
    assert np.all(d <= EXACT.distance + 1e-12)
    if cutoff == math.inf:
        assert below.all()


def test_batched_distance_on_one_thread_and_on_all_agrees():
    one = np.concatenate([WORLD.signed_distance(EXACT_POINTS[k:k + 500], cutoff=1.0) for k in range(0, 3000, 500)])
    np.testing.assert_array_equal(one, WORLD.signed_distance(EXACT_POINTS, cutoff=1.0))  # 3000: the parallel loop


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-5, 65), st.floats(-5, 45)), min_size=1, max_size=40), st.floats(-1.0, 6.0))
def test_bucketed_distance_against_the_exact_one(points, cutoff):
    p = np.array(points)
    exact = WORLD.nearest(p).distance
    d = WORLD.signed_distance(p, cutoff=cutoff)
    below = exact < cutoff - 1e-12
    np.testing.assert_allclose(d[below], exact[below], atol=1e-12, rtol=0)
    assert np.all((d[~below] >= cutoff - 1e-12) | np.isclose(d[~below], exact[~below], rtol=0, atol=1e-12))
    assert np.all(d <= exact + 1e-12)


def test_nearest_obstacle_is_the_exact_ones():
    np.testing.assert_array_equal(WORLD.nearest_obstacle(EXACT_POINTS), EXACT.obstacle)
    empty = World(np.array([[0.0, 5.0], [0.0, 5.0]]), [])
    assert empty.nearest_obstacle(np.array([[1.0, 1.0]])).tolist() == [-1]
    assert np.isinf(empty.signed_distance(np.array([[1.0, 1.0]]))).all()


def _distance_grid_numpy(world, xs, ys, cap):
    """The numpy formula the compiled distance grid replaced, obstacle by obstacle over its window."""
    nx, ny, h = len(xs), len(ys), float(xs[1] - xs[0])
    D = np.full((ny, nx), cap)
    for o in world.obstacles:
        lo_b, hi_b = (o.center - o.radius, o.center + o.radius) if o.kind == "circle" else \
            (o.vertices.min(axis=0), o.vertices.max(axis=0))
        j0, j1 = max(0, math.floor((lo_b[0] - cap - xs[0]) / h)), min(nx, math.ceil((hi_b[0] + cap - xs[0]) / h) + 1)
        i0, i1 = max(0, math.floor((lo_b[1] - cap - ys[0]) / h)), min(ny, math.ceil((hi_b[1] + cap - ys[0]) / h) + 1)
        X, Y = xs[None, j0:j1], ys[i0:i1, None]
        if o.kind == "circle":
            sd = np.hypot(X - o.center[0], Y - o.center[1]) - o.radius
        else:
            v = o.vertices
            e = np.roll(v, -1, axis=0) - v
            L = np.linalg.norm(e, axis=1)
            n = np.c_[e[:, 1], -e[:, 0]] / L[:, None]
            deep, d2 = np.full((len(Y), X.shape[1]), -np.inf), np.full((len(Y), X.shape[1]), np.inf)
            for (ax, ay), (ex, ey), (nxv, nyv), Lk in zip(v, e, n, L):
                deep = np.maximum(deep, nxv * (X - ax) + nyv * (Y - ay))
                t = np.clip(((X - ax) * ex + (Y - ay) * ey) / (Lk * Lk), 0.0, 1.0)
                d2 = np.minimum(d2, (X - ax - t * ex) ** 2 + (Y - ay - t * ey) ** 2)
            sd = np.where(deep < 0.0, deep, np.sqrt(d2))
        np.minimum(D[i0:i1, j0:j1], sd, out=D[i0:i1, j0:j1])
    (bx0, bx1), (by0, by1) = world.bounds
    edge = np.minimum(np.minimum(xs[None, :] - bx0, bx1 - xs[None, :]),
                      np.minimum(ys[:, None] - by0, by1 - ys[:, None]))
    return np.minimum(D, edge).astype(np.float32)


@pytest.mark.parametrize("cap", [0.4, 2.5])
def test_distance_grid_equals_the_numpy_formula_bit_for_bit(cap):
    xs, ys = 0.1 + 0.2 * np.arange(300), 0.1 + 0.2 * np.arange(200)
    np.testing.assert_array_equal(distance_grid(WORLD, xs, ys, cap), _distance_grid_numpy(WORLD, xs, ys, cap))


# ------------------------------------------------------------------------------------------ the centre map
@pytest.fixture(scope="module")
def cmap() -> CentreMap:
    r = np.array([[-1.5, 0.0], [1.5, 0.0], [0.0, 1.2]])
    return CentreMap(crowded_world(7, boxes=40, discs=6), r, 0.3, [Footprint(h, 0.6, 0.6) for h in (0.0, 1.0, 2.0)],
                     resolution=0.25, cap=1.0)


segments = st.tuples(st.floats(-3, 63), st.floats(-3, 43), st.floats(-8, 8), st.floats(-8, 8))


@settings(max_examples=80, deadline=None)
@given(segments, st.floats(-0.5, 0.8))
def test_centre_queries_equal_the_numpy_ones(cmap, seg, threshold):
    ax, ay, dx, dy = seg
    a, b = np.array([ax, ay]), np.array([ax + dx, ay + dy])
    ok = CentreChecker(cmap, threshold)
    states = ok.motion_states(a, b)
    valid, low = ok.scan(a, b)
    assert valid == bool(np.all(ok.is_valid_batch(states)))
    assert low == float(np.min(cmap.clearance_at(states)))
    assert ok.is_valid(a) == bool(ok.is_valid_batch(a)[0])
    assert ok.clearance(a) == float(cmap.clearance_at(a[None])[0])
    assert cmap.segment_min_clearance(a, b) == low
    # the cost: the trapezoid of the numpy penalty over samples a cell apart (summed in another order)
    cost = CentreCost(cmap, 2.0, 3.0)
    n = max(1, math.ceil(float(np.linalg.norm(b - a)) / cmap.h))
    pen = cost.penalty(a + np.linspace(0.0, 1.0, n + 1)[:, None] * (b - a))
    ref = float(np.linalg.norm(b - a)) * (1.0 + float(np.mean(0.5 * (pen[1:] + pen[:-1]))))
    assert cost.segment(a, b) == pytest.approx(ref, rel=1e-12, abs=1e-12)


def test_the_clearance_gradient_points_up_the_map(cmap):
    rng = np.random.default_rng(2)
    for p in rng.uniform([5, 5], [55, 35], (200, 2)):
        c, u = cmap.clearance_and_direction(p)
        assert c == float(cmap.clearance_at(p[None])[0]) and math.hypot(*u) == pytest.approx(1.0)
        e = 0.5 * cmap.h
        g = cmap.clearance_at(np.array([p + [e, 0], p - [e, 0], p + [0, e], p - [0, e]]))
        if math.hypot(g[0] - g[1], g[2] - g[3]) > 1e-9:
            np.testing.assert_allclose(u, np.array([g[0] - g[1], g[2] - g[3]]) / math.hypot(g[0] - g[1], g[2] - g[3]),
                                       atol=1e-12)


def _dijkstra_cost(free, pen, h, s, g):
    ny, nx = free.shape
    ids = -np.ones(free.shape, np.int64)
    rr, cc = np.nonzero(free)
    ids[rr, cc] = np.arange(len(rr))
    src, dst, w = [], [], []
    for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r2, c2 = rr + di, cc + dj
        ok = (r2 < ny) & (c2 >= 0) & (c2 < nx)
        a, b = np.flatnonzero(ok), ids[r2[ok], c2[ok]]
        a, b = a[b >= 0], b[b >= 0]
        src.append(a)
        dst.append(b)
        w.append(0.5 * (pen[rr[a], cc[a]] + pen[rr[b], cc[b]]) * h * math.hypot(di, dj))
    graph = sparse.coo_matrix((np.concatenate(w), (np.concatenate(src), np.concatenate(dst))),
                              shape=(len(rr), len(rr))).tocsr()
    return float(csgraph.dijkstra(graph, directed=False, indices=ids[s])[ids[g]])


def test_grid_astar_finds_the_dijkstra_cost():
    rng = np.random.default_rng(11)
    found = 0
    for _ in range(150):
        ny, nx = rng.integers(3, 35, 2)
        free = rng.random((ny, nx)) > rng.uniform(0.0, 0.45)
        pen = 1.0 + 3.0 * rng.random((ny, nx))
        cells = np.argwhere(free)
        if len(cells) < 2:
            continue
        s, g = (tuple(int(v) for v in cells[rng.integers(len(cells))]) for _ in range(2))
        rows, cols = _centre.grid_astar(free, pen, 0.2, *s, *g)
        ref = _dijkstra_cost(free, pen, 0.2, s, g)
        if len(rows) == 0:
            assert math.isinf(ref)
            continue
        found += 1
        steps = np.maximum(np.abs(np.diff(rows)), np.abs(np.diff(cols)))
        assert (rows[0], cols[0]) == s and (rows[-1], cols[-1]) == g and np.all(steps == 1) and free[rows, cols].all()
        cost = np.sum(0.5 * (pen[rows[:-1], cols[:-1]] + pen[rows[1:], cols[1:]]) * 0.2 *
                      np.hypot(np.diff(rows), np.diff(cols)))
        assert cost == pytest.approx(ref, rel=1e-12)
    assert found > 80


# ------------------------------------------------------------------------------------------ the shape QP
SHAPE = np.array([[-2.0, 0.0], [2.0, 0.0], [0.0, 2.0], [0.0, -2.0], [1.2, 1.1]])


def _qp_reference(region, r, radius, heading, centre, lo_s, hi_s, nominal, margin, sep, max_shift, cw=1e-3):
    """fit_formation's QP in cvxpy (isotropic): ``(objective without constants, s, b, m)``."""
    import cvxpy as cp

    c, s_ = math.cos(heading), math.sin(heading)
    rot = np.array([[c, -s_], [s_, c]]) @ r.T                  # (2, n) rotated shape
    i, j = np.triu_indices(len(r), 1)
    lo = max(lo_s, sep / float(np.min(np.hypot(*(r[i] - r[j]).T))))
    s, b, m = cp.Variable(), cp.Variable(2), cp.Variable()
    cons = [region.normals @ (s * rot + cp.reshape(b, (2, 1), order="F")) + radius + m <= region.offsets[:, None],
            m <= margin, s >= lo, s <= hi_s, cp.abs(b - centre) <= max_shift]
    obj = -MARGIN_WEIGHT * m + 2 * cp.square(s - nominal) + cw * cp.sum_squares(b - centre)
    prob = cp.Problem(cp.Minimize(obj), cons)
    prob.solve(solver=cp.CLARABEL)
    const = 2 * nominal ** 2 + cw * float(centre @ centre)
    return prob.value - const, float(s.value), np.asarray(b.value), float(m.value)


def _random_region(rng, centre):
    n, h = box_halfplanes(centre - rng.uniform(3, 8, 2), centre + rng.uniform(3, 8, 2))
    ang = rng.uniform(0, 2 * math.pi, rng.integers(0, 5))
    extra = np.c_[np.cos(ang), np.sin(ang)]
    return Region(np.r_[n, extra], np.r_[h, extra @ centre + rng.uniform(1.5, 6, len(ang))], np.full(4 + len(ang), -1))


def test_fit_formation_equals_the_cvxpy_qp_with_and_without_the_solver():
    rng = np.random.default_rng(4)
    free, solved = 0, 0
    for _ in range(40):
        centre = rng.uniform(-5, 5, 2)
        region, heading, nominal = _random_region(rng, centre), rng.uniform(-math.pi, math.pi), rng.uniform(0.5, 1.1)
        f = fit_formation(region, SHAPE, 0.4, heading, centre, (0.4, 1.2), nominal, 0.3, 1.0, max_shift=2.0)
        obj, s, b, m = _qp_reference(region, SHAPE, 0.4, heading, centre, 0.4, 1.2, nominal, 0.3, 1.0, 2.0)
        assert f.ok
        assert f.objective == pytest.approx(obj, abs=1e-5)
        np.testing.assert_allclose(f.scale, [s, s], atol=1e-4)
        np.testing.assert_allclose(f.position, b, atol=1e-3)
        assert f.objective >= objective_floor(nominal, centre, 0.3) - 1e-7
        if f.objective == objective_floor(nominal, centre, 0.3):
            free += 1      # the closed form: the nominal shape where asked, with the whole margin
            assert f.margin >= 0.3 and np.all(f.scale == nominal) and np.all(f.position == centre)
        else:
            solved += 1
    assert free >= 5 and solved >= 5


def test_shape_corridor_picks_the_heading_an_exhaustive_search_picks():
    """The branch and bound over headings gives the exhaustive choice (lowest score; ties: lowest heading)."""
    from formplan.planning import corridor
    from formplan.scenario import load_scenario

    sc = load_scenario("paper-plant")
    m, f = sc.mission, sc.formation
    centres = np.array([[5.0, 5.0], [20.0, 6.0], [32.0, 14.0], [40.0, 30.0], [55.0, 31.0]])
    shaped = corridor.shape_corridor(sc, centres, float(m.clearance))
    c = shaped.centres
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))]
    seg = max(1.0, float(np.max(np.linalg.norm(f.r_centered, axis=1))) * max(m.start.scale, m.goal.scale))
    for k, fit in enumerate(shaped.fits, start=1):
        a_in, a_out = corridor._angle(c[k] - c[k - 1]), corridor._angle(c[k + 1] - c[k])
        a_mid = a_in + 0.5 * _wrap(a_out - a_in)
        region = shaped.regions[k - 1] & shaped.regions[k]
        nominal = float(np.clip(m.start.scale + (m.goal.scale - m.start.scale) * arc[k] / arc[-1], *m.scale_range))
        walls = region.normals[region.obstacles >= 0]
        along = [corridor._angle(np.array([-n[1], n[0]])) for n in walls]
        along = [a if abs(_wrap(a - a_mid)) <= math.pi / 2 else _wrap(a + math.pi) for a in along]
        cands = {round(corridor._clip_heading(h, *m.heading_range), 9)
                 for h in (a_in, a_out, a_mid, *[a for a in along if abs(_wrap(a - a_mid)) <= math.radians(45)])}
        best = None
        for h in sorted(cands):
            g = fit_formation(region, f.r_centered, f.robot_radius, h, c[k], tuple(m.scale_range), nominal,
                              float(m.clearance), 2 * f.robot_radius + m.robot_margin, max_shift=0.5 * seg)
            score = g.objective + HEADING_WEIGHT * abs(_wrap(h - a_mid))
            if g.ok and (best is None or score < best[0] - 1e-9):
                best = (score, h)
        assert best is not None and fit.heading == pytest.approx(best[1], abs=1e-12)


def test_segment_regions_skip_only_obstacles_beyond_their_reach():
    """segment_region asks only for obstacles whose box lies within its reach: the same region as
    asking for every obstacle."""
    from formplan.planning.regions import ConvexObstacles, segment_region

    obstacles = ConvexObstacles(WORLD)
    every = obstacles.nearest_to_segment
    rng = np.random.default_rng(8)
    for _ in range(40):
        a = rng.uniform([0, 0], [60, 40])
        b, half = a + rng.normal(0, 3, 2), rng.uniform(1.5, 6.0)
        near = segment_region(obstacles, a, b, half, WORLD.bounds)
        obstacles.nearest_to_segment = lambda p, q, within=None: every(p, q)
        try:
            full = segment_region(obstacles, a, b, half, WORLD.bounds)
        finally:
            obstacles.nearest_to_segment = every
        # the same half-planes (to rounding: numpy's products over fewer rows may round differently)
        np.testing.assert_array_equal(near.obstacles, full.obstacles)
        np.testing.assert_allclose(near.normals, full.normals, rtol=0, atol=1e-12)
        np.testing.assert_allclose(near.offsets, full.offsets, rtol=0, atol=1e-9)
        assert len(every(a, b, within=half)[0]) < len(WORLD.obstacles)   # it did skip some
