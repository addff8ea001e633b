"""Solving a built design problem: dispatch to a back-end, verify the answer, wrap it in a :class:`StressDesign`.

:func:`design_problem` hands a :class:`~.problem.StressProblem` to a back-end from :data:`BACKENDS`
(``"ipm"``, the interior point of :mod:`.ipm`; ``"sdp"``, the cvxpy SDP of :mod:`.sdp`; ``"auto"``
tries the first and falls back to the second). Whatever answered, the weights are normalised to
``tr Omega = n - 3`` and re-checked with :func:`~.verify.verify` before a :class:`StressDesign` is
returned: a back-end that fails, or reports an optimum that fails a check, raises
:class:`~.errors.StressSolverError`; a formation that admits no valid stress raises
:class:`~.errors.StressInfeasibleError` with reasons a user can act on. :func:`from_omega` wraps a
matrix designed elsewhere after the same checks. :func:`~.design.design_stress` (build, solve, suggest
edges) and :func:`~.repair.repair` (add edges, solve again) both solve through here.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from formplan.formation.formation import Formation
from formplan.formation.stress import ipm, sdp
from formplan.formation.stress.errors import StressInfeasibleError, StressSolverError
from formplan.formation.stress.problem import (
    Progress,
    StressProblem,
    StressSolution,
    degree_reasons,
    edge_indices,
    rank_threshold,
    stress_matrix,
)
from formplan.formation.stress.verify import DEFAULT_TOL, VerifyReport, as_matrix, verify

#: The back-ends by method name. Each is ``solve(problem, *, progress=None, **options) -> StressSolution``
#: and reports a numerical failure in the solution's ``status``.
BACKENDS: dict[str, Callable[..., StressSolution]] = {"ipm": ipm.solve, "sdp": sdp.solve}

#: The methods :func:`design_problem` accepts: a back-end's name, or ``"auto"`` (ipm, then the SDP).
METHODS = ("auto", *BACKENDS)

#: ``method="auto"`` falls back to the cvxpy SDP only up to this many robots: beyond, it takes minutes.
SDP_FALLBACK_MAX_N = 120

#: The cvxpy solvers the SDP tries, in order, when none is named.
SDP_SOLVERS = ("CLARABEL", "SCS")

#: The followers objective re-scales ``Omega_ff`` by its own diagonal and solves again at most this many
#: times, stopping once the optimum improves by less than :data:`FOLLOWER_REWEIGHT_GAIN`; each new
#: log-scale moves :data:`FOLLOWER_RELAXATION` of the way to (past) the last design's diagonal, which
#: reaches the fixed point in about half the solves of a plain substitution.
FOLLOWER_REWEIGHTS = 5
FOLLOWER_REWEIGHT_GAIN = 0.05
FOLLOWER_RELAXATION = 1.5
#: The followers objective's solves stop at this relative duality gap: each one only sets the next scale.
FOLLOWER_REL_GAP = 1e-3


@dataclass(frozen=True)
class StressDesign:
    """A verified stress matrix for a formation.

    Parameters
    ----------
    formation:
        The formation it was designed for.
    omega:
        ``(n, n)`` stress matrix, eq. (3) (read-only).
    weights:
        ``(m,)`` weights ``w_ij``, one per row of ``formation.edges`` (``Omega_ij = -w_ij``).
    margin:
        Normalised margin: smallest eigenvalue of ``Q^T Omega Q`` times ``(n - 3) / tr(Omega)``; in
        ``(0, 1]``.
    follower_margin:
        Smallest eigenvalue of ``Omega_ff`` under the same normalisation.
    checks:
        The :func:`verify` report (every check passed, or the design would not exist).
    method, solver, status:
        How it was obtained (``"ipm"``, ``"sdp"`` with the cvxpy solver name, ``"given"``).
    solve_time:
        Wall time of the solve [s].
    iterations:
        Interior-point iterations (ipm) or solver iterations (sdp, when known).
    margin_gap:
        How far the optimum may lie above ``margin`` (the interior point's final duality gap, same
        normalisation; ``nan`` when the solver gives no bound or the objective was not the margin): the
        best margin is in ``[margin, margin + margin_gap]``.
    objective:
        What was maximised (:data:`~.problem.OBJECTIVES`; ``"given"`` for a matrix from elsewhere).
    certificate:
        The back-end's :class:`~.problem.StressSolution` (with the primal matrix the repair scores new
        edges with) and the :class:`~.problem.StressProblem` it solved, or ``None``.
    """

    formation: Formation
    omega: np.ndarray
    weights: np.ndarray
    margin: float
    follower_margin: float
    checks: VerifyReport
    method: str = "given"
    solver: str = ""
    status: str = "verified"
    solve_time: float = 0.0
    iterations: int = 0
    margin_gap: float = float("nan")
    objective: str = "given"
    certificate: tuple[StressSolution, StressProblem] | None = field(default=None, repr=False, compare=False)
    edges: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        om = np.array(self.omega, dtype=float)
        om.setflags(write=False)
        w = np.array(self.weights, dtype=float)
        w.setflags(write=False)
        object.__setattr__(self, "omega", om)
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "edges", self.formation.edges)

    @property
    def n(self) -> int:
        """Number of robots."""
        return self.formation.n

    @property
    def relative_gap(self) -> float:
        """``lambda_min(Q^T Omega Q) / ||Omega||_2``: the eigenvalue gap relative to the spread."""
        return self.checks.relative_gap

    @property
    def rank_rtol(self) -> float:
        """The numerical-rank threshold relative to ``||Omega||_2``, ``n eps``."""
        return self.checks.rank_rtol

    @property
    def headroom(self) -> float:
        """``relative_gap / rank_rtol``: how many times the margin exceeds round-off (>> 1 to be usable)."""
        return self.relative_gap / self.rank_rtol

    @property
    def omega_sparse(self) -> sp.csr_array:
        """Omega as a scipy sparse matrix (for the follower law at large n)."""
        return sp.csr_array(self.omega)

    @property
    def omega_ff(self) -> np.ndarray:
        """``(n_f, n_f)`` followers' block."""
        f = list(self.formation.followers)
        return self.omega[np.ix_(f, f)]

    @property
    def omega_fl(self) -> np.ndarray:
        """``(n_f, n_l)`` follower-leader block."""
        return self.omega[np.ix_(list(self.formation.followers), list(self.formation.leaders))]

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON view: ``omega`` (nested lists), ``weights`` (per edge), ``margin``, ``checks``..."""
        return {
            "n": self.n,
            "r": self.formation.r.tolist(),
            "edges": self.edges.tolist(),
            "leaders": list(self.formation.leaders),
            "robot_radius": self.formation.robot_radius,
            "omega": self.omega.tolist(),
            "weights": [{"edge": [int(i), int(j)], "weight": float(w)}
                        for (i, j), w in zip(self.edges, self.weights, strict=True)],
            "margin": self.margin,
            "margin_gap": self.margin_gap if np.isfinite(self.margin_gap) else None,
            "follower_margin": self.follower_margin if np.isfinite(self.follower_margin) else None,
            "relative_gap": self.relative_gap,
            "rank_rtol": self.rank_rtol,
            "normalisation": "trace(Omega) = n - 3",
            "objective": self.objective,
            "checks": self.checks.as_dict(),
            "method": self.method,
            "solver": self.solver,
            "status": self.status,
            "solve_time": self.solve_time,
            "iterations": self.iterations,
        }


def from_omega(formation: Formation, omega: Any, *, tol: float = DEFAULT_TOL, method: str = "given",
               solver: str = "", status: str = "verified", solve_time: float = 0.0,
               iterations: int = 0, margin_gap: float = float("nan"), objective: str = "given",
               certificate: tuple[StressSolution, StressProblem] | None = None) -> StressDesign:
    """Wrap a given stress matrix into a :class:`StressDesign` after :func:`verify`.

    Parameters
    ----------
    formation:
        The formation the matrix is for.
    omega:
        ``(n, n)`` stress matrix (array-like).
    tol:
        Verification tolerance, as in :func:`verify`.
    method, solver, status, solve_time, iterations, margin_gap, objective:
        How the matrix was obtained, recorded in the design as given.
    certificate:
        The back-end's solution and the problem it solved, when the matrix comes from a solve (the
        repair scores candidate edges from it); ``None`` for a matrix designed elsewhere.

    Raises
    ------
    StressInfeasibleError
        When a check fails; ``reasons`` lists the failed checks' messages.
    """
    report = verify(formation, omega, tol=tol)
    if not report.passed:
        raise StressInfeasibleError([f"{c.name}: {c.message}" for c in report.failures])
    return _design(formation, omega, report, method, solver, status, solve_time, iterations, margin_gap,
                   objective, certificate)


def _design(formation: Formation, omega: Any, report: VerifyReport, method: str, solver: str, status: str,
            solve_time: float, iterations: int, margin_gap: float, objective: str,
            certificate: tuple[StressSolution, StressProblem] | None) -> StressDesign:
    """The :class:`StressDesign` of a stress matrix that passed ``report`` (see :func:`from_omega`)."""
    om = as_matrix(omega, formation.n)
    om = 0.5 * (om + om.T)
    i, j = edge_indices(formation)
    weights = -om[i, j]
    n = formation.n
    norm = (n - 3) / float(np.trace(om))
    margin = report["rank"].value * report.norm * norm
    fm = report["followers_pd"].value * report.norm * norm if formation.followers else float("inf")
    return StressDesign(formation, om, weights, margin, fm, report, method, solver, status, solve_time,
                        iterations, margin_gap, objective, certificate)


def design_problem(formation: Formation, pb: StressProblem, *, method: str = "auto", solver: str | None = None,
                   tol: float = DEFAULT_TOL, progress: Progress | None = None,
                   reweights: int = FOLLOWER_REWEIGHTS, start: np.ndarray | None = None,
                   enough: Callable[[StressDesign], bool] | None = None) -> StressDesign:
    """Solve a built problem, verify the stress and wrap it (see the module docstring).

    For the ``"followers"`` objective the followers' block is scaled by its own diagonal ``D`` (the
    ``gamma_i`` of eq. (5)) and the problem solved again, so that the optimum approaches the largest
    smallest eigenvalue of ``D^{-1/2} Omega_ff D^{-1/2}`` -- the followers' contraction rate -- which a
    scale fixed in advance cannot target: at most ``reweights`` times, starting from ``pb.scale``
    (:func:`follower_scale` of an earlier design warm-starts it). ``start`` (coefficients in
    ``pb``'s basis, see :func:`warm_start`) starts the interior point from an earlier stress.
    ``enough`` (a caller's goal on the design, a settling time say) stops the reweighting as soon as
    the design at hand meets it.

    Raises
    ------
    StressInfeasibleError
        No stress of numerical rank ``n - 3`` (reasons, no suggested edges).
    StressSolverError
        Every back-end tried failed, or returned a stress that fails verification.
    """
    t0 = time.perf_counter()
    if pb.no_self_stress:
        raise infeasible_error(formation, 0.0, "the graph has no equilibrium stress at all for this shape ("
                               f"{len(pb.i)} edges; a stress needs redundant edges, more than 2n - 3 = "
                               f"{2 * formation.n - 3} for a rigid graph): it is not universally rigid, so the "
                               "leaders cannot determine the followers; add edges (try suggest_edges / "
                               "--suggest-edges)")
    options: dict[str, Any] = {"rel_gap": FOLLOWER_REL_GAP} if pb.objective == "followers" else {}
    sol = run_backends(pb, method, solver, progress, **options, **({} if start is None else {"start": start}))

    def finish(best: tuple[StressSolution, StressProblem]) -> StressDesign:
        sol = best[0]
        elapsed = time.perf_counter() - t0
        bound = sol.margin + sol.gap if np.isfinite(sol.gap) else sol.margin
        if sol.infeasible:
            raise infeasible_error(formation, bound, certificate=best)
        omega = stress_matrix(formation.n, formation.edges, sol.weights)
        omega *= (formation.n - 3) / float(np.trace(omega))
        report = verify(formation, omega, tol=tol)
        if not report.passed:
            if {c.name for c in report.failures} <= {"rank", "followers_pd"}:
                # The optimum itself is rank deficient to working precision: the graph is (numerically)
                # not universally rigid for this shape.
                raise infeasible_error(formation, bound, at_threshold=report["rank"].passed, certificate=best)
            # The optimiser claimed success but the matrix fails a check: never hand that out.
            raise StressSolverError(f"{sol.solver} returned a stress that fails verification (margin "
                                    f"{sol.margin:.3g}): "
                                    + "; ".join(f"{c.name}: {c.message}" for c in report.failures))
        gap = sol.gap if pb.objective == "margin" else float("nan")
        return _design(formation, omega, report, "ipm" if sol.solver == "ipm" else "sdp", sol.solver, sol.status,
                       elapsed, sol.iterations, gap, pb.objective, (sol, best[1]))

    best = (sol, pb)
    checked: tuple[StressSolution, StressDesign | None] | None = None  # the last solution ``enough`` saw
    if pb.objective == "followers" and not sol.infeasible:
        fol = list(formation.followers)
        for _ in range(reweights):
            if enough is not None:
                try:
                    design = finish(best)
                except (StressInfeasibleError, StressSolverError):
                    design = None
                checked = (best[0], design)
                if design is not None and enough(design):
                    break
            omega = stress_matrix(formation.n, formation.edges, best[0].weights)
            gamma = np.diag(omega)[fol]
            if np.any(gamma <= 0):
                break
            old = np.ones(len(fol)) if best[1].scale is None else best[1].scale
            new = old ** (1.0 - FOLLOWER_RELAXATION) * (gamma / gamma.mean()) ** (-0.5 * FOLLOWER_RELAXATION)
            nxt = StressProblem.from_formation(formation, objective="followers", basis_of=pb,
                                               scale=new / np.exp(np.mean(np.log(new))))
            s2 = run_backends(nxt, method, solver, progress, **options)
            if s2.infeasible or s2.margin <= best[0].margin * (1 + FOLLOWER_REWEIGHT_GAIN):
                if not s2.infeasible and s2.margin > best[0].margin:
                    best = (s2, nxt)
                break
            best = (s2, nxt)
    if checked is not None and checked[0] is best[0] and checked[1] is not None:
        return checked[1]  # verified already
    return finish(best)


def warm_start(pb: StressProblem, weights: np.ndarray) -> np.ndarray | None:
    """Coefficients ``c`` in ``pb``'s basis of the stress ``weights`` (``(m,)``, ``tr Omega = n - 3``), or
    ``None`` when it is not in the basis' span: an earlier design's weights, with zeros on new edges."""
    w = np.asarray(weights, dtype=float)
    if sp.issparse(pb.z):
        c = spla.lsqr(pb.z, w, atol=1e-14, btol=1e-14, iter_lim=10 * pb.d)[0]
    else:
        c = pb.z.T @ w
    if np.linalg.norm(pb.z @ c - w) > 1e-8 * max(np.linalg.norm(w), 1e-300):
        return None
    return c * ((pb.n - 3) / float(pb.tau @ c))


def follower_scale(design: StressDesign) -> np.ndarray:
    """``(n_f,)`` the followers objective's scale ``D^{-1/2}`` (normalised to mean gamma 1) of a design."""
    gamma = np.diag(design.omega)[list(design.formation.followers)]
    return 1.0 / np.sqrt(gamma / gamma.mean())


def run_backends(pb: StressProblem, method: str, solver: str | None, progress: Progress | None,
                 **options: Any) -> StressSolution:
    """Run the back-ends ``method`` names until one answers conclusively; raise when none does.

    ``options`` go to the interior point. ``"ipm"``: the interior point only. ``"sdp"``: the cvxpy SDP
    with ``solver``, or with each of
    :data:`SDP_SOLVERS` until one reports an optimum. ``"auto"``: the interior point, and when it fails
    the SDP as for ``"sdp"`` (skipped above :data:`SDP_FALLBACK_MAX_N` robots).
    """
    attempts: list[str] = []
    if method in ("auto", "ipm"):
        sol = BACKENDS["ipm"](pb, progress=progress, **options)
        if sol.conclusive:
            return sol
        attempts.append(f"ipm: {sol.status} after {sol.iterations} iterations")
        if method == "ipm":
            attempts.append(f"{sol.solver}: {sol.status}")
            raise StressSolverError("stress design failed, no valid solution from any solver: " + "; ".join(attempts))
        if pb.n > SDP_FALLBACK_MAX_N:
            attempts.append(f"the SDP fallback is skipped above n = {SDP_FALLBACK_MAX_N} (it takes "
                            "minutes there); ask for method='sdp' explicitly to try it")
            raise StressSolverError("stress design failed: " + "; ".join(attempts))
    for s in [solver] if solver else SDP_SOLVERS:
        sol = BACKENDS["sdp"](pb, progress=progress, solver=s)
        if sol.status == "optimal":
            return sol
        attempts.append(f"{s}: {sol.status}")
    raise StressSolverError("stress design failed, no valid solution from any solver: " + "; ".join(attempts))


def infeasible_error(formation: Formation, margin: float, why: str | None = None, at_threshold: bool = False,
                     certificate: tuple[StressSolution, StressProblem] | None = None) -> StressInfeasibleError:
    """The :class:`StressInfeasibleError` for ``formation``; ``margin`` bounds the best margin from above."""
    reasons = degree_reasons(formation)
    if why:
        reasons.append(why)
    else:
        thr = rank_threshold(formation.n, 1.0)
        what = ("the followers' block Omega_ff of the best stress is singular to working precision"
                if at_threshold else
                f"the best normalised margin is at most {max(margin, 0.0):.2e}, at or below the numerical-rank "
                f"threshold n eps = {thr:.1e}")
        reasons.append(f"the graph admits no stress of rank n - 3 = {formation.n - 3} for this shape ({what}): "
                       "it is not universally rigid, so the leaders cannot determine the followers; add edges "
                       "(try suggest_edges / --suggest-edges)")
    return StressInfeasibleError(reasons, margin, None, certificate)
