"""The followers' stage: eq. (5) evaluated from neighbour messages, several exchanges per step.

Three pieces, each with one job:

* the **transport** carries the messages: :class:`PerfectLink` (every message arrives at once) or the
  faulty radio :class:`formplan.faults.MessageChannel`, both behind ``begin_step`` / ``exchange``;
* a **predictor** per ``message_prediction`` mode brings what the transport delivered up to the
  follower's clock before eq. (5) uses it (:class:`ReferencePrediction`, :class:`OwnMotionPrediction`,
  :class:`NoPrediction`);
* :class:`NeighbourFollowers` runs the rounds: ``message_rounds`` exchanges per step, eq. (5) evaluated
  after each.

Why several exchanges per step: with the positions frozen, one exchange is one (relaxed) Jacobi sweep of
the followers' velocity system, which contracts the distance to the centralised velocities only by
:attr:`FollowerLaw.jacobi_radius`. One exchange per step leaves the followers lagging in turns; a few
exchanges per step (a faster radio than the control loop) close most of the gap. Large formations have
a Jacobi radius close to 1 (their softest modes), and there the distributed form needs the reference
warm start of :class:`ReferencePrediction` to follow a moving formation at all;
``follower_mode="centralised"`` is the reference solve.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol

import numpy as np

from formplan.control.follower_law import Convergence, FollowerLaw, MessageBuffer
from formplan.control.reference import FormationReference
from formplan.formation.formation import Formation

if TYPE_CHECKING:  # annotations only: formplan.scenario pulls in pydantic, FCL and OMPL, a measured
    # import-time cost that importing formplan.control does not otherwise pay
    from formplan.scenario import ControlSpec


#: The relaxation of the followers' sweeps (see :class:`FollowerLaw`): the fastest contraction per exchange.
RELAXATION = "optimal"


def follower_convergence(formation: Formation, omega: np.ndarray, settings: ControlSpec) -> Convergence:
    """How fast :class:`NeighbourFollowers` with these ``settings`` settle onto their targets.

    The figures of :meth:`FollowerLaw.convergence` for the stage's gain and relaxation, the scenario's
    ``control.dt`` and ``control.message_rounds``.

    Parameters
    ----------
    formation:
        The formation whose followers settle.
    omega:
        ``(n, n)`` stress matrix of the formation.
    settings:
        The control section: ``gain``, ``dt`` and ``message_rounds`` are read.
    """
    law = FollowerLaw(formation, omega, gain=settings.gain, relaxation=RELAXATION)
    return law.convergence(settings.dt, settings.message_rounds)


class Transport(Protocol):
    """How the neighbours' messages travel: one exchange fills the links of a :class:`MessageBuffer`.

    ``sent`` and ``delivered`` are running totals of link-messages due and delivered.
    """

    sent: int
    delivered: int

    def begin_step(self, n_links: int) -> None:
        """Start a step with ``n_links`` directed links (a faulty link stays down for the whole step)."""

    def exchange(self, buffer: MessageBuffer, index: np.ndarray, p: np.ndarray, v: np.ndarray, t: float,
                 alive: np.ndarray | None = None) -> None:
        """Every running robot sends its ``(n, 2)`` position and velocity (original indices) at ``t``;
        what arrives is written on ``buffer``'s links (local indices, robot ``i`` is ``index[i]``)."""


class PerfectLink:
    """The loss-free, delay-free radio: every message arrives on every link at once."""

    def __init__(self) -> None:
        self.sent = 0
        self.delivered = 0

    def begin_step(self, n_links: int) -> None:
        """Nothing to draw."""

    def exchange(self, buffer: MessageBuffer, index: np.ndarray, p: np.ndarray, v: np.ndarray, t: float,
                 alive: np.ndarray | None = None) -> None:
        """See :class:`Transport` (``alive`` is not needed: a dead robot's links are gone from the graph)."""
        buffer.broadcast(p[index], v[index], t)
        self.sent += buffer.n_links
        self.delivered += buffer.n_links


class NoPrediction:
    """``message_prediction="none"``: eq. (5) exactly as the paper writes it, messages used as they arrive."""

    def warm_start(self, t: float, v: np.ndarray, rows: np.ndarray) -> None:
        """Leave the followers' rows of ``v`` (their last commands) as they are."""

    def observe(self, t: float, p: np.ndarray) -> None:
        """Nothing to remember."""

    def align(self, t: float, messages: MessageBuffer, index: np.ndarray, p_team: np.ndarray) -> MessageBuffer:
        """The messages as eq. (5) uses them at ``t``: here, as delivered."""
        return messages


class ReferencePrediction(NoPrediction):
    """``message_prediction="reference"``: every robot carries the mission's timed reference.

    Like the leaders' MPC's, the reference is uploaded before the mission. A follower uses it twice:

    * :meth:`warm_start`: each step's sweeps start from the follower's last command plus the change of
      its own reference velocity over the step, ``pdot*_i(t) - pdot*_i(t - dt)``. The sweeps only
      contract the velocity error by ``jacobi_radius ** rounds`` per step, so in an accelerating
      reference the velocities would otherwise lag by a few steps' worth of the change. This acts
      without faults too.
    * :meth:`align`: to neighbour ``j``'s stale message it adds the change of ``j``'s target since the
      stamp, ``p*_j(t) - p*_j(s)`` and ``pdot*_j(t) - pdot*_j(s)``. A stale message used as is compares
      the follower's state *now* with the neighbour's ``age`` seconds ago: a moving formation looks
      ``age * v`` out of shape, eq. (5) amplifies that through the followers' coupling (by up to
      ``1 / mu_min`` of ``D^-1 Omega_ff``), and the stale velocities close a delayed loop that rings at
      every change of speed. The correction depends on time only, never on a state, so it adds no
      feedback loop: what stays delayed is only the team's deviation from the reference. If the team
      tracked the reference exactly, the corrected message would be the neighbour's current state.

    Parameters
    ----------
    reference:
        The mission's timed reference (original robot indices).
    dt:
        Simulation step [s]; message stamps are step times.
    horizon:
        How far behind the current step the cached block of the reference reaches [s] (older stamps
        are evaluated directly).
    view:
        A buffer over the same links, written with the aligned contents.
    """

    def __init__(self, reference: FormationReference, dt: float, horizon: float, view: MessageBuffer) -> None:
        self.reference = reference
        self._dt = dt
        self._behind = int(math.ceil(horizon / dt)) + 2
        self._view = view
        self._block: tuple[int, np.ndarray] | None = None   # (first step, (steps, n, 4) [p*, pdot*])

    def warm_start(self, t: float, v: np.ndarray, rows: np.ndarray) -> None:
        """Add each follower's reference velocity change over the last step to its row of ``v``."""
        k = int(round(t / self._dt))
        blk = self._block
        if blk is None or not blk[0] <= k - 1 < k < blk[0] + len(blk[1]):
            self.at(np.array([k - 1, k]) * self._dt)   # (re)fills the block
            blk = self._block
        i = k - blk[0]   # step times are block rows exactly: what at() returns, without its bookkeeping
        v[rows] += blk[1][i, rows, 2:] - blk[1][i - 1, rows, 2:]

    def align(self, t: float, messages: MessageBuffer, index: np.ndarray, p_team: np.ndarray) -> MessageBuffer:
        """Stale messages brought up to ``t`` with the sender's reference change; fresh ones as delivered."""
        m = messages
        if not (m.stamp < t).any():
            return m
        snd = index[m.sender]
        change = self.at(np.full(len(snd), t), snd) - self.at(m.stamp, snd)         # (links, 4)
        self._view.position = m.position + change[:, :2]
        self._view.velocity = m.velocity + change[:, 2:]
        return self._view

    def at(self, times: np.ndarray, robots: np.ndarray | None = None) -> np.ndarray:
        """Reference ``[p*, pdot*]`` at ``times``: ``(len, n, 4)``, or ``(len, 4)`` for ``robots[j]`` at ``times[j]``.

        Step times ``k dt`` (message stamps are times of earlier exchanges, so they are step times
        too) come from a block evaluated once for 256 steps ahead and ``horizon`` behind: one
        vectorised evaluation of the timed pose costs about what a single one does. Other times, and
        stamps older than the block, are evaluated directly.
        """
        times = np.asarray(times, float)
        k = np.rint(times / self._dt).astype(np.int64)
        blk = self._block
        if blk is None or not blk[0] <= k.max() < blk[0] + len(blk[1]):
            first = int(k.max()) - self._behind
            grid = (first + np.arange(self._behind + 256)) * self._dt
            blk = self._block = (first, np.concatenate(self.reference.targets_and_velocities(grid), axis=-1))
        i = k - blk[0]
        miss = (i < 0) | (i >= len(blk[1])) | (k * self._dt != times)
        i = np.clip(i, 0, len(blk[1]) - 1)
        out = blk[1][i] if robots is None else blk[1][i, robots]
        if miss.any():
            direct = np.concatenate(self.reference.targets_and_velocities(times[miss]), axis=-1)   # (m, n, 4)
            out[miss] = direct if robots is None else direct[np.arange(len(direct)), robots[miss]]
        return out


class OwnMotionPrediction(NoPrediction):
    """``message_prediction="own-motion"``: a stale message's position shifted by the follower's own motion.

    A follower adds to a neighbour's last position its *own* displacement since the stamp (from its
    own record, at most ``horizon`` seconds back), so eq. (5) sees the formation's shape error at the
    stamp; the velocities stay stale. (Shifting the velocities by the follower's own velocity change as
    well turns the sweeps into a delayed Richardson iteration with step 1 on ``D^-1 Omega_ff``, which
    its stiff modes make unstable.)

    Parameters
    ----------
    dt:
        Simulation step [s].
    horizon:
        How far back each robot keeps its own positions [s]; older stamps are clipped to it.
    view:
        A buffer over the same links, written with the aligned contents.
    """

    def __init__(self, dt: float, horizon: float, view: MessageBuffer) -> None:
        self._dt = dt
        self._horizon = horizon
        self._steps = int(math.ceil(horizon / dt)) + 2
        self._view = view
        self._history: np.ndarray | None = None
        self._t0 = 0.0

    def observe(self, t: float, p: np.ndarray) -> None:
        """Keep the robots' ``(n, 2)`` positions of the last ``horizon`` seconds (each knows its past)."""
        h = self._history
        if h is None or h.shape[1] != len(p):
            self._history = h = np.repeat(p[None], self._steps, axis=0)
            self._t0 = t
        h[self._slot(t)] = p

    def _slot(self, t):
        return np.rint((np.asarray(t) - self._t0) / self._dt).astype(np.int64) % self._steps

    def align(self, t: float, messages: MessageBuffer, index: np.ndarray, p_team: np.ndarray) -> MessageBuffer:
        """Stale messages' positions shifted by the receiver's own displacement since the stamp."""
        m = messages
        if not (m.stamp < t).any():
            return m
        stamp = np.maximum(m.stamp, t - self._horizon)
        then = self._history[self._slot(stamp), index[m.receiver]]          # (links, 2) own position at the stamp
        self._view.position = m.position + (p_team[m.receiver] - then)
        self._view.velocity = m.velocity
        return self._view


def make_predictor(settings: ControlSpec, reference: FormationReference | None,
                   view: MessageBuffer) -> NoPrediction:
    """The predictor of ``settings.message_prediction`` (``"reference"`` without a reference: none)."""
    mode = settings.message_prediction
    if mode == "reference" and reference is not None:
        return ReferencePrediction(reference, settings.dt, settings.prediction_horizon, view)
    if mode == "own-motion":
        return OwnMotionPrediction(settings.dt, settings.prediction_horizon, view)
    return NoPrediction()


class _NoFollowers:
    """The followers' stage when only leaders are left."""

    robots = np.zeros(0, np.int64)
    index = None

    def __call__(self, t, p, v):
        return np.zeros((0, 2))


class NeighbourFollowers:
    """The followers' stage: eq. (5) from neighbour messages (:class:`formplan.control.FollowerLaw`).

    Each call, every robot sends its position and velocity (leaders: the command just computed;
    followers: what they last applied) through the transport and every follower evaluates eq. (5)
    from what its neighbours' messages say after the predictor has brought them up to date,
    ``settings.message_rounds`` times. ``follower_mode="centralised"`` uses the reference solve.

    Parameters
    ----------
    formation, omega:
        The formation and its verified stress matrix.
    settings:
        Gain, message rounds, mode, prediction.
    index:
        ``(k,)`` the original robot index of each of ``formation``'s robots (default: the identity);
        after a robot loss the stage runs the remaining team's formation inside the full arrays.
    transport:
        How the messages travel (default: a :class:`PerfectLink`; under faults a
        :class:`formplan.faults.MessageChannel`).
    alive:
        ``(n,)`` robots still running (shared with the fault stages; passed to the transport).
    reference:
        The mission's timed reference (original robot indices), which every robot carries
        (``message_prediction="reference"``, see :class:`ReferencePrediction`).

    Attributes
    ----------
    robots:
        ``(n_f,)`` original indices of the followers, the rows the call's result is for.
    """

    def __init__(self, formation: Formation, omega: np.ndarray, settings: ControlSpec,
                 index: np.ndarray | None = None, transport: Transport | None = None,
                 alive: np.ndarray | None = None, reference: FormationReference | None = None) -> None:
        self.law = FollowerLaw(formation, omega, gain=settings.gain, relaxation=RELAXATION)
        self.messages = self.law.new_buffer()
        self.rounds = settings.message_rounds
        self.centralised = settings.follower_mode == "centralised"
        self.index = np.arange(formation.n) if index is None else np.asarray(index, np.int64)
        self.robots = self.index[self.law.followers]
        self.transport = PerfectLink() if transport is None else transport
        self.alive = alive
        self.predictor = make_predictor(settings, reference, self.law.new_buffer())

    def __call__(self, t: float, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``(n_f, 2)`` velocities [m/s] of :attr:`robots` for positions ``p`` and velocities ``v``
        ``(n, 2)`` (the leaders' rows current)."""
        law, idx, rows = self.law, self.index, self.robots
        p_team = p[idx]
        if self.centralised:
            return law.centralised(p_team, v[idx[law.leaders]])
        v = v.copy()
        self.predictor.warm_start(t, v, rows)
        self.transport.begin_step(self.messages.n_links)
        self.predictor.observe(t, p)
        if type(self.transport) is PerfectLink:
            # every message arrives fresh, so no predictor changes it: the sweeps need no buffer
            self.transport.sent += self.rounds * self.messages.n_links
            self.transport.delivered += self.rounds * self.messages.n_links
            v_team = v[idx]
            law.sweeps(p_team, v_team, self.rounds)
            v[idx] = v_team
            return v[rows]
        for _ in range(self.rounds):
            self.transport.exchange(self.messages, idx, p, v, t, self.alive)
            v[rows] = law.distributed(p_team, self.predictor.align(t, self.messages, idx, p_team), v[rows])
        return v[rows]
