"""Search for a leak nobody has located: expected information per second against a lawnmower sweep.

Both strategies drive the same formation with the same planner, detectors, posterior and stopping rule
(the ``level`` credible disc's radius at most ``stop_radius``); only the choice of the next target
differs. The placements are seeded: on the paper's plant (``search-plant``, start south of the wall)
and on generated plants of the planning suite (``benchmarks/plants.py``), sources in the open, behind a
wall (the straight ray from the start crosses a wall: the first readings see only background), inside
a round tank (at most 1 m deep) and, on some plants, two sources. Walls and boxes are concrete, round
obstacles steel; the posterior models the shielding and assumes one source.

A placement is *localised* when the search's stopping rule held, the estimate is within 1 m of the
nearest true source and that source lies inside the reported credible disc. Time to localise counts the
simulated driving time; a search that never localises counts as its time budget (so the median is a
lower bound on the failures' time). The figures printed: success rates, median time to localise of each
strategy and their ratio over the same placements, the largest dose against the budget, the smallest
robot-obstacle clearance (contact-free when positive) and the kinds of failure.

    python benchmarks/bench_search.py                      # 32 placements, both strategies, 2 workers
    python benchmarks/bench_search.py --placements 8 --workers 1 --json out.json
    python benchmarks/bench_search.py --only 6 7 8 24 25 26 --strategies information   # the in-tank ones
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from formplan.scenario import builtin_path, read_yaml, scenario_from_dict  # noqa: E402

#: Strength range of the placed sources [Bq] (log-uniform).
STRENGTHS = (3.0e8, 3.0e9)
#: Attenuation of a round tank [1/m]: water at 662 keV (0.0857 cm²/g x 1 g/cm³). Obstacles are solid, so
#: a steel tank would be a solid steel cylinder, through which a source 0.5 m deep is invisible
#: (exp(-29)); a water-filled tank's steel shell is not modelled.
TANK_MU = 8.57
#: Every search's time budget [s]: a lawnmower needs about 1300 s to sweep the paper's plant at 10 m lanes.
TIME_BUDGET = 2400
#: Kinds of placement, cycled: one source in the open, behind a wall, inside a tank; two sources.
KINDS = ("open", "behind-wall", "in-tank", "open", "behind-wall", "two-sources")


def plant_documents(generated: int) -> list[dict]:
    """The search documents: ``search-plant`` and ``generated`` plants of the planning suite."""
    import plants  # benchmarks/plants.py

    docs = [read_yaml(builtin_path("search-plant"))]
    for seed in range(generated):
        doc = plants.generate_plant(seed).scenario()
        doc["mission"].pop("goal", None)
        doc["mission"]["mode"] = "search"
        doc["name"] = f"{doc['name']}-search"
        docs.append(doc)
    for doc in docs:
        tanks = [o["name"] for o in doc["map"]["obstacles"] if o["type"] == "circle" and o.get("name")]
        doc["radiation"] = {**doc.get("radiation", {}), "sources": [],
                            "shielding": {"default": "concrete", "obstacles": {k: TANK_MU for k in tanks}}}
        doc["search"] = {**doc.get("search", {}), "time_budget": TIME_BUDGET}
    return docs


def _free_point(sc, rng, min_from_start: float) -> np.ndarray:
    (x0, x1), (y0, y1) = sc.world.bounds
    start = sc.pose("start")[:2]
    while True:
        p = np.array([rng.uniform(x0 + 2, x1 - 2), rng.uniform(y0 + 2, y1 - 2)])
        if sc.world.signed_distance(p[None])[0] > 1.0 and np.linalg.norm(p - start) >= min_from_start:
            return p


def place(doc: dict, kind: str, rng: np.random.Generator) -> dict:
    """A copy of ``doc`` with sources placed by ``kind``."""
    sc = scenario_from_dict(doc)
    field_shield = None
    from formplan.sensing import field_from_spec

    field_shield = field_from_spec(sc.radiation, sc.world, sc.obstacle_names)[0].shielding
    start = sc.pose("start")[:2]
    sources = []
    if kind == "in-tank":
        tanks = [o for o in sc.world.obstacles if o.kind == "circle" and o.radius >= 1.0]
        if tanks:
            t = tanks[int(rng.integers(len(tanks)))]
            a = rng.uniform(0, 2 * math.pi)
            depth = rng.uniform(0.1, 0.5)
            sources.append(np.asarray(t.center) + (t.radius - depth) * np.array([math.cos(a), math.sin(a)]))
        else:
            kind = "behind-wall"
    if kind == "behind-wall":
        for _ in range(2000):
            p = _free_point(sc, rng, 20.0)
            if field_shield.transmission(p, start[None])[0] < 1e-3:
                sources.append(p)
                break
    if kind in ("open", "two-sources") or not sources:
        sources.append(_free_point(sc, rng, 20.0))
    if kind == "two-sources":
        while True:
            q = _free_point(sc, rng, 20.0)
            if np.linalg.norm(q - sources[0]) >= 15.0:
                sources.append(q)
                break
    out = json.loads(json.dumps(doc))
    out["radiation"]["sources"] = [{"position": [round(float(p[0]), 3), round(float(p[1]), 3)],
                                    "strength": float(np.exp(rng.uniform(*np.log(STRENGTHS))))} for p in sources]
    return out


def run_one(job: tuple[int, str, str, dict]) -> dict:
    """One search; the figures of :func:`main`."""
    from ompl import util as ou

    from formplan.search import run_search

    ou.setLogLevel(ou.LOG_ERROR)
    k, kind, strategy, doc = job
    sc = scenario_from_dict(doc)
    t0 = time.perf_counter()
    r = run_search(sc, strategy=strategy)
    e = r.estimate
    ok = bool(r.localised and e["error_m"] is not None and e["error_m"] <= 1.0 and e["inside_region"])
    return {"placement": k, "plant": sc.name, "kind": kind, "strategy": strategy, "success": ok,
            "localised": r.localised, "time_to_localise_s": r.time_to_localise, "error_m": e["error_m"],
            "inside_region": e["inside_region"], "radius_m": e["radius_m"], "failure": r.failure,
            "budget_s": sc.search.time_budget, "max_dose_uSv": float(r.dose[-1].max()) if len(r.dose) else 0.0,
            "dose_budget_uSv": r.dose_budget, "min_clearance_m": r.min_clearance, "distance_m": r.distance,
            "sources": doc["radiation"]["sources"], "wall_s": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--placements", type=int, default=32, help="number of seeded placements (default 32)")
    ap.add_argument("--generated", type=int, default=2, help="generated plants besides search-plant (default 2)")
    ap.add_argument("--strategies", nargs="+", default=["information", "lawnmower"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", type=int, nargs="+", metavar="K",
                    help="run only these placements (numbered as in the full run, so the same sources)")
    ap.add_argument("--json", metavar="FILE", help="write every run's figures here")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    docs = plant_documents(args.generated)
    jobs = []
    for k in range(args.placements):
        doc = docs[k % len(docs)]
        kind = KINDS[(k // len(docs)) % len(KINDS)]
        placed = place(doc, kind, rng)   # every placement is drawn, so --only keeps the same sources
        if args.only is None or k in args.only:
            jobs += [(k, kind, s, placed) for s in args.strategies]
    t0 = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for r in pool.map(run_one, jobs):   # in order; one line per search as it ends
            rows.append(r)
            when = f"{r['time_to_localise_s']:.0f} s" if r["success"] else f"failed ({r['failure']})"
            print(f"  [{len(rows)}/{len(jobs)}] {r['plant']} {r['kind']} {r['strategy']}: {when}",
                  file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1, default=float) + "\n")
    n_placed = len({r["placement"] for r in rows})
    print(f"{n_placed} placements on {len(docs)} plants, {len(rows)} searches in {wall:.0f} s wall")
    by = {s: [r for r in rows if r["strategy"] == s] for s in args.strategies}
    med = {}
    for s, rs in by.items():
        ok = [r for r in rs if r["success"]]
        t = [r["time_to_localise_s"] if r["success"] else r["budget_s"] for r in rs]
        med[s] = float(np.median(t))
        over = sum(r["max_dose_uSv"] > r["dose_budget_uSv"] for r in rs)
        print(f"{s:<12} success {len(ok)}/{len(rs)} ({len(ok) / len(rs):.0%}); median time to localise "
              f"{med[s]:.0f} s (failures at the budget); largest dose {max(r['max_dose_uSv'] for r in rs):.3g} µSv, "
              f"{over} over budget; min clearance {min(r['min_clearance_m'] for r in rs):.3f} m")
        for kind in dict.fromkeys(r["kind"] for r in rs):
            kk = [r for r in rs if r["kind"] == kind]
            print(f"    {kind:<12} {sum(r['success'] for r in kk)}/{len(kk)}")
        for r in rs:
            if not r["success"]:
                print(f"    failed: placement {r['placement']} {r['plant']} {r['kind']}: {r['failure']}; "
                      f"error {r['error_m']} m, radius {r['radius_m']:.3g} m, inside {r['inside_region']}")
    if "information" in med and "lawnmower" in med:
        pairs = [(a, b) for a in by["information"] for b in by["lawnmower"] if a["placement"] == b["placement"]]
        ratio = [(a["time_to_localise_s"] if a["success"] else a["budget_s"]) /
                 (b["time_to_localise_s"] if b["success"] else b["budget_s"]) for a, b in pairs]
        print(f"median time ratio information / lawnmower: {med['information'] / med['lawnmower']:.2f} "
              f"(per placement: median {np.median(ratio):.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
