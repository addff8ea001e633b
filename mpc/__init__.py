"""Leader / formation MPC engine: speed-limited reference timing and a CasADi/OSQP MPC.

Takes numpy arrays only; never imports ``formplan`` or ``ompl_planners``.

The closed loop, do-mpc style::

    import numpy as np
    from mpc import FormationMPC, MPCSettings, TimingLimits, time_parameterize

    ref = time_parameterize(position, heading, scale, shape, TimingLimits(v_max=0.9))
    mpc = FormationMPC(shape[leaders], MPCSettings(v_max=1.0))
    x = start[leaders]
    for k in range(steps):
        window, v_lim = ref.window(k * dt, mpc.settings.horizon, dt, leaders, headroom=1 / 0.9)
        u = mpc.make_step(x, window, v_lim)      # (n_l, 2) leader velocities [m/s]
        x = x + dt * u

Modules
-------
timing
    :func:`time_parameterize` turns a pose path (position, heading, scale over
    arc length) into a :class:`TimedReference` ``A(t), b(t)`` (eq. (4)) whose
    every robot respects speed, lateral/tangential acceleration and
    scale-rate limits.
formation_mpc
    :class:`FormationMPC`, the leaders' MPC: QP built once with CasADi, solved
    each step by OSQP (directly, or through ``casadi.qpsol``).
"""

from mpc.formation_mpc import FormationMPC, MPCSettings, StepResult, polygon_tolerance
from mpc.timing import TimedReference, TimingLimits, shape_matrix, time_parameterize

__all__ = [
    "FormationMPC",
    "MPCSettings",
    "StepResult",
    "polygon_tolerance",
    "TimedReference",
    "TimingLimits",
    "shape_matrix",
    "time_parameterize",
]
