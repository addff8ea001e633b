"""The planning figure (the paper's Fig. 6): map, search tree, raw and smoothed path, formation footprints.

Plots read the result objects; they never recompute a plan.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def draw_world(ax: Any, world: Any) -> None:
    """Draw the map bounds and every obstacle of ``world`` on ``ax``."""
    from matplotlib.patches import Circle, Polygon, Rectangle

    (x0, x1), (y0, y1) = world.bounds
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=1.0, ec="0.3"))
    for o in world.obstacles:
        if o.kind == "circle":
            ax.add_patch(Circle(o.center, o.radius, fc="0.55", ec="0.25", lw=0.6))
        else:
            ax.add_patch(Polygon(o.vertices, closed=True, fc="0.55", ec="0.25", lw=0.6))
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")


def draw_footprints(ax: Any, checker: Any, poses: np.ndarray, every: int, color: str = "tab:blue") -> None:
    """Robots (discs of the robot radius) of the formation at every ``every``-th pose."""
    from matplotlib.patches import Circle

    if len(poses) == 0:
        return
    idx = np.unique(np.r_[np.arange(0, len(poses), max(1, every)), len(poses) - 1])
    r = float(getattr(checker, "radius", 0.3)) or 0.3
    for i in idx:
        p = checker.positions(poses[i])
        for c in p:
            ax.add_patch(Circle(c, r, fc=color, ec="none", alpha=0.45))
        if len(p) > 2:
            ax.plot(*np.r_[p, p[:1]].T, color=color, lw=0.3, alpha=0.5)


def plot_plan(scenario: Any, result: Any, smooth: Any | None, path: str | Path, checker: Any | None = None,
              footprints: int = 12) -> Path:
    """Write the planning figure to ``path`` (PNG) and return the path.

    Parameters
    ----------
    scenario:
        The scenario (its ``world``, start and goal).
    result:
        A :class:`~formplan.planning.PlanResult` (tree, raw waypoints).
    smooth:
        A :class:`~formplan.smoothing.SmoothResult` or ``None``.
    path:
        Output file.
    checker:
        Places the robots for the footprints (default: the scenario's).
    footprints:
        About how many formation footprints to draw along the path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    checker = checker or scenario.checker
    fig, ax = plt.subplots(figsize=(8, 8))
    draw_world(ax, scenario.world)
    tree = result.tree
    if tree is not None and len(tree.states) > 1:
        from matplotlib.collections import LineCollection

        e = tree.edges()[:, :, :2]
        ax.add_collection(LineCollection(e, colors="tab:green", linewidths=0.3, alpha=0.5, label="tree"))
    if len(result.path):
        ax.plot(result.path[:, 0], result.path[:, 1], "--", color="tab:red", lw=1.2, label="planned (raw)")
    poses = smooth.poses if smooth is not None else result.path
    if smooth is not None:
        ax.plot(poses[:, 0], poses[:, 1], "-", color="tab:blue", lw=1.6, label="Bézier smoothed")
    if len(poses) and poses.shape[1] > 2:
        length = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1))]
        marks = np.searchsorted(length, np.linspace(0, length[-1], footprints))
        idx = np.unique(np.clip(marks, 0, len(poses) - 1))
        draw_footprints(ax, checker, poses[idx], 1)
    s, g = scenario.pose("start"), scenario.pose("goal")
    ax.plot(*s[:2], "o", color="magenta", ms=8, label="start")
    ax.plot(*g[:2], "o", color="limegreen", ms=8, mec="k", label="goal")
    title = f"{scenario.name}: {result.planner}, {result.status.lower().replace('_', ' ')}"
    if len(result.path):
        title += f", length {result.length:.1f} m"
    ax.set_title(title)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="lower right", fontsize=8)
    out = Path(path)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out
