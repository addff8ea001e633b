"""``formplan run`` end to end on a small scenario this test writes, and its failure modes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from formplan.cli import main

MINI = (Path(__file__).parent / "data" / "mini.yaml").read_text()  # a 34 m x 34 m mission around a tank

KEYS = {
    "scenario", "seed", "plan", "stress", "simulation", "radiation", "timings_s",
}
PLAN = {"planner", "status", "time_to_first_solution_s", "iterations", "path_length_m", "smoothed_length_m",
        "min_clearance_m"}
SIM = {"duration_s", "steps", "reached_goal", "convergence_time_s", "tracking_error_max_after_convergence_m",
       "tracking_error_rms_m", "min_robot_obstacle_clearance_m", "min_robot_robot_distance_m", "max_robot_speed_mps",
       "speed_limit_mps", "mpc_fallbacks"}
TIMINGS = {"plan", "smooth", "stress", "simulate", "report", "total"}


@pytest.fixture()
def mini(tmp_path: Path) -> Path:
    p = tmp_path / "mini.yaml"
    p.write_text(MINI)
    return p


@pytest.mark.slow
def test_run_small_mission_end_to_end(mini: Path, tmp_path: Path, capsys):
    out = tmp_path / "run"
    code = main(["run", str(mini), "--out", str(out), "--seed", "3", "--no-animation", "--compare-speed-limits"])
    assert code == 0, capsys.readouterr().err
    doc = json.loads((out / "summary.json").read_text())
    assert KEYS <= set(doc) and set(doc) - KEYS <= {"failure", "extras", "speed_limit_comparison"}
    assert set(doc["plan"]) == PLAN and set(doc["simulation"]) == SIM and set(doc["timings_s"]) == TIMINGS
    assert set(doc["stress"]) == {"margin", "checks"} and all(doc["stress"]["checks"].values())
    assert set(doc["radiation"]) == {"peak_dose_rate", "source_estimate"}
    assert doc["extras"]["simulation"]["collision_free"]
    assert set(doc["radiation"]["source_estimate"]) == {"x", "y", "strength", "error_m"}
    assert doc["scenario"] == "mini" and doc["seed"] == 3
    sim = doc["simulation"]
    assert sim["reached_goal"] and sim["min_robot_obstacle_clearance_m"] > 0
    assert sim["min_robot_robot_distance_m"] > 0.6
    assert doc["radiation"]["source_estimate"]["error_m"] < 1.0
    cmp_ = doc["speed_limit_comparison"]
    assert (cmp_["speed_limited"]["tracking_error_max_in_motion_m"]
            <= cmp_["baseline_no_speed_limits"]["tracking_error_max_in_motion_m"])
    for f in ("path.png", "trajectory.png", "tracking_error.png", "velocity_x.png", "velocity_y.png", "dose.png",
              "source_estimate.png", "speed_limit_comparison.png"):
        assert (out / f).stat().st_size > 1000, f
    assert not (out / "animation.gif").exists()
    # never overwrite a run without being asked: exit 2, one line
    assert main(["run", str(mini), "--out", str(out), "--no-animation"]) == 2
    assert "already holds" in capsys.readouterr().err


@pytest.mark.slow
def test_animation_is_written(mini: Path, tmp_path: Path):
    import numpy as np

    from formplan.mission import run_mission
    from formplan.report import write_animation
    from formplan.scenario import load_scenario

    sc = load_scenario(mini)
    path = np.array([[6.0, 6.0, 0.0, 1.0], [12.0, 6.0, 0.0, 1.0]])
    m = run_mission(sc, path=path)
    files = write_animation(m.simulation, tmp_path, frames=6)
    gif = tmp_path / "animation.gif"
    assert gif in files and gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")


@pytest.mark.slow
def test_figures_without_any_source(tmp_path: Path):
    import numpy as np

    from formplan.mission import run_mission
    from formplan.report import write_animation, write_figures
    from formplan.scenario import load_scenario

    p = tmp_path / "dark.yaml"
    p.write_text(MINI.split("radiation:")[0] + "radiation: {background: 0.0}\n")
    m = run_mission(load_scenario(p), path=np.array([[6.0, 6.0, 0.0, 1.0], [10.0, 6.0, 0.0, 1.0]]))
    assert m.simulation.final_estimate is None and m.simulation.metrics.peak_dose_rate == 0.0
    files = write_figures(m, tmp_path) + write_animation(m.simulation, tmp_path, frames=3)
    assert all(f.stat().st_size > 1000 for f in files)


@pytest.mark.slow
def test_unreachable_goal_exits_1_with_partial_outputs(tmp_path: Path, capsys):
    walled = MINI.replace("    - {type: circle, name: tank, center: [27, 27], radius: 0.5}",
                          "    - {type: circle, name: tank, center: [27, 27], radius: 0.5}\n"
                          "    - {type: box, name: moat, center: [22, 26], size: [1, 16]}\n"
                          "    - {type: box, name: moat2, center: [28, 19], size: [14, 1]}")
    walled = walled.replace("time_limit: 3", "time_limit: 1")
    p = tmp_path / "walled.yaml"
    p.write_text(walled)
    out = tmp_path / "run"
    assert main(["run", str(p), "--out", str(out), "--no-animation"]) == 1
    assert "no path found" in capsys.readouterr().err
    doc = json.loads((out / "summary.json").read_text())
    assert doc["failure"].startswith("no path found") and doc["simulation"] is None


def test_bad_input_exits_2(tmp_path: Path, capsys):
    assert main(["run", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "o")]) == 2
    buried = MINI.replace("sources: [{position: [27, 27]", "sources: [{position: [17, 13]")
    p = tmp_path / "buried.yaml"
    p.write_text(buried)
    assert main(["run", str(p), "--out", str(tmp_path / "o2"), "--no-animation"]) == 2
    assert "inside obstacle 'block'" in capsys.readouterr().err


@pytest.mark.slow
def test_paper_plant_full_run(tmp_path: Path):
    out = tmp_path / "pp"
    # the planner stops at its first path (~7 s alone); the generous limit keeps a loaded machine from failing it
    code = main(["run", "paper-plant", "--out", str(out), "--no-animation", "--plan-time", "60"])
    doc = json.loads((out / "summary.json").read_text())
    assert code == 0, doc.get("failure")
    sim, extra = doc["simulation"], doc["extras"]["simulation"]
    assert sim["reached_goal"] and extra["collision_free"]
    assert extra["tracking_error_max_in_motion_m"] <= 0.3
    assert doc["radiation"]["source_estimate"]["error_m"] < 1.0


@pytest.mark.slow
def test_paper_plant_speed_limits_against_the_paper_baseline():
    """The closed-loop targets on paper-plant, and the paper's baseline (no turn/scale limits) beside them."""
    from formplan.mission import run_mission
    from formplan.planning import SmoothingSettings
    from formplan.report import comparison
    from formplan.scenario import load_scenario

    m = run_mission(load_scenario("paper-plant"), compare_speed_limits=True, plan_kwargs={"time_limit": 60.0})
    assert m.failure is None, m.failure
    s = m.simulation.metrics
    assert s.reached_goal and s.collision_free and s.mpc_fallbacks == 0
    # no robot exceeds the top speed, at any step of either run (the shell rolls within a step)
    for run in (m.simulation, m.baseline):
        assert np.linalg.norm(run.velocities, axis=-1).max() <= run.settings.v_max + 1e-9
    # the driven path: the corridor planner's (shortcut on its centre path), smoothed, heading and scale
    # rates within the control section's limits; a sampling planner's path is shortcut after it
    assert m.plan.planner == "corridor" and m.plan.solved
    assert m.plan.raw_path is None or m.plan.length <= m.plan.raw_length
    assert m.smoothing["length_m"] <= 1.15 * 130.2  # the bound: bench_corridor's centre lower bound 130.2 m
    assert m.smoothing["method"] == "bezier" and m.smoothing["length_m"] <= m.plan.length + 1e-9
    st = SmoothingSettings.for_control(m.scenario.control)
    assert m.smoothing["max_heading_rate_radpm"] <= st.heading_rate_max + 1e-9
    assert m.smoothing["max_scale_rate_pm"] <= st.scale_rate_max + 1e-9
    c = comparison(m.simulation, m.baseline)
    limited, base = c["speed_limited"], c["baseline_no_speed_limits"]
    assert limited["tracking_error_max_in_motion_m"] <= 0.3
    assert base["tracking_error_max_in_motion_m"] >= 3 * limited["tracking_error_max_in_motion_m"]
    assert m.simulation.final_estimate["error_m"] < 1.0


def test_figures_drawn_in_forked_processes_are_all_there_and_failures_redrawn(tmp_path: Path):
    """``draw_jobs(workers=2)``: every file written once and returned in the jobs' order, the shares
    balanced by cost; when the child fails, its whole share is drawn by the parent afterwards."""
    import os

    from formplan.report.figures import DrawJob, draw_jobs

    parent = os.getpid()

    def job(i, cost, fail_in_child=False):
        path = tmp_path / f"f{i}.txt"

        def draw():
            if fail_in_child and os.getpid() != parent:
                raise RuntimeError("child fails")
            path.write_text(f"{i} by {'parent' if os.getpid() == parent else 'child'}")
        return DrawJob((path, tmp_path / f"never{i}.txt"), draw, cost)

    for fail, drawn_by_child in ((False, "child"), (True, "parent")):
        jobs = [job(0, 5.0), job(1, 1.0), job(2, 3.0, fail_in_child=fail), job(3, 1.0)]
        assert draw_jobs(jobs, 2) == [tmp_path / f"f{i}.txt" for i in range(4)]   # the files that exist
        who = [(tmp_path / f"f{i}.txt").read_text().split(" by ")[1] for i in range(4)]
        # largest first to the least loaded: 0 (5) -> parent, 2 (3) -> child, 1 (1) -> child, 3 (1) -> child
        assert who == ["parent", drawn_by_child, drawn_by_child, drawn_by_child]
