"""Search missions: the scenario keys, the region and its geodesic distances, the information proxy,
the lawnmower's lanes, the surround pose, and a whole search of each strategy on a small hall."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from formplan.cli import main
from formplan.errors import ScenarioError, SearchError
from formplan.planning import centre_map
from formplan.scenario import SearchSpec, load_scenario, scenario_from_dict
from formplan.search import (SearchArea, information_gain, lawnmower_waypoints, points_in_polygon, run_search,
                             surround_pose)
from formplan.sensing import PosteriorSettings, RadiationField, SourcePosterior

DATA = Path(__file__).parent / "data"
HALL = DATA / "search-open.yaml"


def hall_doc() -> dict:
    return yaml.safe_load(HALL.read_text())


def with_(doc: dict, section: str, key: str, value) -> dict:
    out = json.loads(json.dumps(doc))
    if value is None:
        out[section].pop(key, None)
    else:
        out.setdefault(section, {})[key] = value
    return out


# ----------------------------------------------------------------------------------------- scenario keys
@pytest.mark.parametrize(("section", "key", "value", "path", "words"), [
    ("mission", "goal", {"position": [30, 20]}, "mission.goal", "has no goal"),
    ("search", "region", [[0, 0], [50, 0], [0, 20]], "search.region[1]", "outside the map"),
    ("search", "region", [[1, 1], [2, 2], [3, 3]], "search.region", "no area"),
    ("search", "strength_bounds", [1e10, 1e9], "search.strength_bounds", "low < high"),
    ("search", "stop_radius", 0, "search.stop_radius", "greater than or equal"),
    ("search", "strategy", "spiral", "search.strategy", "information"),
    ("faults", "robot_loss", [{"robot": 1, "time": 3}], "faults.robot_loss", "does not model robot losses"),
])
def test_bad_search_keys_name_the_key(section, key, value, path, words):
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(with_(hall_doc(), section, key, value))
    assert err.value.path == path
    assert words in str(err.value)


def test_a_formation_mission_still_needs_its_goal():
    doc = with_(hall_doc(), "mission", "mode", "formation")
    with pytest.raises(ScenarioError, match="required key is missing") as err:
        scenario_from_dict(doc)
    assert err.value.path == "mission.goal"


def test_search_settings_built_in_code_raise_the_search_error():
    with pytest.raises(SearchError, match=r"search\.particles"):
        SearchSpec(particles=3)


def test_planning_a_search_scenario_is_one_line_and_exit_2(capsys):
    assert main(["plan", str(HALL)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "mission.goal" in err[0] and "no goal" in err[0]


def test_check_summarises_a_search(capsys):
    assert main(["check", "search-plant"]) == 0
    out = capsys.readouterr().out
    assert "mode search" in out and "search     information over the whole map" in out
    assert "posterior models it" in out


# ----------------------------------------------------------------------------------------- geometry
def test_points_in_a_square_and_a_triangle():
    square = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], float)
    pts = np.array([[1, 1], [3, 1], [-0.1, 1], [1.9, 1.9], [1, 2.1]])
    assert points_in_polygon(pts, square).tolist() == [True, False, False, True, False]
    assert points_in_polygon(pts, square[::-1]).tolist() == [True, False, False, True, False]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-10, 10), st.floats(-10, 10)), min_size=3, max_size=3),
       st.tuples(st.floats(-12, 12), st.floats(-12, 12)))
def test_points_in_a_triangle_agree_with_the_cross_products(tri, q):
    t = np.array(tri, float)
    area = (t[1, 0] - t[0, 0]) * (t[2, 1] - t[0, 1]) - (t[2, 0] - t[0, 0]) * (t[1, 1] - t[0, 1])
    if abs(area) < 1e-3:
        return
    c = [(b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0])
         for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))]
    if min(abs(v) for v in c) < 1e-6:
        return   # on an edge: either answer
    inside = all(v > 0 for v in c) or all(v < 0 for v in c)
    assert bool(points_in_polygon(np.array([q]), t)[0]) == inside


@pytest.fixture(scope="module")
def hall():
    return load_scenario(HALL)


@pytest.fixture(scope="module")
def hall_map(hall):
    from formplan.search.run import _leg_scenario

    return centre_map(_leg_scenario(hall, hall.pose("start"), hall.pose("start")))


def test_geodesic_distances_on_open_floor_are_octile(hall_map):
    """Between two centres with nothing in the way the graph's distance is the 8-neighbour (octile) one."""
    area = SearchArea(hall_map, np.array([[2, 18], [14, 18], [14, 28], [2, 28]], float), spacing=1.0)
    a = area.centres[int(area.nearest([[4, 20]])[0])]
    d = area.distances_from(a)
    dx, dy = np.abs(area.centres - a).T / area.spacing
    octile = area.spacing * (np.maximum(dx, dy) - np.minimum(dx, dy) + math.sqrt(2) * np.minimum(dx, dy))
    np.testing.assert_allclose(d, octile, atol=1e-9)


def test_geodesic_distances_go_round_the_block(hall_map):
    area = SearchArea(hall_map, None, spacing=1.0)
    south, north = np.array([20.0, 5.0]), np.array([20.0, 19.0])
    d = area.distances_from(south)[int(area.nearest(north[None])[0])]
    assert d > 14.0 + 1.0   # the straight line crosses the block: the way round is longer
    assert np.all(area.contains(area.centres))


def test_a_region_where_the_formation_cannot_stand_is_refused(hall_map):
    with pytest.raises(SearchError, match="search.region"):
        SearchArea(hall_map, np.array([[18, 11], [22, 11], [22, 13], [18, 13]], float))


def test_lawnmower_lanes_are_spaced_and_alternate(hall_map):
    area = SearchArea(hall_map, np.array([[4, 4], [36, 4], [36, 26], [4, 26]], float), spacing=1.0)
    w = lawnmower_waypoints(area, 10.0, np.array([5.0, 5.0]))
    ys = w[::2, 1]
    np.testing.assert_allclose(np.diff(ys), 10.0, atol=area.spacing)
    np.testing.assert_allclose(w[0::2, 1], w[1::2, 1])          # each lane is horizontal
    east = w[1::2, 0] > w[0::2, 0]
    assert east[0] and np.all(east[1:] != east[:-1])            # boustrophedon, starting west (near the start)


# ----------------------------------------------------------------------------------------- information
def test_information_is_zero_where_every_particle_predicts_the_same():
    post = SourcePosterior(RadiationField(()), PosteriorSettings(np.array([[0, 10], [0, 10]], float), seed=0))
    same = np.tile([5.0, 5.0, math.log(1e9), 0.5], (50, 1))
    robots = np.array([[[1.0, 1.0], [2.0, 2.0]], [[8.0, 8.0], [9.0, 1.0]]])
    np.testing.assert_allclose(information_gain(post, robots, 10.0, same), 0.0, atol=1e-20)   # zero to rounding


def test_information_of_two_particles_is_the_gaussian_channel_formula():
    field = RadiationField(())
    post = SourcePosterior(field, PosteriorSettings(np.array([[0, 10], [0, 10]], float), seed=0))
    two = np.array([[2.0, 5.0, math.log(1e8), 0.5], [8.0, 5.0, math.log(1e8), 0.5]])
    robots = np.array([[[3.0, 5.0], [5.0, 9.0]]])
    t = 10.0
    lam = np.array([[1e8 * field.geometry(np.linalg.norm(p - q[:2])) * t + 0.5 * t for q in two] for p in robots[0]])
    want = sum(0.5 * math.log1p(((a - b) / 2) ** 2 / ((a + b) / 2)) for a, b in lam)
    assert information_gain(post, robots, t, two)[0] == pytest.approx(want, rel=1e-12)
    near_one = np.array([[[2.5, 5.0], [2.5, 5.5]]])   # next to one particle: tells them apart better
    assert information_gain(post, near_one, t, two)[0] > information_gain(post, np.array([[[5.0, 5.0]] * 2]), t,
                                                                            two)[0]


def test_the_jitter_floor_moves_a_collapsed_cloud():
    floor = (0.05, 0.05, 0.02, 0.01)
    post = SourcePosterior(RadiationField(()), PosteriorSettings(np.array([[0, 10], [0, 10]], float), n_particles=4000,
                                                                 seed=1, min_jitter=floor))
    post.particles[:] = [5.0, 5.0, math.log(1e9), 1.0]
    post.resample()
    np.testing.assert_allclose(post.particles.std(axis=0), floor, rtol=0.06)
    with pytest.raises(ValueError, match="min_jitter"):
        PosteriorSettings(np.array([[0, 1], [0, 1]], float), min_jitter=(0.1, -1, 0, 0))


def test_the_surround_pose_keeps_every_robot_at_the_standoff(hall):
    est = np.array([30.0, 22.0])
    q = surround_pose(hall.checker, est, hall.pose("start"), np.array([1.0, 0.7, 0.5]), 2.0, (-math.pi, math.pi))
    assert q is not None and hall.checker.is_valid(q)
    assert np.min(np.linalg.norm(hall.checker.positions(q) - est, axis=1)) >= 2.0
    assert np.linalg.norm(q[:2] - est) <= 1e-9   # the formation fits round it: centred on it
    inside = np.array([31.0, 8.0])                 # in the drum: the formation cannot centre there
    q = surround_pose(hall.checker, inside, hall.pose("start"), np.array([1.0, 0.7, 0.5]), 2.0, (-math.pi, math.pi))
    assert q is not None and hall.checker.is_valid(q)
    assert np.min(np.linalg.norm(hall.checker.positions(q) - inside, axis=1)) >= 2.0


def test_the_corridor_planner_drives_round_a_costly_place(hall, hall_map):
    """An extra centre cost (a search's predicted dose) bends the centre's path round a disc where it is high."""
    from formplan.planning import plan
    from formplan.search.run import _leg_scenario

    start, goal = np.array([5.0, 22.0, 0.0, 1.0]), np.array([35.0, 22.0, 0.0, 1.0])
    leg = _leg_scenario(hall, start, goal)

    def hot(points):
        return 50.0 * (np.linalg.norm(np.atleast_2d(points) - [20.0, 22.0], axis=1) < 4.0)

    plain = plan(leg, stop_at_first=True, centre=hall_map, seed=1, centre_planner="grid")
    bent = plan(leg, stop_at_first=True, centre=hall_map, seed=1, centre_planner="grid", extra_cost=hot)
    assert plain.solved and bent.solved

    def closest(path):
        pts = np.concatenate([np.linspace(a[:2], b[:2], 50) for a, b in zip(path[:-1], path[1:])])
        return float(np.min(np.linalg.norm(pts - [20.0, 22.0], axis=1)))
    assert closest(plain.path) < 1.0 and closest(bent.path) >= 3.5


# ----------------------------------------------------------------------------------------- whole searches
@pytest.mark.slow
@pytest.mark.parametrize("strategy", ["information", "lawnmower"])
def test_a_search_locates_the_source_in_the_hall(hall, strategy):
    r = run_search(hall, strategy=strategy)
    e = r.estimate
    assert r.failure is None and r.localised
    assert e["error_m"] <= 1.0 and e["inside_region"]
    ended = np.searchsorted(r.t, r.time_to_localise) - 1   # the reading that ended then
    assert r.radius[ended] <= hall.search.stop_radius
    assert np.all(r.dose[-1] <= hall.search.dose_budget)
    assert r.min_clearance > 0
    assert r.legs[-1].purpose == "surround"
    p = hall.checker.positions(r.legs[-1].target)
    assert np.min(np.linalg.norm(p - r.sources[0], axis=1)) >= hall.search.standoff - 1.0   # round the estimate
    assert np.all(np.diff(r.t) > 0) and np.all(np.diff(r.dose, axis=0) >= 0)


@pytest.mark.slow
def test_a_tight_dose_budget_stops_the_search_before_any_robot_exceeds_it(hall):
    doc = with_(hall_doc(), "search", "dose_budget", 0.02)
    r = run_search(scenario_from_dict(doc))
    assert r.failure is not None and "dose budget" in r.failure
    assert np.all(r.dose <= 0.02)   # (no reading at all when every target is predicted too costly)


@pytest.mark.slow
def test_formplan_run_searches_and_writes_its_report(tmp_path, capsys):
    doc = with_(hall_doc(), "search", "time_budget", 400)
    path = tmp_path / "hall.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "run"
    assert main(["run", str(path), "--out", str(out), "--no-animation", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "source located at" in text
    s = json.loads((out / "summary.json").read_text())
    assert s["mode"] == "search" and s["localised"] and s["within_dose_budget"]
    assert s["estimate"]["error_m"] <= 1.0
    assert len(s["dose_per_robot_uSv"]) == 7
    for name in ("search_posterior.png", "search_track.png", "search_uncertainty.png", "search_dose.png"):
        assert (out / name).stat().st_size > 1000
