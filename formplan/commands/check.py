"""``formplan check SCENARIO``: load, validate and summarise a scenario."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from formplan.errors import ScenarioError
from formplan.planning import centre_map, unreachable_reason
from formplan.scenario import load_scenario
from formplan.sensing import SHIELDING_NOTE


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="validate a scenario and summarise it",
                       description="Load and validate a scenario (a built-in name or a YAML path), then print "
                                   "its bounds, obstacles, formation, and the validity and clearance of the "
                                   "formation at the start and goal poses, and whether any corridor joins start "
                                   "and goal at the formation's smallest footprint. Exit 2 with a one-line "
                                   "reason when the scenario is invalid, 1 when the goal is unreachable.")
    p.add_argument("scenario", metavar="SCENARIO", help="built-in name (see `formplan scenarios`) or YAML path")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario, check_poses=False)
    problems = {w: sc.describe_pose(w) for w in sc.mission.poses}
    f = sc.formation
    (x0, x1), (y0, y1) = sc.bounds
    kinds: dict[str, int] = {}
    for o in sc.world.obstacles:
        kinds[o.kind] = kinds.get(o.kind, 0) + 1
    print(f"scenario   {sc.name}" + (f"  ({sc.path})" if sc.path else ""))
    print(f"bounds     x [{x0:g}, {x1:g}]  y [{y0:g}, {y1:g}] m")
    print(f"obstacles  {len(sc.world.obstacles)} (" + ", ".join(f"{v} {k}" for k, v in sorted(kinds.items())) + ")")
    print(f"formation  {f.n} robots, {len(f.edges)} edges, leaders {list(f.leaders)}, radius {f.robot_radius:g} m")
    print(f"mission    mode {sc.mission.mode}, scale range {list(sc.mission.scale_range)}")
    shield = sc.radiation.shielding
    if shield is not None:
        note = "the search's posterior models it" if sc.mission.mode == "search" else SHIELDING_NOTE
        print(f"shielding  default {shield.default}, {len(shield.obstacles)} obstacle(s) named; {note}")
    if sc.mission.mode == "search":
        s = sc.search
        region = "the whole map" if s.region is None else f"a {len(s.region)}-point polygon"
        print(f"search     {s.strategy} over {region}; stop at a {s.level:.0%} radius <= {s.stop_radius:g} m, "
              f"budgets {s.time_budget:g} s and {s.dose_budget:g} µSv per robot")
    for which in sc.mission.poses:
        pose = sc.pose(which)
        state = "valid" if problems[which] is None else f"INVALID: {problems[which]}"
        print(f"{which:<10} {np.array2string(pose, precision=3)}  {state}, "
              f"clearance {sc.checker.clearance(pose):.3f} m")
    if any(problems.values()):
        which = next(w for w, p in problems.items() if p)
        raise ScenarioError(f"pose in collision: {problems[which]}", f"mission.{which}")
    if sc.mission.mode == "formation":
        cm = centre_map(sc)
        why = unreachable_reason(sc, cm)
        free = float(np.mean(cm.free())) * 100
        print(f"corridor   {'goal reachable' if why is None else 'goal UNREACHABLE'} at the smallest footprint "
              f"({free:.0f} % of the map's {cm.h:g} m cells free for the centre)")
        if why:
            print(f"formplan check: {why}", file=sys.stderr)
            return 1
    return 0
