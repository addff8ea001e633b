"""``formplan run [SCENARIO] [--out DIR] [--seed N] [--no-animation] [--compare-speed-limits] [--planner NAME]``.

Plan -> smooth -> time -> stress -> simulate -> report, with a progress bar. The scenario's
``faults:`` section is injected (see :mod:`formplan.faults`); its events and recoveries are printed
and written to ``summary.json`` (``faults``) and ``faults.png``. Exit codes: 0 the formation reached
the goal without collision; 1 it did not (or no path was found, or the team stopped safely after a
loss it could not recover from; the partial outputs are kept); 2 bad input. The outputs are written
into a staging directory beside ``--out`` and moved into place at the end, so an interrupted run
leaves nothing (or, with ``--force``, the earlier results untouched).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from ompl import util as ou
from tqdm import tqdm

from formplan.commands import _args
from formplan.commands._output import staged_output
from formplan.planning import check_planner_name
from formplan.scenario import load_scenario

OUTPUTS = ("summary.json", "path.png", "trajectory.png", "tracking_error.png", "velocity_x.png", "velocity_y.png",
           "dose.png", "source_estimate.png", "animation.gif", "animation.mp4", "speed_limit_comparison.png",
           "faults.png", "search_posterior.png", "search_track.png", "search_uncertainty.png", "search_dose.png",
           "search_animation.gif")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "run", help="run a whole mission: plan, smooth, time, stress, simulate, report",
        description="Reproduce the paper's experiment on a scenario: plan the formation's pose path, smooth and "
                    "time it under the speed limits, design the stress matrix, simulate the closed loop (MPC "
                    "leaders, distributed followers, spherical-robot kinematics, Poisson detectors with a live "
                    "source estimate) and write summary.json, the figures and an animation.",
        epilog="exit status: 0 the formation reached the goal without collision; 1 it did not, or no path was found "
               "(the reason is printed, partial outputs are kept); 2 bad input.")
    p.add_argument("scenario", nargs="?", default="paper-plant",
                   help="built-in name or YAML path (default paper-plant)")
    p.add_argument("--out", metavar="DIR", help="output directory (default runs/<scenario>-<UTC timestamp>/)")
    p.add_argument("--seed", type=_args.seed, default=None,
                   help="seed of the planner and the detectors, in [0, 2^32) (default: the scenario's)")
    p.add_argument("--planner", metavar="NAME",
                   help="planner name (default: the scenario's; see `formplan plan --help`)")
    p.add_argument("--plan-time", type=_args.seconds, metavar="T",
                   help="planner time limit [s], at most 1e6 (default: the scenario's)")
    p.add_argument("--no-animation", action="store_true", help="skip animation.gif (the slowest output)")
    p.add_argument("--compare-speed-limits", action="store_true",
                   help="also run the paper's baseline (no turn/scale limits, proportional leaders) and compare")
    p.add_argument("--force", action="store_true", help="overwrite the files of an existing output directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _out_dir(args, name: str) -> Path:
    if args.out:
        return Path(args.out)
    stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{name}-{stamp}"  # the name is a plain name (ScenarioSpec): it stays in runs/


class _Progress:
    """A tqdm bar over stages and simulated seconds."""

    def __init__(self, enabled: bool) -> None:
        self.bar = None
        self.enabled = enabled
        self.stage = None

    def __call__(self, stage: str, value: float = 0.0, total: float | None = None) -> None:
        if not self.enabled:
            return
        if stage != self.stage:
            if self.bar is not None:
                self.bar.close()
            self.stage = stage
            self.bar = tqdm(total=round(total) if total else None, desc=stage,
                            unit="s sim" if stage in ("simulate", "baseline") else "it", file=sys.stderr,
                            leave=False, dynamic_ncols=True)
        if self.bar is not None and stage in ("simulate", "baseline"):
            self.bar.update(max(0, round(value) - self.bar.n))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run(args: argparse.Namespace) -> int:
    # here, not at the top: every CLI start imports this module, and the mission's stack (CasADi,
    # cvxpy, the simulation) and the report's matplotlib are a measured part of that start-up
    from formplan.mission import run_mission
    from formplan.report import comparison, write_report
    from formplan.sensing import SHIELDING_NOTE

    t_start = time.perf_counter()
    ou.setLogLevel(ou.LOG_WARN)  # OMPL's per-solve "Info:" lines are not the run's output (formplan plan does the same)
    sc = load_scenario(args.scenario)
    out = _out_dir(args, sc.name)
    plan_kwargs = {"check_reachable": True}  # an unreachable goal is told before the time limit is spent
    if args.planner:
        plan_kwargs["planner"] = check_planner_name(args.planner)
    if args.plan_time is not None:
        plan_kwargs["time_limit"] = args.plan_time
    if sc.mission.mode == "search":
        return _search(args, sc, out, plan_kwargs, t_start)
    with staged_output(out, OUTPUTS, args.force) as stage:  # refused or unwritable: before any planning
        bar = _Progress(not args.quiet and sys.stderr.isatty())
        try:
            mission = run_mission(sc, seed=args.seed, compare_speed_limits=args.compare_speed_limits, progress=bar,
                                  plan_kwargs=plan_kwargs)
        finally:
            bar.close()
        write_report(mission, stage, animation=not args.no_animation, t_start=t_start,
                     workers=2 if (os.cpu_count() or 1) >= 2 else 1)   # the figures on two cores
    sim = mission.simulation
    if sim is not None:
        m = sim.metrics
        est = sim.final_estimate
        err = m.tracking_error_max_after_convergence_m
        print(f"{sc.name}: {'reached the goal' if m.reached_goal else 'did NOT reach the goal'} "
              f"in {m.duration_s:.1f} s simulated; converged at {m.convergence_time_s} s; "
              f"post-convergence max error {err if err is None else round(err, 3)} m; "
              f"min clearance {m.min_robot_obstacle_clearance_m:.3f} m; "
              f"min robot distance {m.min_robot_robot_distance_m:.3f} m")
        if est:
            print(f"source estimate ({est['x']:.2f}, {est['y']:.2f}), strength {est['strength']:.3g} Bq"
                  + (f", error {est['error_m']:.3f} m" if est["error_m"] is not None else "")
                  + (f" ({SHIELDING_NOTE})" if sc.radiation.shielding is not None else ""))
        log = sim.faults
        if log is not None:
            for e in log.events:
                if e["kind"] == "robot_lost":
                    print(f"fault: robot {e['robot']} lost at {e['time_s']:.1f} s "
                          f"at ({e['position'][0]:.1f}, {e['position'][1]:.1f})")
                elif e["kind"] == "loss_detected" and e["failure"] is None:
                    print(f"recovery at {e['time_s']:.1f} s: leaders {e['leaders']}"
                          + (f" (robot {e['promoted_follower']} promoted)"
                             if e["promoted_follower"] is not None else "")
                          + f", edges +{e['added_edges']} -{e['removed_edges']}, "
                          f"stress margin {e['stress_margin']:.3f}, "
                          f"verified {e['stress_verified']}")
            s = log.summary()
            if "message_delivery_ratio" in s:
                print(f"faults: {s['message_delivery_ratio']:.1%} of neighbour messages delivered, "
                      f"{s.get('reading_availability', 1.0):.1%} of readings available")
        if mission.baseline is not None:
            c = comparison(sim, mission.baseline)
            print(f"speed limits: in-motion peak error {c['speed_limited']['tracking_error_max_in_motion_m']:.3f} m "
                  f"vs baseline {c['baseline_no_speed_limits']['tracking_error_max_in_motion_m']:.3f} m "
                  f"({c['in_motion_peak_ratio']:.1f}x)")
    return _finish(out, mission.timings, mission.failure, "mission")


def _search(args: argparse.Namespace, sc, out: Path, plan_kwargs: dict, t_start: float) -> int:
    """``mission.mode: search``: look for the source, surround it, write the search's report."""
    from formplan.report.search import write_search_report
    from formplan.search import run_search

    plan_kwargs.pop("check_reachable", None)   # every leg's target is a reachable centre already
    with staged_output(out, OUTPUTS, args.force) as stage:
        bar = _Progress(not args.quiet and sys.stderr.isatty())
        try:
            result = run_search(sc, seed=args.seed, progress=bar, plan_kwargs=plan_kwargs)
        finally:
            bar.close()
        write_search_report(result, stage, animation=not args.no_animation, t_start=t_start)
    e = result.estimate
    when = (f"located at {result.time_to_localise:.1f} s" if result.localised else "NOT located")
    err = "" if e["error_m"] is None else f", error {e['error_m']:.2f} m"
    print(f"{sc.name}: source {when} ({result.strategy}); estimate ({e['x']:.2f}, {e['y']:.2f}), "
          f"strength {e['strength']:.3g} Bq, {e['level']:.0%} radius {e['radius_m']:.2f} m{err}")
    dose = result.dose[-1] if len(result.dose) else [0.0]
    print(f"drove {result.distance:.0f} m in {result.duration:.0f} s over {len(result.legs)} legs; "
          f"largest dose {max(dose):.3g} of {result.dose_budget:g} µSv; "
          f"min clearance {result.min_clearance:.3f} m")
    return _finish(out, result.timings, result.failure, "search")


def _finish(out: Path, timings: dict, failure: str | None, what: str) -> int:
    """The run's last line, the failure's reason on stderr, and the exit code (0, or 1 on a failure)."""
    print(f"wrote {out}/ in {timings.get('total', 0.0):.1f} s")
    if failure:
        print(f"formplan run: {what} failed: {failure}", file=sys.stderr)
        return 1
    return 0
