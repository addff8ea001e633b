"""Shielding: chord lengths by hand, their properties, exp(-mu L) exactly, and the culled pairwise path."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from formplan.geometry import Obstacle, World
from formplan.scenario import load_scenario
from formplan.sensing import (MU_CONCRETE, MU_STEEL, PointSource, RadiationError, RadiationField, Shielding,
                              attenuation_coefficient)

BOUNDS = [[-20, 20], [-20, 20]]


def world(*obstacles) -> World:
    return World(np.array(BOUNDS, float), list(obstacles))


# the unit box [0, 2] x [0, 1], a 45-degree box of side 2 at (10, 0), a disc of radius 1 at (0, 10)
BOX = Obstacle.box((1.0, 0.5), (2.0, 1.0), name="box")
TILTED = Obstacle.box((10.0, 0.0), (2.0, 2.0), angle=math.pi / 4, name="tilted")
DISC = Obstacle.circle((0.0, 10.0), 1.0, name="disc")
W = world(BOX, TILTED, DISC)
SH = Shielding(W, mu=1.0)


def chord(a, b) -> np.ndarray:
    return SH.chords(np.array(a, float), np.array(b, float))


@pytest.mark.parametrize("a, b, expected", [
    ((-1, 0.5), (3, 0.5), 2.0),                      # straight through, along x
    ((1, -1), (1, 2), 1.0),                          # straight through, along y
    ((-1, -0.5), (3, 1.5), math.sqrt(5.0)),          # diagonal corner (0, 0) to (2, 1)
    ((1, 0.5), (3, 0.5), 1.0),                       # starts inside
    ((0.5, 0.25), (1.5, 0.75), math.hypot(1, 0.5)),  # both ends inside
    ((-1, 2), (3, 2), 0.0),                          # misses, parallel to a face
    ((-1, 0.0), (3, 0.0), 2.0),                      # along the bottom face (closed set: the overlap)
    ((-1, 1.0), (0, 2.0), 0.0),                      # touches the corner (0, 1) from outside, misses
    ((-1, 0.5), (-0.5, 0.5), 0.0),                   # stops before the box
    ((-1, 0.5), (0.5, 0.5), 0.5),                    # stops inside
])
def test_box_chords_by_hand(a, b, expected):
    np.testing.assert_allclose(chord(a, b)[0], expected, atol=1e-12)
    np.testing.assert_allclose(chord(b, a)[0], expected, atol=1e-12)       # the ray's direction does not matter


def test_oriented_box_and_disc_chords_by_hand():
    # the 45-degree box is a diamond with corners at distance sqrt(2) from its centre along the axes
    np.testing.assert_allclose(chord((5, 0), (15, 0))[1], 2 * math.sqrt(2), atol=1e-12)
    np.testing.assert_allclose(chord((10, -5), (10, 5))[1], 2 * math.sqrt(2), atol=1e-12)
    np.testing.assert_allclose(chord((8, 1), (12, 1))[1], 2 * (math.sqrt(2) - 1), atol=1e-12)
    # the disc: through the centre 2 r; at offset 0.6 from the centre 2 sqrt(1 - 0.36) = 1.6
    np.testing.assert_allclose(chord((-5, 10), (5, 10))[2], 2.0, atol=1e-12)
    np.testing.assert_allclose(chord((-5, 10.6), (5, 10.6))[2], 1.6, atol=1e-12)
    np.testing.assert_allclose(chord((0, 10), (5, 10))[2], 1.0, atol=1e-12)   # from the centre out
    np.testing.assert_allclose(chord((-5, 11), (5, 11))[2], 0.0, atol=1e-12)  # tangent
    np.testing.assert_allclose(chord((-5, 12), (5, 12))[2], 0.0, atol=1e-12)  # misses


def test_chords_broadcast_over_all_pairs():
    a = np.array([[-1, 0.5], [1, -1], [5, 0.0]])
    b = np.array([[3, 0.5], [1, 2], [15, 0.0], [-5, 10]])
    full = SH.chords(a[:, None], b[None])
    assert full.shape == (3, 4, 3)
    for i in range(3):
        for j in range(4):
            np.testing.assert_array_equal(full[i, j], SH.chords(a[i], b[j]))


def test_transmission_is_exp_minus_mu_l_exactly():
    sh = Shielding(W, mu=[MU_CONCRETE, MU_STEEL, "steel"])
    a, b = np.array([-1.0, 0.5]), np.array([3.0, 0.5])                  # 2 m of the concrete box only
    assert sh.transmission(a, b) == math.exp(-MU_CONCRETE * 2.0)
    p, q = np.array([[5.0, 0.0]]), np.array([[15.0, 0.0], [5.0, -10.0]])  # 2 sqrt(2) m of steel; no obstacle
    np.testing.assert_allclose(sh.transmission_pairs(p, q), [[math.exp(-MU_STEEL * 2 * math.sqrt(2)), 1.0]],
                               rtol=1e-12)


def test_field_with_shielding_attenuates_and_default_is_unchanged():
    src = (PointSource((-1.0, 0.5), 1e9),)
    det = np.array([[3.0, 0.5], [-1.0, 5.0]])
    plain = RadiationField(src, background=0.0)
    shielded = RadiationField(src, background=0.0, shielding=Shielding(W, mu="concrete"))
    np.testing.assert_array_equal(RadiationField(src, background=0.0, shielding=None).rate(det), plain.rate(det))
    # only the first detector is behind the box: its rate drops by exp(-17.7 * 2)
    np.testing.assert_allclose(shielded.rate(det), plain.rate(det) * [math.exp(-2 * MU_CONCRETE), 1.0], rtol=1e-12)


def test_default_coefficients_are_the_nist_values():
    # mu/rho at 662 keV (NIST SRD 126, log-log between 0.6 and 0.8 MeV) times density
    assert MU_CONCRETE == pytest.approx(0.0771 * 2.30 * 100, rel=2e-3)
    assert MU_STEEL == pytest.approx(0.0733 * 7.85 * 100, rel=2e-3)
    assert attenuation_coefficient("Concrete") == MU_CONCRETE
    assert attenuation_coefficient("none") == 0.0


def test_per_obstacle_mapping_and_scenario_default():
    sh = Shielding(W, mu={"tilted": "steel"}, default="concrete")
    np.testing.assert_array_equal(sh.mu, [MU_CONCRETE, MU_STEEL, MU_CONCRETE])
    assert not Shielding(W, mu=0.0).active
    np.testing.assert_array_equal(Shielding(W, mu=0.0).transmission_pairs(np.zeros((2, 2)), np.ones((3, 2))), 1.0)


@pytest.mark.parametrize("kwargs, name", [
    ({"mu": -1.0}, "mu"),
    ({"mu": [1.0, -0.1, 1.0]}, r"mu\[1\]"),
    ({"mu": [1.0, 1.0]}, "mu"),
    ({"mu": float("nan")}, "mu"),
    ({"mu": "lead"}, "mu"),
    ({"mu": {"nope": 1.0}}, "mu"),
    ({"mu": {}, "default": -3.0}, "default"),
])
def test_bad_coefficients_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=f"^{name}"):
        Shielding(W, **kwargs)


def test_nan_segment_end_is_rejected():
    with pytest.raises(RadiationError, match="finite"):
        SH.chords(np.array([np.nan, 0.0]), np.array([1.0, 1.0]))
    with pytest.raises(RadiationError, match="finite"):
        SH.optical_depth_pairs(np.array([[0.0, np.inf]]), np.array([[1.0, 1.0]]))


coord = st.floats(-15, 15, allow_nan=False)
point = st.tuples(coord, coord)


@settings(max_examples=200, deadline=None)
@given(point, point, st.floats(0.0, 1.0))
def test_chord_properties(a, b, s):
    a, b = np.array(a), np.array(b)
    c = chord(a, b)
    length = float(np.linalg.norm(b - a))
    diag = np.array([math.sqrt(5.0), 2 * math.sqrt(2.0), 2.0])              # box diagonals, disc diameter
    assert np.all(c >= 0)
    assert np.all(c <= length + 1e-9)
    assert np.all(c <= diag + 1e-9)
    m = a + s * (b - a)                                                    # split the segment: chords add
    np.testing.assert_allclose(chord(a, m) + chord(m, b), c, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31))
def test_culled_pairs_equal_the_full_broadcast_on_paper_plant(seed):
    w = load_scenario("paper-plant").world
    sh = Shielding(w, mu={"leaking-tank": "steel"}, default="concrete")
    rng = np.random.default_rng(seed)
    det = rng.uniform(-1, 101, (7, 2))
    src = rng.uniform(-1, 101, (300, 2))
    np.testing.assert_allclose(sh.optical_depth_pairs(det, src), sh.optical_depth(src[None], det[:, None]),
                               rtol=1e-9, atol=1e-9)


def paper_plant_doc(shielding=None) -> dict:
    import yaml
    from importlib.resources import files
    doc = yaml.safe_load((files("formplan.scenario") / "builtin" / "paper-plant.yaml").read_text())
    if shielding is not None:
        doc["radiation"]["shielding"] = shielding
    return doc


def test_scenario_shielding_keys():
    from formplan.errors import ScenarioError
    from formplan.scenario import scenario_from_dict
    from formplan.sensing import field_from_spec
    plain = scenario_from_dict(paper_plant_doc())
    assert plain.radiation.shielding is None
    fld, _ = field_from_spec(plain.radiation, plain.world, plain.obstacle_names)
    assert fld.shielding is None                                     # the default: unchanged runs
    sc = scenario_from_dict(paper_plant_doc({"default": 20.0, "obstacles": {"leaking-tank": "steel"}}))
    fld, _ = field_from_spec(sc.radiation, sc.world, sc.obstacle_names)
    mu = dict(zip(sc.obstacle_names, fld.shielding.mu))
    assert mu["leaking-tank"] == MU_STEEL and mu["wall-west"] == 20.0
    # the leaking tank (0.5 m steel drum, source at its centre) seen from 5 m away: 0.5 m of steel
    p = np.array([[90.0, 95.0]])
    np.testing.assert_allclose(fld.rate(p) - fld.background,
                               (field_from_spec(plain.radiation, plain.world)[0].rate(p) - fld.background)
                               * math.exp(-0.5 * MU_STEEL), rtol=1e-5)   # rounding of the background (0.5)
    with pytest.raises(ScenarioError) as exc:
        bad = scenario_from_dict(paper_plant_doc({"obstacles": {"no-such-tank": "steel"}}))
        field_from_spec(bad.radiation, bad.world, bad.obstacle_names)
    assert exc.value.path == "radiation.shielding.obstacles" and "no-such-tank" in str(exc.value)
    for value in (-1.0, "lead", True, float("nan")):
        with pytest.raises(ScenarioError) as exc:
            scenario_from_dict(paper_plant_doc({"default": value}))
        assert "radiation.shielding.default" in exc.value.path


def test_check_says_the_live_estimate_ignores_shielding(tmp_path, capsys):
    import yaml

    from formplan.cli import main
    from formplan.sensing import SHIELDING_NOTE
    path = tmp_path / "shielded.yaml"
    path.write_text(yaml.safe_dump(paper_plant_doc({"default": "concrete", "obstacles": {"leaking-tank": "steel"}})))
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert f"shielding  default concrete, 1 obstacle(s) named; {SHIELDING_NOTE}" in out
    assert main(["check", "paper-plant"]) == 0
    assert "shielding" not in capsys.readouterr().out  # no key, no note


near = st.floats(-3.0, 13.0, allow_nan=False)
VERTICES = [tuple(v) for o in (BOX, TILTED) for v in np.asarray(o.vertices, float)] + [(0.0, 9.0), (1.0, 10.0)]


@settings(max_examples=150, deadline=None)
@given(st.lists(st.one_of(st.tuples(near, near), st.sampled_from(VERTICES)), min_size=1, max_size=6),
       st.lists(st.one_of(st.tuples(near, near), st.sampled_from(VERTICES)), min_size=1, max_size=40))
def test_wedge_culled_pairs_equal_the_broadcast_near_inside_and_on_obstacles(det, src):
    # detectors and sources anywhere around the three obstacles, inside them and on their corners and
    # the disc's rim: the wedge and distance culling never drops a chord
    det, src = np.array(det, float), np.array(src, float)
    np.testing.assert_allclose(SH.optical_depth_pairs(det, src), SH.optical_depth(src[None], det[:, None]),
                               rtol=1e-9, atol=1e-9)


def test_wedges_by_hand():
    from formplan.sensing import _kernels
    # seen from (-1, 0.5) the box [0, 2] x [0, 1] lies between the rays to (0, 0) and (0, 1), 1 m away;
    # the disc of radius 1 at (0, 10) seen from the origin: tangent rays at +-asin(1/10), 9 m away
    p = np.array([[-1.0, 0.5], [0.0, 0.0], [1.0, 0.5]])
    n, c, m, box, verts, mu_poly, circ, mu_circ = SH.pair_terms()
    w = _kernels.wedges(p, verts, _kernels.edge_values(p, n, c), m, circ)
    np.testing.assert_allclose(w[0, 0, :4], [1 / math.sqrt(1.25), -0.5 / math.sqrt(1.25),
                                             1 / math.sqrt(1.25), 0.5 / math.sqrt(1.25)], atol=1e-12)
    assert w[0, 0, 4] == pytest.approx(1.0)
    a = math.asin(0.1)
    np.testing.assert_allclose(w[1, 2, :4], [math.sin(a), math.cos(a), -math.sin(a), math.cos(a)], atol=1e-12)
    assert w[1, 2, 4] == pytest.approx(81.0)
    assert w[2, 0, 4] == -1.0 and w[1, 0, 4] == -1.0         # inside the box, and on its corner: always tested
