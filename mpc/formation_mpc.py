"""Leader formation MPC: CasADi builds the QP once, OSQP solves it every step.

The leaders are single integrators in the plane (the spherical robots are
velocity-controlled; eq. (1) of the paper maps a planar velocity to motor
rates), ``p_{k+1} = p_k + dt u_k``.  Over a horizon of ``N`` steps the MPC
minimises

    J = sum_{k=1..N}   q_k ||p_k - p^ref_k||^2  +  w_affine ||Pi_perp P_k||_F^2
      + sum_{k=0..N-1} r_rate ||u_k - u_{k-1}||^2 + r_input ||u_k||^2

with ``q_k = q_track`` (times ``terminal_weight`` at ``k = N``), ``u_{-1}``
the command applied at the previous step, ``P_k`` the ``(n_l, 2)`` stacked
leader positions and ``Pi_perp = I - H H^+`` the projector onto the
orthogonal complement of the columns of ``H = [r_l 1]``.  The columns of the
affine images ``{r_l A^T + 1 b^T}`` of the leaders' nominal shape ``r_l``
span exactly ``range(H)``, so ``Pi_perp P_k = 0`` iff the leaders form an
affine image of their nominal shape (then the followers' target, eq. (4),
is a valid formation).  With exactly 3 leaders in 2-D that affinely span the
plane, ``H`` is square and invertible and every configuration is affine:
the term is then identically zero and has no effect; it matters for 4 or
more leaders.

Constraints, for every leader and step:

* speed ``|u_k| <= v_lim_k`` as a regular polygon with ``polygon_sides``
  sides (time-varying ``v_lim_k`` passed each call),
* acceleration ``|u_k - u_{k-1}| <= a_max dt`` as a polygon with
  ``accel_polygon_sides`` sides.

Polygon approximation of a disc of radius ``v`` with ``M`` sides: the
*inscribed* polygon (vertices on the circle, facets at ``v cos(pi/M)``) never
allows more than ``v`` but cuts up to ``1 - cos(pi/M)`` of the speed in the
worst direction (1.92 % for ``M = 16``, 7.6 % for ``M = 8``); the
*circumscribed* polygon (facets tangent to the circle) allows every speed up
to ``v`` but up to ``v / cos(pi/M)`` in the worst direction (+1.96 % for
``M = 16``).  Opposite facets share a row (``M`` even), so each polygon costs
``M / 2`` two-sided rows.

The QP ``min 1/2 z'Pz + q'z  s.t.  l <= Az <= u`` over ``z = [u_0..u_{N-1},
p_1..p_N]`` is built once with CasADi: ``P`` and ``A`` are constant sparse
matrices and ``q, l, u`` are affine in the parameter vector ``theta = [x0,
u_prev, p^ref, v_lim]``, extracted once as one sparse Jacobian.  Each step is
then one sparse mat-vec and either ``osqp.OSQP.update(q, l, u)`` plus a
shifted warm start (backend ``"osqp"``, the fast path), or a call of a
``casadi.qpsol(..., "osqp", ...)`` solver with ``p = theta`` (backend
``"casadi"``, which recomputes and pushes ``P`` and ``A`` every call).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
import osqp
import scipy.sparse as sp

__all__ = ["MPCSettings", "StepResult", "FormationMPC", "polygon_tolerance"]

_BACKENDS = ("osqp", "casadi")
_POLYGONS = ("inscribed", "circumscribed")
_WARM = ("shift", "previous", "none")
_V_INF = 1e6  # [m/s] stand-in for an infinite speed limit
_OSQP_OK = (int(osqp.SolverStatus.OSQP_SOLVED), int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE))


def polygon_tolerance(sides: int, polygon: str = "inscribed") -> float:
    """Relative error of the polygonal speed bound.

    Parameters
    ----------
    sides : int
        Number of polygon sides ``M``.
    polygon : {"inscribed", "circumscribed"}
        Which polygon approximates the disc.

    Returns
    -------
    float
        For ``"inscribed"``: the largest relative speed lost, ``1 - cos(pi/M)``
        (the speed never exceeds the bound).  For ``"circumscribed"``: the
        largest relative excess, ``1/cos(pi/M) - 1``.
    """
    c = math.cos(math.pi / sides)
    return 1.0 - c if polygon == "inscribed" else 1.0 / c - 1.0


def _num(name: str, value, lo: float = 0.0, strict: bool = True, finite: bool = True) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    bad = math.isnan(value) or (value <= lo if strict else value < lo) or (finite and math.isinf(value))
    if bad:
        rel = ">" if strict else ">="
        raise ValueError(f"{name} must be {'finite and ' if finite else ''}{rel} {lo}, got {value!r}")


@dataclass(frozen=True)
class MPCSettings:
    """Settings of :class:`FormationMPC`, checked when built.

    Attributes
    ----------
    horizon : int
        Number of steps ``N`` (>= 1).
    dt : float
        Step [s].
    v_max : float
        Speed bound used when no per-step limit is passed [m/s].
    a_max : float
        Bound on each leader's acceleration ``|u_k - u_{k-1}| / dt`` [m/s^2].
    q_track : float
        Weight of the squared position error [1/m^2].
    terminal_weight : float
        Multiplier of ``q_track`` at the last step [-].
    r_rate : float
        Weight of the squared input change ``|u_k - u_{k-1}|^2`` [s^2/m^2].
    r_input : float
        Weight of the squared input ``|u_k|^2`` [s^2/m^2] (>= 0).
    w_affine : float
        Weight of the squared affine-consistency residual ``||Pi_perp P_k||^2``
        [1/m^2] (>= 0; no effect with 3 leaders).
    polygon_sides : int
        Sides of the speed polygon (even, >= 4).
    accel_polygon_sides : int
        Sides of the acceleration polygon (even, >= 4).
    polygon : {"inscribed", "circumscribed"}
        Inscribed never exceeds the bound; circumscribed never cuts it.
    backend : {"osqp", "casadi"}
        ``"osqp"``: the osqp package directly (fast); ``"casadi"``: a
        ``casadi.qpsol`` OSQP solver with parameters.
    warm_start : {"shift", "previous", "none"}
        Initial guess: the previous solution shifted by one step, the
        previous solution as is, or a cold start.
    eps_abs, eps_rel : float
        OSQP tolerances.
    max_iter : int
        OSQP iteration limit; reaching it triggers the fallback.
    check_termination : int
        OSQP checks convergence every this many iterations.
    rho : float
        OSQP's initial ADMM step size.
    adaptive_rho_interval : int
        OSQP adapts ``rho`` every this many iterations.  Fixed (rather than
        OSQP's default 0, which ties it to the measured setup time) so that
        iteration counts are reproducible.
    polish : bool
        OSQP solution polishing.
    """

    horizon: int = 20
    dt: float = 0.1
    v_max: float = 1.0
    a_max: float = 1.0
    q_track: float = 1.0
    terminal_weight: float = 1.0
    r_rate: float = 0.1
    r_input: float = 0.0
    w_affine: float = 10.0
    polygon_sides: int = 16
    accel_polygon_sides: int = 8
    polygon: str = "inscribed"
    backend: str = "osqp"
    warm_start: str = "shift"
    eps_abs: float = 1e-4
    eps_rel: float = 1e-4
    max_iter: int = 4000
    check_termination: int = 2
    rho: float = 0.01
    adaptive_rho_interval: int = 25
    polish: bool = False

    def __post_init__(self) -> None:
        for name in ("horizon", "max_iter", "check_termination", "adaptive_rho_interval",
                     "polygon_sides", "accel_polygon_sides"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        for name in ("polygon_sides", "accel_polygon_sides"):
            v = getattr(self, name)
            if v < 4 or v % 2:
                raise ValueError(f"{name} must be even and >= 4, got {v!r}")
        for name in ("dt", "v_max", "a_max", "q_track", "terminal_weight", "eps_abs", "eps_rel", "rho"):
            _num(name, getattr(self, name))
        for name in ("r_rate", "r_input", "w_affine"):
            _num(name, getattr(self, name), strict=False)
        if self.r_rate == 0 and self.r_input == 0:
            raise ValueError("r_rate and r_input are both 0: the QP would not be strictly convex in u")
        for name, allowed in (("polygon", _POLYGONS), ("backend", _BACKENDS), ("warm_start", _WARM)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if not isinstance(self.polish, (bool, np.bool_)):
            raise ValueError(f"polish must be a bool, got {self.polish!r}")


@dataclass(frozen=True)
class StepResult:
    """Outcome of one MPC step.

    Attributes
    ----------
    u : (n_l, 2) array
        Leader velocity command to apply now [m/s].
    status : str
        Solver status (``"solved"``, ``"primal infeasible"``, ``"maximum
        iterations reached"``, ...).
    success : bool
        The QP was solved and ``u`` is its first input.
    fallback : bool
        ``u`` comes from the fallback: the last feasible plan shifted, or a
        braking stop when no plan is left.
    iterations : int
        OSQP iterations (-1 when the backend does not report them: CasADi).
    solve_time : float
        Wall time of the step, parameter update and solve included [s].
    u_plan : (N, n_l, 2) array
        Planned inputs [m/s].
    p_pred : (N + 1, n_l, 2) array
        Predicted leader positions, ``p_pred[0] = x0`` [m].
    objective : float
        The cost ``J`` of the plan (constant terms included, so both backends
        report the same number); NaN on fallback.
    """

    u: np.ndarray
    status: str
    success: bool
    fallback: bool
    iterations: int
    solve_time: float
    u_plan: np.ndarray
    p_pred: np.ndarray
    objective: float


def _polygon_normals(sides: int) -> np.ndarray:
    """``(sides/2, 2)`` facet normals; opposite facets share a two-sided row."""
    ang = np.pi * np.arange(sides // 2) / (sides // 2)
    return np.column_stack([np.cos(ang), np.sin(ang)])


class FormationMPC:
    """Formation MPC for the leaders (single integrators in the plane).

    Parameters
    ----------
    leader_shape : (n_l, 2) array
        Nominal positions of the leaders ``r_l`` (rows of the formation's
        nominal shape for the leader indices) [m].  For the affine-consistency
        term the leaders must affinely span the plane (``n_l >= 3``).
    settings : MPCSettings, optional
        Horizon, weights, limits and solver options.

    Notes
    -----
    Build once, solve many: the constructor builds the QP with CasADi and
    sets up the OSQP workspace (or the CasADi solver); :meth:`step` only
    updates vectors.  The closed loop reads ``u = mpc.make_step(x0, ref,
    v_lim)``.  :meth:`step` never raises on a solver failure: it falls back to
    the last feasible plan shifted by one step (or a braking stop), flags it
    and counts it in :attr:`n_fallbacks`.

    Examples
    --------
    >>> import numpy as np
    >>> mpc = FormationMPC(np.array([[1.0, 0.0], [-0.5, 0.8], [-0.5, -0.8]]))
    >>> ref = np.tile([[1.0, 0.0], [-0.5, 0.8], [-0.5, -0.8]], (20, 1, 1))
    >>> u = mpc.make_step(ref[0], ref, 1.0)    # at rest on the reference
    >>> bool(np.allclose(u, 0.0, atol=1e-3))
    True
    """

    def __init__(self, leader_shape: np.ndarray, settings: MPCSettings | None = None) -> None:
        self.settings = MPCSettings() if settings is None else settings
        if not isinstance(self.settings, MPCSettings):
            raise ValueError(f"settings must be an MPCSettings, got {type(self.settings).__name__}")
        r = np.asarray(leader_shape, dtype=float)
        if r.ndim != 2 or r.shape[1] != 2 or r.shape[0] < 1 or not np.all(np.isfinite(r)):
            raise ValueError(f"leader_shape must be a finite (n_l, 2) array, got shape {r.shape}")
        self.leader_shape = r
        self.n_leaders = r.shape[0]
        H = np.column_stack([r, np.ones(self.n_leaders)])
        if self.settings.w_affine > 0 and self.n_leaders >= 3 and np.linalg.matrix_rank(H) < 3:
            raise ValueError("leader_shape: the leaders must affinely span the plane (rank [r 1] = 3)")
        #: Projector onto the orthogonal complement of the affine images of r_l, (n_l, n_l).
        self.affine_projector = np.eye(self.n_leaders) - H @ np.linalg.pinv(H)
        self.n_fallbacks = 0
        self._build()
        self.reset()

    # ------------------------------------------------------------------ build
    def _build(self) -> None:
        st = self.settings
        N, nl, dt = st.horizon, self.n_leaders, st.dt
        m = 2 * nl                          # one step's stacked leader vector
        Ms, Ma = st.polygon_sides // 2, st.accel_polygon_sides // 2
        inscribed = st.polygon == "inscribed"
        fs = math.cos(math.pi / st.polygon_sides) if inscribed else 1.0
        fa = math.cos(math.pi / st.accel_polygon_sides) if inscribed else 1.0

        nz = 2 * N * m
        z = ca.SX.sym("z", nz)
        x0 = ca.SX.sym("x0", m)
        up = ca.SX.sym("u_prev", m)
        ref = ca.SX.sym("ref", N * m)
        vl = ca.SX.sym("v_lim", N * nl)
        theta = ca.vertcat(x0, up, ref, vl)
        U = [z[k * m:(k + 1) * m] for k in range(N)]
        X = [z[N * m + k * m:N * m + (k + 1) * m] for k in range(N)]

        Pi = np.kron(self.affine_projector, np.eye(2))     # acts on a leader-major stacked vector
        Pi = ca.DM(np.where(np.abs(Pi) < 1e-14, 0.0, Pi))
        J = 0
        for k in range(N):
            w = st.q_track * (st.terminal_weight if k == N - 1 else 1.0)
            e = X[k] - ref[k * m:(k + 1) * m]
            J += w * ca.dot(e, e)
            if st.w_affine > 0 and nl > 3:
                J += st.w_affine * ca.dot(X[k], ca.mtimes(Pi, X[k]))
            du = U[k] - (up if k == 0 else U[k - 1])
            J += st.r_rate * ca.dot(du, du) + st.r_input * ca.dot(U[k], U[k])

        C_s = ca.DM(np.kron(np.eye(nl), _polygon_normals(st.polygon_sides)))    # (nl*Ms, m)
        C_a = ca.DM(np.kron(np.eye(nl), _polygon_normals(st.accel_polygon_sides)))
        g_dyn, l_dyn, g_spd, b_spd, g_acc, l_acc, u_acc = [], [], [], [], [], [], []
        for k in range(N):
            # Dynamics p_{k+1} - p_k - dt u_k = 0 (X[k] is p_{k+1}); p_0 = x0 sits in the bounds.
            g_dyn.append(X[k] - dt * U[k] - (0 if k == 0 else X[k - 1]))
            l_dyn.append(x0 if k == 0 else ca.SX.zeros(m))
            g_spd.append(ca.mtimes(C_s, U[k]))
            b_spd.append(fs * ca.vertcat(*[ca.repmat(vl[k * nl + i], Ms, 1) for i in range(nl)]))
            g_acc.append(ca.mtimes(C_a, U[k] - (0 if k == 0 else U[k - 1])))
            c_up = ca.mtimes(C_a, up) if k == 0 else ca.SX.zeros(nl * Ma)
            l_acc.append(c_up - fa * st.a_max * dt)
            u_acc.append(c_up + fa * st.a_max * dt)
        g = ca.vertcat(*g_dyn, *g_spd, *g_acc)
        lbg = ca.vertcat(*l_dyn, *[-b for b in b_spd], *l_acc)
        ubg = ca.vertcat(*l_dyn, *b_spd, *u_acc)

        # Extract the QP data once: constant P, A; q, l, u affine in theta.
        zero_z, zero_th = np.zeros(nz), np.zeros(theta.numel())
        Hs = ca.hessian(J, z)[0]
        grad = ca.gradient(J, z)
        q_expr = ca.substitute(grad, z, ca.DM.zeros(nz))
        Aexpr = ca.jacobian(g, z)
        mats = ca.Function("qp_mats", [z, theta], [Hs, Aexpr])
        P, A = (sp.csc_matrix(M.sparse()) for M in mats(zero_z, zero_th))
        vec = ca.vertcat(q_expr, lbg, ubg)
        vec_fn = ca.Function("qp_vecs", [theta], [ca.jacobian(vec, theta), vec])
        Jv, c0 = vec_fn(zero_th)
        self._theta_map = sp.csr_matrix(Jv.sparse())
        self._theta_offset = np.asarray(c0).ravel()
        self._P, self._A = P, A
        self._nz, self._nc, self._m = nz, A.shape[0], m
        self._rows = (N * m, N * nl * Ms, N * nl * Ma)     # dynamics, speed, acceleration blocks
        w_step = np.full(N, st.q_track)
        w_step[-1] *= st.terminal_weight
        self._w_ref = np.repeat(w_step, m)                  # tracking weight per reference entry
        self._perm_x, self._perm_y = self._shift_permutations()

        if st.backend == "osqp":
            self._solver = osqp.OSQP()
            self._solver.setup(
                sp.triu(P, format="csc"), self._theta_offset[:nz], A.tocsc(),
                self._theta_offset[nz:nz + self._nc], self._theta_offset[nz + self._nc:],
                verbose=False, eps_abs=st.eps_abs, eps_rel=st.eps_rel, max_iter=st.max_iter,
                polishing=st.polish, check_termination=st.check_termination, rho=st.rho,
                adaptive_rho_interval=st.adaptive_rho_interval, warm_starting=st.warm_start != "none",
            )
            # The C-level object behind osqp.OSQP skips per-call Python work (clipping,
            # derivative caches, a namespace of all info fields); public API otherwise.
            self._fast = getattr(self._solver, "_solver", None)
            if not all(hasattr(self._fast, a) for a in ("update_data_vec", "solve", "warm_start", "info", "solution")):
                self._fast = None
        else:
            opts = {
                "osqp": {"verbose": False, "eps_abs": st.eps_abs, "eps_rel": st.eps_rel,
                         "max_iter": st.max_iter, "polish": st.polish, "rho": st.rho,
                         "adaptive_rho_interval": st.adaptive_rho_interval,
                         "check_termination": st.check_termination},
                "warm_start_primal": st.warm_start != "none",
                "warm_start_dual": st.warm_start != "none",
                "error_on_fail": False,
                "print_time": False,
            }
            self._solver = ca.qpsol("formation_mpc", "osqp", {"x": z, "p": theta, "f": J, "g": g}, opts)
            # Everything the solver needs besides theta is computed inside CasADi and kept
            # as DM between calls: converting numpy vectors to DM costs ~50 ns per entry.
            zp, lp = ca.SX.sym("z_prev", nz), ca.SX.sym("lam_prev", self._nc)
            last_u = zp[N * m - m:N * m]
            z_shift = zp[self._perm_x.tolist()] + ca.vertcat(ca.SX.zeros(nz - m), dt * last_u)
            self._prep = ca.Function("prep", [theta, zp, lp], [lbg, ubg, z_shift, lp[self._perm_y.tolist()]])
            self._bounds_x = (ca.DM.ones(nz) * -ca.inf, ca.DM.ones(nz) * ca.inf)
            self._zero_lam_x = ca.DM.zeros(nz)
            self._zero_z, self._zero_lam = ca.DM.zeros(nz), ca.DM.zeros(self._nc)

    def _shift_permutations(self) -> tuple[np.ndarray, np.ndarray]:
        """Index maps shifting each per-step block by one step (the last step repeated)."""
        N = self.settings.horizon

        def perm(blocks):
            out, i = [], 0
            for size in blocks:
                w = size // N
                idx = np.arange(size).reshape(N, w)
                out.append(np.concatenate([idx[1:], idx[-1:]]).ravel() + i)
                i += size
            return np.concatenate(out)

        return perm((self._nz // 2, self._nz // 2)), perm(self._rows)

    # ----------------------------------------------------------------- public
    @property
    def qp_matrices(self) -> tuple[sp.csc_matrix, sp.csc_matrix]:
        """The constant QP matrices ``(P, A)`` (full symmetric ``P``)."""
        return self._P, self._A

    @property
    def last_input(self) -> np.ndarray:
        """The input applied last, ``u_{-1}`` of the next step, (n_l, 2) [m/s]."""
        return self._u_prev.copy()

    def qp_vectors(self, x0, ref_window, v_limit_window=None, u_prev=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The QP vectors ``(q, l, u)`` for given parameters (see :meth:`step`)."""
        theta = self._theta(x0, ref_window, v_limit_window, u_prev)
        v = self._theta_map @ theta + self._theta_offset
        nz, nc = self._nz, self._nc
        return v[:nz], v[nz:nz + nc], v[nz + nc:]

    def reset(self, u_prev: np.ndarray | None = None) -> None:
        """Forget the warm start and the fallback plan; set the last applied input.

        Parameters
        ----------
        u_prev : (n_l, 2) array, optional
            Input applied before the next step [m/s]; zeros by default.
        """
        self._u_prev = np.zeros((self.n_leaders, 2)) if u_prev is None else self._as_leaders(u_prev, "u_prev")
        self._x_ws = None
        self._y_ws = None
        self._plan = None
        self._plan_age = 0
        self._recover = True

    def make_step(self, x0, ref_window, v_limit_window=None) -> np.ndarray:
        """One control step, do-mpc style: returns the leader velocities.

        Parameters are those of :meth:`step`.

        Returns
        -------
        (n_l, 2) array
            Velocity command [m/s].
        """
        return self.step(x0, ref_window, v_limit_window).u

    def step(self, x0, ref_window, v_limit_window=None, u_prev=None) -> StepResult:
        """Solve the MPC for the current state and apply its first input.

        Parameters
        ----------
        x0 : (n_l, 2) array
            Current leader positions [m].
        ref_window : (N, n_l, 2) array
            Reference leader positions at ``t + dt, ..., t + N dt`` [m].
        v_limit_window : float, (N,) or (N, n_l) array, optional
            Speed limit per step (and leader) [m/s]; ``settings.v_max`` if
            omitted.  Negative values are treated as 0.
        u_prev : (n_l, 2) array, optional
            Input applied at the previous step [m/s]; by default the one this
            object returned last.

        Returns
        -------
        StepResult
            ``u`` is the command; the loop should apply it.  Bad argument
            shapes raise ``ValueError``; solver failures never raise.
        """
        t_start = time.perf_counter()
        if u_prev is not None:
            self._u_prev = self._as_leaders(u_prev, "u_prev")
        theta = self._theta(x0, ref_window, v_limit_window, self._u_prev)
        N, nl, m = self.settings.horizon, self.n_leaders, self._m
        if not math.isfinite(theta.sum()):
            # NaN or inf in the state or reference: never hand it to the solver (it would
            # poison OSQP's iterates for the steps after); fall back instead.
            z, y, status, ok, iters, obj = None, None, "non-finite input", False, 0, float("nan")
        elif self.settings.backend == "osqp":
            v = self._theta_map @ theta + self._theta_offset
            nz, nc = self._nz, self._nc
            z, y, status, ok, iters, obj = self._solve_osqp(v[:nz], v[nz:nz + nc], v[nz + nc:])
            if ok:                                 # OSQP drops the constant; CasADi's f keeps it
                obj += self._cost_constant(theta)
        else:
            z, y, status, ok, iters, obj = self._solve_casadi(theta)

        if ok:
            u_plan = z[:N * m].reshape(N, nl, 2)
            self._plan, self._plan_age = u_plan, 0
            self._x_ws, self._y_ws = y if self.settings.backend == "casadi" else (z, y)
            fallback = False
        else:
            self.n_fallbacks += 1
            fallback, obj = True, float("nan")
            u_plan = self._fallback_plan()
            self._x_ws = self._y_ws = None     # a failed iterate is a poor guess
            self._recover = True               # restart the next solve cold, with the initial rho
        u = u_plan[0].copy()
        p_pred = np.empty((N + 1, nl, 2))
        p_pred[0] = theta[:m].reshape(nl, 2)
        np.cumsum(u_plan, axis=0, out=p_pred[1:])
        p_pred[1:] *= self.settings.dt
        p_pred[1:] += p_pred[0]
        self._u_prev = u
        return StepResult(u=u, status=status, success=ok, fallback=fallback, iterations=iters,
                          solve_time=time.perf_counter() - t_start, u_plan=u_plan, p_pred=p_pred,
                          objective=obj)

    # ---------------------------------------------------------------- helpers
    def _as_leaders(self, a, name: str) -> np.ndarray:
        a = np.asarray(a, dtype=float)
        if a.shape != (self.n_leaders, 2):
            raise ValueError(f"{name} must have shape ({self.n_leaders}, 2), got {a.shape}")
        return a

    def _theta(self, x0, ref_window, v_limit_window, u_prev) -> np.ndarray:
        """Stack the parameters ``[x0, u_prev, ref, v_lim]`` into a fresh vector."""
        N, nl, m = self.settings.horizon, self.n_leaders, self._m
        x0 = self._as_leaders(x0, "x0")
        ref = np.asarray(ref_window, dtype=float)
        if ref.shape != (N, nl, 2):
            raise ValueError(f"ref_window must have shape ({N}, {nl}, 2), got {ref.shape}")
        vl = np.asarray(self.settings.v_max if v_limit_window is None else v_limit_window, dtype=float)
        if vl.ndim == 1:
            vl = vl[:, None]
        if vl.ndim > 2 or (vl.ndim == 2 and (vl.shape[0] != N or vl.shape[1] not in (1, nl))):
            raise ValueError(f"v_limit_window must be a scalar, ({N},) or ({N}, {nl}), got {np.shape(v_limit_window)}")
        th = np.empty(2 * m + N * m + N * nl)
        th[:m] = x0.ravel()
        th[m:2 * m] = (self._u_prev if u_prev is None else u_prev).ravel()
        th[2 * m:2 * m + N * m] = ref.ravel()
        # An infinite limit means no bound; a huge finite one keeps OSQP's scaling sane.
        th[2 * m + N * m:].reshape(N, nl)[:] = vl
        np.minimum(th[2 * m + N * m:], _V_INF, out=th[2 * m + N * m:])
        np.maximum(th[2 * m + N * m:], 0.0, out=th[2 * m + N * m:])
        return th

    def _cost_constant(self, theta: np.ndarray) -> float:
        """``J`` at ``z = 0``: the tracking and input-rate terms of the reference and ``u_prev``."""
        m = self._m
        ref, up = theta[2 * m:2 * m + self._w_ref.size], theta[m:2 * m]
        return float(self._w_ref @ (ref * ref) + self.settings.r_rate * (up @ up))

    def _warm_guess(self):
        if self._x_ws is None or self.settings.warm_start == "none":
            return None, None
        if self.settings.warm_start == "previous":
            return self._x_ws, self._y_ws
        x = self._x_ws[self._perm_x]
        m, half = self._m, self._nz // 2
        x[-m:] += self.settings.dt * self._x_ws[half - m:half]   # extrapolate with the last input
        return x, self._y_ws[self._perm_y]

    def _solve_osqp(self, q, lo, hi):
        x, y = self._warm_guess()
        if self._recover:
            # After a failure (or reset) OSQP's internal iterates and adapted rho describe
            # the wrong problem: start from zeros with the configured rho.
            self._solver.update_settings(rho=self.settings.rho)
            x, y = np.zeros(self._nz), np.zeros(self._nc)
            self._recover = False
        f = self._fast
        if f is not None:
            f.update_data_vec(q=q, l=lo, u=hi)
            if x is not None and self.settings.warm_start != "none":
                f.warm_start(x, y)
            f.solve()
            info, sol = f.info, f.solution
        else:
            self._solver.update(q=q, l=lo, u=hi)
            if x is not None and self.settings.warm_start != "none":
                self._solver.warm_start(x=x, y=y)
            sol = self._solver.solve(raise_error=False)
            info = sol.info
        z = np.array(sol.x)
        ok = info.status_val in _OSQP_OK and math.isfinite(z.sum())
        return z, np.array(sol.y), str(info.status), ok, int(info.iter), float(info.obj_val)

    def _solve_casadi(self, theta):
        st = self.settings
        th = ca.DM(theta)
        warm = self._x_ws is not None and st.warm_start != "none"
        zp = self._x_ws if warm else self._zero_z
        lp = self._y_ws if warm else self._zero_lam
        lbg, ubg, z_shift, lam_shift = self._prep.call([th, zp, lp])
        if warm and st.warm_start == "previous":
            z_shift, lam_shift = zp, lp
        try:
            out = self._solver.call([z_shift, th, self._bounds_x[0], self._bounds_x[1],
                                     lbg, ubg, self._zero_lam_x, lam_shift])
            stats = self._solver.stats()
        except RuntimeError as err:          # a solver failure must not end the control loop
            lines = [ln for ln in str(err).splitlines() if ln.strip()]
            return None, None, f"casadi error: {lines[-1] if lines else err}", False, -1, float("nan")
        status = str(stats.get("return_status", "unknown"))
        z = np.array(out[0].nonzeros())
        ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(z)))
        # Keep z and lam_g as DM for the next warm start (no numpy round trip).
        return z, (out[0], out[4]), status, ok, int(stats.get("iter_count", -1)), float(out[1])

    def _fallback_plan(self) -> np.ndarray:
        """Last feasible plan shifted by one step more; a braking stop when none is left."""
        N, st = self.settings.horizon, self.settings
        if self._plan is not None and self._plan_age + 1 < N:
            self._plan_age += 1
            rest = self._plan[self._plan_age:]
            return np.concatenate([rest, np.repeat(rest[-1:], self._plan_age, axis=0)])
        self._plan = None
        # Brake: reduce each leader's speed by at most a_max dt per step until it stops.
        speed = np.linalg.norm(self._u_prev, axis=1)
        k = np.arange(1, N + 1)[:, None]
        factor = np.where(speed > 0, np.maximum(speed - k * st.a_max * st.dt, 0.0) / np.where(speed > 0, speed, 1.0), 0.0)
        return factor[..., None] * self._u_prev[None]
