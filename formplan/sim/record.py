"""What the closed loop records: the per-step recorder, the :class:`SimulationResult` it turns into, and
the fault log.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from formplan.faults import Reconfiguration
from formplan.formation.formation import Formation
from formplan.scenario import ControlSpec, FaultsSpec
from formplan.sim.metrics import SimulationMetrics, _clearance_with_lost, compute_metrics

if TYPE_CHECKING:  # for the annotations only: an import cycle, loop.py imports this module for its recorder
    from formplan.sim.loop import Simulator


@dataclass(frozen=True)
class SimulationResult:
    """Everything recorded by the loop; plots and reports read this, never recompute.

    Arrays over time have ``T`` rows, one per step, holding the state at the step's start time
    ``t[k] = k dt`` and what was applied/measured during the step.

    Attributes
    ----------
    t:
        ``(T,)`` [s].
    positions, targets, velocities:
        ``(T, n, 2)`` robot positions [m], reference targets ``p*(t)`` [m], realised velocities [m/s].
    attitude:
        ``(T, n, 3)`` ``[psi, beta, phi]`` [rad] of eq. (1).
    error_max, error_rms:
        ``(T,)`` tracking error ``max_i |p_i - p*_i|`` and its RMS over robots [m].
    clearance:
        ``(T,)`` smallest robot-obstacle signed distance [m] (sphere surface to obstacle).
    robot_distance:
        ``(T,)`` smallest robot-robot centre distance [m].
    fallback:
        ``(T,)`` True on steps where the leader MPC fell back.
    speed_limit:
        ``(T,)`` the controller's speed bound at each step [m/s].
    counts, dose_rate:
        ``(T, n)`` detector counts in the step and dose rate [µSv/h].
    estimate_t, estimate_position, estimate_strength, estimate_std:
        ``(E,)``, ``(E, 2)``, ``(E,)``, ``(E,)`` live source estimates and their position std [m].
    estimate_error:
        ``(E,)`` distance estimate to the true (first) source [m] (NaN without a source).
    dose_map:
        ``(xs (gx,), ys (gy,), dose (gy, gx))`` expected dose-rate field for heat maps [µSv/h].
    metrics:
        :class:`SimulationMetrics`.
    formation:
        The formation simulated (before any robot loss).
    world:
        The :class:`~formplan.geometry.World` (obstacles and bounds).
    path:
        ``(k, d)`` the pose path the reference was timed from.
    goal:
        ``(2,)`` goal position of the formation's centre [m].
    sources, source_strengths:
        ``(s, 2)`` true source positions [m] and ``(s,)`` strengths [Bq].
    settings:
        The loop's settings (the scenario's ``control`` section).
    wall_time_s:
        Wall-clock time of the simulation [s].
    reference_end_s:
        When the timed reference reaches the goal [s].
    faults:
        The :class:`formplan.sim.FaultLog` (events, recoveries, per-step fault state), or None
        without faults. After a robot loss its rows of ``targets`` are NaN, the errors and metrics are
        over the running robots, and the goal is the survivors' places in the goal pose; missing
        readings are NaN in ``dose_rate``.
    """

    t: np.ndarray
    positions: np.ndarray
    targets: np.ndarray
    velocities: np.ndarray
    attitude: np.ndarray
    error_max: np.ndarray
    error_rms: np.ndarray
    clearance: np.ndarray
    robot_distance: np.ndarray
    fallback: np.ndarray
    speed_limit: np.ndarray
    counts: np.ndarray
    dose_rate: np.ndarray
    estimate_t: np.ndarray
    estimate_position: np.ndarray
    estimate_strength: np.ndarray
    estimate_std: np.ndarray
    estimate_error: np.ndarray
    dose_map: tuple[np.ndarray, np.ndarray, np.ndarray]
    metrics: SimulationMetrics
    formation: Formation
    world: Any
    path: np.ndarray
    goal: np.ndarray
    sources: np.ndarray
    source_strengths: np.ndarray
    settings: ControlSpec
    wall_time_s: float = 0.0
    reference_end_s: float = 0.0
    faults: Any = None

    @property
    def n(self) -> int:
        """Number of robots."""
        return self.positions.shape[1]

    @property
    def final_estimate(self) -> dict[str, float] | None:
        """The last source estimate as ``{x, y, strength, error_m, std_m}`` (None before any)."""
        if len(self.estimate_t) == 0:
            return None
        e = -1
        err = float(self.estimate_error[e])
        return {"x": float(self.estimate_position[e, 0]), "y": float(self.estimate_position[e, 1]),
                "strength": float(self.estimate_strength[e]), "error_m": err if math.isfinite(err) else None,
                "std_m": float(self.estimate_std[e]) if math.isfinite(self.estimate_std[e]) else None}


def closest_pairs(pos: np.ndarray, chunk_values: int = 1 << 21) -> np.ndarray:
    """``(T,)`` the smallest distance between two robots at each step of ``(T, n, 2)`` positions [m].

    For small teams all pairs of a block of steps at once (blocks of at most ``chunk_values`` pair
    distances): one ``pdist`` call per step cost 0.1 ms, 0.5 s for a 200 s mission of seven robots. From
    32 robots on, ``pdist`` per step (its call cost is then small beside the pairs, and it copies less)."""
    T, n = pos.shape[:2]
    if n < 2:
        return np.full(T, np.inf)
    if n >= 32:
        from scipy.spatial.distance import pdist

        return np.array([pdist(p).min() for p in pos])
    i, j = np.triu_indices(n, 1)
    out = np.empty(T)
    step = max(1, chunk_values // len(i))
    for a in range(0, T, step):
        d = pos[a:a + step, i] - pos[a:a + step, j]                                  # (steps, pairs, 2)
        out[a:a + step] = np.sqrt(np.einsum("tpk,tpk->tp", d, d).min(axis=1))
    return out


class _Recorder:
    """Preallocated arrays the loop writes one row of per step (and the fault stages' state, under faults)."""

    def __init__(self, T: int, n: int, faults: bool = False) -> None:
        self.t = np.arange(T) * 0.0
        self.pos = np.zeros((T, n, 2))
        self.vel = np.zeros((T, n, 2))
        self.att = np.zeros((T, n, 3))
        self.fb = np.zeros(T, bool)
        self.counts = np.zeros((T, n), np.int64)
        self.dose = np.zeros((T, n))
        self.est: list[tuple[float, np.ndarray, float, float]] = []
        self._last_est = None
        if faults:
            self.active = np.zeros((T, n), bool)
            self.valid = np.zeros((T, n), bool)
            self.avoiding = np.zeros(T, np.int64)
            self.sent = np.zeros(T, np.int64)                # running totals of link-messages
            self.delivered = np.zeros(T, np.int64)

    def record(self, k, t, q, v, reading, fallback, estimate, sim) -> None:
        self.t[k] = t
        self.pos[k] = q[:, :2]
        self.att[k] = q[:, 2:]
        self.vel[k] = v
        self.fb[k] = fallback
        self.counts[k] = reading.counts
        self.dose[k] = reading.dose_rate
        if estimate is not None and estimate is not self._last_est:
            self._last_est = estimate
            self.est.append((t, estimate.position.copy(), estimate.strength, estimate.position_std))
        if sim.faults is not None:
            self.active[k] = sim.team.alive
            self.valid[k] = reading.valid
            self.avoiding[k] = sim.safety.changed.sum()
            self.sent[k], self.delivered[k] = sim.transport.sent, sim.transport.delivered

    def _fault_log(self, sim: Simulator) -> FaultLog:
        sent, delivered = np.diff(self.sent, prepend=0), np.diff(self.delivered, prepend=0)
        rec = sim.recovery
        return FaultLog(sim.faults, events=rec.events, reconfigurations=rec.reconfigurations, active=self.active,
                        reading_valid=self.valid, delivery=np.where(sent > 0, delivered / np.maximum(sent, 1), 1.0),
                        avoiding=self.avoiding, lost_positions=sim.team.lost_positions, safe_stop_s=rec.safe_stop_s)

    def final_estimate(self, estimate, sim) -> None:
        if estimate is not None:
            self.est.append((float(self.t[-1] + sim.settings.dt), estimate.position.copy(), estimate.strength,
                             estimate.position_std))

    def result(self, sim: Simulator, wall: float) -> SimulationResult:
        st = sim.settings
        targets = sim.reference.targets(self.t)                                    # (T, n, 2), vectorised once
        err = np.linalg.norm(self.pos - targets, axis=-1)
        e_max, e_rms = err.max(axis=1), np.sqrt((err ** 2).mean(axis=1))
        T, n = self.pos.shape[:2]
        if sim.world.obstacles:
            sd = sim.world.signed_distance(self.pos.reshape(-1, 2)).reshape(T, n)
        else:
            sd = np.full((T, n), np.inf)
        b = sim.world.bounds
        wall_d = np.minimum.reduce([self.pos[..., 0] - b[0, 0], b[0, 1] - self.pos[..., 0],
                                    self.pos[..., 1] - b[1, 0], b[1, 1] - self.pos[..., 1]])
        log = self._fault_log(sim) if sim.faults is not None else None
        positions, goal = self.pos, sim.goal
        if log is not None and not log.active.all():
            # lost robots: out of the error, obstacles in the clearance, goal = the survivors' places
            active = log.active
            targets = np.where(active[..., None], targets, np.nan)
            err = np.where(active, err, np.nan)
            e_max = np.where(active, err, -np.inf).max(axis=1)
            e_rms = np.sqrt(np.where(active, err ** 2, 0.0).sum(axis=1) / np.maximum(active.sum(axis=1), 1))
            clearance, rr = _clearance_with_lost(self.pos, np.minimum(sd, wall_d), active, log, sim.radius)
            last = active[-1]
            final_targets = sim.reference.targets(self.t[-1:], np.flatnonzero(last))[0]
            positions, goal = self.pos[:, last], final_targets.mean(axis=0)
        else:
            clearance = np.minimum(sd, wall_d).min(axis=1) - sim.radius
            rr = closest_pairs(self.pos)
        speed_limit = sim.reference.speed_limit(self.t)
        truth = sim.field.positions
        if self.est:
            et = np.array([e[0] for e in self.est])
            ep = np.array([e[1] for e in self.est])
            es = np.array([e[2] for e in self.est])
            esd = np.array([e[3] for e in self.est])
        else:
            et, ep, es, esd = np.zeros(0), np.zeros((0, 2)), np.zeros(0), np.zeros(0)
        eerr = np.linalg.norm(ep - truth[0], axis=1) if len(truth) else np.full(len(et), np.nan)
        b = sim.world.bounds
        xs = np.linspace(b[0, 0], b[0, 1], 161)
        ys = np.linspace(b[1, 0], b[1, 1], 161)
        gx, gy = np.meshgrid(xs, ys)
        dose_map = (xs, ys, sim.detectors.spec.dose_per_count * sim.field.rate(np.stack([gx, gy], -1)))
        metrics = compute_metrics(self.t, e_max, e_rms, clearance, rr, self.vel, int(self.fb.sum()), self.dose,
                                  positions, goal, sim.goal_tolerance, sim.radius, st)
        return SimulationResult(
            t=self.t, positions=self.pos, targets=targets, velocities=self.vel, attitude=self.att,
            error_max=e_max, error_rms=e_rms, clearance=clearance, robot_distance=rr, fallback=self.fb,
            speed_limit=speed_limit, counts=self.counts, dose_rate=self.dose, estimate_t=et,
            estimate_position=ep, estimate_strength=es, estimate_std=esd, estimate_error=eerr, dose_map=dose_map,
            metrics=metrics, formation=sim.formation, world=sim.world, path=sim.path, goal=sim.goal,
            sources=truth, source_strengths=sim.field.strengths, settings=st, wall_time_s=wall,
            reference_end_s=sim.reference.end_time, faults=log)


@dataclass
class FaultLog:
    """Fault events and per-step fault state, filled by the simulation (read by the report and plots).

    Attributes
    ----------
    settings:
        The fault settings (the scenario's ``faults`` section).
    events:
        One dict per event, in time order: ``{"time_s", "kind", ...}`` with ``kind`` in
        ``robot_lost``, ``loss_detected`` (with the :class:`Reconfiguration`'s fields), ``safe_stop``.
    reconfigurations:
        The :class:`Reconfiguration` objects.
    active:
        ``(T, n)`` robots running at each step.
    reading_valid:
        ``(T, n)`` readings that exist.
    delivery:
        ``(T,)`` fraction of due link-messages delivered in the step (1 without message faults).
    avoiding:
        ``(T,)`` number of robots whose command the barrier filter changed.
    lost_positions:
        ``{robot: (x, y)}`` where each lost robot stopped [m].
    safe_stop_s:
        When the team stopped safely after a failed recovery [s] (None: it did not).
    """

    settings: FaultsSpec
    events: list[dict[str, Any]] = field(default_factory=list)
    reconfigurations: list[Reconfiguration] = field(default_factory=list)
    active: np.ndarray | None = None
    reading_valid: np.ndarray | None = None
    delivery: np.ndarray | None = None
    avoiding: np.ndarray | None = None
    lost_positions: dict[int, tuple[float, float]] = field(default_factory=dict)
    safe_stop_s: float | None = None

    def summary(self) -> dict[str, Any]:
        """The ``faults`` block of ``summary.json``."""
        out: dict[str, Any] = {"settings": self.settings.as_dict(), "events": self.events,
                               "safe_stop_s": self.safe_stop_s}
        if self.delivery is not None and len(self.delivery):
            out["message_delivery_ratio"] = float(np.mean(self.delivery))
        if self.reading_valid is not None and self.active is not None and self.active.any():
            out["reading_availability"] = float(self.reading_valid[self.active].mean())
        if self.avoiding is not None:
            out["avoidance_steps"] = int((self.avoiding > 0).sum())
        out["recovered"] = all(r.failure is None for r in self.reconfigurations)
        return out
