"""Benchmark APF-RRT* against stock OMPL RRT* on the same problem and checker.

Usage::

    python benchmarks/bench_planner.py [--scenario table1] [--seeds 30] [--time 1.0] [--limit 5] [--cap 1.5]
        [--shortcut none]

For every seed the planners run interleaved (APF-RRT* with eq. (8) as printed, APF-RRT* with its
field saturated at ``--cap`` steps, goal-biased RRT* without the field, stock C++ RRT*), in two
settings:

- ``paper``: step 3, goal bias 0.3 (the paper's Table 1 settings);
- ``ompl``:  OMPL's defaults (step 20 % of the space's extent, goal bias 0.05) for every planner.

Two runs per planner and seed:

1. time to first solution: the objective's cost threshold is infinite, so every planner returns at
   its first exact solution (stock RRT* only publishes a solution when ``solve`` returns; the same
   rule holds for ours). Wall time of ``solve`` [s], iterations, and the solution's minimum
   clearance, re-checked at fine resolution with the scenario's true checker.
2. final cost at a fixed time: anytime planning for ``--time`` seconds; path cost and minimum
   clearance.

Lengths, costs and clearances are those of the planner's own path: ``formplan.planning.plan`` shortcuts
a path by default (string pulling that keeps up to ``mission.clearance``), which would measure the
shortcut instead of the planner (``--shortcut pull`` shows that path's figures).

Everything runs on one ``SpaceInformation`` with the same validity checker and motion validator. The
motion validator's checker answers a motion in one compiled call
(:meth:`~ompl_planners.apfrrtstar.planar.PlanarObstacles.motion_verdict`); stock RRT* reaches it through
OMPL's C++-to-Python callback for every motion, APF-RRT* calls the same kernel from its compiled loop
(:mod:`ompl_planners.apfrrtstar.planar`), which is where the two differ in cost. Medians are printed side
by side with the planner's targets: time to first solution no worse than stock RRT*'s, at least 20x the
paper's MATLAB time, twice stock RRT*'s clearance.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ompl import util as ou  # noqa: E402

from formplan.planning import build_problem, plan
from formplan.scenario import load_scenario

MATLAB_TTFS = 0.727  # the paper's mean time at p_threshold = 0.3 (Table 1) [s]
#: (row, planner, extra options): APF-RRT* with eq. (8) as printed, with its field saturated at
#: ``max_repulsion`` steps (the departure ``apf_options`` already uses for formations; ``--cap``), the
#: same planner without the field, and OMPL's C++ RRT*.
PLANNERS = (("apfrrtstar", "apfrrtstar", {"max_repulsion": None}), ("apfcapped", "apfrrtstar", "cap"),
            ("gbrrtstar", "gbrrtstar", {}), ("rrtstar", "rrtstar", {}))
LABELS = {"apfrrtstar": "APF-RRT* (ours)", "apfcapped": "APF-RRT*, capped", "gbrrtstar": "GB-RRT* (ours)",
          "rrtstar": "RRT* (OMPL C++)"}


def settings_for(kind: str, extent: float, args: argparse.Namespace) -> dict:
    apf = {k: v for k, v in (("k_rep", args.k_rep), ("influence_range", args.influence)) if v is not None}
    if kind == "paper":
        return {"range": 3.0, "goal_bias": 0.3, **apf}
    return {"range": 0.2 * extent, "goal_bias": 0.05, **apf}


def run_planner(sc, name: str, prob, seed: int, time_limit: float, first: bool, shortcut: str = "none",
                **options):
    """One seeded run of planner ``name`` on the shared problem ``prob``: a ``PlanResult`` whose length and
    clearance are the planner's own path (``shortcut="none"``) unless a shortcut method is named."""
    return plan(sc, name, time_limit=time_limit, seed=seed, stop_at_first=first, problem=prob, max_iterations=None,
                shortcut=shortcut, **options)


def run(args: argparse.Namespace) -> int:
    ou.setLogLevel(ou.LOG_NONE)
    sc = load_scenario(args.scenario)
    prob = build_problem(sc)
    extent = float(prob.space.getMaximumExtent())
    kinds = ("paper", "ompl") if args.settings == "both" else (args.settings,)
    rows: dict[tuple[str, str], dict[str, list]] = {}
    t_start = time.perf_counter()
    load_start = os.getloadavg()
    for kind in kinds:
        opts = settings_for(kind, extent, args)
        for seed in range(1, args.seeds + 1):
            for key, name, extra in PLANNERS:  # interleaved: drifts in machine load hit every planner alike
                popts = {**opts, **({"max_repulsion": args.cap} if extra == "cap" else extra)}
                r = run_planner(sc, name, prob, seed, args.limit, True, args.shortcut, **popts)
                row = rows.setdefault((kind, key), {k: [] for k in ("ttfs", "cpu", "iters", "clr1", "cost",
                                                                    "clr", "ok", "len1")})
                row["ok"].append(r.solved)
                row["ttfs"].append(r.solve_time if r.solved else np.nan)
                row["cpu"].append(r.cpu_time if r.solved else np.nan)
                row["iters"].append(r.iterations if r.iterations is not None else np.nan)
                row["clr1"].append(r.min_clearance if r.solved else np.nan)
                row["len1"].append(r.length if r.solved else np.nan)
                if args.time > 0:
                    f = run_planner(sc, name, prob, seed, args.time, False, args.shortcut, **popts)
                    row["cost"].append(f.cost if f.solved else np.nan)
                    row["clr"].append(f.min_clearance if f.solved else np.nan)
            print(f"  {kind} seed {seed}/{args.seeds} done ({time.perf_counter() - t_start:.0f} s)", file=sys.stderr)

    def med(v):
        v = [x for x in v if x == x]
        return statistics.median(v) if v else float("nan")

    load_end = os.getloadavg()
    print(f"\nscenario {sc.name}: {args.seeds} seeds per planner and setting, first-solution limit {args.limit:g} s, "
          f"fixed time {args.time:g} s, same checker for all, shortcut {args.shortcut}; {os.cpu_count()} cores, "
          "load average (1, 5, 15 min) "
          f"{', '.join(f'{x:.1f}' for x in load_start)} at the start, {', '.join(f'{x:.1f}' for x in load_end)} "
          "at the end\n")
    head = (f"{'setting':<7} {'planner':<18} {'solved':>7} {'ttfs med [ms]':>14} {'cpu med [ms]':>13} "
            f"{'iters med':>10} {'length':>8} "
            f"{'min clr@1st':>12} {'cost@T':>8} {'min clr@T':>10}")
    print(head)
    print("-" * len(head))
    for kind in kinds:
        for key, _, _ in PLANNERS:
            r = rows[(kind, key)]
            label = LABELS[key]
            print(f"{kind:<7} {label:<18} {sum(r['ok']):>3}/{len(r['ok']):<3} {1e3 * med(r['ttfs']):>14.1f} "
                  f"{1e3 * med(r['cpu']):>13.1f} "
                  f"{med(r['iters']):>10.0f} {med(r['len1']):>8.1f} {med(r['clr1']):>12.3f} "
                  f"{med(r['cost']) if r['cost'] else float('nan'):>8.1f} "
                  f"{med(r['clr']) if r['clr'] else float('nan'):>10.3f}")
    for kind in kinds:
        b = rows[(kind, "rrtstar")]
        tb, cb = med(b["ttfs"]), med(b["clr1"])
        for key in ("apfrrtstar", "apfcapped", "gbrrtstar"):
            a = rows[(kind, key)]
            ta, ca = med(a["ttfs"]), med(a["clr1"])
            print(f"\ntargets at {'the paper' if kind == 'paper' else 'OMPL'}'s settings, {LABELS[key]}"
                  + {"apfcapped": f" (max_repulsion {args.cap:g})", "apfrrtstar": " (eq. 8 as printed)",
                     "gbrrtstar": " (no field)"}[key])
            print(f"  ttfs APF-RRT* / stock RRT*        {ta / tb:6.2f}x   (target <= 1.0x; wall time, medians "
                  f"{1e3 * ta:.1f} vs {1e3 * tb:.1f} ms)")
            print(f"  same, CPU time                    {med(a['cpu']) / med(b['cpu']):6.2f}x")
            print(f"  iterations to first solution      {med(a['iters']):6.0f}    (stock RRT*: {med(b['iters']):.0f})")
            if sc.name == "table1" and kind == "paper":
                print(f"  speed-up vs MATLAB 0.727 s        {MATLAB_TTFS / ta:6.1f}x   (target >= 20x; stock RRT*: "
                      f"{MATLAB_TTFS / tb:.1f}x)")
            print(f"  min clearance APF-RRT* / RRT*     {ca / cb if cb > 0 else float('inf'):6.2f}x   (target >= 2x; "
                  f"first solutions, medians {ca:.3f} vs {cb:.3f} m)")
            if a["clr"] and b["clr"]:
                fa, fb = med(a["clr"]), med(b["clr"])
                print(f"  min clearance at {args.time:g} s              {fa / fb if fb > 0 else float('inf'):6.2f}x   "
                      f"(medians {fa:.3f} vs {fb:.3f} m)")
    return 0


def parser() -> argparse.ArgumentParser:
    """The command line (defaults: table1, 30 seeds, the planner's own path)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="table1", help="scenario name or YAML path (default: table1)")
    p.add_argument("--seeds", type=int, default=30, help="seeds per planner and setting (default 30)")
    p.add_argument("--time", type=float, default=1.0, help="fixed time for the final-cost run [s]; 0 skips it")
    p.add_argument("--limit", type=float, default=5.0, help="time limit of a first-solution run [s]")
    p.add_argument("--settings", choices=("paper", "ompl", "both"), default="both")
    p.add_argument("--k-rep", type=float, default=None, help="APF k_rep (default: the scenario's)")
    p.add_argument("--influence", type=float, default=None, help="APF influence range R [m] (default: the scenario's)")
    p.add_argument("--cap", type=float, default=1.5,
                   help="max_repulsion of the capped APF-RRT* row, in steps (default 1.5, table1's setting)")
    p.add_argument("--shortcut", choices=("none", "pull", "ompl"), default="none",
                   help="measure the planner's own path (none, the default) or the path formplan plan returns "
                        "after shortcutting it (pull, ompl)")
    return p


def main(argv: list[str] | None = None) -> int:
    return run(parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
