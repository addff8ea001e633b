"""The robots' control step compiled (numba): :meth:`SphericalRobots.step` for all robots in one call.

The numpy pipeline of :mod:`formplan.control.kinematics` (re-anchoring, the midpoint prediction, inverse
kinematics, motor-rate saturation, the speed bound over the step, the exact zero-order-hold integration)
costs ~1 ms a step for a handful of robots, almost all of it numpy's per-call overhead on arrays of seven
rows. This is the same arithmetic per robot, in the same order: the results agree with the numpy
functions to rounding (tested), the quadrature's 8-term sum being summed in order rather than by BLAS.

Imported (and compiled, or loaded from numba's cache) when the first :class:`SphericalRobots` steps.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _psi_at(psi0, beta0, bd, pd, s):
    """``psi0 + pd * int_0^s sin(beta0 + bd u) du`` (kinematics._psi_at)."""
    if abs(bd * s) < 1e-8:
        integral = math.sin(beta0) * s + 0.5 * math.cos(beta0) * bd * s * s
    else:
        integral = (math.cos(beta0) - math.cos(beta0 + bd * s)) / bd
    return psi0 + pd * integral


@njit(cache=True, nogil=True, inline="always")
def _command(psi, beta, vx, vy, radius, rate_max, cos_beta_min):
    """Inverse kinematics then saturation (SphericalRobot.command) at attitude ``(psi, beta)``."""
    c, s = math.cos(psi), math.sin(psi)
    along = vx * c + vy * s
    across = vx * s - vy * c
    cb = math.cos(beta)
    div = cb
    if abs(cb) < cos_beta_min:
        div = cos_beta_min if cb >= 0 else -cos_beta_min
    bd = along / radius
    pd = across / (radius * div)
    ratio = math.inf
    if abs(bd) > 0:
        ratio = min(ratio, rate_max / abs(bd))
    if abs(pd) > 0:
        ratio = min(ratio, rate_max / abs(pd))
    factor = min(1.0, ratio)
    return bd * factor, pd * factor


@njit(cache=True, nogil=True)
def robots_step(q, v_cmd, w_prev, fresh, dt, radius, rate_max, cos_beta_min, v_max, reanchor_cos, gl_x, gl_w):
    """One step of every robot: ``(q_new (n, 5), v_mean (n, 2), w (n, 2), re-anchored robots)``.

    ``q`` ``(n, 5)`` poses, ``v_cmd`` ``(n, 2)`` commands, ``w_prev`` ``(n, 2)`` the last step's rates
    (ignored with ``fresh``), ``gl_x``/``gl_w`` the 8-point Gauss-Legendre nodes and weights on
    ``[-1, 1]``. See :meth:`formplan.control.SphericalRobots.step`.
    """
    n = q.shape[0]
    qa = q.copy()
    reanchored = 0
    for i in range(n):
        if abs(math.cos(qa[i, 3])) < reanchor_cos:
            qa[i, 3] = 0.0
            reanchored += 1
    fresh = fresh or reanchored > 0
    w = np.empty((n, 2))
    q_new = np.empty((n, 5))
    v_mean = np.empty((n, 2))
    h = dt
    for i in range(n):
        x, y, psi, beta, phi = qa[i, 0], qa[i, 1], qa[i, 2], qa[i, 3], qa[i, 4]
        vx, vy = v_cmd[i, 0], v_cmd[i, 1]
        if fresh:
            bp, pp = _command(psi, beta, vx, vy, radius, rate_max, cos_beta_min)
        else:
            bp, pp = w_prev[i, 0], w_prev[i, 1]
        # the attitude half a step ahead under the previous rates (forward kinematics, Euler)
        psi_mid = psi + (0.5 * dt) * (pp * math.sin(beta))
        beta_mid = beta + (0.5 * dt) * bp
        bd, pd = _command(psi_mid, beta_mid, vx, vy, radius, rate_max, cos_beta_min)
        if math.isfinite(v_max):
            b0, b1 = beta, beta + bd * dt
            lo, hi = min(b0, b1), max(b0, b1)
            if math.floor(hi / math.pi) >= math.ceil(lo / math.pi):
                cos2 = 1.0
            else:
                cos2 = max(math.cos(b0) ** 2, math.cos(b1) ** 2)
            top = radius * math.sqrt(bd * bd + pd * pd * cos2)
            scale = min(1.0, v_max / max(top, 1e-300))
            bd, pd = bd * scale, pd * scale
        w[i, 0], w[i, 1] = bd, pd
        sx = 0.0
        sy = 0.0
        for j in range(gl_x.shape[0]):
            s = 0.5 * h * (gl_x[j] + 1.0)
            ps = _psi_at(psi, beta, bd, pd, s)
            cb = math.cos(beta + bd * s)
            wq = 0.5 * h * gl_w[j]
            sx += radius * (pd * cb * math.sin(ps) + bd * math.cos(ps)) * wq
            sy += radius * (-pd * cb * math.cos(ps) + bd * math.sin(ps)) * wq
        q_new[i, 0] = x + sx
        q_new[i, 1] = y + sy
        q_new[i, 2] = _psi_at(psi, beta, bd, pd, h)
        q_new[i, 3] = beta + bd * h
        q_new[i, 4] = phi + pd * h
        v_mean[i, 0] = (q_new[i, 0] - x) / dt
        v_mean[i, 1] = (q_new[i, 1] - y) / dt
    return q_new, v_mean, w, reanchored
