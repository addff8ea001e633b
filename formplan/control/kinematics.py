r"""Kinematics of the XK-I spherical robot, eq. (1) of the paper, vectorised over ``n`` robots.

Pose ``q = [X, Y, psi, beta, phi]`` (``(n, 5)``: centre position [m] and the shell's X-Y-Z Euler
angles [rad]), input ``W = [beta_dot, phi_dot]`` (``(n, 2)``, [rad/s]), radius ``R`` [m]. Rolling without
slipping gives

.. math::  \dot X = R(\dot\varphi \cos\beta \sin\psi + \dot\beta \cos\psi), \quad
           \dot Y = R(-\dot\varphi \cos\beta \cos\psi + \dot\beta \sin\psi), \quad
           \dot\psi = \dot\varphi \sin\beta .

In matrix form ``[X_dot, Y_dot] = R [[cos psi, cos beta sin psi], [sin psi, -cos beta cos psi]] W`` with
determinant ``-R^2 cos beta``: invertible except at ``beta = pi/2 + k pi``, where ``phi_dot`` only spins
the robot about the vertical and the velocity across the heading ``(sin psi, -cos psi)`` cannot be
commanded. :func:`inverse_kinematics` inverts exactly for ``|cos beta| >= cos_beta_min`` and, inside
that band, keeps ``phi_dot`` bounded by using ``cos_beta_min`` in place of ``|cos beta|``: the
along-heading component is still exact, the cross component is delivered scaled by
``|cos beta| / cos_beta_min`` (continuous at the band's edge, zero at the singularity), and the robots
in the band are reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formplan.errors import FormplanError


def _pose(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape[-1] != 5:
        raise ValueError(f"q: expected (n, 5) poses [X, Y, psi, beta, phi], got shape {q.shape}")
    return q


def planar_velocity(q: np.ndarray, w: np.ndarray, radius: float) -> np.ndarray:
    """``(n, 2)`` centre velocity ``[X_dot, Y_dot]`` [m/s] for inputs ``w`` ``(n, 2)``, eq. (1)."""
    q = _pose(q)
    w = np.asarray(w, dtype=float)
    psi, beta = q[..., 2], q[..., 3]
    bd, pd = w[..., 0], w[..., 1]
    cb = np.cos(beta)
    return radius * np.stack([pd * cb * np.sin(psi) + bd * np.cos(psi),
                              -pd * cb * np.cos(psi) + bd * np.sin(psi)], axis=-1)


def forward_kinematics(q: np.ndarray, w: np.ndarray, radius: float) -> np.ndarray:
    """Eq. (1): ``q_dot`` ``(n, 5)`` = ``[X_dot, Y_dot, psi_dot, beta_dot, phi_dot]`` for ``W`` ``(n, 2)``."""
    q = _pose(q)
    w = np.asarray(w, dtype=float)
    v = planar_velocity(q, w, radius)
    psi_dot = w[..., 1] * np.sin(q[..., 3])
    return np.concatenate([v, psi_dot[..., None], w], axis=-1)


def inverse_kinematics(q: np.ndarray, v: np.ndarray, radius: float,
                       cos_beta_min: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Motor rates ``W`` that produce the planar velocity ``v`` (inverse of eq. (1)).

    ``beta_dot = (v . h) / R`` with the heading ``h = (cos psi, sin psi)`` and
    ``phi_dot = (v . h_perp) / (R cos beta)`` with ``h_perp = (sin psi, -cos psi)``.

    Parameters
    ----------
    q:
        ``(n, 5)`` poses.
    v:
        ``(n, 2)`` commanded velocities [m/s].
    radius:
        ``R`` [m].
    cos_beta_min:
        Singular band: where ``|cos beta| < cos_beta_min`` the divisor is ``+-cos_beta_min`` (bounded
        ``phi_dot``; the cross-heading component is delivered reduced, see the module docstring).

    Returns
    -------
    W:
        ``(n, 2)`` ``[beta_dot, phi_dot]`` [rad/s].
    singular:
        ``(n,)`` True for robots inside the band (their achieved velocity differs from ``v``; use
        :func:`planar_velocity` to get it).
    """
    q = _pose(q)
    v = np.asarray(v, dtype=float)
    psi, beta = q[..., 2], q[..., 3]
    c, s = np.cos(psi), np.sin(psi)
    along = v[..., 0] * c + v[..., 1] * s
    across = v[..., 0] * s - v[..., 1] * c
    cb = np.cos(beta)
    singular = np.abs(cb) < cos_beta_min
    sign = np.where(cb >= 0, 1.0, -1.0)
    div = np.where(singular, sign * cos_beta_min, cb)
    return np.stack([along / radius, across / (radius * div)], axis=-1), singular


def saturate(w: np.ndarray, max_rates: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scale each robot's ``W`` down uniformly so that ``|beta_dot| <= max_rates[0]``, ``|phi_dot| <= max_rates[1]``.

    Uniform scaling keeps the direction of ``W`` and therefore (eq. (1) is linear in ``W`` at a fixed
    pose) the direction of the planar velocity and the ratio to ``psi_dot``.

    Parameters
    ----------
    w:
        ``(n, 2)`` rates [rad/s].
    max_rates:
        Scalar or ``(2,)`` or ``(n, 2)`` limits [rad/s] (``inf`` = no limit).

    Returns
    -------
    w_sat:
        ``(n, 2)`` scaled rates.
    factor:
        ``(n,)`` scale in ``(0, 1]`` applied to each robot (1 = unchanged).
    """
    w = np.asarray(w, dtype=float)
    lim = np.broadcast_to(np.asarray(max_rates, dtype=float), w.shape)
    if np.any(lim <= 0) or np.any(np.isnan(lim)):
        raise ValueError("max_rates: limits must be positive")
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(np.abs(w) > 0, lim / np.abs(w), np.inf)
    factor = np.minimum(1.0, ratio.min(axis=-1))
    return w * factor[..., None], factor


def max_speed_over_step(q: np.ndarray, w: np.ndarray, radius: float, dt: float) -> np.ndarray:
    """Largest planar speed of each robot during a zero-order-hold step of ``dt`` [s] with rates ``w``.

    Under eq. (1) the speed is ``R sqrt(beta_dot^2 + phi_dot^2 cos^2 beta(t))`` with
    ``beta(t) = beta0 + beta_dot t``: it does not depend on ``psi``, only on how far ``|cos beta|``
    rises while ``beta`` sweeps ``[beta0, beta0 + beta_dot dt]``. The largest ``cos^2`` on that
    interval is 1 when it holds a multiple of ``pi``, else the larger of its ends.

    Parameters
    ----------
    q:
        ``(n, 5)`` poses at the start of the step.
    w:
        ``(n, 2)`` rates ``[beta_dot, phi_dot]`` held over the step [rad/s].
    radius:
        ``R`` [m].
    dt:
        Step [s], non-negative.

    Returns
    -------
    ``(n,)`` the supremum of each robot's speed over the step [m/s].
    """
    q = _pose(q)
    w = np.asarray(w, dtype=float)
    b0 = q[..., 3]
    b1 = b0 + w[..., 0] * dt
    lo, hi = np.minimum(b0, b1), np.maximum(b0, b1)
    holds_pole = np.floor(hi / np.pi) >= np.ceil(lo / np.pi)           # some k pi in [lo, hi]
    cos2 = np.where(holds_pole, 1.0, np.maximum(np.cos(b0) ** 2, np.cos(b1) ** 2))
    return radius * np.sqrt(w[..., 0] ** 2 + w[..., 1] ** 2 * cos2)


_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


def integrate(q: np.ndarray, w: np.ndarray, radius: float, dt: float, *, method: str = "exact",
              substeps: int = 1) -> np.ndarray:
    """Advance poses by ``dt`` [s] with ``W`` held constant (zero-order hold).

    Parameters
    ----------
    method:
        ``"exact"``: ``beta``, ``phi`` and ``psi`` in closed form (``psi(t) = psi0 + phi_dot (cos beta0 -
        cos beta(t)) / beta_dot``), the position as the integral of eq. (1) along them by 8-point
        Gauss-Legendre quadrature per substep (exact for straight lines and circles, error
        ``O(dt^16)`` otherwise). ``"rk4"``: classical Runge-Kutta on eq. (1).
    substeps:
        Subdivide ``dt`` (both methods).

    Returns
    -------
    ``(n, 5)`` new poses.
    """
    q = _pose(q).copy()
    w = np.asarray(w, dtype=float)
    if method not in ("exact", "rk4"):
        raise ValueError(f"method: expected 'exact' or 'rk4', got {method!r}")
    if not np.isfinite(dt) or dt < 0 or substeps < 1:
        raise ValueError(f"dt must be finite and >= 0 and substeps >= 1, got dt={dt}, substeps={substeps}")
    h = dt / substeps
    for _ in range(substeps):
        if method == "rk4":
            k1 = forward_kinematics(q, w, radius)
            k2 = forward_kinematics(q + 0.5 * h * k1, w, radius)
            k3 = forward_kinematics(q + 0.5 * h * k2, w, radius)
            k4 = forward_kinematics(q + h * k3, w, radius)
            q = q + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        else:
            q = _exact_step(q, w, radius, h)
    return q


def _psi_at(psi0, beta0, bd, pd, s):
    """Closed-form psi after time s (broadcast): psi0 + pd * int_0^s sin(beta0 + bd u) du."""
    small = np.abs(bd * s) < 1e-8
    safe = np.where(small, 1.0, bd)
    integral = np.where(small, np.sin(beta0) * s + 0.5 * np.cos(beta0) * bd * s * s,
                        (np.cos(beta0) - np.cos(beta0 + bd * s)) / safe)
    return psi0 + pd * integral


def _exact_step(q: np.ndarray, w: np.ndarray, radius: float, h: float) -> np.ndarray:
    psi0, beta0 = q[..., 2], q[..., 3]
    bd, pd = w[..., 0], w[..., 1]
    s = 0.5 * h * (_GL_X + 1.0)  # (8,) nodes in [0, h]
    sn = s.reshape((1,) * psi0.ndim + (-1,))
    psi = _psi_at(psi0[..., None], beta0[..., None], bd[..., None], pd[..., None], sn)
    beta = beta0[..., None] + bd[..., None] * sn
    cb = np.cos(beta)
    vx = radius * (pd[..., None] * cb * np.sin(psi) + bd[..., None] * np.cos(psi))
    vy = radius * (-pd[..., None] * cb * np.cos(psi) + bd[..., None] * np.sin(psi))
    wq = 0.5 * h * _GL_W
    out = q.copy()
    out[..., 0] += vx @ wq
    out[..., 1] += vy @ wq
    out[..., 2] = _psi_at(psi0, beta0, bd, pd, h)
    out[..., 3] = beta0 + bd * h
    out[..., 4] = q[..., 4] + pd * h
    return out


@dataclass(frozen=True)
class SphericalRobot:
    """Parameters of an XK-I spherical robot and the command pipeline velocity -> motor rates -> pose.

    Parameters
    ----------
    radius:
        Shell radius ``R`` [m].
    max_beta_rate:
        Limit on ``|beta_dot|`` [rad/s] (``inf``: none).
    max_phi_rate:
        Limit on ``|phi_dot|`` [rad/s] (``inf``: none).
    cos_beta_min:
        Width of the singular band around ``beta = pi/2`` for :func:`inverse_kinematics`, in ``(0, 1)``.
    """

    radius: float = 0.3
    max_beta_rate: float = float("inf")
    max_phi_rate: float = float("inf")
    cos_beta_min: float = 0.05

    def __post_init__(self) -> None:
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise FormplanError(f"radius: must be a positive length [m], got {self.radius}")
        for name in ("max_beta_rate", "max_phi_rate"):
            val = getattr(self, name)
            if np.isnan(val) or val <= 0:
                raise FormplanError(f"{name}: must be positive [rad/s] (inf for no limit), got {val}")
        if not 0 < self.cos_beta_min < 1:
            raise FormplanError(f"cos_beta_min: must lie in (0, 1), got {self.cos_beta_min}")

    @property
    def max_rates(self) -> np.ndarray:
        """``(2,)`` ``[max_beta_rate, max_phi_rate]`` [rad/s]."""
        return np.array([self.max_beta_rate, self.max_phi_rate])

    def command(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Velocity command ``(n, 2)`` -> saturated motor rates.

        Returns
        -------
        W:
            ``(n, 2)`` rates after inverse kinematics and saturation [rad/s].
        factor:
            ``(n,)`` saturation scale (1 = command met).
        singular:
            ``(n,)`` robots inside the singular band.
        """
        w, singular = inverse_kinematics(q, v, self.radius, self.cos_beta_min)
        w, factor = saturate(w, self.max_rates)
        return w, factor, singular

    def step(self, q: np.ndarray, v: np.ndarray, dt: float, *, method: str = "exact") -> tuple[np.ndarray, np.ndarray]:
        """One control step: command ``v`` ``(n, 2)`` for ``dt`` [s]; returns ``(q_new (n, 5), W (n, 2))``."""
        w, _, _ = self.command(q, v)
        return integrate(q, w, self.radius, dt, method=method), w


class SphericalRobots:
    """The robots' model stage: XK-I kinematics of eq. (1) for all ``n`` robots at once.

    A thin stage object over :class:`formplan.control.SphericalRobot` (inverse kinematics with its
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
    v_max:
        The robots' top speed [m/s] (``inf``: none): the rates of a step are scaled down so that no
        robot exceeds it at any instant of the step (see :meth:`step`).
    """

    def __init__(self, radius: float, motor_rate_max: float, reanchor_cos: float = 0.5,
                 v_max: float = float("inf")) -> None:
        self.model = SphericalRobot(radius=float(radius), max_beta_rate=float(motor_rate_max),
                                    max_phi_rate=float(motor_rate_max))
        if np.isnan(v_max) or v_max <= 0:
            raise FormplanError(f"v_max: must be positive [m/s] (inf for no limit), got {v_max}")
        self.v_max = float(v_max)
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
        otherwise stall the robot for a few tenths of a second each time, a tracking-error spike at
        every pass. The count is kept in :attr:`reanchors`.

        The rates are computed at the attitude half a step ahead and held for the step; as ``beta``
        rolls, ``|cos beta|`` and with it the speed change within the step (eq. (1)). The rates are
        scaled down (direction kept) so that :func:`max_speed_over_step` stays within ``v_max``:
        scaling shrinks the swept ``beta`` interval too, so the bound holds at every instant, and the
        realised mean velocity of the step is within ``v_max`` as well.
        """
        from formplan.control._kinematics import robots_step

        q = _pose(q)
        v_cmd = np.asarray(v_cmd, dtype=float)
        if v_cmd.shape != (len(q), 2):
            raise ValueError(f"v_cmd: expected ({len(q)}, 2) velocities, got shape {v_cmd.shape}")
        m = self.model
        fresh = self._w_prev is None or len(self._w_prev) != len(q)
        w_prev = np.zeros((len(q), 2)) if fresh else self._w_prev
        # the numpy functions above, per robot in one compiled call (see formplan.control._kinematics)
        q_new, v_mean, self._w_prev, reanchored = robots_step(
            np.ascontiguousarray(q), np.ascontiguousarray(v_cmd), w_prev, fresh, float(dt), m.radius,
            m.max_beta_rate, m.cos_beta_min, self.v_max, self.reanchor_cos, _GL_X, _GL_W)
        self.reanchors += int(reanchored)
        return q_new, v_mean

    def step_numpy(self, q: np.ndarray, v_cmd: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step` written with this module's numpy functions (the reference the compiled step is
        tested against; same state and result)."""
        near = np.abs(np.cos(q[:, 3])) < self.reanchor_cos
        if near.any():
            q = q.copy()
            q[near, 3] = 0.0
            self.reanchors += int(near.sum())
        # motor rates from the attitude half a step ahead: under a zero-order hold the heading turns
        # during the step (psi_dot = phi_dot sin beta), and rates computed at its start miss the
        # commanded velocity to first order in dt; the midpoint makes the miss second order
        # (predicted with the previous step's rates: one inverse kinematics per step)
        m = self.model
        if self._w_prev is None or len(self._w_prev) != len(q) or near.any():
            self._w_prev, _, _ = m.command(q, v_cmd)                      # (a re-anchored chart: fresh rates)
        q_mid = q + (0.5 * dt) * forward_kinematics(q, self._w_prev, m.radius)
        w, _, _ = m.command(q_mid, v_cmd)
        if np.isfinite(self.v_max):
            top = max_speed_over_step(q, w, m.radius, dt)
            w = w * np.minimum(1.0, self.v_max / np.maximum(top, 1e-300))[:, None]
        q_new = integrate(q, w, m.radius, dt)
        self._w_prev = w
        return q_new, (q_new[:, :2] - q[:, :2]) / dt
