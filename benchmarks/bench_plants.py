"""Benchmark the formation planner on the generated plant suite (benchmarks/plants.py).

Usage::

    python benchmarks/plants.py write suite/                      # the suite: 20 reachable + 2 walled-off plants
    python benchmarks/bench_plants.py suite/ [--planner NAME] [--time T] [--improve] [--kinds yaml,raster]
                                             [--only NAME[,NAME...]] [--json FILE]

Per plant and map kind (the scenario with YAML obstacles, and the one with the rasterised ROS map)
it runs what a user of ``formplan plan`` gets, through the same public entry points:

* a reachable plant: :func:`formplan.planning.plan` with the scenario's planner (the default of
  ``formplan plan`` unless ``--planner`` names another), stopping at the first solution unless
  ``--improve``; then :func:`formplan.planning.smooth_path` as ``formplan plan`` smooths.
  *success* is an exact solution whose path passed the fine contact re-check (``PlanResult.solved``)
  and whose smoothed samples are all valid; *driven* is the smoothed centre path's length, set
  against the plant's lower bound from ``index.json`` (reduced by the distance at which the path
  stops short of the goal, within the goal tolerance); *clearance* the smallest robot-obstacle
  distance along the smoothed path (the raw path's when smoothing was skipped); *smooth* the
  smoothing's wall time.
* a walled-off plant: ``formplan check`` and ``formplan plan`` as commands (in this process), timed
  wall to wall with their exit codes: the target is exit 1 within 2 s, before the time limit.

Then the issue's summary figures: the share of reachable runs solved (verified, contact-free) with a
first solution within 10 s, the median time to first solution (an unsolved run counts as never),
and the walled-off goals reported unreachable with exit 1 within 2 s. Timing figures are only
meaningful on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import statistics
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from ompl import util as ou

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from formplan.cli import main as formplan_main  # noqa: E402
from formplan.errors import FormplanError  # noqa: E402
from formplan.planning import SmoothingSettings, build_problem, plan, smooth_path  # noqa: E402
from formplan.scenario import load_scenario  # noqa: E402

#: The issue's targets: solved within this many seconds ...
SOLVE_WITHIN = 10.0
#: ... walled-off goals reported unreachable within this many seconds.
UNREACHABLE_WITHIN = 2.0
KINDS = ("yaml", "raster")


@dataclass
class Run:
    """One plant, one map kind: what the planner did (reachable) or what the commands said (walled off)."""

    plant: str
    kind: str
    robots: int
    reachable: bool
    planner: str = ""
    status: str = ""
    success: bool = False
    time_to_first_solution: float | None = None
    solve_time: float | None = None
    iterations: int | None = None
    obstacles: int | None = None
    raw_length: float | None = None
    driven_length: float | None = None
    lower_bound: float | None = None
    ratio: float | None = None
    min_clearance: float | None = None
    smooth_time: float | None = None
    check_exit: int | None = None
    check_time: float | None = None
    plan_exit: int | None = None
    plan_time: float | None = None
    message: str = ""


def _command(argv: list[str]) -> tuple[int, float, str]:
    """Run a ``formplan`` command in this process: exit code, wall time [s], its last line on stderr."""
    out, err = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = int(formplan_main(argv))
        except SystemExit as exc:             # argparse
            code = int(exc.code or 0)
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
    return code, time.perf_counter() - t0, lines[-1] if lines else ""


def run_reachable(path: Path, meta: dict, kind: str, planner: str | None, time_limit: float,
                  improve: bool) -> Run:
    """Plan one reachable plant's scenario and smooth the path as ``formplan plan`` does."""
    sc = load_scenario(path)
    r = Run(meta["name"], kind, meta["robots"], True, obstacles=len(sc.world.obstacles))
    lb = meta["lower_bound"]["centre_path_m"]
    try:
        prob = build_problem(sc)
        res = plan(sc, planner, time_limit=time_limit, stop_at_first=not improve, problem=prob)
    except FormplanError as exc:
        r.status, r.message = "ERROR", str(exc)
        return r
    r.planner, r.status, r.solve_time = res.planner, res.status, res.solve_time
    r.time_to_first_solution, r.iterations = res.time_to_first_solution, res.iterations
    r.success = bool(res.solved)
    if len(res.path):
        r.raw_length = res.length
    if not res.solved:
        r.message = "path failed the fine re-check" if res.status == "EXACT_SOLUTION" else ""
        return r
    driven, r.min_clearance = res.length, res.min_clearance
    if sc.planner.smooth:
        t0 = time.perf_counter()
        sm = smooth_path(res.path, prob.checker, prob.reach, SmoothingSettings.for_scenario(sc))
        r.smooth_time = time.perf_counter() - t0
        driven, r.min_clearance = sm.length_after, sm.min_clearance_after
        if not sm.valid:
            r.success, r.message = False, "smoothed path has invalid samples"
    r.driven_length = driven
    if lb is not None:
        short = float(np.linalg.norm(res.path[-1, :2] - np.asarray(meta["goal"][:2])))
        r.lower_bound = max(lb - short, 1e-9)   # a path ending `short` before the goal: the bound less that
        r.ratio = driven / r.lower_bound
    return r


def run_walled(path: Path, meta: dict, kind: str, planner: str | None, time_limit: float) -> Run:
    """``formplan check`` and ``formplan plan`` on a walled-off plant: exit codes and wall times."""
    r = Run(meta["name"], kind, meta["robots"], False,
            obstacles=len(load_scenario(path, check_poses=False).world.obstacles))
    r.check_exit, r.check_time, msg_check = _command(["check", str(path)])
    with tempfile.TemporaryDirectory(prefix="bench-plants-") as tmp:
        argv = ["plan", str(path), "--time", f"{time_limit:g}", "--first", "--out", tmp, "--force"]
        if planner:
            argv += ["--planner", planner]
        r.plan_exit, r.plan_time, msg_plan = _command(argv)
    r.success = r.plan_exit == 1 and r.plan_time <= UNREACHABLE_WITHIN
    r.message = f"check: {msg_check or '-'}; plan: {msg_plan or '-'}"
    return r


def _f(v, spec=".2f", none="-") -> str:
    return none if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:{spec}}"


def row(r: Run, time_limit: float) -> str:
    """One line of the table."""
    head = f"{r.plant:<17} {r.kind:<6} {r.robots:>2} {'yes' if r.success else 'NO':<3} "
    if not r.reachable:
        return head + (f"{r.obstacles:>5} walled off: check exit {r.check_exit} in {r.check_time:.2f} s, "
                       f"plan exit {r.plan_exit} in {r.plan_time:.2f} s (limit {time_limit:g} s)")
    return head + (f"{r.obstacles:>5} {_f(r.iterations, 'd'):>6} {r.status:<21} "
                   f"{_f(r.time_to_first_solution, '.3f'):>7} {_f(r.driven_length, '.1f'):>9} "
                   f"{_f(r.lower_bound, '.1f'):>8} {_f(r.ratio, '.3f'):>6} {_f(r.min_clearance, '.3f'):>9} "
                   f"{_f(r.smooth_time, '.3f'):>8}" + (f"  {r.message}" if r.message else ""))


def print_table(runs: list[Run], time_limit: float, out=None) -> None:
    """The per-plant table: one line per plant and map kind (on ``out``, default standard output)."""
    out = out or sys.stdout
    print(f"{'plant':<17} {'map':<6} {'n':>2} {'ok':<3} {'obst':>5} {'iters':>6} {'status':<21} {'ttfs s':>7} "
          f"{'driven m':>9} "
          f"{'bound m':>8} {'ratio':>6} {'min clr m':>9} {'smooth s':>8}", file=out)
    for r in runs:
        print(row(r, time_limit), file=out)


def summary(runs: list[Run]) -> dict:
    """The issue's figures over the runs (see the module docstring)."""
    reach = [r for r in runs if r.reachable]
    walled = [r for r in runs if not r.reachable]
    solved = [r for r in reach if r.success and r.time_to_first_solution is not None
              and r.time_to_first_solution <= SOLVE_WITHIN]
    ttfs = [r.time_to_first_solution if r.success and r.time_to_first_solution is not None else math.inf
            for r in reach]
    solved_ttfs = [t for t in ttfs if math.isfinite(t)]
    ratios = [r.ratio for r in reach if r.success and r.ratio is not None]
    clear = [r.min_clearance for r in reach if r.success and r.min_clearance is not None]
    smooth = [r.smooth_time for r in reach if r.smooth_time is not None]
    doc = {
        "reachable_runs": len(reach),
        "solved_within_10s": len(solved),
        "solved_share": len(solved) / len(reach) if reach else None,
        "median_ttfs_s": statistics.median(ttfs) if ttfs else None,
        "median_ttfs_solved_s": statistics.median(solved_ttfs) if solved_ttfs else None,
        "median_length_ratio": statistics.median(ratios) if ratios else None,
        "worst_length_ratio": max(ratios) if ratios else None,
        "min_clearance_m": min(clear) if clear else None,
        "median_smooth_s": statistics.median(smooth) if smooth else None,
        "max_smooth_s": max(smooth) if smooth else None,
        "walled_runs": len(walled),
        "walled_check_exit1_within_2s": sum(r.check_exit == 1 and r.check_time <= UNREACHABLE_WITHIN for r in walled),
        "walled_plan_exit1_within_2s": sum(r.success for r in walled),
    }
    for kind in KINDS:
        k = [r for r in reach if r.kind == kind]
        doc[f"solved_share_{kind}"] = (sum(r in solved for r in k) / len(k)) if k else None
    return doc


def print_summary(s: dict, out=None) -> None:
    """The summary figures next to the issue's targets (on ``out``, default standard output)."""
    out = out or sys.stdout
    def share(v):
        return "-" if v is None else f"{100 * v:.0f} %"

    med = s["median_ttfs_s"]
    print("", file=out)
    print(f"reachable runs solved within {SOLVE_WITHIN:g} s  {s['solved_within_10s']}/{s['reachable_runs']} "
          f"= {share(s['solved_share'])}  (yaml {share(s['solved_share_yaml'])}, raster "
          f"{share(s['solved_share_raster'])}; target >= 95 %)", file=out)
    print(f"median time to first solution  {'never (most runs unsolved)' if med == math.inf else _f(med, '.3f') + ' s'}"
          f"  (solved runs only: {_f(s['median_ttfs_solved_s'], '.3f')} s; target <= 1 s)", file=out)
    print(f"driven length / lower bound    median {_f(s['median_length_ratio'], '.3f')}, worst "
          f"{_f(s['worst_length_ratio'], '.3f')} (solved runs)", file=out)
    print(f"min robot-obstacle clearance   {_f(s['min_clearance_m'], '.3f')} m (solved runs)", file=out)
    print(f"smoothing                      median {_f(s['median_smooth_s'], '.3f')} s, longest "
          f"{_f(s['max_smooth_s'], '.3f')} s (target <= 0.3 s)", file=out)
    print(f"walled-off goals, exit 1 within {UNREACHABLE_WITHIN:g} s: formplan check "
          f"{s['walled_check_exit1_within_2s']}/{s['walled_runs']}, formplan plan "
          f"{s['walled_plan_exit1_within_2s']}/{s['walled_runs']} (target: all)", file=out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_plants.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("directory", metavar="DIR", help="a suite written by `python benchmarks/plants.py write DIR`")
    ap.add_argument("--planner", metavar="NAME", default=None,
                    help="planner name (default: the scenario's, i.e. the default of `formplan plan`)")
    ap.add_argument("--time", metavar="T", type=float, default=SOLVE_WITHIN, help="time limit per run [s] (default 10)")
    ap.add_argument("--improve", action="store_true",
                    help="keep improving until the time limit instead of stopping at the first solution")
    ap.add_argument("--kinds", default=",".join(KINDS), help="map kinds to run: yaml, raster or both (default)")
    ap.add_argument("--only", default=None, metavar="NAMES", help="comma-separated plant names to run")
    ap.add_argument("--json", metavar="FILE", default=None, help="also write the runs and the summary to FILE")
    args = ap.parse_args(argv)
    d = Path(args.directory)
    index_path = d / "index.json"
    if not index_path.is_file():
        ap.error(f"DIR: {index_path} does not exist (write the suite with `python benchmarks/plants.py write DIR`)")
    if not (math.isfinite(args.time) and args.time > 0):
        ap.error(f"--time: must be a positive number of seconds, got {args.time:g}")
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    if not kinds or any(k not in KINDS for k in kinds):
        ap.error(f"--kinds: expected a comma-separated subset of {', '.join(KINDS)}, got {args.kinds!r}")
    plants = json.loads(index_path.read_text())["plants"]
    if args.only:
        names = {n.strip() for n in args.only.split(",")}
        unknown = names - {p["name"] for p in plants}
        if unknown:
            ap.error(f"--only: no plant named {', '.join(sorted(unknown))} in {index_path}")
        plants = [p for p in plants if p["name"] in names]
    ou.setLogLevel(ou.LOG_ERROR)
    runs = []
    for meta in plants:
        for kind in kinds:
            path = d / meta["files"][kind]
            if meta["reachable"]:
                r = run_reachable(path, meta, kind, args.planner, args.time, args.improve)
            else:
                r = run_walled(path, meta, kind, args.planner, args.time)
            runs.append(r)
            print(row(r, args.time), file=sys.stderr, flush=True)   # progress
    print_table(runs, args.time)
    s = summary(runs)
    print_summary(s)
    if args.json:
        doc = {"time_limit": args.time, "planner": args.planner, "improve": args.improve,
               "runs": [asdict(r) for r in runs], "summary": s}
        Path(args.json).write_text(json.dumps(_finite(doc), indent=1) + "\n")
    return 0


def _finite(v):
    """``v`` with every non-finite float replaced by None (JSON has no infinity)."""
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_finite(x) for x in v]
    return None if isinstance(v, float) and not math.isfinite(v) else v


if __name__ == "__main__":
    raise SystemExit(main())
