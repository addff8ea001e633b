"""A search mission's report: ``summary.json``, the posterior over time, the track, the doses, the animation.

Everything is read from a :class:`~formplan.search.SearchResult`; nothing is re-estimated here.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.animation import PillowWriter
from matplotlib.patches import Circle, Ellipse

from formplan.report.figures import _DPI, _save, draw_world

#: Files a search run writes.
SEARCH_OUTPUTS = ("summary.json", "search_posterior.png", "search_track.png", "search_uncertainty.png",
                  "search_dose.png", "search_animation.gif")


def search_summary(result) -> dict[str, Any]:
    """The plain-JSON summary of a search: estimate and its uncertainty, time to localise, distance
    driven, dose per robot, the legs and the wall times.

    Parameters
    ----------
    result:
        A :class:`~formplan.search.SearchResult`.
    """
    s = result.scenario.search
    dose = result.dose[-1] if len(result.dose) else np.zeros(result.scenario.formation.n)
    return {
        "scenario": result.scenario.name,
        "mode": "search",
        "strategy": result.strategy,
        "localised": result.localised,
        "time_to_localise_s": result.time_to_localise,
        "duration_s": result.duration,
        "distance_driven_m": result.distance,
        "failure": result.failure,
        "estimate": result.estimate,
        "true_sources": [{"x": float(p[0]), "y": float(p[1])} for p in result.sources],
        "stopping_rule": {"level": s.level, "stop_radius_m": s.stop_radius},
        "dose_per_robot_uSv": [float(v) for v in dose],
        "dose_budget_uSv": result.dose_budget,
        "within_dose_budget": bool(np.all(dose <= result.dose_budget)),
        "min_robot_obstacle_clearance_m": result.min_clearance,
        "readings": int(len(result.t)),
        "legs": [{"purpose": leg.purpose, "target": [float(v) for v in leg.target], "status": leg.status,
                  "length_m": leg.length, "start_s": leg.start_s, "end_s": leg.end_s, "plan_s": leg.plan_s}
                 for leg in result.legs],
        "settings": s.model_dump(),
        "model": "one source; robots placed on their timed reference (see formplan.search.run)",
        "timings_s": result.timings,
    }


def draw_region(ax, region, color: str = "cyan") -> None:
    """The credible disc (solid) and covariance ellipse (dashed) of a
    :class:`~formplan.sensing.CredibleRegion` on ``ax``."""
    ax.add_patch(Circle(region.center, region.radius, fill=False, ec=color, lw=1.2, zorder=7))
    ax.add_patch(Ellipse(region.center, 2 * region.axes[0], 2 * region.axes[1], angle=math.degrees(region.angle),
                         fill=False, ec=color, lw=0.8, ls="--", zorder=7))


def _track_until(result, t: float) -> np.ndarray:
    k = int(np.searchsorted(result.t, t, side="right"))
    return result.positions[:k].mean(axis=1) if k else np.zeros((0, 2))


def plot_posterior(result, path: Path) -> Path:
    """``search_posterior.png``: the particles (colour: weight), the credible region, the track so far
    and the true source(s), at the snapshots of the result."""
    snaps = result.snapshots
    if len(snaps) > 6:   # six, evenly spaced, the first and the last among them
        snaps = [snaps[i] for i in np.unique(np.linspace(0, len(snaps) - 1, 6).round().astype(int))]
    cols = min(3, len(snaps))
    rows = int(math.ceil(len(snaps) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 4 * rows), squeeze=False)
    for ax in axes.ravel()[len(snaps):]:
        ax.axis("off")
    for ax, (t, parts, w, region) in zip(axes.ravel(), snaps):
        draw_world(ax, result.scenario.world)
        ax.scatter(parts[:, 0], parts[:, 1], s=2, c=w, cmap="viridis", zorder=3)
        tr = _track_until(result, t)
        if len(tr):
            ax.plot(tr[:, 0], tr[:, 1], "-", color="tab:red", lw=1, zorder=4)
        draw_region(ax, region)
        for p in result.sources:
            ax.plot(*p, "*", color="yellow", ms=12, mec="k", zorder=8)
        ax.set_title(f"t = {t:.0f} s, {region.level:.0%} radius {region.radius:.2f} m", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def plot_track(result, path: Path) -> Path:
    """``search_track.png``: the centre's path, each leg's target, the final estimate and its region."""
    fig, ax = plt.subplots(figsize=(6, 6))
    draw_world(ax, result.scenario.world)
    poly = result.scenario.search.region
    if poly is not None:
        p = np.asarray(poly + [poly[0]], float)
        ax.plot(p[:, 0], p[:, 1], ":", color="tab:purple", lw=1, label="search region")
    c = result.centre_path
    ax.plot(c[:, 0], c[:, 1], "-", color="tab:red", lw=1.2, label=f"centre ({result.distance:.0f} m)")
    tg = np.array([leg.target[:2] for leg in result.legs]).reshape(-1, 2)
    ax.plot(tg[:, 0], tg[:, 1], "o", color="tab:orange", ms=4, mec="k", label="targets")
    e = result.estimate
    ax.plot(e["x"], e["y"], "x", color="cyan", ms=10, mew=2, zorder=9, label="estimate")
    ax.add_patch(Circle((e["x"], e["y"]), max(e["radius_m"], 0.2), fill=False, ec="cyan", lw=1.2, zorder=9))
    for p in result.sources:
        ax.plot(*p, "*", color="yellow", ms=12, mec="k", zorder=8)
    when = "not located" if result.time_to_localise is None else f"located at {result.time_to_localise:.0f} s"
    ax.set_title(f"{result.strategy}: {when}", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    return _save(fig, path)


def plot_uncertainty(result, path: Path) -> Path:
    """``search_uncertainty.png``: the credible radius over time against the stopping radius."""
    fig, ax = plt.subplots(figsize=(6, 3.2))
    s = result.scenario.search
    if len(result.t):
        ax.semilogy(result.t, np.maximum(result.radius, 1e-3), color="tab:blue", label=f"{s.level:.0%} radius")
    ax.axhline(s.stop_radius, color="k", ls="--", lw=0.8, label="stopping radius")
    if result.time_to_localise is not None:
        ax.axvline(result.time_to_localise, color="tab:green", lw=0.8, label="located")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("radius [m]")
    ax.legend(fontsize=7)
    return _save(fig, path)


def plot_dose(result, path: Path) -> Path:
    """``search_dose.png``: each robot's cumulative dose against the budget."""
    fig, ax = plt.subplots(figsize=(6, 3.2))
    if len(result.t):
        ax.plot(result.t, result.dose, lw=0.8)
    ax.axhline(result.dose_budget, color="tab:red", ls="--", lw=0.8, label="budget")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("dose [µSv]")
    ax.legend(fontsize=7)
    return _save(fig, path)


def search_animation(result, frames: int = 60, fps: int = 8, figsize: tuple[float, float] = (6, 6)):
    """The search as a :class:`matplotlib.animation.FuncAnimation`: robots, track and the credible
    region over time (the region's centre and radius after each reading). Returns ``(fig, anim)``."""
    from matplotlib.animation import FuncAnimation

    fig, ax = plt.subplots(figsize=figsize)
    draw_world(ax, result.scenario.world)
    ax.set_xticks([])
    ax.set_yticks([])
    for p in result.sources:
        ax.plot(*p, "*", color="yellow", ms=12, mec="k", zorder=8)
    track, = ax.plot([], [], "-", color="tab:red", lw=1)
    bots = ax.scatter([], [], s=14, color="tab:blue", zorder=6)
    disc = Circle((0, 0), 0.0, fill=False, ec="cyan", lw=1.2, zorder=7)
    ax.add_patch(disc)
    txt = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", fontsize=8)
    idx = np.unique(np.linspace(0, max(len(result.t) - 1, 0), max(2, frames)).astype(int))

    def draw(k: int):
        if not len(result.t):
            return track, bots, disc, txt
        c = result.positions[: k + 1].mean(axis=1)
        track.set_data(c[:, 0], c[:, 1])
        bots.set_offsets(result.positions[k])
        disc.center = tuple(result.mean[k])
        disc.set_radius(float(result.radius[k]))
        txt.set_text(f"t = {result.t[k]:.0f} s, radius {result.radius[k]:.2f} m")
        return track, bots, disc, txt

    return fig, FuncAnimation(fig, draw, frames=idx, blit=False)


def write_search_report(result, out_dir: Path, animation: bool = True, t_start: float | None = None) -> list[Path]:
    """Write the figures, the animation (unless disabled) and ``summary.json`` of a search into ``out_dir``.

    Parameters
    ----------
    result:
        A :class:`~formplan.search.SearchResult`; its ``timings`` get ``report`` (and ``total`` the time
        since ``t_start`` when given).
    out_dir:
        The run directory (created if missing).
    animation:
        Write ``search_animation.gif`` too.
    t_start:
        :func:`time.perf_counter` at the start of the whole run.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    files = [plot_posterior(result, out / "search_posterior.png"), plot_track(result, out / "search_track.png"),
             plot_uncertainty(result, out / "search_uncertainty.png"), plot_dose(result, out / "search_dose.png")]
    if animation:
        fig, anim = search_animation(result)
        anim.save(out / "search_animation.gif", writer=PillowWriter(fps=8), dpi=_DPI // 2)
        plt.close(fig)
        files.append(out / "search_animation.gif")
    result.timings["report"] = time.perf_counter() - t0
    if t_start is not None:
        result.timings["total"] = time.perf_counter() - t_start
    path = out / "summary.json"
    path.write_text(json.dumps(search_summary(result), indent=2, default=float) + "\n")
    files.append(path)
    return files
