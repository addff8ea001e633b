"""The leaders' stage: the formation MPC (CasADi builds, OSQP solves) or the paper's proportional tracker.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from formplan.control.reference import FormationReference
from formplan.formation.formation import Formation
from mpc import FormationMPC, MPCSettings

if TYPE_CHECKING:  # annotations only: formplan.scenario pulls in pydantic, FCL and OMPL, a measured
    # import-time cost that importing formplan.control does not otherwise pay
    from formplan.scenario import ControlSpec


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

    def __init__(self, reference: FormationReference, formation: Formation, settings: ControlSpec,
                 leaders: np.ndarray | None = None) -> None:
        self.reference = reference
        self.formation = formation
        self.settings = settings
        self.leaders = np.array(formation.leaders if leaders is None else leaders)
        self.horizon = settings.horizon
        self.dt = settings.control_dt
        w = settings.mpc
        self.mpc = FormationMPC(reference.shape[self.leaders],
                                MPCSettings(horizon=settings.horizon, dt=settings.control_dt, v_max=settings.v_max,
                                            a_max=settings.a_max * w.accel_factor, q_track=w.q_track,
                                            r_rate=w.r_rate, terminal_weight=w.terminal_weight))
        self._block: tuple[float, np.ndarray, np.ndarray] | None = None   # (t0, targets, speed limits)

    #: Control steps whose reference windows one evaluation of the timed reference covers.
    BLOCK = 64

    def __call__(self, t: float, p_leaders: np.ndarray) -> tuple[np.ndarray, bool]:
        """``(n_l, 2)`` velocity command [m/s] and whether the MPC fell back."""
        ref, limit = self.window(t)
        res = self.mpc.step(p_leaders, ref, limit)
        return res.u, bool(res.fallback)

    def window(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The leaders' reference ``(N, n_l, 2)`` [m] and speed limits [m/s] at ``t + dt_c, ..., t + N dt_c``.

        Consecutive control steps' windows overlap in all but one step: the reference is evaluated
        once for :attr:`BLOCK` steps ahead (times ``t0 + j dt_c``) and each window is a slice of that
        block while ``t`` stays on its grid (to 1e-9 s); elsewhere (a re-plan after a robot loss) the
        block restarts at ``t``.
        """
        blk, N = self._block, self.horizon
        c = -1
        if blk is not None:
            c = int(round((t - blk[0]) / self.dt))
            if not (0 <= c < self.BLOCK and abs(blk[0] + c * self.dt - t) <= 1e-9):
                c = -1
        if c < 0:
            times = t + self.dt * np.arange(1, self.BLOCK + N)
            blk = self._block = (t, self.reference.targets(times, self.leaders), self.reference.speed_limit(times))
            c = 0
        return blk[1][c:c + N], blk[2][c:c + N]

    def regroup(self, leaders: np.ndarray, v: np.ndarray) -> MPCLeaders:
        """The stage for a new leader set (original indices), its MPC started from their commands.

        Parameters
        ----------
        leaders:
            ``(n_l,)`` the new leaders.
        v:
            ``(n, 2)`` every robot's last command [m/s]; the new leaders' rows (capped at ``v_max``)
            are the MPC's previous input.
        """
        new = MPCLeaders(self.reference, self.formation, self.settings, leaders=leaders)
        new.mpc.reset(cap_speed(v[leaders], self.settings.v_max))
        return new


class ProportionalLeaders:
    """The baseline: ``u = pdot* + k_p (p* - p)`` capped at ``v_max`` (no turn or scale limits).

    Parameters
    ----------
    reference:
        The mission's timed reference.
    formation:
        The formation (its leaders, unless ``leaders`` is given).
    settings:
        The ``control`` section: ``tracker_gain`` is ``k_p`` [1/s], ``v_max`` the cap [m/s].
    leaders:
        ``(n_l,)`` original indices of the robots it drives (default: the formation's leaders).
    """

    def __init__(self, reference: FormationReference, formation: Formation, settings: ControlSpec,
                 leaders: np.ndarray | None = None) -> None:
        self.reference = reference
        self.formation = formation
        self.settings = settings
        self.leaders = np.array(formation.leaders if leaders is None else leaders)
        self.k = settings.tracker_gain
        self.v_max = settings.v_max

    def __call__(self, t: float, p_leaders: np.ndarray) -> tuple[np.ndarray, bool]:
        """``(n_l, 2)`` velocity command [m/s] and False (the tracker has no fallback)."""
        u = self.reference.velocities(t, self.leaders) + self.k * (self.reference.targets(t, self.leaders) - p_leaders)
        return cap_speed(u, self.v_max), False

    def regroup(self, leaders: np.ndarray, v: np.ndarray) -> ProportionalLeaders:
        """The stage for a new leader set ``(n_l,)`` (original indices); ``v`` is not needed (no state)."""
        return ProportionalLeaders(self.reference, self.formation, self.settings, leaders=leaders)


def cap_speed(v: np.ndarray, v_max: float) -> np.ndarray:
    """``(n, 2)`` rows of ``v`` scaled down to norm ``v_max`` [m/s], direction kept (the robots' top speed)."""
    s = np.linalg.norm(v, axis=1)
    return v * np.minimum(1.0, v_max / np.maximum(s, 1e-300))[:, None]
