"""The run directory: ``summary.json`` and the figures, read from a :class:`~formplan.mission.MissionResult`.

The summary's blocks (``plan``, ``stress``, ``simulation``, ``radiation``, ``timings_s``) have a fixed
set of keys, which readers of the file rely on; beside them ``failure`` (None or the reason),
``extras`` (collision flag, the in-motion error peak, smoothing figures, estimate std, units, and
under ``stress`` the design's conditioning -- relative gap against the numerical-rank threshold -- and
how fast its followers settle: ``convergence``, seconds, from the mission's
:class:`~formplan.control.Convergence`),
``speed_limit_comparison`` when the baseline ran, and ``faults`` when faults were injected (the
settings, every event in time order -- robot lost, loss detected with the recovery's new leaders,
promoted follower, removed and added edges, re-designed margin and its verification, safe stop --
the message delivery ratio, the share of readings that exist, and the steps the barrier around lost
robots acted on). Numbers come
from the result objects; nothing is recomputed here.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from formplan.sim.metrics import motion_error_max
from formplan.report.animation import write_animation
from formplan.report.figures import DrawJob, draw_jobs, figure_jobs


def _num(v: Any) -> Any:
    """JSON-safe number: NaN/inf -> None, numpy scalars -> Python."""
    if v is None:
        return None
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    v = float(v)
    return v if math.isfinite(v) else None


def _sim_block(sim) -> dict[str, Any]:
    m = sim.metrics
    return {
        "duration_s": _num(m.duration_s), "steps": m.steps, "reached_goal": m.reached_goal,
        "convergence_time_s": _num(m.convergence_time_s),
        "tracking_error_max_after_convergence_m": _num(m.tracking_error_max_after_convergence_m),
        "tracking_error_rms_m": _num(m.tracking_error_rms_m),
        "min_robot_obstacle_clearance_m": _num(m.min_robot_obstacle_clearance_m),
        "min_robot_robot_distance_m": _num(m.min_robot_robot_distance_m),
        "max_robot_speed_mps": _num(m.max_robot_speed_mps), "speed_limit_mps": _num(m.speed_limit_mps),
        "mpc_fallbacks": m.mpc_fallbacks,
    }


def _sim_extras(sim) -> dict[str, Any]:
    """Numbers beyond the fixed blocks' keys (in ``extras``, so those blocks keep exactly their keys)."""
    m = sim.metrics
    return {"collision_free": m.collision_free, "tracking_error_max_in_motion_m": _num(motion_error_max(sim)),
            "speed_limited": bool(sim.settings.speed_limits), "final_goal_distance_m": _num(m.final_goal_distance_m),
            "simulation_wall_time_s": _num(sim.wall_time_s), "hold_time_s": _num(sim.settings.hold_time),
            "reference_end_s": _num(sim.reference_end_s)}


def comparison(limited, baseline) -> dict[str, Any]:
    """Side-by-side post-convergence error peaks of the speed-limited run and the baseline.

    Parameters
    ----------
    limited, baseline:
        The two :class:`~formplan.sim.SimulationResult` runs, in either order (the one whose settings
        have ``speed_limits`` is taken as the limited run).
    """
    if not limited.settings.speed_limits:
        limited, baseline = baseline, limited

    def peaks(sim):
        return {"tracking_error_max_after_convergence_m": _num(sim.metrics.tracking_error_max_after_convergence_m),
                "tracking_error_max_in_motion_m": _num(motion_error_max(sim)),
                "tracking_error_rms_m": _num(sim.metrics.tracking_error_rms_m),
                "convergence_time_s": _num(sim.metrics.convergence_time_s),
                "duration_s": _num(sim.metrics.duration_s), "reached_goal": sim.metrics.reached_goal,
                "collision_free": sim.metrics.collision_free}

    a, b = peaks(limited), peaks(baseline)
    ratio = None
    if a["tracking_error_max_in_motion_m"] and b["tracking_error_max_in_motion_m"] is not None:
        ratio = b["tracking_error_max_in_motion_m"] / max(a["tracking_error_max_in_motion_m"], 1e-12)
    return {"speed_limited": a, "baseline_no_speed_limits": b, "in_motion_peak_ratio": _num(ratio)}


def summary(mission) -> dict[str, Any]:
    """The ``summary.json`` document of a mission.

    Parameters
    ----------
    mission:
        A :class:`~formplan.mission.MissionResult` (any stage may be missing after a failure).
    """
    sc, p = mission.scenario, mission.plan
    plan_block = {"planner": getattr(p, "planner", "given"), "status": getattr(p, "status", "GIVEN"),
                  "time_to_first_solution_s": _num(getattr(p, "time_to_first_solution", None)),
                  "iterations": _num(getattr(p, "iterations", None)),
                  "path_length_m": _num(getattr(p, "length", None)),
                  "smoothed_length_m": _num(mission.smoothing.get("length_m")),
                  "min_clearance_m": _num(mission.smoothing.get("min_clearance_m",
                                                                getattr(p, "min_clearance", None)))}
    stress_block = None
    if mission.stress is not None:
        checks = mission.stress.checks
        stress_block = {"margin": _num(mission.stress.margin),
                        "checks": checks.as_dict() if hasattr(checks, "as_dict") else dict(checks)}
    stress_extras = None
    if mission.stress is not None:
        d = mission.stress
        stress_extras = {"objective": d.objective, "margin_gap": _num(d.margin_gap),
                         "follower_margin": _num(d.follower_margin), "relative_gap": _num(d.relative_gap),
                         "rank_rtol": _num(d.rank_rtol),
                         "convergence": None if mission.convergence is None else
                         {k: _num(v) for k, v in mission.convergence.to_dict().items()}}
    sim = mission.simulation
    doc: dict[str, Any] = {"scenario": sc.name, "seed": mission.seed, "plan": plan_block, "stress": stress_block,
                           "simulation": _sim_block(sim) if sim is not None else None}
    if sim is not None:
        est = sim.final_estimate
        doc["radiation"] = {
            "peak_dose_rate": _num(sim.metrics.peak_dose_rate),
            "source_estimate": ({k: _num(est[k]) for k in ("x", "y", "strength", "error_m")} if est else None),
        }
        extras = {"simulation": _sim_extras(sim), "stress": stress_extras,
                  "radiation": {"dose_rate_unit": "uSv/h",
                                "source_estimate_std_m": _num(est["std_m"]) if est else None},
                  "smoothing": {k: _num(v) if not isinstance(v, str) else v for k, v in mission.smoothing.items()}}
    else:
        doc["radiation"] = None
        extras = {"stress": stress_extras} if stress_extras is not None else {}
    doc["timings_s"] = {k: _num(mission.timings.get(k))
                        for k in ("plan", "smooth", "stress", "simulate", "report", "total")}
    doc["failure"] = mission.failure
    doc["extras"] = extras
    if mission.baseline is not None and sim is not None:
        doc["speed_limit_comparison"] = comparison(sim, mission.baseline)
    if sim is not None and getattr(sim, "faults", None) is not None:
        doc["faults"] = _jsonable(sim.faults.summary())
    return doc


def _jsonable(v: Any) -> Any:
    """Nested dicts/lists/tuples of numbers made JSON-safe with :func:`_num`."""
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (str, type(None))):
        return v
    return _num(v)


def write_summary(mission, out_dir: Path) -> Path:
    """Write ``summary.json`` (:func:`summary`); returns its path.

    Parameters
    ----------
    mission:
        A :class:`~formplan.mission.MissionResult`.
    out_dir:
        An existing directory.
    """
    path = Path(out_dir) / "summary.json"
    path.write_text(json.dumps(summary(mission), indent=2) + "\n")
    return path


def write_report(mission, out_dir: Path, animation: bool = True, t_start: float | None = None,
                 frames: int = 100, workers: int = 1) -> list[Path]:
    """Write every figure, the animation (unless disabled) and ``summary.json`` into ``out_dir``.

    ``timings_s.report`` covers the figures and animation; ``total`` is updated to include it.

    Parameters
    ----------
    mission:
        A :class:`~formplan.mission.MissionResult`; its ``timings`` get ``report`` and a new ``total``.
    out_dir:
        The run directory (created if missing).
    animation:
        Write ``animation.gif`` (and MP4) too.
    t_start:
        :func:`time.perf_counter` at the start of the whole run: ``total`` becomes the time since then
        (default: ``total`` plus the report's time).
    frames:
        Frames of the animation.
    workers:
        Processes that draw the figures and the animation (see :func:`~formplan.report.figures.draw_jobs`).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    jobs = figure_jobs(mission, out_dir)
    if animation and mission.simulation is not None:
        jobs.append(DrawJob((out_dir / "animation.gif", out_dir / "animation.mp4"),
                            lambda: write_animation(mission.simulation, out_dir, frames=frames), 0.1 * frames))
    written = draw_jobs(jobs, workers)
    mission.timings["report"] = time.perf_counter() - t0
    mission.timings["total"] = mission.timings.get("total", 0.0) + mission.timings["report"]
    if t_start is not None:
        mission.timings["total"] = time.perf_counter() - t_start
    written.append(write_summary(mission, out_dir))
    return written
