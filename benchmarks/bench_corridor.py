"""The corridor planner against the pose-space APF-RRT* on the built-in and example plants.

Usage::

    python benchmarks/bench_corridor.py [--scenarios paper-plant,tests/data/two-rooms.yaml] [--seeds 5]
                                        [--time 10] [--planners corridor,apfrrtstar]

For every scenario, seed and planner: ``formplan.planning.plan`` stops at the first solution within
``--time`` seconds; the path is smoothed like ``formplan run`` does. Printed per run and as medians:
success (a verified path), wall time to the first verified path [s], raw and smoothed centre path
length [m] against a lower bound, the smallest robot-obstacle clearance along the smoothed path [m],
and the narrow places the corridor planner names.

The lower bound is the shortest centre path at the smallest footprint: A* over the centre map's
free cells with no clearance cost (``formplan.planning.corridor.grid_centre_path`` with a zero
weight), shortened by the same shortcutting; cells are a few centimetres coarse, so it is a close
estimate, not a proof.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from formplan.mission import smooth_path as mission_smooth  # noqa: E402
from formplan.planning import plan  # noqa: E402
from formplan.planning.corridor import CentreChecker, CentreCost, centre_map, grid_centre_path, shortcut  # noqa: E402
from formplan.scenario import load_scenario  # noqa: E402


def lower_bound(sc) -> float:
    """Shortest centre path [m] at the smallest footprint (module docstring)."""
    cm = centre_map(sc)
    cost = CentreCost(cm, 1.0, 1e-12)
    raw = grid_centre_path(cm, cost, sc.pose("start")[:2], sc.pose("goal")[:2])
    if not len(raw):
        return float("nan")
    p = shortcut(raw, CentreChecker(cm), cost)
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default="paper-plant,tests/data/two-rooms.yaml")
    ap.add_argument("--planners", default="corridor,apfrrtstar")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--time", type=float, default=10.0)
    args = ap.parse_args(argv)
    for name in [s for s in args.scenarios.split(",") if s]:
        sc = load_scenario(name)
        lb = lower_bound(sc)
        print(f"\n{sc.name}: lower bound of the centre path {lb:.1f} m")
        print(f"{'planner':<11} {'seed':>4} {'ok':>3} {'time s':>7} {'raw m':>7} {'smooth m':>8} {'ratio':>6} "
              f"{'min clr m':>9}  narrow places")
        for planner in [p for p in args.planners.split(",") if p]:
            rows = []
            for seed in range(1, args.seeds + 1):
                t0 = time.perf_counter()
                res = plan(sc, planner, time_limit=args.time, seed=seed, stop_at_first=True)
                t = time.perf_counter() - t0
                sm_len, clr = float("nan"), float("nan")
                if res.solved:   # smoothed as `formplan run` smooths (its fallback to the polyline included)
                    _, info = mission_smooth(sc, res.path)
                    sm_len, clr = info["length_m"], info["min_clearance_m"]
                rows.append((res.solved, t, res.length, sm_len, clr))
                narrow = "; ".join(p.describe(sc.mission.clearance) for p in res.narrow)
                print(f"{planner:<11} {seed:>4} {'yes' if res.solved else 'no':>3} {t:7.2f} {res.length:7.1f} "
                      f"{sm_len:8.1f} {sm_len / lb:6.3f} {clr:9.3f}  {narrow}")
            ok = [r for r in rows if r[0]]
            if ok:
                print(f"{planner:<11} {'med':>4} {len(ok)}/{len(rows)} {statistics.median(r[1] for r in ok):7.2f} "
                      f"{statistics.median(r[2] for r in ok):7.1f} {statistics.median(r[3] for r in ok):8.1f} "
                      f"{statistics.median(r[3] for r in ok) / lb:6.3f} {statistics.median(r[4] for r in ok):9.3f}")
            else:
                print(f"{planner:<11} {'med':>4} 0/{len(rows)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
