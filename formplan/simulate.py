"""The closed loop: the paper's mission simulated step by step (Sec. 4, Figs. 7-10).

Each step of ``dt`` (0.05 s) reads like the STYLE's three lines, one named object per stage::

    u_l = leaders(t, p[L])                         # MPC (or the baseline tracker) -> leader velocities
    v_f = followers(t, p, v_cmd)                   # eq. (5), neighbours' last messages only
    q, v = robots.step(q, v_cmd, dt)               # eq. (1): inverse kinematics, motor limits, integration
    reading = detectors.read(p, dt)                # Poisson counts -> dose rates
    estimate = estimator.update()                  # live Poisson-MLE of the source

The leaders are re-planned every ``control_dt`` (0.1 s) and hold their command in between.

Reference and timing
--------------------
The robots start where the scenario puts them (the paper's scattered start), not in formation. The
reference holds the start pose for ``hold_time`` seconds while they assemble, then follows the
timed pose path: ``p*(t) = A(t - t_hold) r + b(t - t_hold)`` (eq. 4, ``r`` the centred nominal
shape). Two modes (``speed_limits``):

* **speed-limited** (ours): the path is timed by :func:`mpc.time_parameterize` under *every*
  robot's speed, lateral acceleration and scaling-rate limits, at ``reference_speed`` times
  ``v_max`` so the robots keep headroom to correct; the leaders run the CasADi/OSQP
  :class:`mpc.FormationMPC` with the reference's time-varying speed limit;
* **baseline** (the paper's setup): the formation *centre* moves at ``v_max`` with no turn or scale
  limits (robots outside a turn or a growing formation would need more than ``v_max``), and the leaders run a plain proportional tracker
  ``u = pdot* + k_p (p* - p)`` with only the global speed cap ``v_max``.

Every robot's commanded velocity is capped at ``v_max`` (the robot's top speed, direction kept)
before the inverse kinematics, whose motor-rate limit then applies on top.

Modelling choices (measured on paper-plant; see the settings' docstrings)
-----------------------------------------------------------------------
* Followers exchange ``message_rounds = 4`` neighbour messages per 0.05 s step: one Jacobi sweep of
  eq. (5)'s velocity system contracts only by 0.93 with paper-plant's stress matrix, and one
  exchange per step left 0.4 m errors in turns. At n = 100 (4-lateration grid) a sweep contracts by
  0.999995: without the reference warm start below the distributed form cannot follow a moving
  formation there at any practical rate (9.6 m error), with it 1.4 m; ``follower_mode="centralised"``
  (0.002 m) is the usable reference.
* Every robot carries the mission's timed reference (as the leaders' MPC does). A follower starts
  each step's sweeps from its last command plus its own reference velocity change over the step,
  and brings stale messages up to date with the reference's change since their stamp
  (``message_prediction="reference"``; ``"none"`` is the paper's law as written). On paper-plant the
  warm start lowers the in-motion error peak from 0.080 m to 0.033 m.
* The robots' Euler chart is re-anchored (``beta <- 0``) near eq. (1)'s gimbal lock, see
  :meth:`SphericalRobots.step`.
* Motor rates are computed at the attitude half a step ahead (zero-order-hold heading drift).

Faults (issue 8, :mod:`formplan.faults`)
-----------------------------------------
With a :class:`formplan.faults.FaultSettings` (the scenario's ``faults:`` section) the same loop runs
with four hooks: robot-loss events and their detection at the top of the step (recovery re-plans the
structure: graph, leaders, verified stress, follower law, MPC leader set), the neighbour messages
through a lossy, delayed :class:`~formplan.faults.MessageChannel`, a barrier filter that stops dead
robots and steers the others round them, and corrupted or missing detector readings fed to the
estimator with per-robot exposure. Followers bring a stale message up to date with the mission
reference's change since its stamp (:meth:`NeighbourFollowers._aligned`). Without faults the loop is the fault-free loop, bit for bit.

Metrics (DESIGN.md, one definition everywhere)
----------------------------------------------
tracking error ``max_i |p_i - p*_i|`` (and the RMS over robots) against the timed reference; the
convergence time is the first time after which that error stays below 0.5 m for at least 5 s;
"after convergence" is ``t`` greater than it. With a scattered start the error is continuous, so it
is still just below 0.5 m right after the convergence time and the post-convergence maximum is
~0.5 m by construction; :func:`formplan.report.motion_error_max` (the peak while the reference
moves, after the assembly hold) is the number that shows the turn/scaling peaks of Fig. 8. Clearance is the smallest sphere-to-obstacle signed
distance, robot-robot distance the smallest centre distance (contact below ``2 R``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from scipy.spatial.distance import pdist

from formplan.errors import FormplanError
from formplan.follower import FollowerLaw
from formplan.formation import Formation
from formplan.kinematics import SphericalRobot, forward_kinematics, integrate
from formplan.radiation import (DetectorSpec, Detectors, EstimatorSettings, RadiationField, SourceEstimator)
from mpc import FormationMPC, MPCSettings, TimedReference, TimingLimits, time_parameterize

__all__ = [
    "SimulationSettings",
    "FormationReference",
    "time_reference",
    "MPCLeaders",
    "ProportionalLeaders",
    "SphericalRobots",
    "NeighbourFollowers",
    "Simulator",
    "SimulationResult",
    "SimulationMetrics",
    "convergence_time",
    "compute_metrics",
    "simulate",
]


MESSAGE_PREDICTIONS = ("reference", "own-motion", "none")


class SimulationError(FormplanError, ValueError):
    """Simulation settings or inputs that cannot be used."""


# ------------------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class SimulationSettings:
    """Settings of the closed loop, checked when built (defaults: the scenario's ``control``).

    Parameters
    ----------
    dt:
        Simulation step [s].
    control_dt:
        Leader controller (MPC) step [s]; a multiple of ``dt``.
    horizon:
        MPC horizon [steps of ``control_dt``].
    v_max:
        Every robot's top speed [m/s].
    a_max:
        Tangential acceleration limit [m/s²] (timing and the MPC).
    a_lat_max:
        Lateral acceleration limit [m/s²] of every robot in turns (timing).
    scale_rate_max:
        Largest scaling rate [1/s] (timing).
    gain:
        Follower gain ``k`` of eq. (5) [1/s] (the paper: 1).
    motor_rate_max:
        Largest motor rate ``|beta_dot|``, ``|phi_dot|`` [rad/s].
    speed_limits:
        True: speed-limited timing + MPC; False: the paper's baseline (see the module docstring).
    duration_max:
        Hard stop [s].
    hold_time:
        The reference holds the start pose this long while the scattered robots assemble [s].
    reference_speed:
        The reference is timed at this fraction of ``v_max`` (the rest is headroom to correct).
    tail_time:
        Simulated time after the reference ends (formation settles at the goal) [s].
    tracker_gain:
        ``k_p`` [1/s] of the baseline proportional leader tracker.
    estimate_interval:
        Source estimate refinement period [s].
    converge_threshold, converge_window:
        Convergence: error below ``converge_threshold`` [m] for ``converge_window`` [s].
    robot_radius:
        Radius ``R`` of the spheres [m] (eq. 1 and contact); ``None`` = the formation's.
    seed:
        Seed of the detectors' Poisson generator.
    message_rounds:
        Neighbour message exchanges per step (eq. 5 evaluated once per exchange). Each is one Jacobi
        sweep of the followers' velocity system; with paper-plant's stress matrix a sweep contracts
        only by 0.93, so one exchange per 0.05 s step lags the centralised velocities enough to
        cause 0.4 m errors in turns (measured); 4 exchanges (80 Hz messaging) bring that under 0.1 m.
    follower_mode:
        ``"distributed"`` (neighbour messages only) or ``"centralised"`` (the reference solve).
    message_prediction:
        How a follower brings a neighbour's stale (delayed or lost-since) message up to its own clock
        before eq. (5) uses it, see :meth:`NeighbourFollowers._aligned`. ``"reference"`` (default): add
        the mission reference's change of that neighbour's target position and velocity since the stamp,
        and warm-start each step's sweeps with the follower's own reference velocity change
        (:meth:`NeighbourFollowers._warm_start`; this one acts without faults too); ``"own-motion"``:
        shift the neighbour's position by the follower's own displacement since the stamp (velocities
        unchanged); ``"none"``: use it as is (eq. 5 exactly as the paper writes it).
    prediction_horizon:
        How far back a follower keeps its own positions (``"own-motion"``: older stamps are clipped to
        it) or the reference evaluated ahead of time (``"reference"``: older stamps are evaluated
        directly) [s].
    mpc_q_track, mpc_r_rate, mpc_terminal_weight, mpc_accel_factor:
        MPC tracking weight, input-rate weight, terminal multiplier, and its acceleration bound as a
        multiple of ``a_max`` (the reference is timed at ``reference_speed * a_max``; the rest lets the
        leaders correct).
    """

    dt: float = 0.05
    control_dt: float = 0.1
    horizon: int = 20
    v_max: float = 1.0
    a_max: float = 0.5
    a_lat_max: float = 0.3
    scale_rate_max: float = 0.05
    gain: float = 1.0
    motor_rate_max: float = 10.0
    speed_limits: bool = True
    duration_max: float = 600.0
    hold_time: float = 10.0
    reference_speed: float = 0.8
    tail_time: float = 5.0
    tracker_gain: float = 1.0
    estimate_interval: float = 2.0
    converge_threshold: float = 0.5
    converge_window: float = 5.0
    robot_radius: float | None = None
    seed: int = 0
    message_rounds: int = 4
    mpc_q_track: float = 10.0
    mpc_r_rate: float = 1e-3
    mpc_terminal_weight: float = 1.0
    mpc_accel_factor: float = 2.0
    follower_mode: str = "distributed"
    message_prediction: str = "reference"
    prediction_horizon: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("speed_limits", "robot_radius", "seed", "horizon", "message_rounds", "follower_mode",
                          "message_prediction"):
                continue
            if f.name in ("mpc_r_rate",) and v == 0:
                continue
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise SimulationError(f"simulation.{f.name}: must be a finite number, got {v!r}")
            if f.name in ("hold_time", "tail_time", "prediction_horizon"):
                if v < 0:
                    raise SimulationError(f"simulation.{f.name}: must be >= 0, got {v}")
            elif v <= 0:
                raise SimulationError(f"simulation.{f.name}: must be positive, got {v}")
        if not (isinstance(self.horizon, int) and self.horizon >= 1):
            raise SimulationError(f"simulation.horizon: must be an integer >= 1, got {self.horizon!r}")
        if not 0 < self.reference_speed <= 1:
            raise SimulationError(f"simulation.reference_speed: must lie in (0, 1], got {self.reference_speed}")
        ratio = self.control_dt / self.dt
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise SimulationError(f"simulation.control_dt: {self.control_dt} s must be a multiple of dt = {self.dt} s")
        if not (isinstance(self.message_rounds, int) and self.message_rounds >= 1):
            raise SimulationError(f"simulation.message_rounds: must be an integer >= 1, got {self.message_rounds!r}")
        if self.follower_mode not in ("distributed", "centralised"):
            raise SimulationError(f"simulation.follower_mode: expected 'distributed' or 'centralised', got {self.follower_mode!r}")
        if self.message_prediction not in MESSAGE_PREDICTIONS:
            raise SimulationError(f"simulation.message_prediction: expected one of {', '.join(MESSAGE_PREDICTIONS)}, "
                                  f"got {self.message_prediction!r}")
        if self.robot_radius is not None and not self.robot_radius > 0:
            raise SimulationError(f"simulation.robot_radius: must be positive, got {self.robot_radius}")

    @classmethod
    def from_scenario(cls, scenario, **overrides: Any) -> "SimulationSettings":
        """Settings from a scenario's ``control`` section, with keyword overrides."""
        c = scenario.control
        kw = {k: getattr(c, k) for k in ("dt", "control_dt", "horizon", "v_max", "a_max", "a_lat_max",
                                         "scale_rate_max", "gain", "motor_rate_max", "speed_limits",
                                         "duration_max", "hold_time", "reference_speed", "message_rounds",
                                         "follower_mode", "message_prediction")}
        kw["robot_radius"] = scenario.formation.robot_radius
        kw.update(overrides)
        return cls(**kw)

    @property
    def control_every(self) -> int:
        """Simulation steps per control step."""
        return int(round(self.control_dt / self.dt))


# ------------------------------------------------------------------------------------- reference
class FormationReference:
    """The timed reference ``p*(t)`` of eq. (4), with the start pose held for ``hold`` seconds.

    Parameters
    ----------
    timed:
        The time-parameterised pose path (:class:`mpc.TimedReference`).
    shape:
        ``(n, 2)`` the nominal shape ``r`` the targets map (centred) [m].
    hold:
        Seconds the start pose is held before the path starts [s].
    limit_scale:
        The MPC's speed limit is ``timed.speed_limit / limit_scale`` (capped at ``v_cap``): the
        reference was timed at ``limit_scale * v_max`` and the rest is headroom.
    v_cap:
        The robots' top speed [m/s].
    """

    def __init__(self, timed: TimedReference, shape: np.ndarray, hold: float = 0.0, limit_scale: float = 1.0,
                 v_cap: float = np.inf) -> None:
        self.timed = timed
        self.shape = np.asarray(shape, float)
        self.hold = float(hold)
        self.limit_scale = float(limit_scale)
        self.v_cap = float(v_cap)

    @property
    def end_time(self) -> float:
        """Time the reference reaches the goal [s]."""
        return self.hold + self.timed.total_time

    def _tau(self, t):
        return np.asarray(t, float) - self.hold

    def targets(self, t, indices=None) -> np.ndarray:
        """``(..., m, 2)`` targets ``p*(t)`` [m] (eq. 4)."""
        r = self.shape if indices is None else self.shape[np.asarray(indices)]
        return self.timed.targets(self._tau(t), shape=r)

    def velocities(self, t, indices=None) -> np.ndarray:
        """``(..., m, 2)`` target velocities ``A_dot r + b_dot`` [m/s]."""
        r = self.shape if indices is None else self.shape[np.asarray(indices)]
        return self.timed.target_velocities(self._tau(t), shape=r)

    def targets_and_velocities(self, t, indices=None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`targets` and :meth:`velocities` from one evaluation of the timed pose."""
        r = self.shape if indices is None else self.shape[np.asarray(indices)]
        return self.timed.targets_and_velocities(self._tau(t), shape=r)

    def centre(self, t) -> np.ndarray:
        """``(..., 2)`` ``b(t)`` [m]."""
        return self.timed.b(self._tau(t))

    def speed_limit(self, t) -> np.ndarray:
        """``(...,)`` per-robot speed bound for the controller [m/s]."""
        return np.minimum(self.timed.speed_limit(self._tau(t)) / self.limit_scale, self.v_cap)


def _resample(path: np.ndarray, step: float) -> np.ndarray:
    """Linear resampling of a pose polyline so consecutive centres are at most ``step`` apart."""
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        d = b - a
        d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
        k = max(1, int(math.ceil(np.linalg.norm(d[:2]) / step)))
        s = np.arange(1, k + 1)[:, None] / k
        out.append(a + s * d)
    return np.concatenate(out)


def time_reference(path: np.ndarray, formation: Formation, settings: SimulationSettings,
                   limited: bool | None = None, resample_step: float = 0.25) -> FormationReference:
    """Time a pose path for the closed loop (speed-limited or the paper's baseline).

    Parameters
    ----------
    path:
        ``(K, 4)`` or ``(K, 5)`` poses ``[x, y, heading, scale(, scale_y)]`` (the smoothed path).
    formation:
        Its centred nominal shape is the reference's ``r``.
    settings:
        Limits and mode.
    limited:
        Override ``settings.speed_limits``.
    resample_step:
        Sparse waypoint paths are resampled linearly to this spacing [m] first.
    """
    p = np.asarray(path, float)
    if p.ndim != 2 or p.shape[1] not in (4, 5) or len(p) < 2:
        raise SimulationError(f"path: expected (K, 4) or (K, 5) poses with K >= 2, got shape {p.shape}")
    seg = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)
    if seg.max(initial=0.0) > resample_step * 1.5:
        p = _resample(p, resample_step)
    limited = settings.speed_limits if limited is None else limited
    shape = formation.r_centered
    v_ref = settings.reference_speed * settings.v_max
    scale_y = p[:, 4] if p.shape[1] == 5 else None
    if limited:
        lim = TimingLimits(v_max=v_ref, a_max=settings.a_max * settings.reference_speed,
                           a_lat_max=settings.a_lat_max * settings.reference_speed,
                           scale_rate_max=settings.scale_rate_max)
        timed = time_parameterize(p[:, :2], p[:, 2], p[:, 3], shape, lim, scale_y=scale_y)
        return FormationReference(timed, shape, settings.hold_time, settings.reference_speed, settings.v_max)
    # the paper's setup: only the centre's speed is limited; turns and scaling are not
    lim = TimingLimits(v_max=settings.v_max, a_max=settings.a_max, a_lat_max=math.inf, scale_rate_max=math.inf)
    timed = time_parameterize(p[:, :2], p[:, 2], p[:, 3], np.zeros((1, 2)), lim, scale_y=scale_y)
    return FormationReference(timed, shape, settings.hold_time, 1.0, settings.v_max)


# ------------------------------------------------------------------------------------- leaders
class MPCLeaders:
    """Leader velocities from the formation MPC (built once; OSQP each control step).

    Parameters
    ----------
    reference:
        The timed reference.
    formation:
        Leaders and shape.
    settings:
        Horizon, control step, limits.
    leaders:
        Leader rows of the reference (default ``formation.leaders``; after a robot loss the new set).
    """

    def __init__(self, reference: FormationReference, formation: Formation, settings: SimulationSettings,
                 leaders: np.ndarray | None = None) -> None:
        self.reference = reference
        self.leaders = np.array(formation.leaders if leaders is None else leaders)
        self.horizon = settings.horizon
        self.dt = settings.control_dt
        self.mpc = FormationMPC(reference.shape[self.leaders],
                                MPCSettings(horizon=settings.horizon, dt=settings.control_dt, v_max=settings.v_max,
                                            a_max=settings.a_max * settings.mpc_accel_factor,
                                            q_track=settings.mpc_q_track, r_rate=settings.mpc_r_rate,
                                            terminal_weight=settings.mpc_terminal_weight))
        self._offsets = self.dt * np.arange(1, self.horizon + 1)

    def __call__(self, t: float, p_leaders: np.ndarray) -> tuple[np.ndarray, bool]:
        """``(n_l, 2)`` velocity command [m/s] and whether the MPC fell back."""
        times = t + self._offsets
        ref = self.reference.targets(times, self.leaders)
        res = self.mpc.step(p_leaders, ref, self.reference.speed_limit(times))
        return res.u, bool(res.fallback)


class ProportionalLeaders:
    """The baseline: ``u = pdot* + k_p (p* - p)`` capped at ``v_max`` (no turn or scale limits)."""

    def __init__(self, reference: FormationReference, formation: Formation, settings: SimulationSettings,
                 leaders: np.ndarray | None = None) -> None:
        self.reference = reference
        self.leaders = np.array(formation.leaders if leaders is None else leaders)
        self.k = settings.tracker_gain
        self.v_max = settings.v_max

    def __call__(self, t: float, p_leaders: np.ndarray) -> tuple[np.ndarray, bool]:
        u = self.reference.velocities(t, self.leaders) + self.k * (self.reference.targets(t, self.leaders) - p_leaders)
        return _cap(u, self.v_max), False


def _cap(v: np.ndarray, v_max: float) -> np.ndarray:
    """Scale rows of ``v`` down to norm ``v_max`` (direction kept)."""
    s = np.linalg.norm(v, axis=1)
    return v * np.minimum(1.0, v_max / np.maximum(s, 1e-300))[:, None]


# ------------------------------------------------------------------------------------- robots
class SphericalRobots:
    """The robots' model stage: XK-I kinematics of eq. (1) for all ``n`` robots at once.

    A thin stage object over :class:`formplan.kinematics.SphericalRobot` (inverse kinematics with its
    singular band at ``beta = pi/2``, motor-rate saturation that keeps the direction, exact
    zero-order-hold integration of ``q = [X, Y, psi, beta, phi]``); it returns the realised mean
    planar velocity over the step, which is what the result records.

    Parameters
    ----------
    radius:
        ``R`` [m].
    motor_rate_max:
        Bound on ``|beta_dot|`` and ``|phi_dot|`` [rad/s].
    reanchor_cos:
        Re-anchor the attitude chart when ``|cos beta|`` drops below this (see :meth:`step`); 0 disables.
    """

    def __init__(self, radius: float, motor_rate_max: float, reanchor_cos: float = 0.5) -> None:
        self.model = SphericalRobot(radius=float(radius), max_beta_rate=float(motor_rate_max),
                                    max_phi_rate=float(motor_rate_max))
        self.reanchor_cos = float(reanchor_cos)
        self.reanchors = 0
        self._w_prev: np.ndarray | None = None

    @staticmethod
    def initial_pose(positions: np.ndarray) -> np.ndarray:
        """``(n, 5)`` pose at rest at the given ``(n, 2)`` positions (angles zero)."""
        q = np.zeros((len(positions), 5))
        q[:, :2] = positions
        return q

    def step(self, q: np.ndarray, v_cmd: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Apply planar velocity commands ``(n, 2)`` for ``dt``: the new pose and the realised mean velocity.

        Before the command, a robot whose ``|cos beta|`` fell below ``reanchor_cos`` has its Euler chart
        re-anchored (``beta <- 0``; position, ``psi`` and ``phi`` kept). Eq. (1)'s singularity at
        ``beta = pi/2`` is gimbal lock of the X-Y-Z chart of a symmetric shell, and a holonomic
        velocity command rolls ``beta`` through it every ``pi R`` metres of along-heading travel; there
        the motor-rate limit (``|phi_dot| = |v . h_perp| / (R |cos beta|) <= motor_rate_max``) would
        otherwise stall the robot for a few tenths of a second each time (measured: 0.2 m tracking
        error spikes on paper-plant). The count is kept in :attr:`reanchors`.
        """
        near = np.abs(np.cos(q[:, 3])) < self.reanchor_cos
        if near.any():
            q = q.copy()
            q[near, 3] = 0.0
            self.reanchors += int(near.sum())
        # motor rates from the attitude half a step ahead: under a zero-order hold the heading turns
        # during the step (psi_dot = phi_dot sin beta), and rates computed at its start miss the
        # commanded velocity by up to 10 % (measured); the midpoint makes the miss second order
        # (predicted with the previous step's rates: one inverse kinematics per step)
        m = self.model
        if self._w_prev is None or len(self._w_prev) != len(q) or near.any():
            self._w_prev, _, _ = m.command(q, v_cmd)                      # (a re-anchored chart: fresh rates)
        q_mid = q + (0.5 * dt) * forward_kinematics(q, self._w_prev, m.radius)
        w, _, _ = m.command(q_mid, v_cmd)
        q_new = integrate(q, w, m.radius, dt)
        self._w_prev = w
        return q_new, (q_new[:, :2] - q[:, :2]) / dt


# ------------------------------------------------------------------------------------- result
@dataclass(frozen=True)
class SimulationMetrics:
    """The run's numbers (DESIGN.md definitions).

    Attributes
    ----------
    duration_s, steps:
        Simulated time [s] and steps.
    reached_goal:
        The formation's centroid ended within the goal tolerance and the formation is assembled
        (final tracking error below the convergence threshold).
    collision_free:
        No robot-obstacle contact (clearance > 0) and no robot-robot contact (distance > 2 R) at any step.
    convergence_time_s:
        First time after which the tracking error stays below 0.5 m for 5 s (None if never).
    tracking_error_max_after_convergence_m:
        Max tracking error for ``t > convergence_time`` (None if never converged).
    tracking_error_rms_m:
        RMS over robots and over the steps after convergence (over all steps if never converged).
    min_robot_obstacle_clearance_m, min_robot_robot_distance_m:
        Over every step.
    max_robot_speed_mps, speed_limit_mps:
        Largest realised robot speed and the robots' top speed ``v_max``.
    mpc_fallbacks:
        Number of control steps where the MPC fell back.
    peak_dose_rate:
        Largest dose rate any robot read [µSv/h].
    final_goal_distance_m:
        Distance of the final centroid from the goal [m].
    """

    duration_s: float
    steps: int
    reached_goal: bool
    collision_free: bool
    convergence_time_s: float | None
    tracking_error_max_after_convergence_m: float | None
    tracking_error_rms_m: float
    min_robot_obstacle_clearance_m: float
    min_robot_robot_distance_m: float
    max_robot_speed_mps: float
    speed_limit_mps: float
    mpc_fallbacks: int
    peak_dose_rate: float
    final_goal_distance_m: float

    def failure_reason(self) -> str | None:
        """None on success, else why the mission failed (one line)."""
        if not self.collision_free:
            if self.min_robot_obstacle_clearance_m <= 0:
                return f"a robot touched an obstacle (clearance {self.min_robot_obstacle_clearance_m:.3f} m)"
            return f"two robots touched (centre distance {self.min_robot_robot_distance_m:.3f} m)"
        if not self.reached_goal:
            return f"the formation did not reach the goal (centroid {self.final_goal_distance_m:.2f} m away)"
        return None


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
    faults:
        The :class:`formplan.faults.FaultLog` (events, recoveries, per-step fault state), or None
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
    settings: SimulationSettings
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


def convergence_time(t: np.ndarray, error: np.ndarray, threshold: float = 0.5, window: float = 5.0) -> float | None:
    """First time after which ``error`` stays below ``threshold`` for at least ``window`` seconds.

    Parameters
    ----------
    t:
        ``(T,)`` uniformly spaced times [s].
    error:
        ``(T,)`` tracking error [m].

    Returns
    -------
    The start time of the first run of samples below the threshold lasting ``>= window`` (runs that
    reach the end of the record shorter than ``window`` do not count); None if there is none.
    """
    t = np.asarray(t, float)
    below = np.asarray(error) < threshold
    if len(t) < 2 or not below.any():
        return None
    dt = t[1] - t[0]
    need = int(math.ceil(window / dt - 1e-9))
    edges = np.diff(np.r_[0, below.astype(np.int8), 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    ok = np.flatnonzero(ends - starts >= need)
    return float(t[starts[ok[0]]]) if len(ok) else None


def compute_metrics(t, error_max, error_rms, clearance, robot_distance, velocities, fallback_count, dose_rate,
                    positions, goal, goal_tolerance, radius, settings: SimulationSettings) -> SimulationMetrics:
    """Reduce the recorded arrays to :class:`SimulationMetrics` (the DESIGN.md definitions)."""
    tc = convergence_time(t, error_max, settings.converge_threshold, settings.converge_window)
    after = t > tc if tc is not None else np.zeros(len(t), bool)
    e_after = float(error_max[after].max()) if after.any() else None
    rms_sel = error_rms[after] if after.any() else error_rms
    rms = float(np.sqrt(np.mean(rms_sel ** 2)))
    final_centroid = positions[-1].mean(axis=0)
    goal_dist = float(np.linalg.norm(final_centroid - goal))
    min_clear = float(clearance.min())
    min_rr = float(robot_distance.min())
    return SimulationMetrics(
        duration_s=float(t[-1] + settings.dt), steps=int(len(t)),
        reached_goal=bool(goal_dist <= goal_tolerance and error_max[-1] < settings.converge_threshold),
        collision_free=bool(min_clear > 0 and min_rr > 2 * radius),
        convergence_time_s=tc, tracking_error_max_after_convergence_m=e_after, tracking_error_rms_m=rms,
        min_robot_obstacle_clearance_m=min_clear, min_robot_robot_distance_m=min_rr,
        max_robot_speed_mps=float(np.linalg.norm(velocities, axis=-1).max()), speed_limit_mps=settings.v_max,
        mpc_fallbacks=int(fallback_count), peak_dose_rate=float(np.max(dose_rate, initial=0.0, where=~np.isnan(dose_rate))),
        final_goal_distance_m=goal_dist)


# ------------------------------------------------------------------------------------- the loop
class Simulator:
    """The closed loop, its stages built once.

    Parameters
    ----------
    formation:
        Nominal shape, graph, leaders.
    omega:
        ``(n, n)`` verified stress matrix (``StressDesign.omega``).
    reference:
        From :func:`time_reference`.
    world:
        Obstacles (``signed_distance``) and bounds.
    field:
        The radiation field (sources may be empty).
    settings:
        Loop settings.
    initial_positions:
        ``(n, 2)`` where the robots start [m].
    goal:
        ``(2,)`` goal position of the formation's centre [m].
    goal_tolerance:
        [m].
    detector:
        Dose calibration.
    estimator_settings:
        Source estimator settings (default: over the world's bounds); ``False`` disables estimation.
    path:
        The pose path the reference was timed from (drawn in the figures).
    faults:
        :class:`formplan.faults.FaultSettings` to inject (None or a fault-free one: the loop is the
        fault-free loop, bit for bit). See :mod:`formplan.faults` for the models and the recovery.
    """

    def __init__(self, formation: Formation, omega: np.ndarray, reference: FormationReference, world,
                 field: RadiationField, settings: SimulationSettings, initial_positions: np.ndarray,
                 goal: np.ndarray, goal_tolerance: float = 1.0, detector: DetectorSpec | None = None,
                 estimator_settings: EstimatorSettings | None | bool = None, path: np.ndarray | None = None,
                 faults=None) -> None:
        p0 = np.asarray(initial_positions, float)
        if p0.shape != (formation.n, 2) or not np.all(np.isfinite(p0)):
            raise SimulationError(f"initial_positions: expected finite ({formation.n}, 2), got shape {p0.shape}")
        self.formation = formation
        self.settings = settings
        self.world = world
        self.field = field
        self.reference = reference
        self.goal = np.asarray(goal, float)[:2]
        self.goal_tolerance = float(goal_tolerance)
        self.radius = settings.robot_radius or formation.robot_radius
        self.p0 = p0
        self.path = np.zeros((0, 4)) if path is None else np.asarray(path, float)
        self.leaders = (MPCLeaders if settings.speed_limits else ProportionalLeaders)(reference, formation, settings)
        self.detectors = Detectors(field, detector, seed=settings.seed)
        self.faults = _FaultStage(self, faults) if faults is not None and faults.any else None
        self.followers = NeighbourFollowers(formation, omega, settings, reference=reference,
                                            **(self.faults.follower_kwargs() if self.faults else {}))
        self.robots = SphericalRobots(self.radius, settings.motor_rate_max)
        if estimator_settings is False or not field.sources:
            self.estimator = None
        else:
            # bins grow with the team so the likelihood's data size stays ~ that of 20 robots
            est = estimator_settings or EstimatorSettings(world.bounds, update_interval=settings.estimate_interval,
                                                          bin_time=0.5 * max(1.0, formation.n / 20.0))
            self.estimator = SourceEstimator(field, est, formation.n)
            if self.faults is not None:
                self.faults.feed_estimator(self.estimator)

    def run(self, progress: Callable[[float], None] | None = None) -> SimulationResult:
        """Simulate to the end of the reference plus ``tail_time`` (or ``duration_max``).

        Parameters
        ----------
        progress:
            Called with the simulated time [s] every simulated second.
        """
        st, fm = self.settings, self.formation
        n, dt = fm.n, st.dt
        end = min(self.reference.end_time + st.tail_time, st.duration_max)
        T = int(math.ceil(end / dt - 1e-9))
        rec = _Recorder(T, n)
        q = self.robots.initial_pose(self.p0)
        v_cmd = np.zeros((n, 2))
        fx = self.faults
        L = np.array(fm.leaders)
        u_l, fb = np.zeros((len(L), 2)), False
        every, per_second = st.control_every, max(1, int(round(1.0 / dt)))
        t0 = time.perf_counter()
        for k in range(T):
            t = k * dt
            p = q[:, :2]
            changed = fx is not None and fx.events(k, t, p, v_cmd)               # robot loss, detection, recovery
            L = self.leaders.leaders
            if k % every == 0 or changed:
                u_l, fb = self.leaders(t, p[L])                                   # MPC -> leader velocities
            v_cmd[L] = u_l
            v_cmd[self.followers.robots] = self.followers(t, p, v_cmd)            # eq. (5), neighbours only
            v_app = _cap(v_cmd, st.v_max) if fx is None else fx.apply(p, _cap(v_cmd, st.v_max))
            q_next, v = self.robots.step(q, v_app, dt)                            # eq. (1): IK, limits, integrate
            reading = self.detectors.read(p, dt)                                  # Poisson counts
            if fx is None:
                estimate = self._estimate(p, reading.counts, dt)                  # live source MLE
            else:
                reading, estimate = fx.read(k, p, reading, dt)                    # faulty detectors -> MLE
            rec.record(k, t, q, v, self.reference, reading, fb and k % every == 0, estimate, self)
            q = q_next
            if progress is not None and k % per_second == 0:
                progress(t)
        if self.estimator is not None:
            final = self.estimator.update(force=True) if fx is None else fx.feed.update(force=True)
            rec.final_estimate(final, self)
        return rec.result(self, time.perf_counter() - t0)

    def _estimate(self, p, counts, dt):
        if self.estimator is None:
            return None
        self.estimator.add(p, counts, dt)
        return self.estimator.update()


class _FaultStage:
    """The simulator's fault hooks (:mod:`formplan.faults`): events, the command filter, the detectors.

    Holds the team's state across a run: which robots run, the current structure (original indices of
    the team, its formation and stress design), the lost robots awaiting detection, the log.
    """

    def __init__(self, sim: Simulator, settings) -> None:
        from formplan.faults import DetectorFaults, FaultLog, MessageChannel

        self.sim = sim
        self.settings = settings
        n = sim.formation.n
        for x in settings.robot_loss:
            if x.robot >= n:
                raise SimulationError(f"faults.robot_loss: robot {x.robot} out of range for {n} robots")
        rng_links, rng_det = settings.generators()
        st = sim.settings
        self.alive = np.ones(n, bool)
        self.index = np.arange(n)
        self.team = sim.formation
        self.channel = MessageChannel(n, settings.message_loss, settings.message_delay, st.message_rounds, rng_links) \
            if settings.messages else None
        spec = sim.detectors.spec
        self.detectors = DetectorFaults(settings.detector_noise, settings.detector_dropout, spec.dose_per_count,
                                        spec.max_dose_rate, rng_det)
        self.loss_steps = {x.robot: int(math.ceil(x.time / st.dt - 1e-9)) for x in settings.robot_loss}
        self.detect_steps = {x.robot: int(math.ceil((x.time + settings.detection_delay) / st.dt - 1e-9))
                             for x in settings.robot_loss}
        self.lost: list[int] = []
        self.stopped = False
        self.feed = None
        self.log = FaultLog(settings)
        self._active: list[np.ndarray] = []
        self._valid: list[np.ndarray] = []
        self._delivery: list[float] = []
        self._avoiding: list[int] = []
        self._sent = 0
        self._delivered = 0

    def follower_kwargs(self) -> dict:
        return {"index": self.index, "channel": self.channel, "alive": self.alive}

    def feed_estimator(self, estimator) -> None:
        from formplan.faults import ExposureFeed

        self.feed = ExposureFeed(estimator, self.sim.formation.n)

    # -------------------------------------------------------------- events
    def events(self, k: int, t: float, p: np.ndarray, v: np.ndarray) -> bool:
        """Apply this step's losses and detections; True when the structure changed."""
        changed = False
        for robot, ks in self.loss_steps.items():
            if ks == k and self.alive[robot]:
                self.alive[robot] = False
                self.lost.append(robot)
                self.log.lost_positions[robot] = (float(p[robot, 0]), float(p[robot, 1]))
                self.log.events.append({"time_s": t, "kind": "robot_lost", "robot": robot,
                                        "position": list(self.log.lost_positions[robot]),
                                        "was_leader": bool(robot in self.sim.leaders.leaders)})
        for robot, kd in self.detect_steps.items():
            if kd == k and not self.stopped and robot in self.index:
                changed |= self._recover(robot, t, p, v)
        return changed

    def _recover(self, robot: int, t: float, p: np.ndarray, v: np.ndarray) -> bool:
        from formplan.faults import carry_over, reconfigure

        sim = self.sim
        rc = reconfigure(self.team, self.index, robot, self.settings.recovery_margin)
        self.log.reconfigurations.append(rc)
        self.log.events.append({"time_s": t, "kind": "loss_detected", "robot": robot, **rc.as_dict()})
        if rc.failure is not None:
            self.stopped = True
            self.log.safe_stop_s = t
            self.log.events.append({"time_s": t, "kind": "safe_stop", "reason": rc.failure})
            return False
        old = sim.followers
        self.team, self.index = rc.formation, rc.index
        st = sim.settings
        leaders = np.array(rc.leaders)
        if rc.design is not None:
            new = NeighbourFollowers(rc.formation, rc.design.omega, st, index=self.index, channel=self.channel,
                                     alive=self.alive, reference=sim.reference)
            carry_over(old.messages, old.index if old.index is not None else np.arange(len(p)), new.messages,
                       self.index)
        else:                                     # only leaders left: nobody runs eq. (5)
            new = _NoFollowers()
        sim.followers = new
        if not np.array_equal(np.sort(leaders), np.sort(sim.leaders.leaders)):
            sim.leaders = type(sim.leaders)(sim.reference, sim.formation, st, leaders=leaders)
            if isinstance(sim.leaders, MPCLeaders):
                sim.leaders.mpc.reset(_cap(v[leaders], st.v_max))
        return True

    # -------------------------------------------------------------- commands
    def apply(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Dead robots stop, a safe stop stops everyone; after a loss the barriers keep the rest off everything.

        From the first loss on, each running robot slides round the lost robots (:func:`avoid_discs`)
        and its command is then projected onto all its barriers at once: the lost robots, its nearest
        running neighbours and the nearest obstacle (:func:`formplan.faults.project_half_planes`).
        Before any loss nothing filters: the planned path knows every hazard. (An always-on barrier
        against the walls with gain 1/s and 0.1 m margin was measured worse on paper-plant: the
        formation fought the walls of the passage, in-motion errors of 3-9 m; the mutual and wall
        barriers here use ``keep_apart_gain`` = 10/s, so they act only just before contact.)
        """
        from formplan.faults import (apart_constraints, avoid_discs, disc_constraints, obstacle_constraints,
                                     project_half_planes)

        v = v.copy()
        v[~self.alive] = 0.0
        s, sim = self.settings, self.sim
        R = sim.radius
        hit = np.zeros(len(v), bool)
        if self.stopped:
            v[:] = 0.0
        elif self.lost:            # recovery mode: round the lost robots, and the running ones apart
            centres = np.array([self.log.lost_positions[i] for i in self.lost])
            radii = np.full(len(centres), R)
            v, hit = avoid_discs(p, v, centres, radii, R, s.avoid_margin, s.avoid_gain, self.alive,  # slide round
                                 world=sim.world)
            planes = [disc_constraints(p, centres, radii, R, s.avoid_margin, s.avoid_gain),
                      apart_constraints(p, R, s.keep_apart_margin, s.keep_apart_gain, self.alive),
                      obstacle_constraints(p, sim.world, R, s.obstacle_margin, s.keep_apart_gain)]
            v, held = project_half_planes(v, np.concatenate([a for a, _ in planes]),
                                          np.concatenate([b for _, b in planes]), self.alive)
            v = _cap(v, sim.settings.v_max)
            hit |= held
        self._avoiding.append(int(hit.sum()))
        self._active.append(self.alive.copy())
        if self.channel is not None:
            ds, dd = self.channel.sent - self._sent, self.channel.delivered - self._delivered
            self._sent, self._delivered = self.channel.sent, self.channel.delivered
            self._delivery.append(dd / ds if ds else 1.0)
        return v

    # -------------------------------------------------------------- detectors
    def read(self, k: int, p: np.ndarray, reading, dt: float):
        reading, valid = self.detectors.corrupt(reading, self.alive, dt)
        self._valid.append(valid)
        estimate = None
        if self.feed is not None:
            self.feed.add(p, reading.counts, valid, dt)
            estimate = self.feed.update()
        return reading, estimate

    def finish(self):
        """The :class:`formplan.faults.FaultLog` with its per-step arrays."""
        log = self.log
        log.active = np.array(self._active)
        log.reading_valid = np.array(self._valid)
        log.delivery = np.array(self._delivery) if self._delivery else np.ones(len(self._active))
        log.avoiding = np.array(self._avoiding)
        return log


class _NoFollowers:
    """The followers' stage when only leaders are left."""

    robots = np.zeros(0, np.int64)
    index = None

    def __call__(self, t, p, v):
        return np.zeros((0, 2))


class NeighbourFollowers:
    """The followers' stage: eq. (5) from neighbour messages (:class:`formplan.follower.FollowerLaw`).

    Each call, every robot broadcasts its position and velocity (leaders: the command just computed;
    followers: what they last applied) and every follower evaluates eq. (5) from what its neighbours
    sent, ``settings.message_rounds`` times. ``follower_mode="centralised"`` uses the reference solve.

    Parameters
    ----------
    formation, omega:
        The formation and its verified stress matrix.
    settings:
        Gain, message rounds, mode.
    index:
        ``(k,)`` the original robot index of each of ``formation``'s robots (default: the identity);
        after a robot loss the stage runs the remaining team's formation inside the full arrays.
    channel:
        A :class:`formplan.faults.MessageChannel` the messages go through (default: a perfect radio).
    alive:
        ``(n,)`` robots still running (shared with the simulator; only read with a channel).
    reference:
        The mission's timed reference (original robot indices), which every robot carries; used to
        warm-start the sweeps and to bring stale messages up to date
        (``settings.message_prediction == "reference"``).

    Attributes
    ----------
    robots:
        ``(n_f,)`` original indices of the followers, the rows the call's result is for.
    """

    def __init__(self, formation: Formation, omega: np.ndarray, settings: SimulationSettings,
                 index: np.ndarray | None = None, channel=None, alive: np.ndarray | None = None,
                 reference: FormationReference | None = None) -> None:
        self.law = FollowerLaw(formation, omega, gain=settings.gain, relaxation=_sweep_relaxation(formation, omega))
        self.messages = self.law.new_buffer()
        self.rounds = settings.message_rounds
        self.centralised = settings.follower_mode == "centralised"
        self.index = None if index is None else np.asarray(index, np.int64)
        self.robots = self.law.followers if self.index is None else self.index[self.law.followers]
        self.channel = channel
        self.alive = alive
        self.prediction = settings.message_prediction if reference is not None or \
            settings.message_prediction != "reference" else "none"
        self.reference = reference
        self.prediction_horizon = settings.prediction_horizon
        self._view = self.law.new_buffer()
        self._dt = settings.dt
        self._steps = int(math.ceil(settings.prediction_horizon / settings.dt)) + 2
        self._history: np.ndarray | None = None
        self._ref_block: tuple[int, np.ndarray] | None = None   # (first step, (steps, n, 4) [p*, pdot*])
        self._t0 = 0.0

    def __call__(self, t: float, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``(n_f, 2)`` velocities [m/s] of :attr:`robots` for positions ``p`` and velocities ``v`` ``(n, 2)`` (leaders' rows current)."""
        law = self.law
        if self.index is not None or self.channel is not None:
            return self._through_channel(t, p, v)
        if self.centralised:
            return law.centralised(p, v[law.leaders])
        v = v.copy()
        self._warm_start(t, v, law.followers)
        for _ in range(self.rounds):
            self.messages.broadcast(p, v, t)
            v[law.followers] = law.distributed(p, self.messages, v[law.followers])
        return v[law.followers]

    def _through_channel(self, t: float, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The same exchanges in the team's sub-formation, through the (faulty) channel."""
        law, idx = self.law, (np.arange(len(p)) if self.index is None else self.index)
        p_team = p[idx]
        if self.centralised:
            return law.centralised(p_team, v[idx[law.leaders]])
        v = v.copy()
        rows = self.robots
        self._warm_start(t, v, rows)
        if self.channel is None:
            for _ in range(self.rounds):
                self.messages.broadcast(p_team, v[idx], t)
                v[rows] = law.distributed(p_team, self.messages, v[rows])
            return v[rows]
        alive = np.ones(len(p), bool) if self.alive is None else self.alive
        self.channel.begin_step(self.messages.n_links)
        if self.prediction == "own-motion":
            self._remember(t, p)
        for _ in range(self.rounds):
            self.channel.exchange(self.messages, idx, p, v, t, alive)
            self.channel.handshake(self.messages, idx, p, v, t)
            v[rows] = law.distributed(p_team, self._aligned(t, p_team), v[rows])
        return v[rows]

    def _warm_start(self, t: float, v: np.ndarray, rows: np.ndarray) -> None:
        """Start this step's sweeps from each follower's last command plus its reference's velocity change since.

        A follower's own row of ``v`` is the command it computed one step ago; the sweeps of eq. (5)
        only contract its error by ``jacobi_radius ** rounds`` per step, so in an accelerating
        reference the velocities would lag by a few steps' worth of the change. Each follower carries
        the reference and knows its own place in it, so it adds ``pdot*_i(t) - pdot*_i(t - dt)``
        (``message_prediction == "reference"`` only; the paper's law is ``"none"``).
        """
        if self.prediction != "reference":
            return
        k = int(round(t / self._dt))
        then, now = self._reference_at(np.array([k - 1, k]) * self._dt)
        v[rows] += now[rows, 2:] - then[rows, 2:]

    def _reference_at(self, times: np.ndarray, robots: np.ndarray | None = None) -> np.ndarray:
        """Reference ``[p*, pdot*]`` at ``times``: ``(len, n, 4)``, or ``(len, 4)`` for ``robots[j]`` at ``times[j]``.

        Step times ``k dt`` (message stamps are times of earlier exchanges, so they are step times
        too) come from a block evaluated once for 256 steps ahead and ``prediction_horizon`` behind:
        one vectorised evaluation of the timed pose costs what a single one does (~0.1 ms). Other
        times, and stamps older than the block, are evaluated directly.
        """
        times = np.asarray(times, float)
        k = np.rint(times / self._dt).astype(np.int64)
        blk = self._ref_block
        if blk is None or not blk[0] <= k.max() < blk[0] + len(blk[1]):
            first = int(k.max()) - self._steps
            grid = (first + np.arange(self._steps + 256)) * self._dt
            blk = self._ref_block = (first, np.concatenate(self.reference.targets_and_velocities(grid), axis=-1))
        i = k - blk[0]
        miss = (i < 0) | (i >= len(blk[1])) | (k * self._dt != times)
        i = np.clip(i, 0, len(blk[1]) - 1)
        out = blk[1][i] if robots is None else blk[1][i, robots]
        if miss.any():
            direct = np.concatenate(self.reference.targets_and_velocities(times[miss]), axis=-1)   # (m, n, 4)
            out[miss] = direct if robots is None else direct[np.arange(len(direct)), robots[miss]]
        return out

    def _remember(self, t: float, p: np.ndarray) -> None:
        """Keep the robots' own positions of the last ``prediction_horizon`` seconds (each knows its past)."""
        h = self._history
        if h is None or h.shape[1] != len(p):
            self._history = h = np.repeat(p[None], self._steps, axis=0)
            self._t0 = t
        h[self._slot(t)] = p

    def _slot(self, t):
        return np.rint((np.asarray(t) - self._t0) / self._dt).astype(np.int64) % self._steps

    def _aligned(self, t: float, p_team: np.ndarray):
        """The messages as each follower uses them: a stale message brought up to the follower's clock.

        Messages are time-stamped. A delayed or stale message, used as is, compares the follower's
        position and velocity *now* with the neighbour's ``age`` seconds ago: a moving formation then
        looks ``age * v`` out of shape, and eq. (5) amplifies that through the followers' coupling by
        up to ``1 / mu_min`` of ``D^-1 Omega_ff`` (paper-plant, unaligned: 0.84 m of error per 0.05 s
        of delay at 0.8 m/s). Worse, the stale velocities close a delayed loop through the neighbours
        (a neutral delay system: ``v(t) = (I - D^-1 Omega_ff) v(t - age) + ...``) that rings at every
        change of speed.

        ``"reference"``: every robot carries the mission's timed reference (it is uploaded before the
        mission, like the leaders' MPC's), so a follower adds to neighbour ``j``'s message the change
        of ``j``'s target since the stamp, ``p*_j(t) - p*_j(s)`` and ``pdot*_j(t) - pdot*_j(s)``. The
        correction depends on time only, never on a state, so it adds no feedback loop: what stays
        delayed is only the team's deviation from the reference, which is small. If the team tracked
        the reference exactly, the corrected message would be the neighbour's current state.
        (Measured on paper-plant: in-motion error peaks 0.029 / 0.105 m at one / two steps of delay,
        against 0.53 / 1.14 m with ``"own-motion"`` and 0.84 / 1.66 m with ``"none"``, both of which
        touch the wall.)

        ``"own-motion"``: a follower shifts a neighbour's last position by its *own* displacement since
        the stamp (from its own record, at most ``prediction_horizon`` seconds back), so eq. (5) sees
        the formation's shape error at the stamp; velocities stay stale. (Shifting the velocities by
        the follower's own velocity change as well turns the sweeps into a delayed Richardson
        iteration with step 1 on ``D^-1 Omega_ff``, which its stiff modes make unstable.)

        Fresh messages (age 0) are used unchanged, so a fault-free run is not affected.
        """
        m = self.messages
        if self.prediction == "none":
            return m
        stale = m.stamp < t
        if not stale.any():
            return m
        idx = np.arange(len(p_team)) if self.index is None else self.index
        view = self._view
        if self.prediction == "reference":
            snd = idx[m.sender]
            change = self._reference_at(np.full(len(snd), t), snd) - self._reference_at(m.stamp, snd)  # (links, 4)
            view.position = m.position + change[:, :2]
            view.velocity = m.velocity + change[:, 2:]
            return view
        stamp = np.maximum(m.stamp, t - self.prediction_horizon)
        then = self._history[self._slot(stamp), idx[m.receiver]]          # (links, 2) own position at the stamp
        view.position = m.position + (p_team[m.receiver] - then)
        view.velocity = m.velocity
        return view


def _sweep_relaxation(formation: Formation, omega: np.ndarray) -> float:
    """Relaxation of the followers' velocity sweeps: ``2 / (mu_min + mu_max)`` of ``D^-1/2 Omega_ff D^-1/2``.

    With several message exchanges per step the positions are frozen during the exchanges, so the
    velocities follow a plain (relaxed) Jacobi iteration whose fastest contraction,
    ``(mu_max - mu_min) / (mu_max + mu_min)``, is at this relaxation (1 for paper-plant's design).
    """
    f = np.array(formation.followers)
    if len(f) == 0:
        return 1.0
    off = np.asarray(omega, float)[np.ix_(f, f)]
    dh = 1.0 / np.sqrt(np.diag(off))
    mu = np.linalg.eigvalsh(off * dh[:, None] * dh[None, :])
    return float(min(1.9, 2.0 / (mu[0] + mu[-1])))


class _Recorder:
    """Preallocated arrays the loop writes one row of per step."""

    def __init__(self, T: int, n: int) -> None:
        self.t = np.arange(T) * 0.0
        self.pos = np.zeros((T, n, 2))
        self.vel = np.zeros((T, n, 2))
        self.att = np.zeros((T, n, 3))
        self.fb = np.zeros(T, bool)
        self.counts = np.zeros((T, n), np.int64)
        self.dose = np.zeros((T, n))
        self.est: list[tuple[float, np.ndarray, float, float]] = []
        self._last_est = None

    def record(self, k, t, q, v, reference, reading, fallback, estimate, sim) -> None:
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
        log = sim.faults.finish() if sim.faults is not None else None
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
            rr = np.array([pdist(p).min() for p in self.pos])                      # O(n^2) per step, in C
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


def _clearance_with_lost(pos: np.ndarray, obstacle_d: np.ndarray, active: np.ndarray, log, radius: float):
    """``(T,)`` clearance and robot-robot distance when robots were lost.

    A lost robot is a disc obstacle of radius ``radius`` from its loss on: the running robots'
    clearance counts it (sphere to sphere), and robot-robot distance is over the running robots only.
    """
    T, n = active.shape
    clear = np.where(active, obstacle_d, np.inf).min(axis=1) - radius
    for robot, c in log.lost_positions.items():
        gone = ~active[:, robot]
        d = np.linalg.norm(pos - np.asarray(c), axis=-1) - 2 * radius        # (T, n) sphere to sphere
        d = np.where(active & gone[:, None], d, np.inf).min(axis=1)
        clear = np.minimum(clear, d)
    i, j = np.triu_indices(n, 1)
    dij = np.linalg.norm(pos[:, i] - pos[:, j], axis=-1)                       # (T, n(n-1)/2)
    both = active[:, i] & active[:, j]
    rr = np.where(both, dij, np.inf).min(axis=1)
    return clear, rr


def simulate(scenario, omega: np.ndarray, path: np.ndarray, settings: SimulationSettings | None = None,
             progress: Callable[[float], None] | None = None, faults: Any = None,
             **overrides: Any) -> SimulationResult:
    """Simulate a scenario's mission along a (smoothed) pose path.

    Parameters
    ----------
    scenario:
        The :class:`~formplan.scenario.Scenario` (formation, world, radiation, control, start).
    omega:
        ``(n, n)`` verified stress matrix.
    path:
        ``(K, 4|5)`` pose path ``[x, y, heading, scale(, scale_y)]``.
    settings:
        Loop settings (default: from the scenario, with ``overrides``).
    progress:
        See :meth:`Simulator.run`.
    faults:
        :class:`formplan.faults.FaultSettings` (default: the scenario's ``faults`` section; ``False``: none).
    """
    from formplan.faults import FaultSettings
    from formplan.radiation import field_from_scenario

    st = settings or SimulationSettings.from_scenario(scenario, **overrides)
    field, det = field_from_scenario(scenario)
    reference = time_reference(path, scenario.formation, st)
    if faults is None:
        faults = FaultSettings.from_spec(scenario.faults)
    sim = Simulator(scenario.formation, omega, reference, scenario.world, field, st, scenario.initial_positions,
                    np.asarray(scenario.mission.goal.position, float), scenario.mission.goal_tolerance, det,
                    path=path, faults=faults or None)
    return sim.run(progress)
