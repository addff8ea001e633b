"""The corridor planner: the affine-fit QP against hand-computed answers, the centre map against the
footprint checker, reachability on a walled-off map, the two-rooms plan verified contact-free, and the
CLI's answers to unreachable goals and impossible starts."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from formplan.cli import main
from formplan.geometry import FootprintChecker
from formplan.planning import centre_map, fine_samples, plan, unreachable_reason
from formplan.planning.cspace import Footprint
from formplan.planning.regions import ConvexObstacles, Region, box_halfplanes, fit_formation, segment_region
from formplan.scenario import load_scenario, scenario_from_dict

TWO_ROOMS = Path(__file__).parent / "data" / "two-rooms.yaml"
# a square-ish shape: closest pair (2, 0)-(0, 2) at 2 sqrt 2 m, so spacing 1.1 m allows scale 0.389
SHAPE = np.array([[-2.0, 0.0], [2.0, 0.0], [0.0, 2.0], [0.0, -2.0]])


def box(x0, x1, y0, y1) -> Region:
    n, h = box_halfplanes(np.array([x0, y0]), np.array([x1, y1]))
    return Region(n, h, np.full(4, -1))


def fit(region, **kw):
    args = dict(r=SHAPE, radius=0.5, heading=0.0, centre=np.array([5.0, 2.0]), scale_range=(0.4, 1.2),
                nominal=1.0, target_margin=0.3, min_separation=1.1)
    args.update(kw)
    return fit_formation(region, **args)


# ------------------------------------------------------------------------------------------ the QP
def test_fit_shrinks_to_keep_the_clearance_in_a_4m_corridor():
    # y extent 2 * 2 s + 2 * radius + 2 * margin = 4 at margin 0.3: s = (4 - 1 - 0.6) / 4 = 0.6
    f = fit(box(0, 10, 0, 4))
    assert f.ok
    np.testing.assert_allclose(f.scale, [0.6, 0.6], atol=1e-6)
    np.testing.assert_allclose(f.margin, 0.3, atol=1e-6)
    np.testing.assert_allclose(f.position, [5.0, 2.0], atol=1e-4)


def test_fit_keeps_the_nominal_scale_where_the_region_allows():
    f = fit(box(-5, 15, -8, 12))
    np.testing.assert_allclose(f.scale, [1.0, 1.0], atol=1e-6)
    # the margin reported is the robots' real distance to the boundary: 8 - 0.5 on every side
    np.testing.assert_allclose(f.margin, 7.5, atol=1e-4)


def test_fit_centres_in_a_door_narrower_than_the_clearance():
    # 3 m wide: at the smallest scale 0.4 the margin is (3 - 1.6 - 1) / 2 = 0.2 < 0.3, centred at y = 1.5
    f = fit(box(0, 10, 0, 3), centre=np.array([5.0, 1.0]))
    np.testing.assert_allclose(f.scale, [0.4, 0.4], atol=1e-6)
    np.testing.assert_allclose(f.margin, 0.2, atol=1e-6)
    np.testing.assert_allclose(f.position[1], 1.5, atol=1e-6)


def test_fit_anisotropic_compresses_across_the_corridor_only():
    # s_y = 0.4 gives margin 0.2 (as above); s_x minimises (s_x - 1)^2 + (s_x - 0.4)^2: s_x = 0.7
    f = fit(box(0, 10, 0, 3), centre=np.array([5.0, 1.5]), anisotropic=True)
    np.testing.assert_allclose(f.scale, [0.7, 0.4], atol=1e-5)
    np.testing.assert_allclose(f.margin, 0.2, atol=1e-6)


def test_fit_respects_the_heading():
    # turned by 90 degrees in a corridor 4 m wide along y: the same 0.6 as along x
    f = fit(box(0, 4, 0, 10), heading=math.pi / 2, centre=np.array([2.0, 5.0]))
    np.testing.assert_allclose(f.scale, [0.6, 0.6], atol=1e-6)
    np.testing.assert_allclose(f.position, [2.0, 5.0], atol=1e-4)


def test_segment_region_through_a_door_is_the_door_strip():
    sc = load_scenario(TWO_ROOMS)
    reg = segment_region(ConvexObstacles(sc.world), np.array([18.0, 10.0]), np.array([22.0, 10.0]), 5.0, sc.bounds)
    # the walls' faces at y = 8.8 and y = 11.2 bound it
    walls = reg.obstacles >= 0
    np.testing.assert_allclose(sorted(reg.depth(np.array([[20.0, 10.0]]))), [1.2], atol=1e-9)
    assert {sc.obstacle_names[i] for i in reg.obstacles[walls]} == {"wall-south", "wall-north"}
    # the region is free: points inside it are outside every obstacle
    rng = np.random.default_rng(0)
    p = rng.uniform([13, 0], [27, 20], size=(4000, 2))
    inside = p[reg.contains(p)]
    assert len(inside) > 100
    assert np.all(sc.world.signed_distance(inside) >= -1e-9)


# ------------------------------------------------------------------------------------------ the centre map
def test_centre_map_clearance_matches_the_footprint_checker():
    sc = load_scenario(TWO_ROOMS)
    cm = centre_map(sc)
    f = sc.formation
    exact = FootprintChecker(sc.world, f, margin=0.0, backend="fcl")
    rng = np.random.default_rng(3)
    rows, cols = rng.integers(0, cm.ny, 300), rng.integers(0, cm.nx, 300)
    for i, j in zip(rows, cols):
        c = float(cm.clearance[i, j])
        if abs(c) >= cm.cap - 1e-6:
            continue
        fp: Footprint = cm.footprints[int(cm.footprint[i, j])]
        pose = fp.pose(cm.cell_centre([i], [j])[0], anisotropic=False)
        # the map's clearance is the best footprint's exact clearance (obstacles and the map's edge) up to
        # the bilinear interpolation's error (below a cell)
        p = exact.positions(pose)
        (x0, x1), (y0, y1) = sc.bounds
        edge = float(np.min(np.minimum(np.minimum(p[:, 0] - x0, x1 - p[:, 0]), np.minimum(p[:, 1] - y0, y1 - p[:, 1]))))
        truth = min(exact.clearance(pose), edge - f.robot_radius)
        assert abs(truth - c) <= 0.75 * cm.h
        if c > cm.h:
            assert exact.is_valid(pose)          # FCL agrees: the formation stands there
        if c < -cm.h:                              # no footprint of the map fits (FCL)
            for g in cm.footprints[:36]:
                assert not exact.is_valid(g.pose(cm.cell_centre([i], [j])[0], anisotropic=False))


def walled_off() -> dict:
    doc = yaml.safe_load(TWO_ROOMS.read_text())
    doc = copy.deepcopy(doc)
    doc["map"]["obstacles"].append({"type": "box", "name": "door-leaf", "center": [20, 10], "size": [1, 2.4]})
    return doc


@pytest.mark.slow
def test_reachability_on_a_walled_off_map():
    sc = scenario_from_dict(walled_off())
    cm = centre_map(sc)
    r = cm.reachability(sc.pose("start")[:2], sc.pose("goal")[:2])
    assert not r.reachable and r.start_component and r.goal_component
    assert r.start_component != r.goal_component
    # the goal's component is the east room: it starts past the wall (x > 20.5) and spans the room
    assert r.goal_extent[0, 0] > 20.5 and r.goal_extent[0, 1] < 40 and r.goal_extent[1, 1] < 20
    names = {sc.obstacle_names[i] for i in r.boundary_obstacles if i >= 0}
    assert {"wall-south", "wall-north", "door-leaf"} & names
    msg = unreachable_reason(sc, cm)
    assert "unreachable" in msg and "\n" not in msg and "x [2" in msg
    assert unreachable_reason(load_scenario(TWO_ROOMS)) is None


# ------------------------------------------------------------------------------------------ planning
@pytest.mark.slow
def test_two_rooms_corridor_plan_is_contact_free():
    sc = load_scenario(TWO_ROOMS)
    res = plan(sc, "corridor", seed=7)
    assert res.solved and res.verified and res.planner == "corridor"
    np.testing.assert_allclose(res.path[0], sc.pose("start"))
    np.testing.assert_allclose(res.path[-1], sc.pose("goal"))
    # every fine sample, checked with FCL one by one (robots 1 cm apart at most)
    checker = FootprintChecker(sc.world, sc.formation, margin=sc.mission.robot_margin, backend="fcl")
    samples = fine_samples(res.path, checker.reach, 0.01)
    assert all(checker.is_valid(q) for q in samples)
    assert res.min_clearance > 0
    # the door is narrower than mission.clearance allows: the plan names it and the clearance there
    (door,) = [p for p in res.narrow if 17.5 <= p.position[0] <= 22.5]
    assert set(door.obstacles[:2]) == {"wall-south", "wall-north"}
    assert 0 < door.clearance < 0.3
    # centred in the door: at scale 0.4 the rows are 0.8 m off the centre line, 0.1 m from the walls' faces,
    # the most possible (a little more at the wall's ends)
    assert abs(door.position[1] - 10.0) < 0.02 and 0.09 <= door.clearance <= 0.11
    assert res.min_clearance >= 0.09


# ------------------------------------------------------------------------------------------ the CLI
def write(tmp_path: Path, doc: dict, name: str) -> Path:
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def narrow_door() -> dict:
    doc = yaml.safe_load(TWO_ROOMS.read_text())
    for o in doc["map"]["obstacles"]:
        if o["name"] in ("wall-south", "wall-north"):      # the door becomes 2.0 m: narrower than 2.2 m
            o["size"] = [1, 9.0]
            o["center"] = [20, 4.5 if o["name"] == "wall-south" else 15.5]
    return doc


@pytest.mark.parametrize("command", ["check", pytest.param("plan", marks=pytest.mark.slow)])
def test_door_narrower_than_the_smallest_footprint_exits_1_with_one_line(tmp_path, capsys, command):
    p = write(tmp_path, narrow_door(), "narrow")
    argv = [command, str(p)] + (["--out", str(tmp_path / "o")] if command == "plan" else [])
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unreachable" in err and "wall-" in err


def test_start_where_the_formation_cannot_stand_exits_2(tmp_path, capsys):
    doc = yaml.safe_load(TWO_ROOMS.read_text())
    doc["mission"]["start"]["position"] = [20.0, 6.0]              # inside the south wall
    p = write(tmp_path, doc, "bad-start")
    assert main(["check", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "mission.start" in err


def test_unknown_corridor_option_names_it():
    sc = load_scenario(TWO_ROOMS)
    with pytest.raises(TypeError, match="bogus"):
        plan(sc, "corridor", bogus=1)


@pytest.mark.slow
def test_the_corridor_planner_reuses_a_centre_map_built_with_its_settings(monkeypatch):
    import formplan.planning.corridor as corridor

    sc = load_scenario(TWO_ROOMS)
    given = centre_map(sc)
    assert given.request == (math.radians(10.0), None, None)
    built = []
    monkeypatch.setattr(corridor, "centre_map", lambda *a, **k: built.append(a[1:]) or centre_map(*a, **k))
    res = plan(sc, "corridor", seed=7, centre=given)
    assert res.solved and built == []  # the given map fits the default settings: not built again
    plan(sc, "corridor", seed=7, centre=given, resolution=2 * given.h, time_limit=2.0)
    assert built == [(math.radians(10.0), 2 * given.h)]  # another resolution: its own map


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_paper_plant_corridor_path_keeps_the_mission_clearance(seed):
    """The passage allows 0.41 m at scale 0.4, so every robot keeps mission.clearance (0.3 m) along the
    whole raw path, the gap's entry included: there a straight interpolation of the shrinking used to cut
    to 0.26 m (seed 3) before the motion was split at a re-fitted midpoint."""
    sc = load_scenario("paper-plant")
    res = plan(sc, time_limit=10, seed=seed, stop_at_first=True)
    assert res.solved and res.planner == "corridor"
    samples = fine_samples(res.path, float(np.max(np.linalg.norm(sc.formation.r_centered, axis=1))), res.check_step)
    assert float(np.min(sc.checker.clearance_batch(samples))) >= sc.mission.clearance - 1e-6
    assert res.min_clearance >= sc.mission.clearance - 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["yaml", "raster"])
def test_a_seeded_corridor_plan_does_not_depend_on_the_machines_speed(monkeypatch, tmp_path, kind):
    """The centre tree's budget is counted in iterations: on a generated plant whose tree finds its
    path, slowing every cost query down (as a loaded machine does) until the tree takes longer than the
    old 0.5 s budget allowed plans the same tree, iteration for iteration, and the same path."""
    import sys
    import time

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks.plants import generate_plant, suite_entries
    from formplan.planning import corridor

    sc = load_scenario(generate_plant(*suite_entries()[9]).write(tmp_path)[kind])
    trees = []
    real_centre = corridor.plan_centre

    def timed_centre(*a, **k):
        t0 = time.perf_counter()
        out = real_centre(*a, **k)
        trees.append((out.method, out.iterations, time.perf_counter() - t0))
        return out

    monkeypatch.setattr(corridor, "plan_centre", timed_centre)
    fast = plan(sc, seed=0, stop_at_first=True)
    real = corridor.CentreCost.segment

    def slow(self, a, b):
        time.sleep(5e-4)
        return real(self, a, b)

    monkeypatch.setattr(corridor.CentreCost, "segment", slow)
    slowed = plan(sc, seed=0, stop_at_first=True)
    (m_fast, it_fast, _), (m_slow, it_slow, t_slow) = trees
    assert m_fast == m_slow == "apfrrtstar" and it_fast == it_slow
    assert t_slow > 0.5   # a 0.5 s budget would have stopped this tree before its path
    assert fast.solved and slowed.solved
    np.testing.assert_array_equal(fast.path, slowed.path)
