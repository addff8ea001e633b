"""Fault injection and recovery for the closed loop (issue 8): what goes wrong on a nuclear site.

The scenario's ``faults`` section (:class:`formplan.scenario.FaultsSpec`) becomes a frozen
:class:`FaultSettings`; the simulation (:class:`formplan.simulate.Simulator`) plugs four pieces in:

* :class:`MessageChannel` -- neighbour messages of eq. (5) through a lossy, delayed radio. Each
  directed link is *down* for a whole control step with probability ``message_loss`` (one draw per
  link and step from the fault generator; every message exchange of that step is lost on it), and a
  message sent at step ``s`` arrives at step ``s + message_delay``. A follower keeps the last message a
  link delivered (:class:`formplan.follower.MessageBuffer`). A lost robot sends nothing any more.
* :class:`DetectorFaults` -- each count gets a relative Gaussian gain error (``detector_noise``, the
  standard deviation relative to the count, rounded back to a non-negative integer) and each reading
  is missing with probability ``detector_dropout``. A missing reading is recorded as NaN dose rate
  (never as zero dose) and enters the source estimator with zero exposure (:class:`ExposureFeed`).
* robot loss -- at ``time`` the robot stops dead (no motion, no messages, no readings) and becomes a
  disc obstacle of its own radius for the others. Its neighbours notice it ``detection_delay`` seconds
  later (a heartbeat timeout) and the team re-plans its structure with :func:`reconfigure`: remove the
  robot from the graph, promote a follower if a leader was lost (so the leaders still affinely span
  the plane), re-design the stress (adding :func:`formplan.stress.suggest_edges`' edges when the
  remaining graph admits none), :func:`formplan.stress.verify` it, then rebuild the follower law and
  the MPC's leader set, and continue. A recovery that cannot produce a verified design puts the team
  into a safe stop (every robot holds position) and says why.
* :func:`avoid_discs` -- the lost robots are not on the planned path, so every robot's command passes
  a control-barrier-function filter around them: with ``h = |p - c| - (R + R_c + margin)`` the
  approach speed is bounded, ``n . v >= -gain h``; the part of the command removed is turned into
  motion along the disc's tangent, so a robot directly behind a lost one slides round it instead of
  stopping. Robots far from every lost robot are untouched. From the first loss on, every running
  robot's command is then projected onto all its barriers at once (:func:`project_half_planes`, the
  CBF quadratic programme solved by Dykstra's projections): the lost robots, its two nearest running
  neighbours (:func:`apart_constraints`) and the nearest obstacle (:func:`obstacle_constraints`).
  Robots that swerve round a lost one, or whose targets move when the structure changes, must not
  run into each other or into a wall. The last two act only just before contact, so they are off
  in normal flight. (Filtering against one hazard after another was measured on paper-plant: each
  filter undid the previous one and a robot squeezed between a lost robot and its neighbour touched.)

Randomness: one :class:`numpy.random.SeedSequence` from ``seed`` spawns independent generators for
the links and for the detectors, apart from the detectors' Poisson generator, so adding a fault
section with zero faults changes nothing and a larger ``message_loss`` drops a superset of the links
(the same uniform draw per link and step is compared against the probability).
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from formplan.errors import FormationError, FormplanError
from formplan.follower import MessageBuffer
from formplan.formation import Formation, leaders_span_plane
from formplan.radiation import Reading

__all__ = [
    "FaultError",
    "RobotLoss",
    "FaultSettings",
    "MessageChannel",
    "DetectorFaults",
    "ExposureFeed",
    "Reconfiguration",
    "reconfigure",
    "sub_formation",
    "avoid_discs",
    "disc_constraints",
    "apart_constraints",
    "obstacle_constraints",
    "project_half_planes",
    "barrier",
    "carry_over",
    "FaultLog",
]


class FaultError(FormplanError, ValueError):
    """Fault settings that cannot be used."""


# ------------------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class RobotLoss:
    """Robot ``robot`` (index in the scenario's formation) stops dead at ``time`` [s]."""

    robot: int
    time: float

    def __post_init__(self) -> None:
        if not (isinstance(self.robot, (int, np.integer)) and self.robot >= 0):
            raise FaultError(f"faults.robot_loss.robot: must be a robot index >= 0, got {self.robot!r}")
        if not (math.isfinite(self.time) and self.time >= 0):
            raise FaultError(f"faults.robot_loss.time: must be a finite time >= 0 [s], got {self.time!r}")


@dataclass(frozen=True)
class FaultSettings:
    """What goes wrong, checked when built (the scenario's ``faults`` section plus recovery settings).

    Parameters
    ----------
    message_loss:
        Probability that a directed neighbour link is down for a control step, in ``[0, 1)``.
    message_delay:
        Delay of every neighbour message [steps of ``dt``].
    detector_noise:
        Relative standard deviation of a count's Gaussian gain error (0 = none).
    detector_dropout:
        Probability that a robot's reading of a step is missing, in ``[0, 1)``.
    robot_loss:
        The loss events (:class:`RobotLoss` or ``(robot, time)`` pairs), any order; kept sorted by time.
    seed:
        Seed of the fault generators (separate from the detectors' Poisson counts).
    detection_delay:
        Time from a robot's loss to its neighbours noticing it (heartbeat timeout) [s]; until then they
        use its last messages and the structure is unchanged.
    avoid_gain:
        ``gain`` [1/s] of the barrier filter around lost robots (:func:`avoid_discs`).
    avoid_margin:
        Clearance kept from a lost robot's sphere beyond contact [m].
    keep_apart_margin:
        Gap kept between two running robots' spheres [m] by :func:`apart_constraints`, the last line
        of defence when a fault pushes robots out of shape (paper-plant's formation keeps 0.19 m).
    keep_apart_gain:
        ``gain`` [1/s] of the mutual and the obstacle barriers: two robots may close in at most
        ``gain`` times their gap beyond the margin, so a high gain acts only just before contact
        (``gain * dt < 1``).
    obstacle_margin:
        Clearance from the map's obstacles held by the barrier of :func:`obstacle_constraints` [m];
        below the planner's 2 cm inflation, so a robot on its planned path is not held.
    recovery_margin:
        Normalised stress margin a recovery adds edges to reach (see :func:`reconfigure`; paper-plant's
        fault-free design has 0.37).
    """

    message_loss: float = 0.0
    message_delay: int = 0
    detector_noise: float = 0.0
    detector_dropout: float = 0.0
    robot_loss: tuple[RobotLoss, ...] = ()
    seed: int = 0
    detection_delay: float = 0.5
    avoid_gain: float = 1.0
    avoid_margin: float = 0.1
    keep_apart_margin: float = 0.05
    keep_apart_gain: float = 10.0
    obstacle_margin: float = 0.01
    recovery_margin: float = 0.3

    def __post_init__(self) -> None:
        for name in ("message_loss", "detector_dropout"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 <= v < 1):
                raise FaultError(f"faults.{name}: must be a probability in [0, 1), got {v!r}")
        if not (isinstance(self.message_delay, (int, np.integer)) and self.message_delay >= 0):
            raise FaultError(f"faults.message_delay: must be an integer number of steps >= 0, got {self.message_delay!r}")
        for name in ("detector_noise", "detection_delay", "avoid_margin", "keep_apart_margin", "obstacle_margin",
                     "recovery_margin"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise FaultError(f"faults.{name}: must be a finite number >= 0, got {v!r}")
        for name in ("avoid_gain", "keep_apart_gain"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise FaultError(f"faults.{name}: must be positive [1/s], got {v!r}")
        losses = tuple(x if isinstance(x, RobotLoss) else RobotLoss(int(x[0]), float(x[1])) for x in self.robot_loss)
        robots = [x.robot for x in losses]
        if len(set(robots)) != len(robots):
            raise FaultError(f"faults.robot_loss: robot {max(set(robots), key=robots.count)} is lost twice")
        object.__setattr__(self, "robot_loss", tuple(sorted(losses, key=lambda x: (x.time, x.robot))))
        object.__setattr__(self, "message_delay", int(self.message_delay))

    @classmethod
    def from_spec(cls, spec: Any, **overrides: Any) -> "FaultSettings":
        """From a :class:`formplan.scenario.FaultsSpec` (the scenario's ``faults``), with overrides."""
        kw = {k: getattr(spec, k) for k in ("message_loss", "message_delay", "detector_noise", "detector_dropout",
                                            "seed", "detection_delay", "recovery_margin")}
        kw["robot_loss"] = tuple(RobotLoss(int(x.robot), float(x.time)) for x in spec.robot_loss)
        kw.update(overrides)
        return cls(**kw)

    @property
    def messages(self) -> bool:
        """True when neighbour messages go through a :class:`MessageChannel` (loss, delay or a dead robot)."""
        return self.message_loss > 0 or self.message_delay > 0 or bool(self.robot_loss)

    @property
    def detectors(self) -> bool:
        """True when detector readings are corrupted or can be missing."""
        return self.detector_noise > 0 or self.detector_dropout > 0 or bool(self.robot_loss)

    @property
    def any(self) -> bool:
        """True when any fault is configured (False: the simulation is the fault-free loop, bit for bit)."""
        return self.messages or self.detectors

    def generators(self) -> tuple[np.random.Generator, np.random.Generator]:
        """Independent generators ``(links, detectors)`` spawned from ``seed``."""
        a, b = np.random.SeedSequence(self.seed).spawn(2)
        return np.random.default_rng(a), np.random.default_rng(b)

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON view."""
        return {"message_loss": self.message_loss, "message_delay_steps": self.message_delay,
                "detector_noise": self.detector_noise, "detector_dropout": self.detector_dropout,
                "robot_loss": [{"robot": x.robot, "time_s": x.time} for x in self.robot_loss],
                "seed": self.seed, "detection_delay_s": self.detection_delay,
                "avoid_gain_per_s": self.avoid_gain, "avoid_margin_m": self.avoid_margin,
                "keep_apart_margin_m": self.keep_apart_margin, "keep_apart_gain_per_s": self.keep_apart_gain,
                "obstacle_margin_m": self.obstacle_margin,
                "recovery_margin": self.recovery_margin}


# ------------------------------------------------------------------------------------- messages
class MessageChannel:
    """The neighbours' radio: per-link loss per step, a delay of ``k`` steps, silent dead robots.

    The queue holds what every robot sent at each of the last ``delay * rounds + 1`` exchanges (in the
    team's original robot indices, so it survives a reconfiguration); a link delivers the entry sent
    ``delay`` steps ago unless it is down this step or its sender was dead when it would have sent.

    Parameters
    ----------
    n:
        Robots in the original team.
    loss:
        Probability a directed link is down for a step.
    delay:
        Message delay [steps].
    rounds:
        Message exchanges per step (``SimulationSettings.message_rounds``).
    rng:
        Generator of the link draws.

    Attributes
    ----------
    sent, delivered:
        Running totals of link-messages due and delivered (``delivered / sent`` is the delivery ratio).
    """

    def __init__(self, n: int, loss: float, delay: int, rounds: int, rng: np.random.Generator) -> None:
        self.n = int(n)
        self.loss = float(loss)
        self.lag = int(delay) * int(rounds)
        self.rng = rng
        self._queue: deque[tuple[np.ndarray, np.ndarray, float, np.ndarray]] = deque(maxlen=self.lag + 1)
        self._up: np.ndarray | None = None
        self.sent = 0
        self.delivered = 0

    def begin_step(self, n_links: int) -> None:
        """Draw which of the ``n_links`` links are up for this step (one uniform per link and step)."""
        if self.loss > 0:
            self._up = self.rng.random(n_links) >= self.loss
        else:
            self._up = np.ones(n_links, bool)

    def exchange(self, buffer: MessageBuffer, index: np.ndarray, p: np.ndarray, v: np.ndarray, t: float,
                 alive: np.ndarray) -> None:
        """One exchange: every live robot sends ``(p, v)`` (original indices, ``(n, 2)``); due messages arrive.

        Parameters
        ----------
        buffer:
            The current graph's links, in the team's local indices.
        index:
            ``(n_team,)`` original index of each local robot.
        alive:
            ``(n,)`` robots still running (dead robots send nothing).
        """
        self._queue.append((p.copy(), v.copy(), float(t), alive.copy()))
        if self._up is None or len(self._up) != buffer.n_links:
            self.begin_step(buffer.n_links)
        self.sent += buffer.n_links
        if len(self._queue) <= self.lag:           # nothing sent long enough ago has arrived yet
            return
        ps, vs, ts, alive_then = self._queue[0]
        src = index[buffer.sender]
        ok = self._up & alive_then[src]
        self.delivered += int(ok.sum())
        if ok.all():
            buffer.deliver(slice(None), ps[src], vs[src], np.full(buffer.n_links, ts))
        elif ok.any():
            buffer.deliver(ok, ps[src[ok]], vs[src[ok]], np.full(int(ok.sum()), ts))

    def handshake(self, buffer: MessageBuffer, index: np.ndarray, p: np.ndarray, v: np.ndarray, t: float) -> None:
        """Fill every link that never delivered with the oldest message in flight (or the current state).

        The first exchange of a (re)configured graph is acknowledged: a follower must hear every
        neighbour once before eq. (5) can run. Links that already carry a message keep it.
        """
        empty = ~np.isfinite(buffer.stamp)
        if not empty.any():
            return
        if self._queue:
            ps, vs, ts, _ = self._queue[0]
        else:
            ps, vs, ts = p, v, float(t)
        src = index[buffer.sender[empty]]
        buffer.deliver(empty, ps[src], vs[src], np.full(int(empty.sum()), ts))


def carry_over(old: MessageBuffer, old_index: np.ndarray, new: MessageBuffer, new_index: np.ndarray) -> None:
    """Copy the last messages of links present in both graphs (matched by original robot indices)."""
    key_old = old_index[old.sender] * 1_000_003 + old_index[old.receiver]
    key_new = new_index[new.sender] * 1_000_003 + new_index[new.receiver]
    order = np.argsort(key_old)
    pos = np.searchsorted(key_old[order], key_new)
    pos = np.minimum(pos, len(order) - 1)
    hit = key_old[order][pos] == key_new if len(order) else np.zeros(len(key_new), bool)
    src = order[pos[hit]]
    new.deliver(hit, old.position[src], old.velocity[src], old.stamp[src])


# ------------------------------------------------------------------------------------- detectors
class DetectorFaults:
    """Gain noise and dropout of the detectors; dead robots read nothing.

    Parameters
    ----------
    noise:
        Relative standard deviation of each count's gain error.
    dropout:
        Probability that a reading is missing.
    dose_per_count:
        Calibration [µSv/h per count/s] to recompute the dose rate of a noisy count.
    max_dose_rate:
        Top of the detector's range [µSv/h].
    rng:
        Generator of the detector faults.
    """

    def __init__(self, noise: float, dropout: float, dose_per_count: float, max_dose_rate: float,
                 rng: np.random.Generator) -> None:
        self.noise = float(noise)
        self.dropout = float(dropout)
        self.k = float(dose_per_count)
        self.max_dose = float(max_dose_rate)
        self.rng = rng

    def corrupt(self, reading: Reading, alive: np.ndarray, dt: float) -> tuple[Reading, np.ndarray]:
        """The reading as the robots report it, and ``(n,)`` which readings exist.

        Missing readings have count 0 and dose rate NaN.
        """
        n = len(reading.counts)
        counts = reading.counts
        if self.noise > 0:
            gain = 1.0 + self.noise * self.rng.standard_normal(n)
            counts = np.maximum(0, np.rint(counts * gain)).astype(np.int64)
        valid = alive.copy()
        if self.dropout > 0:
            valid &= self.rng.random(n) >= self.dropout
        counts = np.where(valid, counts, 0)
        true_dose = self.k * counts / dt
        dose = np.where(valid, np.minimum(true_dose, self.max_dose), np.nan)
        return Reading(counts, dose, valid & (true_dose > self.max_dose)), valid


class ExposureFeed:
    """Feeds a :class:`~formplan.radiation.SourceEstimator` readings with per-robot exposure.

    The estimator's own :meth:`~formplan.radiation.SourceEstimator.add` assumes every robot counted for
    the whole step; with missing readings that would bias the strength low by the dropout fraction.
    This feed bins each robot's counts and *its own* counting time and hands closed bins to
    ``add_readings``, then re-solves on the estimator's schedule (``update_interval``, grid every
    ``grid_interval``), with the same public calls the estimator's ``update`` makes.
    """

    def __init__(self, estimator: Any, n: int) -> None:
        self.est = estimator
        self.n = int(n)
        self._pos = np.zeros((n, 2))
        self._cnt = np.zeros(n)
        self._exp = np.zeros(n)
        self._bin_t = 0.0
        self._t = 0.0
        self._last_update = -np.inf
        self._last_grid = -np.inf

    def add(self, p: np.ndarray, counts: np.ndarray, valid: np.ndarray, dt: float) -> None:
        """One step: ``(n, 2)`` positions, ``(n,)`` counts, ``(n,)`` which readings exist."""
        w = valid * dt
        self._pos += p * w[:, None]
        self._cnt += np.where(valid, counts, 0)
        self._exp += w
        self._bin_t += dt
        self._t += dt
        if self._bin_t >= self.est.settings.bin_time - 1e-12:
            self._flush()

    def _flush(self) -> None:
        ok = self._exp > 0
        if ok.any():
            self.est.add_readings(self._pos[ok] / self._exp[ok, None], self._cnt[ok], self._exp[ok])
        self._pos[:] = 0.0
        self._cnt[:] = 0.0
        self._exp[:] = 0.0
        self._bin_t = 0.0

    def update(self, force: bool = False):
        """Like :meth:`SourceEstimator.update`: re-solve every ``update_interval`` of data (or now)."""
        st = self.est.settings
        if not force and self._t - self._last_update < st.update_interval - 1e-9:
            return self.est.estimate
        if force:
            self._flush()
        grid = force or self._t - self._last_grid >= st.grid_interval - 1e-9
        est = self.est.solve(self._t, grid=grid)
        if est is None:                 # no counts yet: try again next step, as the estimator does
            return self.est.estimate
        self._last_update = self._t
        if grid:
            self._last_grid = self._t
        return est


# ------------------------------------------------------------------------------------- avoidance
def barrier(v: np.ndarray, normal: np.ndarray, h: np.ndarray, gain: float, mask: np.ndarray,
            share: float = 1.0, slide: bool = True, side: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One control-barrier constraint per robot: ``normal . v >= -share * gain * h``.

    A violating command loses the offending part along ``normal`` (the unit vector pointing away from
    the hazard) and gains as much speed along the tangent, on the side the command already leans to
    (left on a tie), so a robot heading straight at a hazard slides round it instead of stopping.

    Parameters
    ----------
    v:
        ``(n, 2)`` commands [m/s].
    normal:
        ``(n, 2)`` unit normals away from each robot's hazard.
    h:
        ``(n,)`` barrier value: distance beyond the allowed minimum [m] (``inf``: no hazard).
    gain:
        Barrier gain [1/s]: the distance can only shrink like ``exp(-gain t)``.
    mask:
        ``(n,)`` robots the constraint applies to.
    share:
        The robot's share of a mutual constraint (1/2 between two robots that both filter).
    slide:
        Turn the removed normal speed into tangential speed (False: plain projection).
    side:
        ``(n,)`` +1 / -1: the tangent ``(-n_y, n_x)`` or its opposite to slide along (default: the
        side the command leans to).

    Returns
    -------
    ``(n, 2)`` filtered commands and ``(n,)`` True where the command changed.
    """
    vn = np.einsum("ij,ij->i", normal, v)
    with np.errstate(invalid="ignore"):
        short = np.where(mask & np.isfinite(h), np.maximum(0.0, -share * gain * h - vn), 0.0)
    act = short > 0
    if not act.any():
        return v, act
    v = v.copy()
    if not slide:
        v[act] += short[act, None] * normal[act]
        return v, act
    tang = np.stack([-normal[:, 1], normal[:, 0]], axis=1)
    if side is None:
        side = _lean(tang, v)
    v[act] += short[act, None] * (normal[act] + side[act, None] * tang[act])
    return v, act


def _lean(tang: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``(n,)`` +1 where the command leans along the tangent, -1 where against it (+1 on a tie)."""
    side = np.sign(np.einsum("ij,ij->i", tang, v))
    side[side == 0] = 1.0
    return side


def avoid_discs(p: np.ndarray, v: np.ndarray, centres: np.ndarray, radii: np.ndarray, radius: float,
                margin: float, gain: float, moving: np.ndarray, world=None) -> tuple[np.ndarray, np.ndarray]:
    """Barrier filter of velocity commands around static discs (the lost robots), see :func:`barrier`.

    For robot ``i`` and disc ``c`` the barrier is :func:`disc_constraints`'. A robot slides round a
    disc on the side its command leans to, unless a ``world`` says the robot would not fit there (the
    passing point beside the disc, one robot diameter out, is nearer than ``radius + margin`` to an
    obstacle) and the other side has more room. (A lost robot in paper-plant's wall gap left 0.42 m on
    the side the command leaned to and 2.4 m on the other; sliding by the lean, the robot behind it
    stuck there.)

    Parameters
    ----------
    p, v:
        ``(n, 2)`` positions [m] and commands [m/s].
    centres, radii:
        ``(k, 2)`` disc centres [m] and ``(k,)`` radii [m].
    radius:
        The robots' radius [m].
    margin:
        Extra clearance [m].
    gain:
        Barrier gain [1/s].
    moving:
        ``(n,)`` robots to filter (the lost ones are not).
    world:
        A :class:`formplan.world.World` whose obstacles choose the side (optional).

    Returns
    -------
    ``(n, 2)`` filtered commands and ``(n,)`` True where a disc changed the command.
    """
    v = np.array(v, float)
    touched = np.zeros(len(v), bool)
    centres = np.asarray(centres, float).reshape(-1, 2)
    radii = np.asarray(radii, float).reshape(-1)
    normals, bounds = disc_constraints(p, centres, radii, radius, margin, 1.0)     # bound = -h
    for c, rc, nrm, h in zip(centres, radii, normals, -bounds):
        side = None
        if world is not None and world.obstacles:
            tang = np.stack([-nrm[:, 1], nrm[:, 0]], axis=1)
            reach = rc + margin + 2.0 * radius
            room = world.signed_distance(np.concatenate([c + reach * tang, c - reach * tang]))
            side = _lean(tang, v)
            here = np.where(side > 0, room[: len(p)], room[len(p):])     # room on the side it leans to
            there = np.where(side > 0, room[len(p):], room[: len(p)])
            side = np.where((here < radius + margin) & (there > here), -side, side)
        v, act = barrier(v, nrm, h, gain, moving, side=side)
        touched |= act
    return v, touched


def disc_constraints(p: np.ndarray, centres: np.ndarray, radii: np.ndarray, radius: float, margin: float,
                     gain: float) -> tuple[np.ndarray, np.ndarray]:
    """Barrier half-planes ``normal . v >= bound`` of every robot against every disc (the lost robots).

    ``h = |p_i - c| - (radius + r_c + margin)``, ``bound = -gain h``. Returns ``(k, n, 2)`` normals and
    ``(k, n)`` bounds for ``k`` discs.
    """
    c = np.asarray(centres, float).reshape(-1, 1, 2)
    d = p[None] - c                                                       # (k, n, 2)
    dist = np.hypot(d[..., 0], d[..., 1])
    normal = d / np.maximum(dist, 1e-9)[..., None]
    h = dist - (radius + np.asarray(radii, float).reshape(-1, 1) + margin)
    return normal, -gain * h


def apart_constraints(p: np.ndarray, radius: float, margin: float, gain: float, moving: np.ndarray,
                      neighbours: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Mutual barrier half-planes between running robots: each robot against its nearest running ones.

    ``h = |p_i - p_j| - (2 radius + margin)`` and each robot takes half (``bound = -gain h / 2``), so
    two robots together close in at most ``gain h``. Returns ``(neighbours, n, 2)`` normals and
    ``(neighbours, n)`` bounds (``-inf``: no constraint).
    """
    moving = np.asarray(moving, bool)
    n = len(p)
    k = max(0, min(neighbours, int(moving.sum()) - 1))
    d = p[:, None, :] - p[None, :, :]
    dist = np.hypot(d[..., 0], d[..., 1])
    dist[~moving[:, None] | ~moving[None, :]] = np.inf
    np.fill_diagonal(dist, np.inf)
    j = np.argsort(dist, axis=1)[:, :k].T                                 # (k, n) nearest first
    rows = np.arange(n)[None, :]
    dj = dist[rows, j]
    normal = d[rows, j] / np.maximum(dj, 1e-9)[..., None]
    with np.errstate(invalid="ignore"):
        bound = np.where(np.isfinite(dj), -0.5 * gain * (dj - (2.0 * radius + margin)), -np.inf)
    return normal, bound


def obstacle_constraints(p: np.ndarray, world, radius: float, margin: float,
                         gain: float) -> tuple[np.ndarray, np.ndarray]:
    """Barrier half-plane of every robot against the map's nearest obstacle, ``(1, n, 2)`` and ``(1, n)``.

    ``h = d - (radius + margin)`` with ``d`` the exact signed distance of the robot's centre
    (:meth:`formplan.world.World.nearest`) and its push-away direction as the normal.
    """
    if not world.obstacles:
        return np.zeros((0, len(p), 2)), np.zeros((0, len(p)))
    near = world.nearest(p)
    return near.direction[None], (-gain * (near.distance - (radius + margin)))[None]


def project_half_planes(v: np.ndarray, normals: np.ndarray, bounds: np.ndarray, mask: np.ndarray,
                        iterations: int = 50, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """The command closest to ``v`` inside every half-plane ``normals[k] . u >= bounds[k]``, per robot.

    The control-barrier-function QP ``min |u - v|^2`` subject to all the barriers at once, solved for
    every robot together by Dykstra's alternating projections (exact projection onto an intersection of
    convex sets; a few constraints per robot, so it converges in a few sweeps). A robot whose
    half-planes do not intersect (boxed in) gets the point Dykstra's iteration reaches, which spreads
    the violation over them.

    Parameters
    ----------
    v:
        ``(n, 2)`` commands.
    normals, bounds:
        ``(K, n, 2)`` unit normals and ``(K, n)`` bounds (``-inf``: inactive).
    mask:
        ``(n,)`` robots to filter.

    Returns
    -------
    ``(n, 2)`` commands and ``(n,)`` True where they changed.
    """
    v = np.asarray(v, float)
    mask = np.asarray(mask, bool)
    if normals.shape[0] == 0:
        return v, np.zeros(len(v), bool)
    viol = (np.einsum("kni,ni->kn", normals, v) < bounds) & mask[None]
    act = viol.any(axis=0)
    if not act.any():
        return v, act
    nrm, b = normals[:, act], bounds[:, act]
    u = v[act].copy()
    corr = np.zeros_like(nrm)                                             # Dykstra's increments
    for _ in range(iterations):
        moved = 0.0
        for k in range(nrm.shape[0]):
            y = u + corr[k]
            short = np.maximum(0.0, b[k] - np.einsum("ni,ni->n", nrm[k], y))
            new = y + short[:, None] * nrm[k]
            corr[k] = y - new
            moved = max(moved, float(np.abs(new - u).max()))
            u = new
        if moved < tol:
            break
    out = v.copy()
    out[act] = u
    return out, act


# ------------------------------------------------------------------------------------- recovery
def sub_formation(formation: Formation, keep: np.ndarray, leaders: tuple[int, ...],
                  extra_edges: list[tuple[int, int]] = ()) -> Formation:
    """The formation of robots ``keep`` (indices into ``formation``), re-indexed ``0..k-1``.

    ``leaders`` and ``extra_edges`` are in the *new* indices; edges touching a removed robot go.
    """
    keep = np.asarray(keep, np.int64)
    local = -np.ones(formation.n, np.int64)
    local[keep] = np.arange(len(keep))
    e = local[formation.edges]
    e = e[(e >= 0).all(axis=1)]
    if len(extra_edges):
        e = np.vstack([e, np.asarray(extra_edges, np.int64).reshape(-1, 2)])
    return Formation(formation.r[keep], e, tuple(int(i) for i in leaders), formation.robot_radius)


@dataclass(frozen=True)
class Reconfiguration:
    """What :func:`reconfigure` did after a robot loss.

    Attributes
    ----------
    lost:
        Original index of the lost robot.
    index:
        ``(k,)`` original indices of the robots that remain (the new formation's robot ``i`` is ``index[i]``).
    formation:
        The remaining robots' formation (new indices), with any added edges; None when recovery failed.
    design:
        Its verified :class:`~formplan.stress.StressDesign` (None with no followers left or on failure).
    verification:
        :func:`formplan.stress.verify` of ``design.omega`` on ``formation`` (re-run here, not trusted).
    leaders:
        Original indices of the new leaders.
    promoted:
        Original index of the follower promoted to leader (None when no leader was lost).
    added_edges:
        Edges added from :func:`formplan.stress.suggest_edges`, as original index pairs.
    removed_edges:
        Edges that touched the lost robot, original index pairs.
    wall_time_s:
        Wall time of the whole recovery [s].
    failure:
        None, or why no valid structure exists (the team then stops safely).
    """

    lost: int
    index: np.ndarray
    formation: Formation | None
    design: Any
    verification: Any
    leaders: tuple[int, ...]
    promoted: int | None
    added_edges: tuple[tuple[int, int], ...]
    removed_edges: tuple[tuple[int, int], ...]
    wall_time_s: float
    failure: str | None = None

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON view (original robot indices throughout)."""
        d = self.design
        return {"lost_robot": self.lost, "remaining_robots": [int(i) for i in self.index],
                "leaders": list(self.leaders), "promoted_follower": self.promoted,
                "removed_edges": [list(e) for e in self.removed_edges],
                "added_edges": [list(e) for e in self.added_edges],
                "stress_margin": None if d is None else float(d.margin),
                "stress_verified": None if self.verification is None else bool(self.verification.passed),
                "checks": None if self.verification is None else self.verification.as_dict(),
                "recovery_wall_time_s": self.wall_time_s, "failure": self.failure}


def _with_edges(fm: Formation, extra) -> Formation:
    return Formation(fm.r, np.vstack([fm.edges, np.asarray(extra, np.int64).reshape(-1, 2)]), fm.leaders,
                     fm.robot_radius)


def _design_with_repair(fm: Formation, min_margin: float = 0.0):
    """Design a stress for ``fm``; when none exists, add the suggested edges and design again.

    A design whose normalised margin is below ``min_margin`` gets the further edges
    :func:`~formplan.stress.suggest_edges` proposes to reach it (kept as is if none reach it).
    """
    from formplan.stress import StressInfeasibleError, design_stress, suggest_edges

    extra: list = []
    try:
        design = design_stress(fm, suggest=True)
    except StressInfeasibleError as exc:
        extra = list(exc.suggested_edges or [])
        design = None
    except FormationError:          # e.g. a disconnected graph: no self-stress to start from
        design = None
    if design is None:
        if not extra:
            extra = suggest_edges(fm)
        fm = _with_edges(fm, extra)
        design = design_stress(fm)
    if design.margin < min_margin:
        try:
            more = suggest_edges(fm, min_margin=min_margin)
        except StressInfeasibleError:
            more = []
        if more:
            fm = _with_edges(fm, more)
            design = design_stress(fm)
            extra = list(extra) + list(more)
    return fm, design, [tuple(int(x) for x in e) for e in extra]


def _promotion_candidates(fm_r: np.ndarray, leaders: list[int], followers: list[int], keep: int = 4) -> list[int]:
    """Followers that make the leaders span the plane, best-conditioned leader geometry first."""
    scored = []
    for f in followers:
        pts = fm_r[leaders + [f]]
        if not leaders_span_plane(pts):
            continue
        s = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
        scored.append((-float(s[-1]), f))
    return [f for _, f in sorted(scored)[:keep]]


def reconfigure(formation: Formation, index: np.ndarray, lost: int, min_margin: float = 0.3) -> Reconfiguration:
    """Re-plan the team's structure after robot ``lost`` (an original index) stopped.

    Parameters
    ----------
    formation:
        The team's current formation (local indices ``0..k-1``; robot ``i`` is original ``index[i]``).
    index:
        ``(k,)`` original indices of the current team.
    lost:
        Original index of the lost robot (must be in ``index``).
    min_margin:
        Normalised stress margin the recovery adds edges to reach (:func:`formplan.stress.suggest_edges`
        with ``min_margin``). Just-feasible repairs are soft: losing paper-plant's robot 6 left a margin
        of 0.089 and a follower touched a wall in the passage (measured); one more edge gives 0.38.

    Returns
    -------
    Reconfiguration
        Verified structure of the ``k - 1`` remaining robots, or ``failure`` set when there is none:
        fewer than 3 robots, no follower that makes the leaders span the plane, or no stress even with
        the suggested edges.

    Notes
    -----
    A lost leader is replaced by the follower whose promotion gives the largest stress margin among
    the (up to four) best-conditioned leader triangles; the stress is re-designed by
    :func:`formplan.stress.design_stress` (edges added when none exists or its margin is below
    ``min_margin``) and re-checked with :func:`formplan.stress.verify`.
    """
    from formplan.stress import verify

    t0 = time.perf_counter()
    index = np.asarray(index, np.int64)
    pos = np.flatnonzero(index == lost)
    if len(pos) != 1:
        raise FaultError(f"robot {lost} is not in the team {index.tolist()}")
    j = int(pos[0])
    keep = np.delete(np.arange(formation.n), j)
    new_index = index[keep]
    local = -np.ones(formation.n, np.int64)
    local[keep] = np.arange(len(keep))
    removed = tuple(tuple(int(x) for x in index[e]) for e in formation.edges if j in e)
    leaders = [int(local[i]) for i in formation.leaders if i != j]
    followers = [int(local[i]) for i in formation.followers if i != j]
    r = formation.r[keep]

    def fail(msg: str) -> Reconfiguration:
        return Reconfiguration(lost, new_index, None, None, None, tuple(int(new_index[i]) for i in leaders), None, (),
                               removed, time.perf_counter() - t0, msg)

    if len(keep) < 3:
        return fail(f"only {len(keep)} robots remain; an affine formation in the plane needs 3")
    candidates: list[int | None] = [None]
    if len(leaders) < 3 or not leaders_span_plane(r[leaders]):
        candidates = _promotion_candidates(r, leaders, followers)
        if not candidates:
            return fail(f"no remaining follower makes the leaders {[int(new_index[i]) for i in leaders]} span the plane")
    best = None
    reasons = []
    for c in candidates:
        lead = tuple(sorted(leaders + ([] if c is None else [c])))
        try:
            fm = sub_formation(formation, keep, lead)
            if fm.n - len(lead) == 0:           # only leaders left: no stress needed, MPC drives everyone
                option = (np.inf, fm, None, [], c)
            else:
                fm2, design, extra = _design_with_repair(fm, min_margin)
                option = (float(design.margin), fm2, design, extra, c)
        except FormplanError as exc:
            reasons.append(f"{'no promotion' if c is None else f'promoting robot {int(new_index[c])}'}: {exc}")
            continue
        if best is None or option[0] > best[0]:
            best = option
    if best is None:
        return fail("no valid stress for the remaining robots (" + "; ".join(reasons) + ")")
    _, fm, design, extra, c = best
    report = verify(fm, design.omega) if design is not None else None
    if report is not None and not report.passed:
        return fail("the re-designed stress failed verification: " + report.summary())
    return Reconfiguration(lost, new_index, fm, design, report, tuple(int(new_index[i]) for i in fm.leaders),
                           None if c is None else int(new_index[c]),
                           tuple(tuple(int(x) for x in new_index[list(e)]) for e in extra), removed,
                           time.perf_counter() - t0)


# ------------------------------------------------------------------------------------- the log
@dataclass
class FaultLog:
    """Fault events and per-step fault state, filled by the simulation (read by the report and plots).

    Attributes
    ----------
    settings:
        The :class:`FaultSettings`.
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
    """

    settings: FaultSettings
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
