"""The benchmark harness: OMPL's log format, the database OMPL's reader builds from it, timing rules,
seeds, crashes (raised, returned, and a worker process that dies)."""

from __future__ import annotations

import multiprocessing
import os
import sqlite3
import threading
from dataclasses import dataclass

import numpy as np
import pytest
from ompl import base as ob, geometric as og

from ompl_planners import (
    PoseSpaceSettings,
    alloc_state,
    install_checker,
    make_point_space,
    make_pose_space,
    stock_planner_names,
)
from ompl_planners.benchmark import (BenchmarkError, BenchmarkProblem, BenchmarkRequest, PlannerConfig, RUN_PROPERTIES,
                                     format_log, make_tasks, read_logs_into_database, run_benchmark,
                                     status_descriptions, summarize, task_seed)
from ompl_planners.spaces import SpaceMetric


# ----------------------------------------------------------------------------- a toy problem
class WallChecker:
    """A 10 x 10 square with a wall ``4 < x < 6, y < 8``; optionally misbehaving."""

    resolution = 0.05

    def __init__(self, explode_after: int | None = None, die_in_worker: bool = False,
                 hang_in_worker: bool = False, hang: bool = False) -> None:
        self.explode_after = explode_after
        self.die_in_worker = die_in_worker
        self.hang_in_worker = hang_in_worker
        self.hang = hang
        self.calls = 0

    def _tick(self) -> None:
        self.calls += 1
        in_worker = multiprocessing.parent_process() is not None
        if self.die_in_worker and in_worker:
            os._exit(3)  # a hard crash: no exception, the process is gone
        if (self.hang_in_worker and in_worker) or (self.hang and self.calls > 5):
            threading.Event().wait()  # a solve that never returns
        if self.explode_after is not None and self.calls > self.explode_after:
            raise RuntimeError("checker exploded")

    def is_valid_batch(self, v: np.ndarray) -> np.ndarray:
        self._tick()
        v = np.atleast_2d(v)
        return ~((v[:, 0] > 4) & (v[:, 0] < 6) & (v[:, 1] < 8))

    def is_valid(self, v: np.ndarray) -> bool:
        return bool(self.is_valid_batch(np.asarray(v)[None])[0])

    def motion_valid(self, a: np.ndarray, b: np.ndarray) -> bool:
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / self.resolution)))
        return bool(np.all(self.is_valid_batch(a + np.linspace(0, 1, n + 1)[:, None] * (b - a))))

    def clearance_batch(self, v: np.ndarray) -> np.ndarray:
        v = np.atleast_2d(v)
        dx = np.maximum(np.maximum(4 - v[:, 0], v[:, 0] - 6), 0)
        dy = np.maximum(v[:, 1] - 8, 0)
        return np.hypot(dx, dy)

    def clearance(self, v: np.ndarray) -> float:
        return float(self.clearance_batch(v)[0])

    def clearance_and_direction(self, v: np.ndarray) -> tuple[float, np.ndarray]:
        return self.clearance(v), np.array([1.0 if v[0] > 5 else -1.0, 0.0])


@dataclass(frozen=True)
class ToyFactory:
    """Picklable factory of the toy problem (start (1, 1), goal (9, 1), tolerance 0.2)."""

    explode_after: int | None = None
    die_in_worker: bool = False
    hang_in_worker: bool = False
    tail: tuple[float, float] | None = None  # a state every exact solution is completed with
    hang: bool = False
    pose: bool = False  # the formation pose space R^2 x SO(2) x R^1, and three goal states (headings)

    def __call__(self) -> BenchmarkProblem:
        if self.pose:
            space = make_pose_space(PoseSpaceSettings(low=(0, 0), high=(10, 10), scale_range=(0.5, 1.0),
                                                      formation_radius=1.0))
        else:
            space = make_point_space((0, 0), (10, 10))
        metric = SpaceMetric(space)
        ss = og.SimpleSetup(space)
        si = ss.getSpaceInformation()
        chk = WallChecker(self.explode_after, self.die_in_worker, self.hang_in_worker, self.hang)
        svc, mv = install_checker(si, chk, None, metric)
        if self.pose:
            s = alloc_state(space, [1, 1, 0, 1], metric)
            goals = ob.GoalStates(si)
            goals.setThreshold(0.2)
            g = [alloc_state(space, [9, 1, h, 1], metric) for h in (0.0, 2.0, -2.0)]
            for q in g:
                goals.addState(q)
            ss.setStartState(s)
            ss.setGoal(goals)
            g = (goals, *g)
        else:
            s, g = alloc_state(space, [1, 1], metric), alloc_state(space, [9, 1], metric)
            ss.setStartAndGoalStates(s, g, 0.2)
        obj = ob.PathLengthOptimizationObjective(si)
        ss.setOptimizationObjective(obj)

        def verify(path: np.ndarray) -> tuple[bool, float]:
            ok = all(chk.motion_valid(a, b) for a, b in zip(path[:-1], path[1:]))
            return ok, float(np.min(chk.clearance_batch(path)))

        tail = None if self.tail is None else (lambda path: np.array([self.tail]))
        return BenchmarkProblem(ss, obj, metric, chk, planner_options={"range": 1.0}, complete=tail,
                                apf_options={"obstacle_info": chk, "k_rep": 0.0}, verify=verify,
                                smoother=lambda p: p, setup_info="toy wall problem",
                                experiment_properties={"wall height": ("REAL", 8.0)}, keep=(svc, mv, s, g))


# Long enough for every planner to find the exact detour on a loaded 2-core machine.
FAST = BenchmarkRequest(time_limit=0.5, runs=2, seed=7, experiment="toy")


@pytest.fixture(scope="module")
def campaign():
    configs = [PlannerConfig("rrtconnect"), PlannerConfig("rrtstar"),
               PlannerConfig.parse("apfrrtstar:goal_bias=0.2,label=APF-p0.2")]
    return run_benchmark(ToyFactory(), configs, FAST)


def _db(result, tmp_path, name="bench"):
    return sqlite3.connect(result.to_database(tmp_path / f"{name}.db", tmp_path / f"{name}.log"))


# ----------------------------------------------------------------------------- the log and the database
@pytest.mark.slow
def test_log_parses_into_one_row_per_run_with_every_property(campaign, tmp_path):
    con = _db(campaign, tmp_path)
    n_runs = len(campaign.planners) * FAST.runs
    assert con.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == n_runs
    cols = {r[1] for r in con.execute("PRAGMA table_info(runs)")}
    assert {k.replace(" ", "_") for k in RUN_PROPERTIES} <= cols
    names = [r[0] for r in con.execute("SELECT name FROM plannerConfigs ORDER BY id")]
    assert names == ["geometric_RRTConnect", "geometric_RRTstar", "geometric_APF-p0.2"]
    exp = con.execute("SELECT name, timelimit, memorylimit, runcount, seed, wallheight FROM experiments").fetchall()
    assert exp == [("toy", FAST.time_limit, FAST.memory_limit, FAST.runs, "7", 8.0)]
    enums = [r[0] for r in con.execute("SELECT description FROM enums WHERE name='status' ORDER BY value")]
    assert enums == status_descriptions() and enums[6] == "Exact solution"
    # every value in the database is the one recorded
    rows = con.execute("SELECT p.name, r.seed, r.time, r.status, r.solved, r.time_to_first_solution, r.best_cost "
                       "FROM runs r JOIN plannerConfigs p ON p.id = r.plannerid ORDER BY r.id").fetchall()
    recorded = [(f"geometric_{campaign.planners[rec.config_index].name}", rec.seed, rec.values["time"],
                 rec.values["status"], int(rec.values["solved"]), rec.values["time to first solution"],
                 rec.values["best cost"]) for rec in campaign.records]
    assert rows == recorded


def test_runs_have_the_recorded_properties_and_sane_values(campaign):
    assert sorted((r.config_index, r.run) for r in campaign.records) == [(i, k) for i in range(3) for k in range(2)]
    for rec in campaign.records:
        v = rec.values
        assert rec.status == "EXACT_SOLUTION", rec.error
        assert v["solved"] and not v["approximate solution"] and v["correct solution"] and v["correct solution strict"]
        # the straight line is 8 m long; the wall forces a detour over y = 8
        assert v["solution length"] >= np.hypot(4, 7) * 2 - 1e-6
        assert v["best cost"] == pytest.approx(v["solution length"])
        assert v["first solution found"] and v["time to first solution"] > 0
        assert v["graph states"] >= v["solution segments"] + 1 > 1
        assert v["memory"] >= 0 and v["solution clearance"] >= 0 and v["min formation clearance"] >= 0
        assert v["smoothed length"] == pytest.approx(v["solution length"])  # the toy smoother is the identity
    for i, name in ((1, "RRTstar"), (2, "APF-p0.2")):  # anytime planners run to the limit, iterate, improve
        for rec in campaign.runs_of(i):
            v = rec.values
            assert v["time"] >= FAST.time_limit - 1e-3, name
            assert v["iterations"] > 0 and v["first solution iterations"] <= v["iterations"]
            assert v["time to first solution"] < v["time"]
            assert v["best cost"] <= v["first solution cost"] + 1e-9
    apf = campaign.runs_of(2)[0].values
    assert apf["planner reported time to first solution"] is not None
    assert campaign.planners[2].settings["goal_bias"] == "0.2"


def test_summary_counts_and_quartiles(campaign):
    s = {x.name: x for x in summarize(campaign)}
    assert set(s) == {"RRTConnect", "RRTstar", "APF-p0.2"}
    for x in s.values():
        assert (x.runs, x.exact, x.crashes, x.first_found, x.success_rate) == (2, 2, 0, 2, 1.0)
        med, lo, hi = x.ttfs
        assert lo <= med <= hi
    ttfs = campaign.column(1, "time to first solution")
    assert s["RRTstar"].ttfs[0] == pytest.approx(np.median(ttfs))


def test_ompl_benchmark_writes_a_compatible_log(tmp_path, monkeypatch, campaign):
    """OMPL's own Benchmark on the same problem: same enum line, its core properties are ours too, and
    both logs go into one database."""
    from ompl import tools as ot

    monkeypatch.chdir(tmp_path)  # Benchmark may write files into the working directory
    prob = ToyFactory()()
    bm = ot.Benchmark(prob.setup, "toy")
    bm.addPlanner(og.RRTConnect(prob.setup.getSpaceInformation()))
    req = ot.Request()
    req.maxTime, req.maxMem, req.runCount = 0.2, 1000.0, 1
    req.displayProgress, req.saveConsoleOutput = False, False
    bm.benchmark(req)
    bm.saveResultsToFile(str(tmp_path / "ompl.log"))
    text = (tmp_path / "ompl.log").read_text()
    ours = format_log(campaign)
    enum_line = next(ln for ln in text.splitlines() if ln.startswith("status|")).split("|")
    ours_enum = next(ln for ln in ours.splitlines() if ln.startswith("status|")).split("|")
    # OMPL's text for every status, but the two it prints as "Unknown status" (no case in PlannerStatus.cpp)
    assert ours_enum[:9] == enum_line[:9] and enum_line[9:] == ["Unknown status"] * 2
    assert ours_enum[9:] == ["Abort", "Infeasible"]
    campaign.write_log(tmp_path / "ours.log")
    con = sqlite3.connect(read_logs_into_database(tmp_path / "both.db", [tmp_path / "ompl.log", tmp_path / "ours.log"]))
    assert con.execute("SELECT COUNT(*) FROM experiments").fetchone()[0] == 2
    assert con.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 1 + len(campaign.records)
    omplprops = {ln.rsplit(" ", 1)[0] for ln in text.splitlines()
                 if ln.endswith((" REAL", " BOOLEAN", " INTEGER", " ENUM")) and " = " not in ln}
    core = {p for p in omplprops if not p.startswith(("simplif", "valid segment", "approx goal"))}
    assert core and core <= set(RUN_PROPERTIES)
    assert not list(tmp_path.glob("*.console"))


# ----------------------------------------------------------------------------- timing rules, seeds
def test_first_solution_solve_stops_at_the_first_solution():
    req = BenchmarkRequest(time_limit=1.0, runs=1, seed=3, anytime=False)
    res = run_benchmark(ToyFactory(), [PlannerConfig("rrtstar"), PlannerConfig("bitstar")], req)
    for rec in res.records:
        v = rec.values
        assert v["first solution found"] and v["status"] == 6
        assert v["time to first solution"] == v["time"] < 0.5 * req.time_limit  # stopped well before the limit
        assert v["first solution cost"] == pytest.approx(v["best cost"])


@pytest.mark.slow
def test_completion_states_are_part_of_the_measured_path():
    req = BenchmarkRequest(time_limit=1.0, runs=2, seed=3, anytime=False)
    cfg = [PlannerConfig("rrtconnect")]
    plain = run_benchmark(ToyFactory(), cfg, req)
    tailed = run_benchmark(ToyFactory(tail=(9.0, 3.0)), cfg, req)  # same seeds: same paths, plus (9, 3)
    for a, b in zip(plain.records, tailed.records):
        va, vb = a.values, b.values
        assert vb["solution segments"] == va["solution segments"] + 1
        assert 2.0 - 0.2 <= vb["solution length"] - va["solution length"] <= 2.0 + 0.2  # the goal region is 0.2 wide
        assert vb["correct solution"] and vb["correct solution strict"]


def test_seeds_are_stable_and_make_runs_reproducible():
    assert task_seed(1, "RRTConnect", 0) == task_seed(1, "RRTConnect", 0)
    assert len({task_seed(1, "RRTConnect", r) for r in range(50)}) == 50
    assert task_seed(1, "RRTConnect", 0) != task_seed(2, "RRTConnect", 0)
    req = BenchmarkRequest(time_limit=1.0, runs=3, seed=11, anytime=False)
    a, b = (run_benchmark(ToyFactory(), [PlannerConfig("rrtconnect")], req) for _ in range(2))
    la, lb = a.column(0, "first solution length"), b.column(0, "first solution length")
    np.testing.assert_array_equal(la, lb)
    assert len(set(la)) > 1  # different runs, different seeds, different paths
    c = run_benchmark(ToyFactory(), [PlannerConfig("rrtconnect")], BenchmarkRequest(time_limit=1.0, runs=3, seed=12,
                                                                                   anytime=False))
    assert not np.array_equal(la, c.column(0, "first solution length"))


# ----------------------------------------------------------------------------- crashes
def test_a_planner_that_raises_is_recorded_as_crash_and_the_campaign_goes_on():
    req = BenchmarkRequest(time_limit=0.3, runs=2, seed=1)
    res = run_benchmark(ToyFactory(explode_after=50), [PlannerConfig("rrtconnect"), PlannerConfig("apfrrtstar")], req)
    assert len(res.records) == 4
    for rec in res.records:
        assert rec.status == "CRASH"
        assert "exploded" in rec.error
        assert not rec.values["first solution found"]
    assert all(s.crashes == 2 and s.success_rate == 0 for s in summarize(res))
    assert "Crash" in format_log(res)  # the enum text is there for the status value 7


@pytest.mark.slow
def test_a_run_that_kills_its_worker_process_is_recorded_as_crash():
    req = BenchmarkRequest(time_limit=0.2, runs=2, seed=1, anytime=False)
    res = run_benchmark(ToyFactory(die_in_worker=True), [PlannerConfig("rrtconnect")], req, workers=1)
    assert [(r.run, r.status) for r in res.records] == [(0, "CRASH"), (1, "CRASH")]
    assert all("died" in r.error for r in res.records)


@pytest.mark.slow
def test_a_hung_solve_in_a_worker_is_ended_and_recorded_as_crash(capfd):
    req = BenchmarkRequest(time_limit=0.2, runs=1, seed=1, anytime=False, hang_grace=0.5)
    res = run_benchmark(ToyFactory(hang_in_worker=True), [PlannerConfig("rrtconnect")], req, workers=1)
    assert [(r.run, r.status) for r in res.records] == [(0, "CRASH")]
    assert "hung" in res.records[0].error and "\n" not in res.records[0].error
    assert "most recent call first" not in capfd.readouterr().err  # a one-line record, no thread dump
    # the watchdog is never armed in the campaign's own process
    assert not any(t.isolated for t in make_tasks(ToyFactory(), res.planners, req))


@pytest.mark.slow
def test_worker_processes_give_the_same_results_as_one_process():
    req = BenchmarkRequest(time_limit=1.0, runs=4, seed=5, anytime=False)
    cfg = [PlannerConfig("rrtconnect")]
    inline = run_benchmark(ToyFactory(), cfg, req)
    pooled = run_benchmark(ToyFactory(), cfg, req, workers=2)
    assert [(r.run, r.seed) for r in pooled.records] == [(r.run, r.seed) for r in inline.records]
    np.testing.assert_array_equal(pooled.column(0, "first solution length"), inline.column(0, "first solution length"))


# ----------------------------------------------------------------------------- bad input
def test_unknown_planner_lists_the_valid_names():
    with pytest.raises(BenchmarkError, match="unknown planner 'rrtsta'.*rrtstar.*bitstar"):
        run_benchmark(ToyFactory(), [PlannerConfig("rrtsta")], FAST)


def test_unknown_parameter_lists_the_planners_parameters():
    with pytest.raises(BenchmarkError, match="no parameter 'bogus'.*rewire_factor"):
        run_benchmark(ToyFactory(), [PlannerConfig.parse("rrtstar:bogus=1")], FAST)


def test_parameter_overrides_reach_the_planner(tmp_path):
    req = BenchmarkRequest(time_limit=0.1, runs=1)
    res = run_benchmark(ToyFactory(), [PlannerConfig.parse("rrtstar:rewire_factor=1.5,range=0.5")], req)
    info = res.planners[0]
    assert info.name == "RRTstar[range=0.5,rewire_factor=1.5]"
    assert float(info.settings["rewire_factor"]) == 1.5 and float(info.settings["range"]) == 0.5


@pytest.mark.parametrize("kwargs, field", [({"time_limit": 0}, "time_limit"), ({"runs": 0}, "runs"),
                                           ({"memory_limit": -1}, "memory_limit"), ({"seed": -1}, "seed"),
                                           ({"first_solution": False, "anytime": False}, "first_solution"),
                                           ({"hang_grace": 0}, "hang_grace")])
def test_request_validation_names_the_field(kwargs, field):
    with pytest.raises(BenchmarkError, match=field):
        BenchmarkRequest(**kwargs)


def test_planner_spec_parsing():
    c = PlannerConfig.parse("rrtstar:range=5,goal_bias=0.1,use_k_nearest=false,label=R5")
    assert c.name == "rrtstar" and c.label == "R5"
    assert dict(c.params) == {"range": 5, "goal_bias": 0.1, "use_k_nearest": False}
    assert PlannerConfig.parse(" bitstar ") == PlannerConfig("bitstar")
    with pytest.raises(BenchmarkError, match="key=value"):
        PlannerConfig.parse("rrtstar:range")
    with pytest.raises(BenchmarkError, match="label"):
        PlannerConfig("rrtstar", label="a;b")


# ----------------------------------------------------------------------------- Planner Arena
@pytest.mark.slow
def test_planner_arena_loads_the_database(campaign, tmp_path):
    arena = pytest.importorskip("plannerarena.database", reason="plannerarena is an optional test dependency")
    db = campaign.to_database(tmp_path / "arena.db", tmp_path / "arena.log")
    data = arena.load_database(db)
    assert data["runs"].height == len(campaign.records)
    assert {"time to first solution", "min formation clearance", "status"} <= set(data["attributes"])
    assert set(data["runs"]["planner"].cast(str).to_list()) == {"RRTConnect", "RRTstar", "APF-p0.2"}


# ----------------------------------------------------------------------------- progress, journal
def test_progress_section_is_read_back_by_ompls_reader(campaign, tmp_path):
    con = _db(campaign, tmp_path, "progress")
    rows = con.execute("SELECT p.name, r.id, g.time, g.best_cost, g.iterations FROM progress g "
                       "JOIN runs r ON r.id = g.runid JOIN plannerConfigs p ON p.id = r.plannerid "
                       "ORDER BY r.id, g.time").fetchall()
    by_run: dict[int, list] = {}
    for name, run, t, cost, it in rows:
        by_run.setdefault(run, []).append((name, t, cost, it))
    anytime = {"geometric_RRTstar", "geometric_APF-p0.2"}
    seen = {samples[0][0] for samples in by_run.values()}
    assert anytime <= seen  # every anytime run of an optimising planner has a series
    for samples in by_run.values():
        name = samples[0][0]
        times = [t for _, t, _, _ in samples]
        assert times == sorted(times) and len(set(times)) == len(times)
        assert 0 < times[-1] <= FAST.time_limit * 1.25 + 1.0  # slack: a loaded machine stops late
        if name in anytime:  # sampled during the solve: iterations grow, the best cost never rises
            its = [it for _, _, _, it in samples]
            costs = [c for _, _, c, _ in samples if c is not None]
            assert its == sorted(its) and its[-1] > 0 and len(samples) >= 2
            assert costs and all(b <= a + 1e-12 for a, b in zip(costs, costs[1:]))
    # the last sample of each run is the state the solve ended in: the run's own best cost
    for rec in campaign.runs_of(1):
        assert rec.progress[-1][1] == pytest.approx(rec.values["best cost"], rel=1e-9)


def test_a_record_survives_the_journal():
    from ompl_planners.benchmark import RunRecord

    rec = RunRecord(2, 5, 123, {"time": 0.25, "solved": True, "status": 6, "best cost": None,
                                "time to first solution": float("nan")}, "first-solution solve: x", "h", "h:1",
                    ((0.05, None, 10), (0.1, 3.5, 20)))
    back = RunRecord.from_json(rec.to_json())
    assert "\n" not in rec.to_json()
    assert (back.config_index, back.run, back.seed, back.error, back.host, back.worker, back.progress) == \
        (2, 5, 123, rec.error, "h", "h:1", rec.progress)
    assert {k: v for k, v in back.values.items() if k != "time to first solution"} == \
        {k: v for k, v in rec.values.items() if k != "time to first solution"}
    assert np.isnan(back.values["time to first solution"])


# ----------------------------------------------------------------------------- every planner of the wheel
@pytest.mark.parametrize("pose", [False, True], ids=["point", "pose"])
def test_every_planner_of_the_wheel_runs_on_the_plane_and_on_the_pose_space(pose):
    """All 14 stock planners, in this process, on R^2 and on the formation pose space with three goal
    states (PRM's deadlock case): no crash, and on the pose space each runs with the setting it needs."""
    import faulthandler

    faulthandler.dump_traceback_later(120, exit=True)  # a deadlock would hang the suite: end it loudly instead
    try:
        req = BenchmarkRequest(time_limit=0.1, runs=1, seed=2, anytime=False)
        res = run_benchmark(ToyFactory(pose=pose), [PlannerConfig(n) for n in stock_planner_names()], req)
    finally:
        faulthandler.cancel_dump_traceback_later()
    assert len(res.records) == 14
    for rec in res.records:
        name = res.planners[rec.config_index].name
        assert rec.status != "CRASH" and rec.error is None, (name, rec.error)
        assert rec.values["time"] <= 1.25 * req.time_limit + 2.0, name  # ended, not hung (slack for load)
    ran_with = {p.name: p.settings.get("ran_with", "") for p in res.planners}
    assert "primed" in ran_with["PRM"] and "primed" in ran_with["PRMstar"]
    if pose:
        for name in ("InformedRRTstar", "SORRTstar"):
            assert "rejection sampling on" in ran_with[name]
        assert "StateCostIntegralObjective" in ran_with["AORRTC"]
        assert "projection onto subspace 0" in ran_with["KPIECE1"]
        assert any("StateCostIntegralObjective" in v for k, v in ran_with.items() if "BITstar" in k)
    else:
        assert ran_with["InformedRRTstar"] == "" and ran_with["KPIECE1"] == ""


def test_a_hung_solve_in_this_process_is_interrupted_and_recorded_in_one_line():
    req = BenchmarkRequest(time_limit=0.2, runs=1, seed=1, anytime=False, hang_grace=0.4)
    for planner in ("rrtconnect", "apfrrtstar"):  # a C++ planner calling a Python checker, and ours
        res = run_benchmark(ToyFactory(hang=True), [PlannerConfig(planner)], req)
        (rec,) = res.records
        assert rec.status == "CRASH" and "hung" in rec.error and "\n" not in rec.error
        assert rec.values["time"] == pytest.approx(1.25 * req.time_limit + 0.5 * req.hang_grace, abs=0.15)


def test_a_signal_whose_exception_a_callback_loses_still_ends_the_in_process_campaign():
    """SIGINT during a solve terminates that solve's condition, and the executor raises it again after the run."""
    import signal

    from ompl_planners.benchmark.executors import _Signals
    from ompl_planners.benchmark.run import _running

    ptc = ob.timedPlannerTerminationCondition(100.0)
    with _Signals() as signals, _running(ptc):
        assert not ptc()
        try:
            signal.raise_signal(signal.SIGINT)
        except KeyboardInterrupt:
            pass  # a callback that swallows it
        assert ptc()  # the running solve was told to stop
        with pytest.raises(KeyboardInterrupt):
            signals.check()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
