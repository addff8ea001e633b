"""``formplan plan SCENARIO``: plan the formation's pose (or the point robot), smooth, report, draw."""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path

from ompl import util as ou
from tqdm import tqdm

from formplan.commands import _args
from formplan.commands._output import staged_output
from formplan.planning import (
    SHORTCUT_METHODS,
    CentreMap,
    SmoothingSettings,
    all_planner_names,
    build_problem,
    centre_map,
    check_planner_name,
    plan,
    smooth_path,
    unreachable_reason,
)
from formplan.scenario import load_scenario

OUTPUTS = ("plan.json", "path.png")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan", help="plan a path for a scenario with APF-RRT* or a stock OMPL planner",
        description="Plan the formation's pose (x, y, heading, scale) from the scenario's start to its goal "
                    "with the goal-biased APF-RRT* (default) or any stock OMPL planner on the same space and "
                    "footprint checker; re-check the path at fine resolution, smooth it with Bézier corner "
                    "cuts (every sample re-checked), print a summary and write DIR/plan.json and DIR/path.png "
                    "(map, tree, raw and smoothed path, formation footprints). Exit 0 on success, 1 when no "
                    "path was found, 2 on bad input.")
    p.add_argument("scenario", metavar="SCENARIO", help="built-in name (see `formplan scenarios`) or YAML path")
    p.add_argument("--planner", metavar="NAME", default=None,
                   help=f"planner (default: the scenario's); one of: {', '.join(all_planner_names())} "
                        "('corridor': the formation's centre first, then its shape in convex regions)")
    p.add_argument("--time", metavar="T", type=_args.seconds, default=None,
                   help="planning time limit in seconds, at most 1e6 (default: the scenario's planner.time_limit)")
    p.add_argument("--seed", metavar="N", type=_args.seed, default=None,
                   help="random seed in [0, 2^32) (default: the scenario's)")
    p.add_argument("--out", metavar="DIR", default=None, help="output directory (default: ./plan-SCENARIO)")
    p.add_argument("--force", action="store_true", help="overwrite plan.json / path.png already in DIR")
    p.add_argument("--first", action="store_true",
                   help="stop at the first solution instead of improving it until the time limit")
    p.add_argument("--no-smooth", action="store_true", help="skip the Bézier smoothing")
    p.add_argument("--shortcut", metavar="METHOD", default="pull", choices=SHORTCUT_METHODS,
                   help="shortcut the planner's path before smoothing: pull (batched string pulling, default), "
                        "ompl (OMPL's PathSimplifier.reduceVertices) or none")
    p.set_defaults(func=run)


def _with_progress(fn, seconds: float):
    """Run ``fn()`` while a progress bar counts the planning time (only on a terminal)."""
    done = threading.Event()

    def tick(bar) -> None:
        t0 = time.perf_counter()
        while not done.wait(0.1):
            bar.n = min(seconds, round(time.perf_counter() - t0, 1))
            bar.refresh()

    if not sys.stderr.isatty() or seconds < 2.0:
        return fn()
    with tqdm(total=seconds, unit="s", desc="planning", leave=False,
              bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} s") as bar:
        th = threading.Thread(target=tick, args=(bar,), daemon=True)
        th.start()
        try:
            return fn()
        finally:
            done.set()
            th.join()


def run(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    name = check_planner_name(args.planner or sc.planner.name)
    out = Path(args.out) if args.out else Path(f"plan-{sc.name}")
    cmap = centre_map(sc) if sc.mission.mode == "formation" else None
    why = unreachable_reason(sc, cmap)  # told at once, before any output or planning
    if why:
        print(f"formplan plan: {why}", file=sys.stderr)
        return 1
    with staged_output(out, OUTPUTS, args.force) as stage:  # refused or unwritable: before any planning
        solved = _plan(args, sc, name, stage, cmap)
    print(f"wrote           {out / 'plan.json'}, {out / 'path.png'}")
    if not solved:
        print("no path found", file=sys.stderr)
        return 1
    return 0


def _plan(args: argparse.Namespace, sc, name: str, out: Path, cmap: CentreMap | None = None) -> bool:
    """Plan, smooth, print the summary and write plan.json and path.png into ``out``; True when solved."""
    # here, not at the top: every CLI start imports this module, and the report's matplotlib is a
    # measured part of that start-up (the planning stack is loaded at start-up by other commands anyway)
    from formplan.report import plot_plan

    ou.setLogLevel(ou.LOG_WARN)
    prob = build_problem(sc)
    time_limit = float(args.time if args.time is not None else sc.planner.time_limit)
    res = _with_progress(lambda: plan(sc, name, time_limit=time_limit, seed=args.seed,
                                      stop_at_first=args.first, problem=prob, shortcut=args.shortcut, centre=cmap),
                         time_limit)
    sm = None
    if res.solved and sc.planner.smooth and not args.no_smooth:
        sm = smooth_path(res.path, prob.checker, prob.reach, SmoothingSettings.for_scenario(sc))

    def fmt(v, spec=".3f", unit=""):
        return "-" if v is None else f"{v:{spec}}{unit}"

    print(f"scenario        {sc.name}")
    print(f"planner         {res.planner}  "
          f"(seed {res.seed}, {time_limit:g} s{' , first solution' if args.first else ''})")
    if res.ran_with:
        print(f"settings        {res.ran_with}")
    print(f"status          {res.status}" + ("" if res.solved or not len(res.path) else
                                             ("  (path failed the fine re-check)" if res.status == "EXACT_SOLUTION"
                                              else "  (approximate: does not reach the goal)")))
    if res.message:
        print(f"note            {res.message}")
    for place in res.narrow:
        print(f"narrow          {place.describe(sc.mission.clearance)}")
    print(f"first solution  {fmt(res.time_to_first_solution, '.3f', ' s')}   iterations {fmt(res.iterations, 'd')}"
          f"   tree {fmt(None if res.tree is None else len(res.tree.states), 'd')} nodes")
    if len(res.path):
        extra = ""
        if res.path.shape[1] > 2:
            extra = f", scale {res.path[:, 3].min():.2f}..{res.path[:, 3].max():.2f}"
        if res.raw_path is not None:
            print(f"raw path        {len(res.raw_path)} waypoints, length {res.raw_length:.2f} m")
        label = f"shortcut ({res.shortcut})" if res.raw_path is not None else "raw path"
        print(f"{label:<16}{len(res.path)} waypoints, length {res.length:.2f} m, cost {fmt(res.cost, '.2f')}, "
              f"min clearance {res.min_clearance:.3f} m{extra}"
              + (f", {res.shortcut_time:.2f} s" if res.raw_path is not None else ""))
    if sm is not None:
        print(f"smoothed        length {sm.length_after:.2f} m, "
              f"max curvature {fmt(sm.max_curvature_after, '.3f', ' 1/m')}, "
              f"min clearance {sm.min_clearance_after:.3f} m, {sm.fallbacks} corner(s) cut less, "
              f"{'all samples valid' if sm.valid else 'INVALID SAMPLES'}, {sm.time:.2f} s")
        if res.path.shape[1] > 2:
            print(f"rates           heading {sm.max_heading_rate:.3f} rad/m, scale {sm.max_scale_rate:.4f} 1/m"
                  + (f", turn at the goal {sm.goal_turn:.2f} rad" if sm.goal_turn else "")
                  + (f", limits relaxed at {sm.rate_relaxed} samples" if sm.rate_relaxed else ""))
    doc = {"scenario": sc.name, "time_limit": time_limit, "stop_at_first": bool(args.first),
           "plan": res.to_dict(), "smoothed": None if sm is None else sm.to_dict()}
    (out / "plan.json").write_text(json.dumps(doc, indent=1))
    plot_plan(sc, res, sm, out / "path.png", checker=prob.checker)
    return bool(res.solved)
