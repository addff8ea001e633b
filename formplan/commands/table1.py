"""``formplan table1``: reproduce the paper's Table 1 (p_threshold 0.1 ... 0.5) on the Table 1 map.

The paper (Sec. 4, Table 1) runs its goal-biased APF-RRT* 50 times per p_threshold on a 100 x 100
map, step 3, at most 1000 iterations, from (1, 1) to (100, 100), and reports the mean time, path
length and iterations until the path is found. We run ours the same way through the benchmark
harness: the first-solution solve (the planner stops at its first exact solution), capped at the
scenario's ``max_iterations``, and print our means beside the paper's. The paper does not publish
its obstacles (``table1`` is our reconstruction) and ran MATLAB, so absolute numbers differ; the
comparison that means something is the *trend* over p_threshold, which the report states step by
step, with the step's significance (difference of means against twice its standard error).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from formplan.commands import _args
from formplan.commands._output import staged_output
from formplan.planning import BenchmarkInputError, ScenarioProblemFactory
from ompl_planners.benchmark import (BenchmarkError, BenchmarkInterrupted, BenchmarkRequest, PlannerConfig,
                                     run_benchmark)

#: The paper's Table 1: p_threshold -> (mean time [s], mean path length, mean iterations).
PAPER = {0.1: (1.331, 165.682, 295.660), 0.2: (0.985, 168.176, 245.880), 0.3: (0.7270, 164.859, 213.060),
         0.4: (0.7598, 166.304, 262.540), 0.5: (0.7903, 165.063, 290.900)}
OUTPUTS = ("table1.md", "table1.json", "table1.log", "table1.db")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("table1", help="reproduce the paper's Table 1 (p_threshold sweep) beside the paper's values",
                       description="Run APF-RRT* RUNS times for each p_threshold 0.1 ... 0.5 on the Table 1 map "
                                   "(first-solution solves, at most max_iterations iterations, step 3) and write "
                                   "DIR/table1.md and DIR/table1.json with our mean time, path length and "
                                   "iterations beside the paper's, and whether the trends agree; also "
                                   "DIR/table1.log and DIR/table1.db (OMPL log and Planner Arena database).")
    p.add_argument("--runs", type=_args.count(1, 10**6), default=50,
                   help="runs per p_threshold (default 50, as in the paper)")
    p.add_argument("--out", default="table1", metavar="DIR", help="output directory (default: table1)")
    p.add_argument("--scenario", default="table1", help="scenario (default: the built-in table1 map)")
    p.add_argument("--time", type=_args.seconds, default=None, metavar="T",
                   help="time limit per run [s] (default: the scenario's planner.time_limit; "
                        "the iteration cap normally ends a failed run first)")
    p.add_argument("--seed", type=_args.seed, default=1, help="base seed in [0, 2^32) (default 1)")
    p.add_argument("--workers", type=_args.count(0, 256), default=1, metavar="K",
                   help="worker processes (default 1; 0 = in this process); parallel runs disturb timing")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    probe = ScenarioProblemFactory(args.scenario)
    sc = probe.load()
    max_it = sc.planner.max_iterations
    factory = ScenarioProblemFactory(args.scenario, max_iterations=max_it, smooth=False)
    time_limit = float(args.time if args.time is not None else sc.planner.time_limit)
    try:
        request = BenchmarkRequest(time_limit=time_limit, runs=args.runs, seed=args.seed, first_solution=True,
                                   anytime=False, experiment=f"{sc.name}-p_threshold")
    except BenchmarkError as exc:
        raise BenchmarkInputError(str(exc)) from None
    configs = [PlannerConfig("apfrrtstar", (("goal_bias", p), ("range", sc.planner.range)),
                             label=f"APFRRTstar_p{p:.1f}")
               for p in PAPER]
    if args.workers > 1:
        print("formplan table1: warning: parallel runs share cores; times are disturbed", file=sys.stderr)
    # the old outputs (--force) are replaced only once the new ones are complete
    with staged_output(out, OUTPUTS, args.force) as stage:
        with tqdm(total=len(configs) * args.runs, unit="run", desc="table1", file=sys.stderr,
                  disable=not sys.stderr.isatty()) as bar:
            try:
                result = run_benchmark(factory, configs, request, workers=args.workers,
                                       progress=lambda r: bar.update(1))
            except BenchmarkInterrupted as stop:
                # the table needs every run: nothing is written (the staging directory goes, an earlier
                # result stays), and the interrupt (Ctrl-C, or SIGTERM as Terminated) goes on to the CLI
                interrupt = stop.__context__
                raise (interrupt if isinstance(interrupt, KeyboardInterrupt) else KeyboardInterrupt()) from None
        result.to_database(stage / "table1.db", stage / "table1.log")
        report = build_report(result, sc.name, max_it, sc.planner.range)
        (stage / "table1.json").write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
        md = render_markdown(report)
        (stage / "table1.md").write_text(md)
    print(md)
    return 0


# ----------------------------------------------------------------------------- the report
def _stats(x: np.ndarray) -> dict[str, float | None]:
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {"mean": None, "std": None, "sem": None, "median": None}
    sd = float(np.std(x, ddof=1)) if len(x) > 1 else 0.0
    return {"mean": float(np.mean(x)), "std": sd, "sem": sd / math.sqrt(len(x)), "median": float(np.median(x))}


def _trend(values: list[float | None], sems: list[float | None], paper: list[float]) -> dict[str, Any]:
    steps = []
    for k in range(len(paper) - 1):
        pd_ = paper[k + 1] - paper[k]
        a, b = values[k], values[k + 1]
        if a is None or b is None:
            steps.append({"from": k, "paper": "up" if pd_ > 0 else "down", "ours": None, "significant": False,
                          "agrees": None})
            continue
        d = b - a
        se = math.hypot(sems[k] or 0.0, sems[k + 1] or 0.0)
        steps.append({"from": k, "paper": "up" if pd_ > 0 else "down", "ours": "up" if d > 0 else "down",
                      "difference": d, "significant": bool(abs(d) > 2 * se), "agrees": (d > 0) == (pd_ > 0)})
    ours_valid = [v for v in values if v is not None]
    best = int(np.nanargmin([np.nan if v is None else v for v in values])) if ours_valid else None
    return {"steps": steps, "argmin_ours": best, "argmin_paper": int(np.argmin(paper))}


def build_report(result: Any, scenario: str, max_iterations: int | None, step: float) -> dict[str, Any]:
    """Our Table 1 from a benchmark result (one configuration per p_threshold), with the paper's values
    and the trend comparison; JSON-ready."""
    ps = list(PAPER)
    rows = []
    for i, p in enumerate(ps):
        recs = result.runs_of(i)
        found = sum(1 for r in recs if r.values.get("first solution found"))
        t = _stats(result.column(i, "time to first solution"))
        length = _stats(result.column(i, "first solution length"))
        it = _stats(result.column(i, "first solution iterations"))
        rows.append({"p_threshold": p, "runs": len(recs), "found": found,
                     "crashes": sum(1 for r in recs if r.status == "CRASH"),
                     "time": t, "length": length, "iterations": it,
                     # every run, a failed one with the time / iterations it spent before giving up
                     # (the iteration cap): the cost of one attempt, free of survivorship bias
                     "time_all": _stats(result.column(i, "time")),
                     "iterations_all": _stats(result.column(i, "iterations")),
                     "paper": dict(zip(("time", "length", "iterations"), PAPER[p]))})
    trends = {}
    for key, j in (("time", 0), ("length", 1), ("iterations", 2), ("time_all", 0), ("iterations_all", 2)):
        trends[key] = _trend([r[key]["mean"] for r in rows], [r[key]["sem"] for r in rows],
                             [PAPER[p][j] for p in ps])
    return {"scenario": scenario, "paper_source": "He, Huo, Lin 2025, Sec. 4, Table 1",
            "runs_per_setting": result.request.runs, "seed": result.request.seed,
            "time_limit": result.request.time_limit, "max_iterations": max_iterations, "step": step,
            "host": result.host, "rows": rows, "trends": trends, "verdict": _verdict(rows, trends, ps)}


def _verdict(rows: list[dict], trends: dict, ps: list[float]) -> list[str]:
    out = []
    fails = [(r["p_threshold"], r["runs"] - r["found"]) for r in rows if r["found"] < r["runs"]]
    if fails:
        out.append("Runs without a path within the iteration cap (left out of the means): "
                   + ", ".join(f"p={p:.1f}: {n}" for p, n in fails) + ".")
    if fails:
        rates = [100.0 * r["found"] / r["runs"] for r in rows]
        out.append("success rate by p_threshold: " + ", ".join(f"{p:.1f}: {x:.0f} %" for p, x in zip(ps, rates))
                   + ". The means over successful runs alone favour settings that fail more often (the hard runs "
                     "drop out); the 'all runs' columns count a failed run with what it spent until the cap.")
    for key, what in (("time", "mean time (successful runs)"), ("iterations", "mean iterations (successful runs)"),
                      ("time_all", "mean time (all runs)"), ("iterations_all", "mean iterations (all runs)")):
        tr = trends[key]
        if tr["argmin_ours"] is None:
            out.append(f"{what}: no run found a path.")
            continue
        agree = [s for s in tr["steps"] if s["agrees"]]
        sig_dis = [s for s in tr["steps"] if s["agrees"] is False and s["significant"]]
        pmin = ps[tr["argmin_ours"]]
        n_sig = sum(1 for s in tr["steps"] if s["significant"])
        head = (f"{what}: the paper's minimum is at p=0.3, ours at p={pmin:.1f} "
                f"({'matches' if tr['argmin_ours'] == tr['argmin_paper'] else 'does not match'}); "
                f"{len(agree)} of {len(tr['steps'])} steps move the paper's way, {n_sig} of our steps "
                "exceed twice their standard error")
        if sig_dis:
            head += "; against the paper, significantly: " + ", ".join(
                f"{ps[s['from']]:.1f}->{ps[s['from'] + 1]:.1f} ({s['ours']})" for s in sig_dis)
        out.append(head + ".")
    lengths = [r["length"]["mean"] for r in rows if r["length"]["mean"] is not None]
    if lengths:
        spread = (max(lengths) - min(lengths)) / (sum(lengths) / len(lengths))
        out.append(f"mean path length: the paper's varies by {100 * (168.176 - 164.859) / 165.6:.1f} % over p "
                   "(no trend); "
                   f"ours by {100 * spread:.1f} %, around {np.mean(lengths):.1f} m against the paper's 166 m "
                   "(our obstacles are a reconstruction: the paper does not publish its map).")
    out.append("Absolute times are not comparable: the paper ran MATLAB on an unnamed machine, we run Python with "
               "an exact geometric checker; compare the shape of the curve, not the seconds.")
    return out


def _cell(s: dict[str, float | None], digits: int = 3) -> str:
    if s["mean"] is None:
        return "–"
    return f"{s['mean']:.{digits}g} ± {s['sem']:.2g}"


def render_markdown(report: dict[str, Any]) -> str:
    """The report as a Markdown page (table beside the paper's, then the verdict)."""
    lines = [f"# Table 1 reproduced: p_threshold sweep on `{report['scenario']}`", "",
             f"APF-RRT*, {report['runs_per_setting']} runs per setting, step {report['step']:g}, at most "
             f"{report['max_iterations']} iterations, first-solution solves (stop at the first path), "
             f"time limit {report['time_limit']:g} s, seed {report['seed']}, host {report['host']}. "
             "Ours: mean ± standard error over the runs that found a path.", "",
             "| p_threshold | found | mean time [s] (ours) | paper | mean path length (ours) | paper | "
             "mean iterations (ours) | paper | mean time, all runs [s] | mean iterations, all runs |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in report["rows"]:
        pp = r["paper"]
        lines.append(f"| {r['p_threshold']:.1f} | {r['found']}/{r['runs']} | {_cell(r['time'])} | {pp['time']:.3f} | "
                     f"{_cell(r['length'], 4)} | {pp['length']:.1f} | {_cell(r['iterations'], 4)} | "
                     f"{pp['iterations']:.1f} | {_cell(r['time_all'])} | {_cell(r['iterations_all'], 4)} |")
    lines += ["", "## Where our trend matches the paper's and where not", ""]
    lines += [f"- {v}" for v in report["verdict"]]
    lines += ["", "Step by step (direction of the mean from one p_threshold to the next; * = more than twice "
                  "the standard error):", ""]
    ps = [r["p_threshold"] for r in report["rows"]]
    lines.append("| step | time: paper / ours | iterations: paper / ours | time, all runs: paper / ours | "
                 "iterations, all runs: paper / ours |")
    lines.append("| --- | --- | --- | --- | --- |")
    for k in range(len(ps) - 1):
        cells = []
        for key in ("time", "iterations", "time_all", "iterations_all"):
            s = report["trends"][key]["steps"][k]
            ours = "–" if s["ours"] is None else s["ours"] + ("*" if s["significant"] else "")
            cells.append(f"{s['paper']} / {ours}")
        lines.append(f"| {ps[k]:.1f} -> {ps[k + 1]:.1f} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
