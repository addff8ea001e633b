"""Bézier corner smoothing: the curve's geometry, the pose coordinates, the collision fallback."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from formplan.planning.smoothing import (SmoothingSettings, corner_bezier, from_smooth_coords, planar_curvature,
                                         rate_limit, smooth_path, to_smooth_coords)


class Free:
    """Everything valid; clearance = distance to a far-away point (the protocol, nothing more)."""

    def is_valid_batch(self, q):
        return np.ones(len(np.atleast_2d(q)), bool)

    def clearance_batch(self, q):
        return np.full(len(np.atleast_2d(q)), 10.0)


class Disc(Free):
    def __init__(self, c, r):
        self.c, self.r = np.asarray(c, float), float(r)

    def is_valid_batch(self, q):
        return np.linalg.norm(np.atleast_2d(q)[:, :2] - self.c, axis=1) > self.r

    def clearance_batch(self, q):
        return np.linalg.norm(np.atleast_2d(q)[:, :2] - self.c, axis=1) - self.r


def _cross2(u: np.ndarray, v: np.ndarray) -> float:
    """The z component of the cross product of two plane vectors (numpy 2 deprecates np.cross on 2-vectors)."""
    return float(u[0] * v[1] - u[1] * v[0])


def test_corner_piece_joins_the_segments_with_matching_tangent_and_zero_curvature():
    a, p, b = np.array([0.0, 0.0]), np.array([4.0, 0.0]), np.array([4.0, 3.0])
    pos, d1, d2 = corner_bezier(a, p, b, np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(pos[0], a)
    np.testing.assert_allclose(pos[2], b)
    # tangents along the incoming and the outgoing segment
    np.testing.assert_allclose(d1[0] / np.linalg.norm(d1[0]), [1, 0], atol=1e-12)
    np.testing.assert_allclose(d1[2] / np.linalg.norm(d1[2]), [0, 1], atol=1e-12)
    k = planar_curvature(d1, d2)
    assert k[0] == pytest.approx(0.0, abs=1e-12) and k[2] == pytest.approx(0.0, abs=1e-12)  # G2 with the lines
    assert k[1] > 0


def test_l_corner_is_cut_shorter_curvature_bounded_and_continuous():
    w = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    res = smooth_path(w, Free(), settings=SmoothingSettings(beta=0.5, step=0.01))
    assert res.valid and res.fallbacks == 0
    assert res.length_after < res.length_before == pytest.approx(20.0)
    assert res.max_curvature_before == math.inf and 0 < res.max_curvature_after < 1.0
    np.testing.assert_allclose(res.poses[0], w[0])
    np.testing.assert_allclose(res.poses[-1], w[-1])
    # no kinks: the turning angle between consecutive sample chords is small everywhere
    d = np.diff(res.poses, axis=0)
    ang = np.abs(np.diff(np.unwrap(np.arctan2(d[:, 1], d[:, 0]))))
    assert ang.max() < 0.01


def test_pose_coordinates_unwrap_the_heading_and_use_log_scale():
    w = np.array([[0.0, 0.0, 3.0, 1.0], [5.0, 0.0, -3.0, 0.5], [5.0, 5.0, -2.8, 0.25]])
    c = to_smooth_coords(w)
    assert c[1, 2] == pytest.approx(2 * math.pi - 3.0)  # +0.28 rad across pi, not -6
    np.testing.assert_allclose(np.exp(c[:, 3]), w[:, 3])
    np.testing.assert_allclose(from_smooth_coords(c), w, atol=1e-12)
    res = smooth_path(w, Free(), reach=3.0, settings=SmoothingSettings(step=0.02))
    assert res.valid
    dh = np.abs(np.diff(np.unwrap(res.poses[:, 2])))
    assert dh.max() < 0.05                                   # the heading never takes the long way round
    assert np.all(np.diff(np.log(res.poses[:, 3])) <= 1e-12)  # scale shrinks monotonically (log-linear)
    assert res.poses[:, 3].min() == pytest.approx(0.25)


def test_a_corner_that_would_collide_falls_back_toward_the_polyline():
    # disc just inside the corner: the full cut hits it, a smaller one does not
    w = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    ch = Disc([9.0, 1.0], 0.8)
    assert np.all(ch.is_valid_batch(np.c_[np.linspace(0, 10, 500), np.zeros(500)]))
    res = smooth_path(w, ch, settings=SmoothingSettings(beta=0.5, step=0.01))
    assert res.valid and res.fallbacks == 1
    assert 0 < res.betas[0] < 0.5
    assert np.all(ch.is_valid_batch(res.poses))
    assert res.min_clearance_after > 0


def test_no_safe_cut_keeps_the_corner():
    w = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    ch = Disc([9.0, 1.0], 0.8)  # the full cut goes through it, and no smaller cut is allowed
    res = smooth_path(w, ch, settings=SmoothingSettings(beta=0.5, step=0.01, max_halvings=0))
    assert res.valid and res.betas[0] == 0.0 and res.fallbacks == 1
    assert res.max_curvature_after == math.inf


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=2, max_size=8, unique=True))
def test_random_polylines_get_no_longer_and_keep_their_ends(pts):
    w = np.array(pts, float)
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    if np.any(seg < 1e-3):
        return
    res = smooth_path(w, Free(), settings=SmoothingSettings(step=0.5))
    assert res.length_after <= res.length_before * (1 + 1e-9) + 1e-9
    np.testing.assert_allclose(res.poses[0], w[0], atol=1e-9)
    np.testing.assert_allclose(res.poses[-1], w[-1], atol=1e-9)
    assert np.all(np.linalg.norm(np.diff(res.poses, axis=0), axis=1) <= 0.5 + 1e-9)


def test_settings_name_the_bad_field():
    with pytest.raises(ValueError, match="beta"):
        SmoothingSettings(beta=0.7)
    with pytest.raises(ValueError, match="step"):
        SmoothingSettings(step=0)


# ------------------------------------------------------------------ rate limits and a real footprint
def test_rate_limit_is_lipschitz_and_leaves_feasible_profiles_alone():
    rng = np.random.default_rng(2)
    arc = np.r_[0.0, np.cumsum(rng.uniform(0.0, 0.3, 400))]
    v = np.cumsum(rng.normal(0.0, 0.2, 401))
    rho = 0.4
    for mode in ("middle", "lower"):
        out, reached = rate_limit(v, arc, rho, mode)
        assert np.all(np.abs(np.diff(out)) <= rho * np.diff(arc) + 1e-12)
        assert out[0] == v[0]
        assert reached == (abs(v[-1] - v[0]) <= rho * arc[-1]) and (not reached or out[-1] == v[-1])
    lower, _ = rate_limit(v, arc, rho, "lower", anchor_end=False)
    # the scale only ever shrinks earlier, except where the start itself cannot shrink fast enough
    assert np.all(lower <= np.maximum(v, v[0] - rho * arc) + 1e-12)
    # a profile that keeps the bound comes back unchanged
    smooth = 0.3 * np.sin(arc)
    np.testing.assert_allclose(rate_limit(smooth, arc, rho)[0], smooth, atol=1e-12)
    # a step of 1 at arc 10: the envelopes are ramps of slope rho ending (lower: starting) there, and
    # their mean is the ramp of slope rho / 2 through (10, 1/2)
    arc = np.linspace(0.0, 20.0, 2001)
    step = (arc >= 10.0).astype(float)
    out, _ = rate_limit(step, arc, 0.5, anchor_end=True)
    np.testing.assert_allclose(out[arc <= 8.0], 0.0, atol=1e-12)
    np.testing.assert_allclose(out[arc >= 12.0], 1.0, atol=1e-12)
    ramp = (arc > 8.0) & (arc < 12.0)
    np.testing.assert_allclose(out[ramp], 0.25 * (arc[ramp] - 8.0), atol=0.006)  # a sample's width at the jump
    lower, _ = rate_limit(step, arc, 0.5, "lower")
    up = (arc >= 10.0) & (arc < 11.9)
    np.testing.assert_allclose(lower[arc < 10.0], 0.0, atol=1e-12)
    np.testing.assert_allclose(lower[up], 0.5 * (arc[up] - 9.99), atol=1e-9)   # from the last 0 sample, at 9.99


@pytest.fixture(scope="module")
def mini():
    from pathlib import Path

    from formplan.scenario import load_scenario

    sc = load_scenario(Path(__file__).parent / "data" / "mini.yaml")
    reach = float(np.max(np.linalg.norm(sc.formation.r_centered, axis=1)))
    return sc, reach


def _body(poses: np.ndarray) -> int:
    """Index after the last sample that moves the centre (what follows is the turn at the goal)."""
    moving = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1) > 1e-9
    return int(np.flatnonzero(moving)[-1]) + 2


def test_pose_path_is_g2_at_the_joins_contact_free_and_rate_limited(mini):
    sc, reach = mini
    w = np.array([[6.0, 6.0, 0.0, 1.0], [9.0, 17.0, 0.6, 0.8], [17.0, 20.5, -0.4, 0.7], [24.5, 23.0, 0.3, 0.9],
                  [27.0, 27.0, 0.7853981633974483, 1.0]])
    assert all(sc.checker.motion_valid(a, b) for a, b in zip(w[:-1], w[1:]))
    st_ = SmoothingSettings.for_control(sc.control, step=0.03)
    res = smooth_path(w, sc.checker, reach, st_)
    assert res.valid and res.rate_relaxed == 0 and res.fallbacks == 0
    assert np.all(sc.checker.is_valid_batch(res.poses)) and res.min_clearance_after > 0
    # G2: every corner piece leaves and meets its straight neighbours with their tangent and zero curvature
    assert len(res.corners) == 3
    for a, p, b in res.corners:
        pos, d1, d2 = corner_bezier(a, p, b, np.array([0.0, 1.0]))
        assert planar_curvature(d1, d2) == pytest.approx([0.0, 0.0], abs=1e-9)
        np.testing.assert_allclose(_cross2(d1[0, :2], p[:2] - a[:2]), 0.0, atol=1e-9)
        np.testing.assert_allclose(_cross2(d1[1, :2], b[:2] - p[:2]), 0.0, atol=1e-9)
        # the joins are samples of the path
        assert np.min(np.linalg.norm(res.poses[:, :2] - a[:2], axis=1)) < 1e-9
        assert np.min(np.linalg.norm(res.poses[:, :2] - b[:2], axis=1)) < 1e-9
    # curvature between the joins is continuous: consecutive sample chords turn by small angles only
    d = np.diff(res.poses[:, :2], axis=0)
    assert np.abs(np.diff(np.unwrap(np.arctan2(d[:, 1], d[:, 0])))).max() < 0.01
    # rate bounds, sample by sample, over the whole path (this goal needs no turn in place)
    assert res.goal_turn == 0.0
    dl = np.linalg.norm(d, axis=1)
    assert np.all(np.abs(np.diff(np.unwrap(res.poses[:, 2]))) <= st_.heading_rate_max * dl + 1e-9)
    assert np.all(np.abs(np.diff(res.poses[:, 3])) <= st_.scale_rate_max * dl + 1e-9)
    assert res.max_heading_rate <= st_.heading_rate_max + 1e-9 and res.max_scale_rate <= st_.scale_rate_max + 1e-9
    np.testing.assert_allclose(res.poses[[0, -1]], w[[0, -1]], atol=1e-9)


def test_turns_in_place_only_at_the_goal(mini):
    sc, reach = mini
    # the planner turned in place at (9, 17) and again at the goal
    w = np.array([[6.0, 6.0, 0.0, 1.0], [9.0, 17.0, 0.2, 0.9], [9.0, 17.0, 0.8, 0.9], [17.0, 20.5, 0.5, 0.8],
                  [24.5, 23.0, 0.3, 0.9], [24.5, 23.0, 1.2, 0.9]])
    st_ = SmoothingSettings.for_control(sc.control, step=0.03)
    res = smooth_path(w, sc.checker, reach, st_)
    assert res.valid and res.rate_relaxed == 0
    end = _body(res.poses)
    body = res.poses[:end]
    dl = np.linalg.norm(np.diff(body[:, :2], axis=0), axis=1)
    dh = np.abs(np.diff(np.unwrap(body[:, 2])))
    assert np.all(dh <= st_.heading_rate_max * dl + 1e-9)     # no turn on the spot on the way
    assert res.goal_turn == pytest.approx(0.9)                # the goal's own turn is kept
    np.testing.assert_allclose(res.poses[-1], w[-1], atol=1e-9)
    assert np.all(np.linalg.norm(res.poses[end - 1:, :2] - w[-1, :2], axis=1) < 1e-9)


def test_corner_cuts_keep_the_clearance_their_legs_had():
    w = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    ch = Disc([9.0, 1.0], 0.8)             # both legs pass it at 0.2 m
    free = smooth_path(w, ch, settings=SmoothingSettings(step=0.01))
    kept = smooth_path(w, ch, settings=SmoothingSettings(step=0.01, clearance=0.15))
    assert free.valid and kept.valid
    assert free.min_clearance_after < 0.15                   # a collision-free cut alone comes closer
    assert kept.min_clearance_after >= 0.15 - 1e-12
    assert kept.betas[0] < free.betas[0] and kept.length_after >= free.length_after
    # where the legs themselves are closer than asked, the corner keeps the legs' clearance
    tight = smooth_path(w, ch, settings=SmoothingSettings(step=0.01, clearance=0.5))
    assert tight.min_clearance_after >= 0.2 - 1e-9
    with pytest.raises(ValueError, match="clearance"):
        SmoothingSettings(clearance=-0.1)
