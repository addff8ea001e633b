r"""The followers' control law, eq. (5) of the paper (Zhao 2018's single-integrator law), with a gain.

.. math::  \dot p_i = -\frac{1}{\gamma_i} \sum_{j \in N_i} w_{ij} \left[ k (p_i - p_j) - \dot p_j \right],
           \qquad \gamma_i = \sum_{j \in N_i} w_{ij} = \Omega_{ii}, \qquad i \in V_f .

The paper's law is ``k = 1``. Stacked over the followers it reads
``Omega_ff pdot_f = -k (Omega_ff p_f + Omega_fl p_l) - Omega_fl pdot_l``; with the target
``p_f* = -Omega_ff^{-1} Omega_fl p_l`` (the followers' places in the affine image the leaders span) the
error ``e = p_f - p_f*`` obeys ``de/dt = -k e`` exactly, for static and for moving leaders.

Follower velocities appear on both sides, so two forms are provided:

* :meth:`FollowerLaw.centralised` solves the stacked linear system (the reference);
* :meth:`FollowerLaw.distributed` is what a robot can run: each follower uses its own position and the
  last :class:`MessageBuffer` entries from its neighbours (their positions and velocities as last sent).
  Evaluating it once per control step is one (relaxed) Jacobi sweep of the linear system per step:
  ``v <- (1 - omega) v_prev + omega v_jacobi``, still neighbour-only.

Stability of the distributed form (derived for this module; checked in the tests). With
``T = D^{-1} Omega_ff`` (``D = diag(gamma)``, eigenvalues ``0 < mu_min <= ... <= mu_max``, mean 1) and an
Euler step ``dt``, each eigen-mode of the error obeys ``z^2 - (2 - a (1 + k dt)) z + (1 - a) = 0`` with
``a = omega mu``: the closed loop is stable iff ``omega mu_max < 4 / (2 + k dt)``. The paper's law
(``omega = 1``) therefore diverges whenever ``mu_max >= 4 / (2 + k dt)`` -- Zhao's 7-agent design has
``mu_max = 1.93``, so it is stable at ``dt = 0.05 s`` but not at ``dt = 0.1 s`` (k = 1), and larger
formations have ``mu_max`` well above 2. The default relaxation ``omega = min(1, 1 / mu_max)`` keeps every
``a <= 1``: stable for every ``k dt < 2``, no sign-alternating mode; as ``dt -> 0`` every mode with
``a > 4 k dt`` decays at the centralised rate ``k``, so the distributed form converges to the
centralised one. Modes with small ``a`` decay only at about ``a / (2 dt)`` per second: for large
formations (``mu_min / mu_max`` shrinks fast with ``n``) the distributed law is slow in its softest modes
-- a property of eq. (5) with one message exchange per step, not of the implementation.
With ``r`` exchanges per control step the condition becomes ``1 - (1 - omega mu)^r < 4 / (2 + k dt)``
(always true for even ``r``); :meth:`FollowerLaw.max_stable_dt` evaluates it.

How fast the followers settle, in seconds (:meth:`FollowerLaw.convergence`). With ``r`` exchanges per
step a mode's velocity moves ``b = 1 - (1 - omega mu)^r`` of the way to its centralised value, and the
mode obeys ``z^2 - (2 - b (1 + k dt)) z + (1 - b) = 0`` per step. A well-coupled mode (``b`` near 1)
decays like the centralised law, ``z = 1 - k dt``. A soft mode (small ``b``) is a lightly damped
oscillator of the position error and the lagging velocity: its roots are complex with
``|z| = sqrt(1 - b)``, which for the relaxed sweeps' slowest modes (``|1 - omega mu| = rho``, the
:attr:`FollowerLaw.jacobi_radius`) is ``rho^(r/2)`` per step. The error's envelope therefore shrinks
by the largest ``|z|`` over the spectrum per step: time constant ``tau = -dt / ln max|z|``, about
``2 dt / (r (-ln rho))`` when the soft modes dominate -- twice the sweeps' own
``dt / (r (-ln rho))``, because half of each step's contraction goes into the velocity lag.

Everything is vectorised over robots with sparse matrices over the directed links.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from formplan.errors import FormationError
from formplan.formation.formation import Formation


class MessageBuffer:
    """The last message each robot received from each neighbour (one slot per directed link).

    A message from robot ``j`` carries its position [m], velocity [m/s] and the time it was sent [s].
    Storing per link (not per sender) lets a simulation drop or delay messages on individual links:
    :meth:`broadcast` is the loss-free, delay-free case; :meth:`deliver` writes chosen links with
    chosen (possibly old) contents.

    Parameters
    ----------
    n:
        Number of robots.
    edges:
        ``(m, 2)`` undirected edges; links are ``edges`` in both directions (``2m`` of them).

    Attributes
    ----------
    sender, receiver:
        ``(2m,)`` robot indices of every link.
    position, velocity:
        ``(2m, 2)`` last delivered contents (NaN before the first delivery).
    stamp:
        ``(2m,)`` send time of the last delivered message (``-inf`` before the first).
    """

    def __init__(self, n: int, edges: np.ndarray) -> None:
        e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
        self.n = int(n)
        self.sender = np.concatenate([e[:, 0], e[:, 1]])
        self.receiver = np.concatenate([e[:, 1], e[:, 0]])
        links = len(self.sender)
        self.position = np.full((links, 2), np.nan)
        self.velocity = np.full((links, 2), np.nan)
        self.stamp = np.full(links, -np.inf)

    @property
    def n_links(self) -> int:
        """Number of directed links ``2m``."""
        return len(self.sender)

    def broadcast(self, positions: np.ndarray, velocities: np.ndarray, t: float,
                  delivered: np.ndarray | None = None) -> None:
        """Every robot sends its ``(n, 2)`` position and velocity at time ``t``.

        Parameters
        ----------
        delivered:
            ``(2m,)`` boolean mask of the links on which the message arrives (default all); the other
            links keep their previous contents (message loss).
        """
        p = np.asarray(positions, dtype=float)
        v = np.asarray(velocities, dtype=float)
        if p.shape != (self.n, 2) or v.shape != (self.n, 2):
            raise ValueError(f"broadcast: positions and velocities must be ({self.n}, 2), got {p.shape}, {v.shape}")
        mask = slice(None) if delivered is None else np.asarray(delivered, dtype=bool)
        src = self.sender[mask]
        self.position[mask] = p[src]
        self.velocity[mask] = v[src]
        self.stamp[mask] = t

    def deliver(self, links: np.ndarray, positions: np.ndarray, velocities: np.ndarray,
                stamps: np.ndarray) -> None:
        """Write messages on chosen links: ``links`` (k,) indices or (2m,) mask, contents ``(k, 2)``, ``(k,)``."""
        self.position[links] = positions
        self.velocity[links] = velocities
        self.stamp[links] = stamps

    def age(self, t: float) -> np.ndarray:
        """``(2m,)`` age of every link's last message at time ``t`` [s]."""
        return t - self.stamp


#: Settling means the error's envelope has shrunk to this fraction of its start.
SETTLE_FRACTION = 0.01


@dataclass(frozen=True)
class Convergence:
    """How fast the followers settle onto their targets, distributed and centralised (units: seconds).

    Parameters
    ----------
    dt:
        Euler step of the simulation [s].
    rounds:
        Message exchanges (relaxed Jacobi sweeps of eq. (5)) per step.
    gain:
        ``k`` of eq. (5) [1/s].
    relaxation:
        ``omega`` of the sweeps.
    mu_min, mu_max:
        Extreme eigenvalues of ``D^{-1} Omega_ff``.
    mu:
        ``(n_f,)`` all its eigenvalues, ascending.
    jacobi_radius:
        Contraction of one sweep with the positions frozen, ``max |1 - omega mu|``.
    step_radius:
        Contraction of the error's envelope per step of the closed loop, the largest ``|z|``.
    time_constant_s, settling_time_s:
        Distributed law: ``tau = -dt / ln(step_radius)`` and the time to :data:`SETTLE_FRACTION` of
        the initial error, ``tau ln(1 / SETTLE_FRACTION)`` (``inf`` when it does not converge).
    centralised_time_constant_s, centralised_settling_time_s:
        The centralised solve, whose error shrinks by ``1 - k dt`` per step whatever the stress.
    """

    dt: float
    rounds: int
    gain: float
    relaxation: float
    mu_min: float
    mu_max: float
    jacobi_radius: float
    step_radius: float
    time_constant_s: float
    settling_time_s: float
    centralised_time_constant_s: float
    centralised_settling_time_s: float

    @property
    def slowdown(self) -> float:
        """How many times slower the distributed law settles than the centralised solve."""
        return self.settling_time_s / self.centralised_settling_time_s

    def to_dict(self) -> dict[str, float | int | None]:
        """Plain-JSON view (``None`` for an infinite time)."""
        return {k: (v if not isinstance(v, float) or np.isfinite(v) else None) for k, v in asdict(self).items()}


def _time_constant(radius: float, dt: float) -> float:
    """``-dt / ln(radius)`` [s]: ``inf`` for a radius of 1 or more, 0 for 0."""
    if radius >= 1.0:
        return float("inf")
    if radius <= 0.0:
        return 0.0
    return -dt / float(np.log(radius))


class FollowerLaw:
    """Eq. (5) for every follower at once, built once per stress matrix.

    Parameters
    ----------
    formation:
        Leaders, followers, edges.
    omega:
        ``(n, n)`` valid stress matrix (e.g. ``StressDesign.omega``).
    gain:
        ``k > 0`` [1/s]: the tracking error decays like ``exp(-k t)``. The paper uses 1.
    relaxation:
        ``omega`` of the relaxed distributed form in ``(0, 2)``; ``None`` chooses ``min(1, 1/mu_max)``
        (stable for every ``k dt < 2``, see the module docstring); ``1.0`` is the paper's law exactly;
        ``"optimal"`` chooses ``min(1.9, 2 / (mu_min + mu_max))``, the relaxation at which repeated
        message exchanges with the positions frozen (a relaxed Jacobi iteration of the velocity
        system) contract fastest, by ``(mu_max - mu_min) / (mu_max + mu_min)`` per exchange.

    Attributes
    ----------
    followers, leaders:
        Index arrays.
    gamma:
        ``(n_f,)`` the followers' ``gamma_i = Omega_ii``.
    mu_min, mu_max:
        Extreme eigenvalues of ``D^{-1} Omega_ff``.
    mu:
        ``(n_f,)`` all its eigenvalues, ascending.
    jacobi_radius:
        Contraction factor per message round of the distributed velocity iteration with positions
        frozen (< 1: repeated exchanges converge to the centralised velocities).
    """

    def __init__(self, formation: Formation, omega: Any, *, gain: float = 1.0,
                 relaxation: float | Literal["optimal"] | None = None) -> None:
        gain = float(gain)
        if not np.isfinite(gain) or gain <= 0:
            raise FormationError(f"gain: must be a positive number [1/s], got {gain}")
        om = sp.csr_array(omega, dtype=float)
        n = formation.n
        if om.shape != (n, n):
            raise FormationError(f"omega: expected shape ({n}, {n}), got {om.shape}")
        self.formation = formation
        self.gain = gain
        self.followers = np.array(formation.followers, dtype=np.int64)
        self.leaders = np.array(formation.leaders, dtype=np.int64)
        f, ld = self.followers, self.leaders
        self.omega_ff = sp.csc_array(om[f][:, f])
        self.omega_fl = sp.csr_array(om[f][:, ld])
        self.gamma = om.diagonal()[f].copy()
        if np.any(self.gamma <= 0):
            k = int(f[np.argmin(self.gamma)])
            raise FormationError(f"omega: follower {k} has gamma = Omega_kk = {om.diagonal()[k]:.3g} <= 0; "
                                 "eq. (5) divides by it (is omega a verified stress matrix?)")
        self._lu = spla.splu(self.omega_ff) if len(f) else None
        # Links into followers: weight w_ij on link j -> i.
        self.buffer_edges = formation.edges
        links = MessageBuffer(n, formation.edges)
        self._n_links = links.n_links
        fpos = -np.ones(n, dtype=np.int64)
        fpos[f] = np.arange(len(f))
        into = fpos[links.receiver] >= 0
        w_link = -np.asarray(om[links.receiver, links.sender]).ravel()
        self._s = sp.csr_array((w_link[into], (fpos[links.receiver[into]], np.flatnonzero(into))),
                               shape=(len(f), links.n_links))
        # The same sums over the senders directly, for a loss-free exchange (every link carries its
        # sender's current state): eq. (5)'s neighbour sums are W @ p. Dense for the team sizes a
        # step sees (a scipy.sparse product costs ~30 us of overhead a call; seven robots' dense one
        # ~1 us), sparse beyond.
        w_send = sp.csr_array((w_link[into], (fpos[links.receiver[into]], links.sender[into])), shape=(len(f), n))
        self._w_send = w_send.toarray() if len(f) * n <= 1 << 16 else w_send
        # Relaxation from the spectrum of D^{-1/2} Omega_ff D^{-1/2}.
        if len(f):
            dh = 1.0 / np.sqrt(self.gamma)
            mu = np.linalg.eigvalsh((self.omega_ff.toarray() * dh[:, None]) * dh[None, :])
            mu_min, mu_max = float(mu[0]), float(mu[-1])
        else:
            mu = np.ones(0)
            mu_min = mu_max = 1.0
        self.mu = mu
        self.mu_min, self.mu_max = mu_min, mu_max
        if relaxation is None:
            relaxation = min(1.0, 1.0 / mu_max)
        elif relaxation == "optimal":
            relaxation = min(1.9, 2.0 / (mu_min + mu_max))
        relaxation = float(relaxation)
        if not 0 < relaxation < 2:
            raise FormationError(f"relaxation: must lie in (0, 2), got {relaxation}")
        self.relaxation = relaxation
        self.jacobi_radius = max(abs(1 - relaxation * mu_min), abs(1 - relaxation * mu_max))

    def max_stable_dt(self, rounds: int = 1) -> float:
        """Largest Euler step [s] for which the distributed form is stable.

        With ``rounds`` message exchanges per control step (positions frozen in between) every mode's
        velocity moves by ``b = 1 - (1 - omega mu)^rounds`` of the way to the centralised value, and the
        loop is stable iff ``0 < b < 4 / (2 + k dt)`` for every ``mu``. For even ``rounds`` (or
        ``omega mu_max <= 1``) that holds for every ``k dt < 2``; for odd ``rounds`` it is bounded by the
        stiffest mode ``mu_max``. Capped at ``2 / k`` (the centralised law's own Euler limit); 0 when no
        step is stable.
        """
        if rounds < 1:
            raise ValueError(f"rounds: must be >= 1, got {rounds}")
        a = self.relaxation * self.mu_max
        if a >= 2.0:
            return 0.0
        b = 1.0 - (1.0 - a) ** rounds
        return min(2.0, 4.0 / b - 2.0) / self.gain if b > 1.0 else 2.0 / self.gain

    def step_radius(self, dt: float, rounds: int = 1) -> float:
        """Per-step contraction of the error's envelope under the distributed form (see the module docstring).

        The largest ``|z|`` over every mode ``mu`` of ``D^{-1} Omega_ff``, ``z`` a root of
        ``z^2 - (2 - b (1 + k dt)) z + (1 - b) = 0`` with ``b = 1 - (1 - omega mu)^rounds``, for an
        Euler step ``dt`` [s] and ``rounds`` exchanges per step. At least 1 when the loop is unstable.
        """
        if rounds < 1:
            raise ValueError(f"rounds: must be >= 1, got {rounds}")
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt: must be a positive number [s], got {dt}")
        if len(self.mu) == 0:
            return 0.0
        b = 1.0 - (1.0 - self.relaxation * self.mu) ** rounds
        tr = 2.0 - b * (1.0 + self.gain * dt)
        det = 1.0 - b
        disc = tr * tr - 4.0 * det
        root = np.sqrt(np.abs(disc))
        real = np.maximum(np.abs(tr + root), np.abs(tr - root)) / 2.0
        z = np.where(disc < 0, np.sqrt(np.abs(det)), real)
        return float(np.max(z))

    def convergence(self, dt: float, rounds: int = 1) -> Convergence:
        """How fast the followers settle for an Euler step ``dt`` [s] and ``rounds`` exchanges per step."""
        radius = self.step_radius(dt, rounds)
        tau = _time_constant(radius, dt)
        tau_c = _time_constant(abs(1.0 - self.gain * dt), dt)
        settle = float(np.log(1.0 / SETTLE_FRACTION))
        return Convergence(float(dt), int(rounds), self.gain, self.relaxation, self.mu_min, self.mu_max,
                           float(self.jacobi_radius), radius, tau, tau * settle, tau_c, tau_c * settle)

    @classmethod
    def from_design(cls, design: Any, **kwargs: Any) -> FollowerLaw:
        """Build from a :class:`formplan.formation.stress.StressDesign`."""
        return cls(design.formation, design.omega, **kwargs)

    def new_buffer(self) -> MessageBuffer:
        """An empty :class:`MessageBuffer` over this formation's links."""
        return MessageBuffer(self.formation.n, self.formation.edges)

    # ------------------------------------------------------------------------------------------

    def targets(self, p_leaders: np.ndarray) -> np.ndarray:
        """``(n_f, 2)`` followers' targets ``-Omega_ff^{-1} Omega_fl p_l`` for ``(n_l, 2)`` leader positions."""
        if self._lu is None:
            return np.zeros((0, 2))
        return -self._lu.solve(self.omega_fl @ np.asarray(p_leaders, dtype=float))

    def error(self, p: np.ndarray) -> np.ndarray:
        """``(n_f, 2)`` followers' errors ``p_f - p_f*`` for ``(n, 2)`` positions ``p``."""
        p = np.asarray(p, dtype=float)
        return p[self.followers] - self.targets(p[self.leaders])

    def centralised(self, p: np.ndarray, v_leaders: np.ndarray) -> np.ndarray:
        """Reference solve ``Omega_ff pdot_f = -k (Omega_ff p_f + Omega_fl p_l) - Omega_fl pdot_l``.

        Parameters
        ----------
        p:
            ``(n, 2)`` all robots' positions [m].
        v_leaders:
            ``(n_l, 2)`` leaders' velocities [m/s], in the order of ``formation.leaders``.

        Returns
        -------
        ``(n_f, 2)`` followers' velocities [m/s] (order of ``formation.followers``).
        """
        p = np.asarray(p, dtype=float)
        if self._lu is None:
            return np.zeros((0, 2))
        rhs = -self.gain * (self.omega_ff @ p[self.followers] + self.omega_fl @ p[self.leaders]) \
            - self.omega_fl @ np.asarray(v_leaders, dtype=float)
        return self._lu.solve(rhs)

    def sweeps(self, p: np.ndarray, v: np.ndarray, rounds: int) -> np.ndarray:
        """``rounds`` loss-free exchanges of eq. (5) with the positions frozen (what :meth:`distributed`
        computes from a freshly broadcast buffer, round after round), without the buffer.

        Parameters
        ----------
        p:
            ``(n, 2)`` positions [m].
        v:
            ``(n, 2)`` velocities [m/s]: the leaders' commands and the followers' previous velocities;
            the followers' rows are overwritten with each round's result.
        rounds:
            Number of exchanges (>= 1).

        Returns
        -------
        ``(n_f, 2)`` followers' velocities [m/s] after the last round.
        """
        f, w, k, om = self.followers, self._w_send, self.gain, self.relaxation
        if isinstance(w, np.ndarray) and v.flags.c_contiguous and p.flags.c_contiguous:
            from formplan.control._sweeps import sweeps

            sweeps(w, self.gamma, f, k, om, np.asarray(p, float), v, int(rounds))
            return v[f]
        return self._sweeps_numpy(p, v, rounds)

    def _sweeps_numpy(self, p: np.ndarray, v: np.ndarray, rounds: int) -> np.ndarray:
        """:meth:`sweeps` in numpy (sparse weights, and the tested reference of the compiled rounds)."""
        f, w, k, om = self.followers, self._w_send, self.gain, self.relaxation
        g = self.gamma[:, None]
        if isinstance(w, np.ndarray):
            # einsum's own loops, not BLAS: BLAS's kernels order the sum by the operands' memory
            # alignment (measured: last-bit differences between two identical runs), and a run must
            # be reproducible bit for bit (faults off vs fault hooks idle)
            def nsum(x):
                return np.einsum("ij,jk->ik", w, x)
        else:
            def nsum(x):
                return w @ x
        p_term = k * (nsum(p) - g * p[f])         # -k (gamma p_i - sum_j w_ij p_j), fixed over the rounds
        vf = v[f]
        for _ in range(rounds):
            new = (p_term + nsum(v)) / g
            vf = new if om == 1.0 else (1.0 - om) * vf + om * new
            v[f] = vf
        return vf

    def distributed(self, p: np.ndarray, messages: MessageBuffer,
                    v_prev: np.ndarray | None = None) -> np.ndarray:
        """Eq. (5) as each follower computes it from its neighbours' last messages.

        Parameters
        ----------
        p:
            ``(n, 2)`` positions; only the followers' own rows are read (each knows where it is).
        messages:
            The links' last messages (neighbours' positions and velocities as sent).
        v_prev:
            ``(n_f, 2)`` each follower's own previous velocity, used only when ``relaxation != 1``
            (default zeros).

        Returns
        -------
        ``(n_f, 2)`` followers' velocities [m/s].
        """
        if messages.n_links != self._n_links:
            raise ValueError("distributed: the message buffer was built for another graph")
        pm, vm = messages.position, messages.velocity
        p_f = np.asarray(p, dtype=float)[self.followers]
        used = self._s.indices
        if np.isnan(pm[used]).any() or np.isnan(vm[used]).any():
            bad = used[np.isnan(pm[used]).any(axis=1) | np.isnan(vm[used]).any(axis=1)][0]
            raise ValueError(f"distributed: no message yet from robot {messages.sender[bad]} to robot "
                             f"{messages.receiver[bad]}; broadcast once before the first step")
        s = self._s
        v = (-self.gain * (self.gamma[:, None] * p_f - s @ pm) + s @ vm) / self.gamma[:, None]
        if self.relaxation != 1.0:
            prev = np.zeros_like(v) if v_prev is None else np.asarray(v_prev, dtype=float)
            v = (1.0 - self.relaxation) * prev + self.relaxation * v
        return v
