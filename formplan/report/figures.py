"""The paper's figures (Figs. 6-10) and the planning figure, drawn from result objects only.

Every function reads a :class:`~formplan.sim.SimulationResult` (or the mission holding it)
and writes one file; nothing is simulated or recomputed here (the heat map is the result's
``dose_map``). Figures are written to files and closed; the backend is the user's (Agg when headless).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.colors import LogNorm
from matplotlib.patches import Circle, Polygon


_DPI = 110


@contextmanager
def _quiet():
    """Silence numpy's all-NaN warnings (a window where every reading is missing)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


def draw_world(ax, world, color: str = "0.35") -> None:
    """Obstacles as filled shapes and the map's bounds.

    Parameters
    ----------
    ax:
        The matplotlib axes to draw on (limits and aspect are set to the map's).
    world:
        A :class:`~formplan.geometry.World`.
    color:
        Fill colour of the obstacles (any matplotlib colour).
    """
    for o in world.obstacles:
        if o.kind == "circle":
            ax.add_patch(Circle(o.center, o.radius, fc=color, ec="k", lw=0.5, zorder=2))
        else:
            ax.add_patch(Polygon(o.vertices, closed=True, fc=color, ec="k", lw=0.5, zorder=2))
    b = world.bounds
    ax.set_xlim(b[0])
    ax.set_ylim(b[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _dose_norm(dose: np.ndarray) -> LogNorm:
    """A log colour scale valid for any field (also background-only or all-zero)."""
    pos = dose[dose > 0]
    hi = float(pos.max()) if pos.size else 1e-3
    lo = max(float(pos.min()) if pos.size else 1e-4, hi * 1e-6)
    return LogNorm(vmin=lo, vmax=max(hi, 10 * lo) if hi <= lo else hi)


def _edges(formation, p) -> np.ndarray:
    e = formation.edges
    return np.stack([p[e[:, 0]], p[e[:, 1]]], axis=1)


def _graph_at(sim, t: float) -> np.ndarray:
    """``(m, 2)`` communication edges (original robot indices) in effect at time ``t`` [s].

    After a robot loss is detected the graph is the recovery's (lost robot removed, edges added).
    """
    log = getattr(sim, "faults", None)
    edges = sim.formation.edges
    if log is None:
        return edges
    for e, rc in zip([e for e in log.events if e["kind"] == "loss_detected"], log.reconfigurations):
        if e["time_s"] <= t and rc.formation is not None:
            edges = rc.index[rc.formation.edges]
    return edges


def _leaders_at(sim, t: float) -> np.ndarray:
    """Leader indices (original) in effect at time ``t`` [s] (a promoted follower leads after recovery)."""
    log = getattr(sim, "faults", None)
    lead = np.array(sim.formation.leaders)
    if log is not None:
        for e in log.events:
            if e["kind"] == "loss_detected" and e["time_s"] <= t and e.get("failure") is None:
                lead = np.array(e["leaders"])
    return lead


def _fault_marks(ax, sim) -> None:
    """Vertical lines at robot losses (red) and their detection / recovery (green) on a time axis."""
    log = getattr(sim, "faults", None)
    if log is None:
        return
    for e in log.events:
        if e["kind"] == "robot_lost":
            ax.axvline(e["time_s"], color="tab:red", lw=0.9, ls="--",
                       label=f"robot {e['robot']} lost {e['time_s']:.1f} s")
        elif e["kind"] == "loss_detected":
            extra = f", robot {e['promoted_follower']} promoted" if e.get("promoted_follower") is not None else ""
            ok = "re-designed, verified" if e.get("failure") is None else "recovery failed"
            ax.axvline(e["time_s"], color="tab:green", lw=0.9, ls=":", label=f"{ok}{extra}")
        elif e["kind"] == "safe_stop":
            ax.axvline(e["time_s"], color="k", lw=1.2, label="safe stop")


def _draw_lost(ax, sim, t: float | None = None) -> None:
    """Lost robots as obstacles (grey discs with a red cross) from their loss on."""
    log = getattr(sim, "faults", None)
    if log is None:
        return
    times = {e["robot"]: e["time_s"] for e in log.events if e["kind"] == "robot_lost"}
    for i, c in log.lost_positions.items():
        if t is None or times[i] <= t:
            ax.add_patch(Circle(c, sim.formation.robot_radius, fc="0.5", ec="tab:red", lw=1.0, zorder=7))
            ax.plot(*c, marker="x", color="tab:red", ms=7, mew=1.5, zorder=8)


def _moving_mean(x: np.ndarray, w: int) -> np.ndarray:
    """Moving mean over ``w`` samples along axis 0, ignoring NaN (missing readings); ``(T, ...)`` in and
    out (a series shorter than the window is averaged over its own length)."""
    kern = np.ones(max(1, min(w, len(x))))  # np.convolve's "same" is as long as the longer of the two
    ok = np.isfinite(x)
    num = np.apply_along_axis(lambda c: np.convolve(c, kern, mode="same"), 0, np.where(ok, x, 0.0))
    den = np.apply_along_axis(lambda c: np.convolve(c, kern, mode="same"), 0, ok.astype(float))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.maximum(den, 1e-300), np.nan)


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=_DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_path(mission, path: Path) -> Path:
    """Fig. 6: map, the planner's tree, the raw and the smoothed path, footprints at intervals.

    With a planner result this is :func:`formplan.report.plot_plan` (the figure ``formplan plan``
    writes); for a given path (no planner run) our own drawing of the same elements.
    """
    if mission.plan is not None:  # the planner's Fig. 6 (tree, raw and smoothed path, footprints)

        return Path(plot_plan(mission.scenario, mission.plan, mission.smooth_result, path))
    sc = mission.scenario
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    draw_world(ax, sc.world)
    tree = getattr(mission.plan, "tree", None)
    ed = tree.edges() if tree is not None and callable(getattr(tree, "edges", None)) else None
    if ed is not None and len(ed):
        ax.add_collection(LineCollection(np.asarray(ed)[:, :, :2], colors="0.8", lw=0.4, zorder=1))
    if mission.plan is not None and len(mission.plan.path):
        raw = mission.plan.path
        ax.plot(raw[:, 0], raw[:, 1], "o--", color="tab:orange", ms=2, lw=0.8, label="planner waypoints", zorder=3)
    if mission.smoothed is not None:
        s = mission.smoothed
        ax.plot(s[:, 0], s[:, 1], "-", color="tab:blue", lw=1.5, label=f"smoothed ({mission.smoothing.get('method')})",
                zorder=4)
        checker = sc.checker
        for k in np.linspace(0, len(s) - 1, 12).astype(int):
            p = checker.positions(s[k])
            ax.plot(p[:, 0], p[:, 1], ".", color="tab:green", ms=3, zorder=5)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("Fig. 6: planned path")
    return _save(fig, path)


def plot_trajectory(sim, path: Path, snapshots: int = 9) -> Path:
    """Fig. 7: formation snapshots along the run over the dose-rate heat map, with dose readings."""
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    xs, ys, dose = sim.dose_map
    im = ax.imshow(dose, extent=(xs[0], xs[-1], ys[0], ys[-1]), origin="lower", interpolation="bilinear",
                   norm=_dose_norm(dose), cmap="inferno", alpha=0.55, zorder=0)
    fig.colorbar(im, ax=ax, label="expected dose rate [µSv/h]", shrink=0.8)
    draw_world(ax, sim.world)
    log = getattr(sim, "faults", None)
    if log is not None:                       # the running robots' centroid (a lost robot stays behind)
        a = log.active[..., None]
        c = (sim.positions * a).sum(axis=1) / np.maximum(a.sum(axis=1), 1)
    else:
        c = sim.positions.mean(axis=1)
    if len(sim.path):
        ax.plot(sim.path[:, 0], sim.path[:, 1], "--", color="tab:blue", lw=0.8, label="path", zorder=3)
    ax.plot(c[:, 0], c[:, 1], "-", color="w", lw=1.0, label="formation centroid", zorder=3)
    idx = np.linspace(0, len(sim.t) - 1, snapshots).astype(int)
    lead = np.array(sim.formation.leaders)
    for k in idx:
        p = sim.positions[k]
        e = _graph_at(sim, sim.t[k])
        ax.add_collection(LineCollection(np.stack([p[e[:, 0]], p[e[:, 1]]], axis=1), colors="tab:cyan", lw=0.6,
                                         zorder=4))
        lead = _leaders_at(sim, sim.t[k])
        ax.scatter(p[:, 0], p[:, 1], s=10, c="tab:green", zorder=5)
        ax.scatter(p[lead, 0], p[lead, 1], s=14, c="tab:red", zorder=6)
        with np.errstate(invalid="ignore"), _quiet():
            dmax = np.nanmax(np.nanmean(sim.dose_rate[max(k - 20, 0):k + 1], axis=0))
        ax.annotate(f"{sim.t[k]:.0f} s\n{dmax:.2g} µSv/h", p.max(axis=0), fontsize=6, color="w", zorder=7)
    _draw_lost(ax, sim)
    for s in sim.sources:
        ax.plot(*s, marker="*", color="yellow", ms=12, mec="k", zorder=8, label="source")
    if len(sim.estimate_t):
        ax.plot(*sim.estimate_position[-1], marker="x", color="cyan", ms=9, mew=2, zorder=9, label="final estimate")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title("Fig. 7: formation trajectory and dose readings")
    return _save(fig, path)


def plot_tracking_error(sim, path: Path) -> Path:
    """Fig. 8: tracking error (max and RMS over robots) with the convergence time."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(sim.t, sim.error_max, lw=1, label="max over robots")
    ax.plot(sim.t, sim.error_rms, lw=1, label="RMS over robots")
    tc = sim.metrics.convergence_time_s
    if tc is not None:
        ax.axvline(tc, color="k", ls=":", lw=0.8, label=f"converged {tc:.1f} s")
    _fault_marks(ax, sim)
    ax.set_yscale("log")
    ax.set_ylim(1e-3, None)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("tracking error [m]")
    ax.set_title(f"Fig. 8: tracking error ({'speed-limited MPC' if sim.settings.speed_limits else 'baseline'})")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_velocity(sim, axis: int, path: Path) -> Path:
    """Figs. 9-10: every robot's velocity along x (``axis=0``) or y (``axis=1``)."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i in range(sim.n):
        ax.plot(sim.t, sim.velocities[:, i, axis], lw=0.7, label=f"robot {i}" if sim.n <= 10 else None)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"v_{'xy'[axis]} [m/s]")
    ax.set_title(f"Fig. {9 + axis}: velocity along {'xy'[axis]}")
    if sim.n <= 10:
        ax.legend(fontsize=6, ncol=4)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_dose(sim, path: Path) -> Path:
    """Each robot's dose rate over time (1 s moving mean of the per-step readings)."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    w = max(1, int(round(1.0 / sim.settings.dt)))
    dose = _moving_mean(sim.dose_rate, w)
    for i in range(sim.n):
        ax.plot(sim.t, dose[:, i], lw=0.7, label=f"robot {i}" if sim.n <= 10 else None)
    _fault_marks(ax, sim)
    ax.set_yscale("symlog", linthresh=0.01)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("dose rate [µSv/h]")
    ax.set_title("dose rate per robot (1 s mean)")
    if sim.n <= 10:
        ax.legend(fontsize=6, ncol=4)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_source_estimate(sim, path: Path) -> Path:
    """Source-estimate error and its Cramér-Rao standard deviation over time."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    if len(sim.estimate_t):
        ax.plot(sim.estimate_t, sim.estimate_error, lw=1, label="|estimate - true source|")
        std = np.where(np.isfinite(sim.estimate_std), sim.estimate_std, np.nan)
        ax.plot(sim.estimate_t, std, lw=1, ls="--", label="position std (Fisher)")
        ax.axhline(1.0, color="k", ls=":", lw=0.8, label="1 m")
        ax.set_yscale("log")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no source in this scenario: nothing to estimate", ha="center", transform=ax.transAxes)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("[m]")
    ax.set_title("live source estimate")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_comparison(limited, baseline, path: Path) -> Path:
    """Tracking error with and without the speed limits, side by side (same axes)."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(baseline.t, baseline.error_max, lw=1, color="tab:red", label="baseline: no turn/scale limits, P tracker")
    ax.plot(limited.t, limited.error_max, lw=1, color="tab:blue", label="speed-limited timing + MPC")
    ax.set_yscale("log")
    ax.set_ylim(1e-3, None)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("max tracking error [m]")
    ax.set_title("speed limits in turns and scaling: tracking error")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_faults(sim, path: Path) -> Path:
    """The faults over time: message delivery, readings available, robots running, barrier activity."""
    log = sim.faults
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    w = max(1, int(round(1.0 / sim.settings.dt)))
    ax = axes[0]
    ax.plot(sim.t, _moving_mean(log.delivery.astype(float)[:, None], w)[:, 0], lw=1,
            label="neighbour messages delivered (1 s mean)")
    act = log.active
    avail = np.where(act.any(axis=1), (log.reading_valid & act).sum(axis=1) / np.maximum(act.sum(axis=1), 1), np.nan)
    ax.plot(sim.t, _moving_mean(avail[:, None], w)[:, 0], lw=1, label="readings available (1 s mean)")
    ax.set_ylim(-0.05, 1.05)
    ax.set_ylabel("fraction")
    _fault_marks(ax, sim)
    ax.legend(fontsize=7, loc="lower left")
    ax.grid(alpha=0.3)
    ax.set_title("faults injected and the team's state")
    ax = axes[1]
    ax.step(sim.t, act.sum(axis=1), where="post", lw=1, label="robots running")
    ax.step(sim.t, log.avoiding, where="post", lw=1, label="robots steering round a lost robot")
    _fault_marks(ax, sim)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("robots")
    ax.legend(fontsize=7, loc="center left")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def write_figures(mission, out_dir: Path, workers: int = 1) -> list[Path]:
    """Every PNG of the run directory that the mission's stages reached.

    Parameters
    ----------
    mission:
        A :class:`~formplan.mission.MissionResult`.
    out_dir:
        An existing directory.
    workers:
        Draw the figures in this many processes (see :func:`draw_jobs`; ``formplan run`` uses 2 on a
        machine with 2 cores or more).

    Returns
    -------
    list of Path
        The files written, in the same order whatever ``workers``.
    """
    return draw_jobs(figure_jobs(mission, out_dir), workers)


@dataclass(frozen=True)
class DrawJob:
    """One drawing of the report: ``draw()`` writes ``files`` (those of them that exist afterwards are
    the job's output); ``cost`` is its relative drawing time, for sharing jobs out."""

    files: tuple[Path, ...]
    draw: Callable[[], Any]
    cost: float = 1.0


def figure_jobs(mission, out_dir: Path) -> list[DrawJob]:
    """The figures :func:`write_figures` draws, as jobs (costs: relative times measured on paper-plant)."""
    out_dir = Path(out_dir)
    jobs: list[DrawJob] = []

    def job(name: str, fn: Callable[[Path], Any], cost: float = 1.0) -> DrawJob:
        path = out_dir / name
        return DrawJob((path,), lambda: fn(path), cost)

    if mission.plan is not None or mission.smoothed is not None:
        jobs.append(job("path.png", lambda f: plot_path(mission, f), 2.5))
    sim = mission.simulation
    if sim is not None:
        jobs += [job("trajectory.png", lambda f: plot_trajectory(sim, f), 2.0),
                 job("tracking_error.png", lambda f: plot_tracking_error(sim, f)),
                 job("velocity_x.png", lambda f: plot_velocity(sim, 0, f)),
                 job("velocity_y.png", lambda f: plot_velocity(sim, 1, f)),
                 job("dose.png", lambda f: plot_dose(sim, f)),
                 job("source_estimate.png", lambda f: plot_source_estimate(sim, f))]
        if getattr(sim, "faults", None) is not None:
            jobs.append(job("faults.png", lambda f: plot_faults(sim, f)))
        if mission.baseline is not None:
            a, b = (sim, mission.baseline) if sim.settings.speed_limits else (mission.baseline, sim)
            jobs.append(job("speed_limit_comparison.png", lambda f: plot_comparison(a, b, f), 2.0))
    return jobs


#: Seconds a forked drawing process may take before it is killed and its jobs drawn in the parent.
CHILD_TIMEOUT = 120.0


def draw_jobs(jobs: list[DrawJob], workers: int = 1) -> list[Path]:
    """Run ``jobs`` in ``workers`` processes; return their files that exist, in the jobs' order.

    The other processes are forked from this one (no pickling, no re-import: matplotlib and the
    results are already in memory) and draw their share while this process draws its own; the shares
    are balanced by ``cost`` (largest first, each to the least loaded). When a child fails, or is still
    running after :data:`CHILD_TIMEOUT` s (it is then killed), its whole share is drawn here afterwards;
    without ``os.fork`` everything is drawn here.
    """
    import os
    import signal
    import time

    workers = max(1, min(int(workers), len(jobs)))
    shares: list[list[DrawJob]] = [[] for _ in range(workers)]
    if workers == 1 or not hasattr(os, "fork"):
        shares = [list(jobs)]
    else:
        load = [0.0] * workers
        for j in sorted(jobs, key=lambda j: -j.cost):
            w = load.index(min(load))
            shares[w].append(j)
            load[w] += j.cost
    children: dict[int, list[DrawJob]] = {}
    redraw: list[DrawJob] = []
    try:
        for share in shares[1:]:
            pid = os.fork()
            if pid == 0:  # the child: draw, then leave without running the parent's cleanup
                code = 1
                try:
                    for j in share:
                        j.draw()
                    code = 0
                finally:
                    os._exit(code)
            children[pid] = share
        for j in shares[0]:
            j.draw()
        deadline = time.monotonic() + CHILD_TIMEOUT
        while children and time.monotonic() < deadline:
            for pid in list(children):
                done, status = os.waitpid(pid, os.WNOHANG)
                if done:
                    share = children.pop(pid)
                    if os.waitstatus_to_exitcode(status) != 0:
                        redraw += share                # the child failed: its jobs are drawn here
            time.sleep(0.01)
    finally:
        for pid, share in children.items():            # still running (timeout, an interrupt): end it
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            redraw += share
    for j in redraw:
        j.draw()
    return [f for j in jobs for f in j.files if f.exists()]


def draw_footprints(ax: Any, checker: Any, poses: np.ndarray, every: int, color: str = "tab:blue") -> None:
    """Robots (discs of the robot radius) of the formation at every ``every``-th pose."""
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
        A :class:`~formplan.planning.PlanResult` (tree, the planner's raw waypoints and the shortcut ones).
    smooth:
        A :class:`~formplan.planning.SmoothResult` or ``None``.
    path:
        Output file.
    checker:
        Places the robots for the footprints (default: the scenario's).
    footprints:
        About how many formation footprints to draw along the path.
    """
    checker = checker or scenario.checker
    fig, ax = plt.subplots(figsize=(8, 8))
    draw_world(ax, scenario.world)
    tree = result.tree
    if tree is not None and len(tree.states) > 1:
        e = tree.edges()[:, :, :2]
        ax.add_collection(LineCollection(e, colors="tab:green", linewidths=0.3, alpha=0.5, label="tree"))
    raw = result.raw_path
    if raw is not None and len(raw):
        ax.plot(raw[:, 0], raw[:, 1], ":", color="tab:gray", lw=1.0, label="planned (raw)")
    if len(result.path):
        ax.plot(result.path[:, 0], result.path[:, 1], "--", color="tab:red", lw=1.2,
                label="shortcut" if raw is not None else "planned (raw)")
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
