"""``formplan bench`` and ``formplan table1`` end to end: outputs, database, no-overwrite, bad input."""

from __future__ import annotations

import csv
import json
import sqlite3

import pytest

from formplan.cli import main

PNG = b"\x89PNG\r\n\x1a\n"


def _bench(tmp_path, *extra: str) -> int:
    return main(["bench", "table1", "--planners", "rrtconnect,apfrrtstar", "--runs", "2", "--time", "0.3",
                 "--workers", "0", "--out", str(tmp_path / "out"), *extra])


@pytest.mark.slow
def test_bench_writes_log_database_summaries_and_plots(tmp_path, capsys):
    assert _bench(tmp_path) == 0
    out = tmp_path / "out"
    for name in ("table1.log", "benchmark.db", "summary.csv", "summary.md", "time.png", "cost.png", "clearance.png"):
        assert (out / name).stat().st_size > 0, name
    for name in ("time.png", "cost.png", "clearance.png"):
        assert (out / name).read_bytes()[:8] == PNG
    con = sqlite3.connect(out / "benchmark.db")
    assert con.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 4
    per_planner = dict(con.execute("SELECT p.name, COUNT(*) FROM runs r JOIN plannerConfigs p ON p.id = r.plannerid "
                                   "GROUP BY p.name"))
    assert per_planner == {"geometric_RRTConnect": 2, "geometric_APFRRTstar": 2}
    statuses = {s for (s,) in con.execute("SELECT status FROM runs")}
    assert statuses <= {4, 5, 6}  # timeout, approximate or exact: nothing crashed
    assert con.execute("SELECT COUNT(*) FROM runs WHERE time_to_first_solution IS NOT NULL").fetchone()[0] >= 2
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert [r["planner"] for r in rows] == ["RRTConnect", "APFRRTstar"]
    for r in rows:
        assert int(r["runs"]) == 2 and 0 <= float(r["success_rate"]) <= 1
        assert {"ttfs_median", "ttfs_q25", "ttfs_q75", "cost_median", "clearance_median"} <= set(r)
    md = (out / "summary.md").read_text()
    assert "| RRTConnect |" in md and "| APFRRTstar |" in md and "time to first solution" in md
    assert "| RRTConnect |" in capsys.readouterr().out


@pytest.mark.slow
def test_bench_never_overwrites_without_force(tmp_path, capsys):
    assert _bench(tmp_path) == 0
    log = tmp_path / "out" / "table1.log"
    before = log.read_text()
    capsys.readouterr()
    assert _bench(tmp_path, "--seed", "2") == 2
    err = capsys.readouterr().err
    assert "--force" in err and "table1.log" in err and "Traceback" not in err
    assert log.read_text() == before
    assert _bench(tmp_path, "--seed", "2", "--force") == 0
    con = sqlite3.connect(tmp_path / "out" / "benchmark.db")
    assert con.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 4  # replaced, not appended
    assert "2 is the random seed" in log.read_text()


def test_unknown_planner_lists_valid_names_and_exits_2(tmp_path, capsys):
    rc = main(["bench", "table1", "--planners", "rrtconnect,rrtsatr", "--out", str(tmp_path / "o")])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "rrtsatr" in err[0] and "rrtstar" in err[0] and "bitstar" in err[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("argv, what", [(["--runs", "0"], "--runs"), (["--time", "-1"], "--time"),
                                        (["--planner", "rrtstar:range"], "key=value"),
                                        (["--planner", "rrtstar:bogus=1"], "bogus")])
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, argv, what):
    rc = main(["bench", "table1", "--planners", "rrtconnect", "--workers", "0", "--out", str(tmp_path / "o"), *argv])
    assert rc == 2
    err = capsys.readouterr().err
    assert what in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_workers_warn_that_timing_is_disturbed(tmp_path, capsys):
    rc = main(["bench", "table1", "--planners", "rrtconnect", "--runs", "2", "--time", "0.2", "--workers", "2",
               "--no-first-solution", "--out", str(tmp_path / "w")])
    assert rc == 0
    assert "disturbed" in capsys.readouterr().err
    assert sqlite3.connect(tmp_path / "w" / "benchmark.db").execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 2


@pytest.mark.slow
def test_bench_on_the_formation_scenario(tmp_path):
    rc = main(["bench", "paper-plant", "--planners", "rrtconnect", "--runs", "1", "--time", "0.5", "--workers", "0",
               "--no-smooth", "--out", str(tmp_path / "pp")])
    assert rc == 0
    con = sqlite3.connect(tmp_path / "pp" / "benchmark.db")
    (dim, robots), = con.execute("SELECT statedimension, robots FROM experiments").fetchall()
    assert (dim, robots) == (4, 7)


@pytest.mark.slow
def test_table1_small_run_gives_a_well_formed_table(tmp_path, capsys):
    out = tmp_path / "t1"
    assert main(["table1", "--runs", "2", "--workers", "0", "--out", str(out)]) == 0
    report = json.loads((out / "table1.json").read_text())
    assert [r["p_threshold"] for r in report["rows"]] == [0.1, 0.2, 0.3, 0.4, 0.5]
    assert [r["paper"]["time"] for r in report["rows"]] == [1.331, 0.985, 0.727, 0.7598, 0.7903]
    for r in report["rows"]:
        assert r["runs"] == 2 and 0 <= r["found"] <= 2 and r["crashes"] == 0
        for key in ("time", "length", "iterations"):
            m = r[key]["mean"]
            assert m is None or m > 0
        if r["found"]:
            assert r["iterations"]["mean"] <= report["max_iterations"]
            assert r["length"]["mean"] >= 138.5  # the straight line from (1, 1) to (99, 99) minus the tolerance
    for key in ("time", "length", "iterations", "time_all", "iterations_all"):
        assert len(report["trends"][key]["steps"]) == 4
    for r in report["rows"]:  # a failed run counts with the iterations it spent: the iteration cap
        assert r["iterations_all"]["mean"] >= (r["iterations"]["mean"] or 0) * r["found"] / r["runs"] - 1e-9
    md = (out / "table1.md").read_text()
    table = [ln for ln in md.splitlines() if ln.startswith("| 0.")]
    assert len(table) == 5 + 4  # the table and the step-by-step trend table
    assert "1.331" in md and "295.7" in md and "165.7" in md
    assert "Where our trend matches" in md
    con = sqlite3.connect(out / "table1.db")
    assert con.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 10
    assert main(["table1", "--runs", "2", "--workers", "0", "--out", str(out)]) == 2  # no overwrite


def test_dask_without_the_cluster_extra_is_a_one_line_error(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "distributed", None)  # as if Dask were not installed
    rc = main(["bench", "table1", "--planners", "rrtconnect", "--dask", "local", "--out", str(tmp_path / "o")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "formplan[cluster]" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_list_planners_names_every_planner_with_what_it_needs(capsys):
    from ompl_planners import planner_names

    assert main(["bench", "--list-planners"]) == 0
    out = capsys.readouterr().out
    names = [ln.split()[0] for ln in out.splitlines() if ln and not ln.startswith(" ")]
    assert names == planner_names() and len(names) == 16
    assert out.count("needs:") == 16
    assert {"aorrtc", "bfmt", "bitstar", "bkpiece1", "fmt", "informedrrtstar", "kpiece1", "lbkpiece1", "prm",
            "prmstar", "rrt", "rrtconnect", "rrtstar", "sorrtstar"} <= set(names)


@pytest.mark.slow
def test_every_wheel_planner_runs_a_second_on_paper_plant_under_the_watchdog(tmp_path):
    """The 14 planners of the OMPL wheel on the formation problem (several goal states: PRM's deadlock
    case), 1 s each, in a worker process whose watchdog ends a hang: every run finishes in time, none crashes."""
    from formplan.planning import ScenarioProblemFactory
    from ompl_planners import stock_planner_names
    from ompl_planners.benchmark import BenchmarkRequest, PlannerConfig, run_benchmark

    req = BenchmarkRequest(time_limit=1.0, runs=1, seed=1, first_solution=False, hang_grace=3.0)
    res = run_benchmark(ScenarioProblemFactory("paper-plant", smooth=False),
                        [PlannerConfig(n) for n in stock_planner_names()], req, workers=1)
    assert len(res.records) == 14
    for rec in res.records:
        name = res.planners[rec.config_index].name
        assert rec.status != "CRASH" and rec.error is None, (name, rec.error)
        assert rec.values["time"] <= 1.25 * req.time_limit, name


def _interrupted_bench(tmp_path, sig, workers: str, *extra: str):
    """``formplan bench`` in a process group of its own, signalled (as a terminal's Ctrl-C signals the whole
    group) once its journal holds two runs. Returns (exit code, seconds to exit, journal lines at the signal,
    stderr, processes of the group still running)."""
    import os
    import signal as _signal
    import subprocess
    import sys
    import time

    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "formplan.cli", "bench", "table1", "--planners", "rrtconnect,apfrrtstar", "--runs",
           "10", "--time", "1", "--no-smooth", "--workers", workers, "--out", str(out), *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.time() + 120
    lines = 0
    while time.time() < deadline and lines < 2:
        for journal in tmp_path.glob(".out.staging-*/table1.runs.jsonl"):
            lines = len(journal.read_text().splitlines())
        time.sleep(0.02)
    assert lines >= 2, proc.stderr.read() if proc.poll() is not None else "no two runs in 120 s"
    t0 = time.time()
    os.killpg(proc.pid, getattr(_signal, sig))
    _, err = proc.communicate(timeout=30)
    dt = time.time() - t0

    def still_running() -> list[str]:
        ps = subprocess.run(["ps", "-o", "stat=", "-g", str(proc.pid)], capture_output=True, text=True).stdout
        return [s for s in ps.split() if not s.startswith("Z")]

    # multiprocessing's helper processes (resource tracker, forkserver) end when they see the bench
    # gone, a moment after it; under load that moment is visible. Whatever still runs 2 s after the
    # signal (the interrupt's promise) is a process left behind.
    running = still_running()
    while running and time.time() - t0 < 2.0:
        time.sleep(0.05)
        running = still_running()
    return proc.returncode, dt, lines, err, running, out


def _runs_in(db) -> int:
    return sqlite3.connect(db).execute("SELECT COUNT(*) FROM runs").fetchone()[0]


@pytest.mark.slow
@pytest.mark.parametrize("sig, workers, code", [("SIGINT", "1", 130), ("SIGTERM", "0", 143)])
def test_an_interrupted_bench_keeps_its_finished_runs_and_exits_promptly(tmp_path, sig, workers, code):
    rc, dt, lines, err, running, out = _interrupted_bench(tmp_path, sig, workers)
    # promptly: not after the remaining runs (~30 s); the bound leaves room for a loaded CI machine
    assert rc == code and dt < 5.0, (rc, dt, err)
    assert running == []  # no worker left running
    assert "leaked semaphore" not in err and "Traceback" not in err
    n = _runs_in(out / "benchmark.db")  # a log and a database of the runs that finished
    assert f"interrupted after {n} of 20 runs" in err and n >= lines
    assert len((out / "table1.runs.jsonl").read_text().splitlines()) == n
    assert f"**Interrupted** after {n} of 20 runs" in (out / "summary.md").read_text()
    log = (out / "table1.log").read_text().splitlines()
    assert sum(int(ln.split()[0]) for ln in log if ln.endswith(" runs") and ln.split()[0].isdigit()) >= n


@pytest.mark.slow
def test_an_interrupted_force_run_leaves_the_old_results_and_keeps_the_new_beside_them(tmp_path):
    out = tmp_path / "out"
    assert main(["bench", "table1", "--planners", "rrtconnect", "--runs", "1", "--time", "0.2", "--workers", "0",
                 "--no-smooth", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    rc, dt, lines, err, running, _ = _interrupted_bench(tmp_path, "SIGINT", "1", "--force")
    assert rc == 130 and running == []
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before  # untouched
    (partial,) = [p for p in out.iterdir() if p.is_dir()]
    assert partial.name.startswith("interrupted-") and str(partial) in err
    assert _runs_in(partial / "benchmark.db") >= lines
