"""Stress-matrix design for affine formation control (eq. (3) of the paper, Zhao 2018).

Given a :class:`~formplan.formation.Formation` (nominal shape ``r``, undirected edges, leaders), find
edge weights ``w`` and the stress matrix

.. math::  \\Omega_{ij} = -w_{ij} \\ (ij \\in E), \\quad \\Omega_{ij} = 0 \\ (ij \\notin E), \\quad \\Omega \\mathbf 1 = 0

such that ``Omega @ [r 1] = 0`` (equilibrium), ``Omega`` is positive semidefinite with rank ``n - 3``
and the followers' block ``Omega_ff`` is positive definite. Then the leaders' positions determine the
followers' through ``p_f = -Omega_ff^{-1} Omega_fl p_l`` for every affine image of ``r``.

The design problem
------------------
Let ``Z`` (``m x d``) be an orthonormal basis of the equilibrium stresses, the null space of the linear
map ``w -> Omega(w) r`` (``2n x m``), and ``Q`` (``n x (n-3)``) an orthonormal basis of the orthogonal
complement of ``span[r 1]``. Every equilibrium stress is ``w = Z c`` and, because ``Omega(w) [r 1] = 0``,
its spectrum is three zeros plus the spectrum of ``Q^T Omega Q``. We solve

.. math::  \\max_{c, \\lambda} \\ \\lambda \\quad \\text{s.t.} \\quad Q^T \\Omega(Zc) Q \\succeq \\lambda I, \\qquad
           \\operatorname{tr} \\Omega(Zc) = n - 3 .

**Normalisation.** ``tr(Omega) = n - 3`` makes the mean non-zero eigenvalue 1, so the *margin* (the
optimal ``lambda``, the smallest non-zero eigenvalue of ``Omega``) lies in ``(0, 1]``, with 1 only for
the complete graph; a design is valid exactly when the margin is positive. Every reported margin is
this normalised value, also for a matrix the user brings (``lambda_4(Omega) (n - 3) / tr(Omega)``).

Two methods solve the same problem:

* ``"sdp"``: the basis SDP in cvxpy (``d + 1`` variables, one LMI of size ``n - 3``) with Clarabel
  (``static_regularization_constant=1e-7``; without it Clarabel 0.11 stops with a NumericalError from
  n ~ 20-50) and SCS as a fallback. The reference at small ``n``.
* ``"ipm"``: a primal-dual interior-point method (HKM direction, Mehrotra predictor-corrector)
  written for this structure. Its Schur complement ``tr(A_k X A_l S^{-1})`` is assembled edge-wise:
  with ``G_X = Q X Q^T``, ``G_S = Q S^{-1} Q^T`` and edge vectors ``a_e`` it is
  ``Z^T ([a_e^T G_X a_f] o [a_e^T G_S a_f]) Z`` -- two ``m x m`` gathers, one Hadamard product and
  two BLAS-3 products, no conic-solver overhead and no ``(n-3)^2 x d`` coefficient matrix. Both the
  primal (``X = I/(n-3)``) and dual (``lambda`` below ``lambda_min``) starts are strictly feasible,
  so ``lambda + tr(X S)`` bounds the optimum at every iterate, which also certifies infeasibility
  early. 6-32 iterations from n = 7 to 500; checked against the SDP in the tests and the benchmark.
  Measured (``benchmarks/bench_stress.py``, 2 cores shared with other jobs): n = 7 in 6 ms, n = 100 in
  0.18 s (Clarabel: 47 s, SCS: 133 s and 11 % below the optimum), n = 500 in 20 s.

Because the stress space and ``span[r 1]`` are affine invariants, ``r`` is whitened (centred, unit
covariance) before building the problem, which keeps both methods well conditioned for any shape.

Whatever the method, the result is always re-checked with :func:`verify` before it is returned; a
solver that fails or reports an inaccurate solution raises :class:`StressSolverError`, a formation that
admits no valid stress raises :class:`StressInfeasibleError` with reasons a user can act on, and
:func:`suggest_edges` proposes short 2-hop edges that make it feasible.
"""

from __future__ import annotations

import ctypes
import json
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from formplan.errors import FormationError, FormplanError
from formplan.formation import Formation, leaders_span_plane

__all__ = [
    "Check",
    "StressDesign",
    "StressInfeasibleError",
    "StressSolverError",
    "VerifyReport",
    "blas_threads",
    "design_stress",
    "equilibrium_basis",
    "from_omega",
    "lateration_edges",
    "load_design",
    "save_design",
    "stress_matrix",
    "suggest_edges",
    "verify",
]

#: Relative tolerance of :func:`verify` (against the largest eigenvalue of Omega).
DEFAULT_TOL = 1e-8
#: Normalised margins at or below this are treated as zero: no stress of rank n - 3.
MARGIN_TOL = 1e-9
#: When the interior point loses definiteness with the bound on the optimum below this, the
#: optimum is zero to round-off (the design is numerically not universally rigid).
NUMERIC_ZERO_MARGIN = 1e-7
#: ``method="auto"`` falls back to the cvxpy SDP only up to this many robots (Clarabel: 47 s at n = 100).
SDP_FALLBACK_MAX_N = 120


class StressInfeasibleError(FormationError):
    """The formation admits no valid stress matrix (or a given matrix is not one).

    Attributes
    ----------
    reasons:
        One sentence per failed condition, in words a user can act on.
    margin:
        The best normalised margin found (``<= 0`` when no stress of rank ``n - 3`` exists), or ``nan``.
    suggested_edges:
        Edges ``(i, j)`` that make the formation feasible, when :func:`suggest_edges` was asked.
    """

    def __init__(self, reasons: list[str], margin: float = float("nan"),
                 suggested_edges: list[tuple[int, int]] | None = None) -> None:
        self.reasons = list(reasons)
        self.margin = float(margin)
        self.suggested_edges = suggested_edges
        msg = "; ".join(self.reasons)
        if suggested_edges:
            msg += f"; adding edges {suggested_edges} makes it feasible"
        super().__init__(msg)


class StressSolverError(FormplanError, RuntimeError):
    """The numerical solver failed or returned an inaccurate solution; nothing was designed."""


@contextmanager
def blas_threads(k: int | None) -> Iterator[None]:
    """Limit OpenBLAS (numpy's and scipy's copies) to ``k`` threads inside the block; ``None``: no change.

    Small dense kernels (n < a few hundred) run several times faster on one thread, and far faster
    when other processes share the cores (measured: 0.38 s vs 1.8 s for one n = 100 design on the
    2-core machine under load). Best effort: silently does nothing where OpenBLAS is not found.
    """
    if k is None:
        yield
        return
    setters: list[tuple[Any, Any, int]] = []
    try:
        paths = {ln.split()[-1] for ln in Path("/proc/self/maps").read_text().splitlines()
                 if "openblas" in ln.lower() and ln.split()[-1].startswith("/")}
    except OSError:
        paths = set()
    for p in sorted(paths):
        try:
            lib = ctypes.CDLL(p)
        except OSError:
            continue
        for suffix in ("", "64_"):
            get = getattr(lib, f"scipy_openblas_get_num_threads{suffix}", None) or \
                getattr(lib, f"openblas_get_num_threads{suffix}", None)
            put = getattr(lib, f"scipy_openblas_set_num_threads{suffix}", None) or \
                getattr(lib, f"openblas_set_num_threads{suffix}", None)
            if get is not None and put is not None:
                setters.append((get, put, int(get())))
                put(int(k))
                break
    try:
        yield
    finally:
        for _get, put, old in setters:
            put(old)


# --------------------------------------------------------------------------------------------------
# Checks
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Check:
    """One condition of a valid stress matrix.

    Parameters
    ----------
    name:
        ``finite``, ``symmetric``, ``sparsity``, ``equilibrium``, ``psd``, ``rank``, ``followers_pd``
        or ``leaders_span``.
    passed:
        Whether it holds.
    value:
        The measured quantity (a residual or an eigenvalue, relative to ``||Omega||_2`` where stated).
    message:
        One line saying what was measured and, on failure, what to do.
    """

    name: str
    passed: bool
    value: float
    message: str


@dataclass(frozen=True)
class VerifyReport:
    """All checks of :func:`verify`, in a fixed order."""

    checks: tuple[Check, ...]

    @property
    def passed(self) -> bool:
        """True when every check passed."""
        return all(c.passed for c in self.checks)

    @property
    def failures(self) -> tuple[Check, ...]:
        """The checks that failed."""
        return tuple(c for c in self.checks if not c.passed)

    def __getitem__(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def as_dict(self) -> dict[str, bool]:
        """``{check name: passed}``."""
        return {c.name: c.passed for c in self.checks}

    def summary(self) -> str:
        """One line per check, ``[ok]`` or ``[FAIL]`` then the message."""
        return "\n".join(f"[{'ok' if c.passed else 'FAIL'}] {c.name}: {c.message}" for c in self.checks)


def _edge_array(formation: Formation) -> tuple[np.ndarray, np.ndarray]:
    e = formation.edges
    return e[:, 0].astype(np.int64), e[:, 1].astype(np.int64)


def stress_matrix(n: int, edges: np.ndarray, weights: np.ndarray, *, sparse: bool = False):
    """Build the stress matrix of eq. (3) from edge weights.

    Parameters
    ----------
    n:
        Number of robots.
    edges:
        ``(m, 2)`` index pairs.
    weights:
        ``(m,)`` stress weights ``w_ij`` (any sign).
    sparse:
        Return a ``scipy.sparse.csr_array`` instead of a dense ``(n, n)`` array.

    Returns
    -------
    ``(n, n)`` symmetric matrix with ``Omega_ij = -w_ij`` on edges, zero off edges, zero row sums.
    """
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    w = np.asarray(weights, dtype=float).reshape(-1)
    i, j = e[:, 0], e[:, 1]
    rows = np.concatenate([i, j, i, j])
    cols = np.concatenate([j, i, i, j])
    vals = np.concatenate([-w, -w, w, w])
    om = sp.coo_array((vals, (rows, cols)), shape=(n, n)).tocsr()
    return om if sparse else om.toarray()


def _complement_basis(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal ``U`` (n x 3) spanning ``[r 1]`` and ``Q`` (n x (n-3)) spanning its complement."""
    n = r.shape[0]
    full, _ = np.linalg.qr(np.column_stack([np.ones(n), r]), mode="complete")
    return full[:, :3], full[:, 3:]


def verify(formation: Formation, omega: Any, *, tol: float = DEFAULT_TOL) -> VerifyReport:
    """Check that ``omega`` is a valid stress matrix for ``formation``.

    Works for any matrix, including one designed elsewhere (MATLAB, another tool): every check is
    relative to ``||Omega||_2`` so the matrix's scale does not matter.

    Parameters
    ----------
    formation:
        The formation (shape ``r``, edges, leaders).
    omega:
        ``(n, n)`` candidate stress matrix (dense or scipy sparse).
    tol:
        Relative tolerance.

    Returns
    -------
    VerifyReport
        Checks, in order: ``finite``, ``symmetric``, ``sparsity`` (non-zeros only on edges and the
        diagonal), ``equilibrium`` (``Omega [r 1] = 0``, eq. (3)), ``psd``, ``rank`` (exactly
        ``n - 3``), ``followers_pd`` (``Omega_ff > 0``), ``leaders_span``.
    """
    n = formation.n
    om = omega.toarray() if sp.issparse(omega) else np.asarray(omega, dtype=float)
    if om.shape != (n, n):
        raise FormationError(f"omega: expected shape ({n}, {n}) for {n} robots, got {om.shape}")
    checks: list[Check] = []
    finite = bool(np.all(np.isfinite(om)))
    checks.append(Check("finite", finite, 0.0 if finite else float("nan"),
                        "all entries finite" if finite else "omega contains NaN or infinity"))
    if not finite:
        return VerifyReport(tuple(checks))
    scale = float(np.max(np.abs(om))) if om.size else 0.0
    if scale == 0.0:
        checks.append(Check("symmetric", True, 0.0, "omega is the zero matrix"))
        checks.append(Check("rank", False, 0.0, f"omega is zero: rank 0, need {n - 3}"))
        return VerifyReport(tuple(checks))
    asym = float(np.max(np.abs(om - om.T))) / scale
    checks.append(Check("symmetric", asym <= tol, asym,
                        f"max |Omega - Omega^T| / max|Omega| = {asym:.2e}"))
    oms = 0.5 * (om + om.T)
    adj = formation.adjacency() | np.eye(n, dtype=bool)
    off = np.abs(oms[~adj])
    bad = float(off.max()) / scale if off.size else 0.0
    if bad <= tol:
        msg = "non-zeros only on graph edges and the diagonal"
    else:
        i, j = np.argwhere((np.abs(oms) > tol * scale) & ~adj)[0]
        msg = (f"Omega[{i}, {j}] = {oms[i, j]:.3g} but ({i}, {j}) is not an edge: robots {i} and {j} "
               "would need to communicate; add the edge or zero the entry")
    checks.append(Check("sparsity", bad <= tol, bad, msg))
    u, q = _complement_basis(formation.r_centered / max(1.0, float(np.max(np.abs(formation.r_centered)))))
    eig = np.linalg.eigvalsh(oms)
    lam_max = float(max(np.max(np.abs(eig)), 1e-300))
    x = np.column_stack([formation.r, np.ones(n)])
    res = float(np.max(np.abs(oms @ x)) / (lam_max * max(1.0, float(np.max(np.abs(x))))))
    if res <= tol:
        msg = f"max |Omega [r 1]| = {res:.2e} (relative)"
    else:
        k = int(np.argmax(np.max(np.abs(oms @ x), axis=1)))
        msg = (f"Omega [r 1] = 0 fails (relative residual {res:.2e}); worst at robot {k}: its weighted "
               "neighbour forces do not balance for this shape")
    checks.append(Check("equilibrium", res <= tol, res, msg))
    lmin = float(eig[0]) / lam_max
    checks.append(Check("psd", lmin >= -tol, lmin,
                        f"smallest eigenvalue / ||Omega|| = {lmin:.2e}"
                        + ("" if lmin >= -tol else ": Omega is indefinite; followers would diverge")))
    comp = np.linalg.eigvalsh(q.T @ oms @ q) if n > 3 else np.array([np.inf])
    lam4 = float(comp[0]) / lam_max
    rank = int(np.sum(np.abs(eig) > tol * lam_max))
    ok_rank = lam4 > tol and rank == n - 3
    checks.append(Check("rank", ok_rank, lam4,
                        f"rank {rank} (need {n - 3}); smallest eigenvalue off span[r 1] / ||Omega|| = {lam4:.2e}"
                        + ("" if ok_rank else ": the leaders would not determine the followers; "
                           "the graph may not be universally rigid (see suggest_edges)")))
    f = list(formation.followers)
    if f:
        lf = float(np.linalg.eigvalsh(oms[np.ix_(f, f)])[0]) / lam_max
        ok = lf > tol
        msg = f"smallest eigenvalue of Omega_ff / ||Omega|| = {lf:.2e}"
        if not ok:
            msg += ": the followers' block is singular, their positions are not determined by the leaders"
    else:
        lf, ok, msg = float("inf"), True, "no followers"
    checks.append(Check("followers_pd", ok, lf, msg))
    span = leaders_span_plane(formation.r[list(formation.leaders)])
    checks.append(Check("leaders_span", span, float(len(formation.leaders)),
                        f"leaders {list(formation.leaders)} "
                        + ("affinely span the plane" if span else "are collinear: pick three leaders not on one line")))
    return VerifyReport(tuple(checks))


# --------------------------------------------------------------------------------------------------
# Result object, persistence
# --------------------------------------------------------------------------------------------------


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
                        for (i, j), w in zip(self.edges, self.weights)],
            "margin": self.margin,
            "follower_margin": self.follower_margin if np.isfinite(self.follower_margin) else None,
            "normalisation": "trace(Omega) = n - 3",
            "checks": self.checks.as_dict(),
            "method": self.method,
            "solver": self.solver,
            "status": self.status,
            "solve_time": self.solve_time,
            "iterations": self.iterations,
        }

    def save(self, path: str | Path) -> Path:
        """Save to ``.npz`` or ``.json`` (by suffix); see :func:`save_design`."""
        return save_design(self, path)


def from_omega(formation: Formation, omega: Any, *, tol: float = DEFAULT_TOL, method: str = "given",
               solver: str = "", status: str = "verified", solve_time: float = 0.0,
               iterations: int = 0) -> StressDesign:
    """Wrap a given stress matrix into a :class:`StressDesign` after :func:`verify`.

    Raises
    ------
    StressInfeasibleError
        When a check fails; ``reasons`` lists the failed checks' messages.
    """
    report = verify(formation, omega, tol=tol)
    if not report.passed:
        raise StressInfeasibleError([f"{c.name}: {c.message}" for c in report.failures])
    om = omega.toarray() if sp.issparse(omega) else np.asarray(omega, dtype=float)
    om = 0.5 * (om + om.T)
    i, j = _edge_array(formation)
    weights = -om[i, j]
    n = formation.n
    tr = float(np.trace(om))
    norm = (n - 3) / tr
    margin = report["rank"].value * float(np.max(np.abs(np.linalg.eigvalsh(om)))) * norm
    f = list(formation.followers)
    fm = float(np.linalg.eigvalsh(om[np.ix_(f, f)])[0]) * norm if f else float("inf")
    return StressDesign(formation, om, weights, margin, fm, report, method, solver, status, solve_time,
                        iterations)


def save_design(design: StressDesign, path: str | Path) -> Path:
    """Save a design to ``path`` (``.npz`` binary, or ``.json`` readable); returns the path."""
    p = Path(path)
    if p.suffix == ".npz":
        np.savez(p, omega=design.omega, weights=design.weights, r=design.formation.r,
                 edges=design.edges, leaders=np.array(design.formation.leaders),
                 robot_radius=design.formation.robot_radius,
                 meta=json.dumps({k: v for k, v in design.to_dict().items()
                                  if k in ("method", "solver", "status", "solve_time", "iterations")}))
    elif p.suffix == ".json":
        p.write_text(json.dumps(design.to_dict(), indent=1))
    else:
        raise FormationError(f"save: unknown design file type {p.suffix!r}; use .npz or .json")
    return p


def load_design(path: str | Path, formation: Formation | None = None, *,
                tol: float = DEFAULT_TOL) -> StressDesign:
    """Load a design saved by :func:`save_design` and re-verify it.

    Parameters
    ----------
    path:
        ``.npz`` or ``.json`` file.
    formation:
        Check the stored matrix against this formation instead of the one stored in the file.

    Raises
    ------
    FormationError
        Unreadable file, or a shape that does not match ``formation``.
    StressInfeasibleError
        The stored matrix fails a check (for this formation).
    """
    p = Path(path)
    if not p.exists():
        raise FormationError(f"{p}: no such design file")
    meta: dict[str, Any] = {}
    try:
        if p.suffix == ".npz":
            with np.load(p) as z:
                omega = z["omega"]
                stored = Formation(z["r"], z["edges"], tuple(int(i) for i in z["leaders"]),
                                   float(z["robot_radius"]))
                meta = json.loads(str(z["meta"]))
        elif p.suffix == ".json":
            d = json.loads(p.read_text())
            omega = np.array(d["omega"], dtype=float)
            stored = Formation(np.array(d["r"], dtype=float), np.array(d["edges"]).reshape(-1, 2),
                               tuple(d["leaders"]), float(d.get("robot_radius", 0.3)))
            meta = {k: d[k] for k in ("method", "solver", "status", "solve_time", "iterations") if k in d}
        else:
            raise FormationError(f"{p}: unknown design file type {p.suffix!r}; use .npz or .json")
    except (KeyError, ValueError, OSError) as exc:
        if isinstance(exc, FormationError):
            raise
        raise FormationError(f"{p}: not a stress design file ({exc})") from exc
    return from_omega(formation or stored, omega, tol=tol, **meta)


# --------------------------------------------------------------------------------------------------
# Problem data
# --------------------------------------------------------------------------------------------------


def _whiten(r: np.ndarray) -> np.ndarray:
    """Affine-normalise a shape: centred, identity covariance (the stress space is affine invariant)."""
    x = r - r.mean(axis=0)
    cov = x.T @ x / len(x)
    evals, evecs = np.linalg.eigh(cov)
    return x @ evecs / np.sqrt(np.maximum(evals, 1e-300))


def equilibrium_basis(formation: Formation) -> np.ndarray:
    """Orthonormal basis ``Z`` (``m x d``) of the equilibrium stresses ``{w : Omega(w) r = 0}``.

    ``d = m - rank(rigidity matrix)``; ``d = 0`` means the graph has no self-stress at all.
    """
    r = _whiten(formation.r)
    n = formation.n
    i, j = _edge_array(formation)
    m = len(i)
    d = r[j] - r[i]  # (m, 2): force direction on node i from edge e
    e_mat = np.zeros((2 * n, m))
    cols = np.arange(m)
    for k in range(2):
        e_mat[2 * i + k, cols] += d[:, k]
        e_mat[2 * j + k, cols] -= d[:, k]
    if m == 0:
        return np.zeros((0, 0))
    # Rank-revealing (column-pivoted) QR of E^T: its first rank columns span the row space of E,
    # the rest the null space (as accurate as an SVD here, and cheaper at n = 500).
    qf, rr, _ = sla.qr(e_mat.T, mode="full", pivoting=True)
    diag = np.abs(np.diag(rr))
    tol = max(e_mat.shape) * np.finfo(float).eps * (diag[0] if diag.size else 1.0) * 10
    rank = int(np.sum(diag > tol))
    return np.ascontiguousarray(qf[:, rank:])


def _check_graph(formation: Formation) -> None:
    n = formation.n
    if n < 4:
        raise FormationError(f"a stress design needs at least 4 robots, got {n}")
    e = formation.edges
    adj = sp.coo_array((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    ncomp, labels = connected_components(adj, directed=False)
    if ncomp > 1:
        lone = np.flatnonzero(labels != labels[0])
        raise FormationError(f"edges: the graph is disconnected ({ncomp} components); robots "
                             f"{lone.tolist()[:10]}{'...' if len(lone) > 10 else ''} cannot reach robot 0")


def _degree_reasons(formation: Formation) -> list[str]:
    deg = np.bincount(formation.edges.ravel(), minlength=formation.n)
    return [f"node {k} has fewer than 3 neighbours ({deg[k]}): it can fold about its neighbours; "
            "connect it to a third robot" for k in np.flatnonzero(deg < 3)]


# --------------------------------------------------------------------------------------------------
# Solvers
# --------------------------------------------------------------------------------------------------


@dataclass
class _Problem:
    n: int
    i: np.ndarray
    j: np.ndarray
    z: np.ndarray  # (m, d)
    u: np.ndarray  # (n, 3)
    q: np.ndarray  # (n, n-3)
    tau: np.ndarray  # (d,) trace of each basis stress

    @classmethod
    def build(cls, formation: Formation, z: np.ndarray | None = None) -> _Problem:
        z = equilibrium_basis(formation) if z is None else z
        i, j = _edge_array(formation)
        u, q = _complement_basis(_whiten(formation.r))
        return cls(formation.n, i, j, z, u, q, 2.0 * z.sum(axis=0))

    def omega(self, c: np.ndarray) -> np.ndarray:
        return stress_matrix(self.n, np.column_stack([self.i, self.j]), self.z @ c)


@dataclass
class _Solution:
    weights: np.ndarray
    margin: float  # the optimal lambda (normalised)
    status: str
    solver: str
    iterations: int
    infeasible: bool
    x: np.ndarray | None = None  # primal matrix (n-3 x n-3): the certificate used by suggest_edges
    gap: float = float("nan")  # duality gap: the optimum lies in [margin, margin + gap]


def _solve_pd(pb: _Problem, *, rel_gap: float = 1e-6, abs_gap: float = 1e-11,
              max_iter: int = 80, progress: Callable[[int, float, float], None] | None = None) -> _Solution:
    """Primal-dual interior point (HKM direction, Mehrotra predictor-corrector) for the design SDP.

    Dual form: maximise ``lambda`` s.t. ``S = Q^T Omega(w0 + Z' y) Q - lambda I >= 0``, where
    ``w0 = Z c0`` meets the trace normalisation and ``Z'`` spans the trace-free equilibrium stresses;
    primal: ``X >= 0``, ``tr X = 1``, ``tr(Q^T Omega(z'_k) Q X) = 0``. Both starts are strictly feasible
    (``X = I / (n - 3)``; ``lambda`` one below ``lambda_min``), so ``lambda + tr(X S)`` bounds the optimum
    from above at every iterate: that certifies infeasibility early. The Schur complement
    ``tr(A_k X A_l S^{-1})`` is assembled edge-wise as ``Z'^T (B_X o B_S) Z'`` with
    ``B_X = [a_e^T Q X Q^T a_f]`` -- the one ``O(m^2 d)`` step of an iteration.
    """
    n, z, q = pb.n, pb.z, pb.q
    d = z.shape[1]
    nk = n - 3
    i, j = pb.i, pb.j
    flat = np.concatenate([i * n + j, j * n + i, i * n + i, j * n + j])

    def omega_of(w: np.ndarray) -> np.ndarray:
        return np.bincount(flat, weights=np.concatenate([-w, -w, w, w]), minlength=n * n).reshape(n, n)

    def inner(w: np.ndarray) -> np.ndarray:  # Q^T Omega(w) Q
        return q.T @ (omega_of(w) @ q)

    def lift(y_mat: np.ndarray) -> np.ndarray:  # Q Y Q^T, symmetrised
        g = q @ (0.5 * (y_mat + y_mat.T)) @ q.T
        return g

    def gvec(g: np.ndarray) -> np.ndarray:  # a_e^T G a_e per edge
        return np.diag(g)[i] + np.diag(g)[j] - 2.0 * g[i, j]

    def gather(g: np.ndarray) -> np.ndarray:  # [a_e^T G a_f]
        ga = g[:, i] - g[:, j]
        return ga[i, :] - ga[j, :]

    tau = pb.tau
    c0 = nk * tau / float(tau @ tau)
    # Householder reflector mapping tau to a multiple of e_1: its columns 2..d span tau-perp.
    v = tau / np.linalg.norm(tau)
    v = v.copy()
    v[0] += np.sign(v[0]) if v[0] != 0 else 1.0
    v /= np.linalg.norm(v)
    zp = z - 2.0 * np.outer(z @ v, v)
    zp = zp[:, 1:]  # (m, d-1): trace-free equilibrium stresses
    w0 = z @ c0
    p = zp.shape[1]
    k0 = inner(w0)
    k0 = 0.5 * (k0 + k0.T)
    eye = np.eye(nk)

    def a_op(y_mat: np.ndarray) -> np.ndarray:  # (tr(F_k Y))_k with F_k = -A_k, F_lambda = I
        return np.concatenate([-(zp.T @ gvec(lift(y_mat))), [float(np.trace(y_mat))]])

    def at_op(dy: np.ndarray) -> np.ndarray:  # sum_k dy_k F_k
        m_ = -inner(zp @ dy[:p])
        return 0.5 * (m_ + m_.T) + dy[p] * eye

    def max_step(x_chol: np.ndarray, dx: np.ndarray) -> float:
        t1 = sla.solve_triangular(x_chol, dx, lower=True)
        t2 = sla.solve_triangular(x_chol, t1.T, lower=True)
        emin = float(sla.eigh(0.5 * (t2 + t2.T), eigvals_only=True, subset_by_index=[0, 0])[0])
        return np.inf if emin >= 0 else -1.0 / emin

    b = np.zeros(p + 1)
    b[p] = 1.0
    y = np.zeros(p + 1)
    y[p] = float(np.linalg.eigvalsh(k0)[0]) - 1.0
    x = eye / nk
    s_mat = k0 - y[p] * eye
    status, infeasible, it = "max_iterations", False, 0
    last_ub, last = np.inf, (x, y, s_mat)
    for it in range(1, max_iter + 1):
        ls, info = sla.lapack.dpotrf(s_mat, lower=True, clean=True)
        lx, info_x = sla.lapack.dpotrf(x, lower=True, clean=True)
        if info or info_x:
            # Lost definiteness near the end: if the bound on the optimum was already at the level of
            # round-off, the optimum is zero -- the graph is numerically not universally rigid.
            x, y, s_mat = last
            lam_last = float(y[p])
            if last_ub <= NUMERIC_ZERO_MARGIN:
                status, infeasible = "infeasible", True
            elif lam_last > 0 and last_ub - lam_last <= 1e-4 * lam_last:
                # Both iterates are strictly feasible, so the optimum lies in [lambda, lambda + gap]:
                # the margin is certified to 1e-4 even though the last step failed.
                status = "optimal"
            else:
                status = "numerical error (lost positive definiteness)"
            break
        s_inv, _ = sla.lapack.dpotri(ls, lower=True)
        s_inv = np.tril(s_inv) + np.tril(s_inv, -1).T
        gap = float(np.sum(x * s_mat))
        lam = float(y[p])
        last_ub, last = lam + gap, (x, y, s_mat)
        r_p = b - a_op(x)
        feas = float(np.linalg.norm(r_p))
        if gap <= max(abs_gap, rel_gap * abs(lam)) and feas <= 1e-8:
            status = "optimal"
            break
        if lam + gap <= MARGIN_TOL and feas <= 1e-8:
            status, infeasible = "infeasible", True
            break
        if progress is not None:
            progress(it, lam, gap)
        mu_c = gap / nk
        gx, gs = lift(x), lift(s_inv)
        hmat = gather(gx)
        hmat *= gather(gs)
        schur = np.empty((p + 1, p + 1))
        schur[:p, :p] = zp.T @ (hmat @ zp)
        del hmat
        cross = -(zp.T @ gvec(lift(x @ s_inv)))
        schur[:p, p] = cross
        schur[p, :p] = cross
        schur[p, p] = float(np.sum(x * s_inv))
        try:
            cho = sla.cho_factor(schur, lower=True, check_finite=False)
            solve = lambda rhs: sla.cho_solve(cho, rhs, check_finite=False)  # noqa: E731
        except np.linalg.LinAlgError:
            pinv = np.linalg.pinv(schur, hermitian=True)
            solve = lambda rhs: pinv @ rhs  # noqa: E731
        ax = b - r_p  # = a_op(x)

        def direction(phi: np.ndarray, a_phi: np.ndarray):
            dy = solve(r_p - (a_phi - ax))
            ds = -at_op(dy)
            dx = phi - x - x @ ds @ s_inv
            return dy, ds, 0.5 * (dx + dx.T)

        # predictor (sigma = 0)
        dy_a, ds_a, dx_a = direction(np.zeros_like(x), np.zeros(p + 1))
        ap = min(1.0, max_step(lx, dx_a))
        ad = min(1.0, max_step(ls, ds_a))
        mu_aff = float(np.sum((x + ap * dx_a) * (s_mat + ad * ds_a))) / nk
        sigma = min(1.0, (mu_aff / mu_c) ** 3)
        phi = (sigma * mu_c * eye - dx_a @ ds_a) @ s_inv
        dy, ds, dx = direction(phi, a_op(phi))
        ap = min(1.0, 0.98 * max_step(lx, dx))
        ad = min(1.0, 0.98 * max_step(ls, ds))
        x = x + ap * dx
        x = 0.5 * (x + x.T)
        y = y + ad * dy
        s_mat = k0 + inner(zp @ y[:p])
        s_mat = 0.5 * (s_mat + s_mat.T) - y[p] * eye
    c_full = c0 + (np.eye(d) - 2.0 * np.outer(v, v))[:, 1:] @ y[:p]
    lam = float(y[p])
    gap_final = float(np.sum(x * s_mat))
    return _Solution(z @ c_full, lam, status, "ipm", it, infeasible or (status == "optimal" and lam <= MARGIN_TOL), x, gap_final)


def _solve_sdp(pb: _Problem, solver: str) -> _Solution:
    import cvxpy as cp

    n, z, q = pb.n, pb.z, pb.q
    d = z.shape[1]
    nk = n - 3
    # (nk*nk, d) stack of Q^T Omega_k Q, one column per basis stress
    e = np.column_stack([pb.i, pb.j])
    mats = np.empty((nk * nk, d))
    for k in range(d):  # d small matrices; this is setup, not the solve
        om = stress_matrix(n, e, z[:, k], sparse=True)
        mats[:, k] = (q.T @ (om @ q)).reshape(-1)
    c = cp.Variable(d)
    lam = cp.Variable()
    kmat = cp.reshape(mats @ c, (nk, nk), order="C")
    kmat = 0.5 * (kmat + kmat.T)
    cons = [kmat - lam * np.eye(nk) >> 0, pb.tau @ c == nk]
    prob = cp.Problem(cp.Maximize(lam), cons)
    opts: dict[str, Any] = {}
    if solver.upper() == "CLARABEL":
        opts = {"static_regularization_constant": 1e-7}
    try:
        prob.solve(solver=solver.upper(), **opts)
    except cp.error.SolverError as exc:
        return _Solution(np.zeros(len(pb.i)), float("nan"), f"solver error: {exc}", solver, 0, False)
    status = str(prob.status)
    iters = int(getattr(prob.solver_stats, "num_iters", 0) or 0)
    if status in ("infeasible", "unbounded") or c.value is None:
        return _Solution(np.zeros(len(pb.i)), float("nan"), status, solver, iters, False)
    return _Solution(z @ c.value, float(lam.value), status, solver, iters,
                     status == "optimal" and float(lam.value) <= MARGIN_TOL)


# --------------------------------------------------------------------------------------------------
# Design
# --------------------------------------------------------------------------------------------------

_METHODS = ("auto", "ipm", "sdp")


def design_stress(formation: Formation, *, method: str = "auto", solver: str | None = None,
                  tol: float = DEFAULT_TOL, suggest: bool = False,
                  threads: int | None = 1,
                  progress: Callable[[int, float, float], None] | None = None) -> StressDesign:
    """Design the stress matrix of eq. (3) with the largest normalised margin.

    Parameters
    ----------
    formation:
        Nominal shape, edges, leaders.
    method:
        ``"ipm"`` (structured primal-dual interior point: milliseconds at n = 7,
        well under a second at n = 100), ``"sdp"`` (cvxpy basis SDP, the reference), or ``"auto"``
        (= ``"ipm"``; if it fails, the SDP is tried).
    solver:
        cvxpy solver for ``"sdp"``: ``"CLARABEL"`` (default, SCS tried if it fails) or ``"SCS"``,
        or any installed SDP-capable solver; giving one disables the fallback.
    tol:
        Relative tolerance of :func:`verify`.
    suggest:
        On infeasibility, run :func:`suggest_edges` and attach its edges to the error.
    threads:
        BLAS threads during the solve (see :func:`blas_threads`); ``None`` leaves the setting alone.
    progress:
        Called as ``progress(iteration, margin_lower_bound, duality_gap)`` each ipm iteration (a
        progress bar for large formations).

    Returns
    -------
    StressDesign
        Verified: equilibrium, PSD, rank ``n - 3``, ``Omega_ff > 0``, leaders spanning, sparsity.

    Raises
    ------
    FormationError
        Fewer than 4 robots, or a disconnected graph.
    StressInfeasibleError
        No stress of rank ``n - 3`` exists for this graph and shape (reasons name the nodes of degree
        < 3 or say the graph is not universally rigid).
    StressSolverError
        Every solver tried failed or reported an inaccurate solution.
    """
    if method not in _METHODS:
        raise FormationError(f"method: expected one of {_METHODS}, got {method!r}")
    _check_graph(formation)
    with blas_threads(threads):
        return _design(formation, method, solver, tol, suggest, progress)


def _design(formation: Formation, method: str, solver: str | None, tol: float, suggest: bool,
            progress: Callable[[int, float, float], None] | None = None) -> StressDesign:
    t0 = time.perf_counter()
    pb = _Problem.build(formation)
    d = pb.z.shape[1]
    if d == 0 or float(np.max(np.abs(pb.tau), initial=0.0)) < 1e-12:
        _raise_infeasible(formation, 0.0, suggest,
                          "the graph has no equilibrium stress at all for this shape ("
                          f"{len(pb.i)} edges; a stress needs redundant edges, more than 2n - 3 = "
                          f"{2 * formation.n - 3} for a rigid graph): it is not universally rigid, so the leaders "
                          "cannot determine the followers; add edges (try suggest_edges / --suggest-edges)")
    attempts: list[str] = []
    sol: _Solution | None = None
    if method in ("auto", "ipm"):
        sol = _solve_pd(pb, progress=progress)
        if sol.status not in ("optimal", "infeasible"):
            attempts.append(f"ipm: {sol.status} after {sol.iterations} iterations")
            if method == "auto" and formation.n > SDP_FALLBACK_MAX_N:
                attempts.append(f"the SDP fallback is skipped above n = {SDP_FALLBACK_MAX_N} (it takes "
                                "minutes there); ask for method='sdp' explicitly to try it")
                raise StressSolverError("stress design failed: " + "; ".join(attempts))
            sol = None if method == "auto" else sol
    if sol is None or method == "sdp":
        solvers = [solver] if solver else ["CLARABEL", "SCS"]
        for s in solvers:
            sol = _solve_sdp(pb, s)
            if sol.status == "optimal":
                break
            attempts.append(f"{s}: {sol.status}")
            sol = None
    if sol is None or sol.status not in ("optimal", "infeasible"):
        if sol is not None:
            attempts.append(f"{sol.solver}: {sol.status}")
        raise StressSolverError("stress design failed, no valid solution from any solver: " + "; ".join(attempts))
    elapsed = time.perf_counter() - t0
    if sol.infeasible:
        _raise_infeasible(formation, sol.margin, suggest)
    omega = stress_matrix(formation.n, formation.edges, sol.weights)
    omega *= (formation.n - 3) / float(np.trace(omega))
    report = verify(formation, omega, tol=tol)
    if not report.passed:
        if {c.name for c in report.failures} <= {"rank", "followers_pd"}:
            # The optimum itself is rank deficient at the verification tolerance: the graph is
            # (numerically) not universally rigid for this shape.
            _raise_infeasible(formation, sol.margin, suggest)
        # The optimiser claimed success but the matrix fails a check: never hand that out.
        raise StressSolverError(f"{sol.solver} returned a stress that fails verification (margin "
                                f"{sol.margin:.3g}): " + "; ".join(f"{c.name}: {c.message}" for c in report.failures))
    design = from_omega(formation, omega, tol=tol, method="ipm" if sol.solver == "ipm" else "sdp",
                        solver=sol.solver, status=sol.status, solve_time=elapsed, iterations=sol.iterations)
    return design


def _raise_infeasible(formation: Formation, margin: float, suggest: bool, why: str | None = None) -> None:
    reasons = _degree_reasons(formation)
    if why:
        reasons.append(why)
    else:
        reasons.append(f"the graph admits no stress of rank n - 3 = {formation.n - 3} for this shape (best "
                       f"normalised margin {margin:.2e}{', numerically zero' if margin > 0 else ''}): it is not "
                       "universally rigid, so "
                       "the leaders cannot determine the followers; add edges (try suggest_edges / --suggest-edges)")
    edges = None
    if suggest:
        try:
            edges = suggest_edges(formation)
        except StressInfeasibleError:
            edges = None
    raise StressInfeasibleError(reasons, margin, edges)


def _solve_for_repair(formation: Formation) -> tuple[float, _Solution | None, _Problem | None]:
    try:
        _check_graph(formation)
    except FormationError:
        return -np.inf, None, None
    pb = _Problem.build(formation)
    if pb.z.shape[1] == 0 or float(np.max(np.abs(pb.tau), initial=0.0)) < 1e-12:
        return -np.inf, None, pb
    sol = _solve_pd(pb)
    if sol.status not in ("optimal", "infeasible"):
        return -np.inf, None, pb
    return sol.margin, sol, pb


def _edge_scores(formation: Formation, pb: _Problem, sol: _Solution,
                 cands: list[tuple[int, int]]) -> np.ndarray:
    """First-order gain of the optimal margin per unit weight on each candidate edge.

    At the optimum the Lagrangian is stationary in every existing edge weight:
    ``a_e^T G_X a_e = E_e^T mu + 2 nu`` (``G_X = Q X Q^T``, ``E_e`` the edge's column of the
    equilibrium map). The multipliers ``mu, nu`` follow by least squares; a new edge's reduced gradient
    ``a_e^T G_X a_e - E_e^T mu - 2 nu`` is the rate at which a small weight on it raises the margin.
    """
    n = formation.n
    r = _whiten(formation.r)
    g = pb.q @ sol.x @ pb.q.T

    def columns(ii: np.ndarray, jj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cols = np.zeros((len(ii), 2 * n + 1))
        d = r[jj] - r[ii]
        k = np.arange(len(ii))
        for c in range(2):
            cols[k, 2 * ii + c] += d[:, c]
            cols[k, 2 * jj + c] -= d[:, c]
        cols[:, 2 * n] = 2.0
        gv = g[ii, ii] + g[jj, jj] - 2.0 * g[ii, jj]
        return cols, gv

    cols, gv = columns(pb.i, pb.j)
    mult = np.linalg.lstsq(cols, gv, rcond=None)[0]
    ci = np.array([c[0] for c in cands])
    cj = np.array([c[1] for c in cands])
    ccols, cg = columns(ci, cj)
    return np.abs(cg - ccols @ mult)


def _two_hop_candidates(formation: Formation, extra: list[tuple[int, int]]) -> list[tuple[int, int]]:
    n = formation.n
    e = np.vstack([formation.edges, np.array(extra, dtype=np.int64).reshape(-1, 2)])
    a = sp.coo_array((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    a = ((a + a.T) > 0).astype(float)
    two = (a @ a).tocoo()
    ii, jj = two.row, two.col
    keep = (ii < jj) & ~(a[ii, jj] > 0)
    ii, jj = ii[keep], jj[keep]
    length = np.linalg.norm(formation.r[ii] - formation.r[jj], axis=1)
    order = np.argsort(length, kind="stable")
    return [(int(ii[k]), int(jj[k])) for k in order]


def suggest_edges(formation: Formation, *, max_edges: int | None = None,
                  candidates: int = 30, min_margin: float = 0.0) -> list[tuple[int, int]]:
    """Propose edges that make the formation admit a valid stress (short 2-hop edges, fewest first).

    Greedy, one design per added edge: first every node with fewer than 3 neighbours gets its
    shortest 2-hop edges; then, while the best margin is (numerically) zero, the optimal primal
    matrix of the design SDP scores the ``candidates`` shortest 2-hop non-edges by the first-order gain
    of the margin per unit weight (the reduced gradient, see ``_edge_scores``), and the best-scoring
    one is added. Without a certificate (no self-stress at all yet) the shortest candidate is added.

    Parameters
    ----------
    formation:
        The formation to repair.
    max_edges:
        Give up after this many added edges (default ``n``).
    candidates:
        How many of the shortest 2-hop non-edges compete in each round.
    min_margin:
        Keep adding edges until the normalised margin reaches this (default: just feasible). A
        margin far below 1 means a nearly flexible formation: large weights, slow distributed law.

    Returns
    -------
    list of (i, j)
        Edges to add, in the order chosen (empty when the formation is already feasible).

    Raises
    ------
    StressInfeasibleError
        When no repair within ``max_edges`` was found.
    """
    n = formation.n
    max_edges = n if max_edges is None else max_edges
    added: list[tuple[int, int]] = []

    def with_edges(extra: list[tuple[int, int]]) -> Formation:
        return Formation(formation.r, np.vstack([formation.edges, np.array(extra, dtype=np.int64).reshape(-1, 2)]),
                         formation.leaders, formation.robot_radius)

    # degree repair first: a node with < 3 neighbours can never be determined
    deg = np.bincount(formation.edges.ravel(), minlength=n)
    for k in np.flatnonzero(deg < 3):
        while deg[k] < 3:
            cands = [c for c in _two_hop_candidates(formation, added) if k in c]
            if not cands:  # no 2-hop partner: the nearest non-neighbour
                f = with_edges(added)
                nb = set(f.neighbours(int(k)).tolist()) | {int(k)}
                dist = np.linalg.norm(formation.r - formation.r[k], axis=1)
                other = next(int(v) for v in np.argsort(dist) if int(v) not in nb)
                cands = [(min(int(k), other), max(int(k), other))]
            e = cands[0]
            added.append(e)
            deg[e[0]] += 1
            deg[e[1]] += 1
    with blas_threads(1):
        margin, sol, pb = _solve_for_repair(with_edges(added))
        while margin <= max(MARGIN_TOL, min_margin) or not _valid(with_edges(added), sol):
            if len(added) >= max_edges:
                raise StressInfeasibleError([f"no repair found with {max_edges} added edges "
                                             f"(best margin {margin:.2e})"], margin, None)
            cands = _two_hop_candidates(formation, added)[:candidates]
            if not cands:
                raise StressInfeasibleError(["no 2-hop edge left to add"], margin, None)
            if sol is None or sol.x is None:
                best = cands[0]
            else:
                best = cands[int(np.argmax(_edge_scores(with_edges(added), pb, sol, cands)))]
            added.append(best)
            margin, sol, pb = _solve_for_repair(with_edges(added))
    return added


def _valid(formation: Formation, sol: _Solution | None) -> bool:
    if sol is None or sol.infeasible:
        return False
    omega = stress_matrix(formation.n, formation.edges, sol.weights)
    tr = float(np.trace(omega))
    return tr > 0 and verify(formation, omega * (formation.n - 3) / tr).passed


def lateration_edges(r: np.ndarray, k: int = 3, order: np.ndarray | None = None) -> np.ndarray:
    """A k-lateration graph on a shape: each robot joins its ``k`` nearest predecessors.

    The first ``k`` robots (in ``order``, default: by distance from the centroid) form a clique;
    each later robot links to its ``k`` nearest earlier robots. With ``k = 3`` and no three
    predecessors collinear this is a trilateration graph, universally rigid in general position, so
    :func:`design_stress` finds a valid stress; it is the recommended starting graph for a new shape.

    Parameters
    ----------
    r:
        ``(n, 2)`` nominal shape [m].
    k:
        Neighbours per new robot (>= 3 in the plane).
    order:
        Insertion order (a permutation of ``range(n)``).

    Returns
    -------
    ``(m, 2)`` sorted unique edges.
    """
    r = np.asarray(r, dtype=float)
    n = len(r)
    if order is None:
        order = np.argsort(np.linalg.norm(r - r.mean(axis=0), axis=1), kind="stable")
    order = np.asarray(order)
    edges: set[tuple[int, int]] = set()
    head = order[: k]
    for a in range(len(head)):
        for b in range(a + 1, len(head)):
            edges.add(tuple(sorted((int(head[a]), int(head[b])))))
    for pos in range(k, n):
        v = int(order[pos])
        prev = order[:pos]
        near = prev[np.argsort(np.linalg.norm(r[prev] - r[v], axis=1), kind="stable")[:k]]
        for u in near:
            edges.add(tuple(sorted((v, int(u)))))
    return np.array(sorted(edges), dtype=np.int64).reshape(-1, 2)
