r"""The default back-end: a primal-dual interior-point method written for the stress-design SDP.

HKM search direction with Mehrotra's predictor-corrector (with SDPT3's rules for the centring exponent
and the corrector's step fraction, Toh, Todd and Tutuncu 1999), on the LMI of :class:`~.problem.StressProblem`

.. math::  \max_{c, \lambda} \ \lambda \quad \text{s.t.} \quad
           S = C + \sum_e (Zc)_e \, b_e b_e^T - \lambda I \succeq 0, \qquad \tau^T c = n - 3 .

For the margin objective ``b_e = e_i - e_j`` on the whole ``n x n`` space and ``C = 2 U U^T`` (``U``
an orthonormal basis of ``span[r 1]``): because ``Omega U = 0`` for every equilibrium stress, ``S`` is
``Q^T Omega Q - lambda I`` on the complement and ``2 - lambda > 0`` on ``span[r 1]``, so the optimum
is Zhao's and neither ``S`` nor the primal matrix ``X`` ever needs the dense change of basis ``Q``. For
the followers objective ``b_e`` is the (scaled) followers' part of ``e_i - e_j`` and ``C = 0``.

Why a solver of its own: the Schur complement ``tr(A_k X A_l S^{-1})`` has structure a conic solver
does not see. With the edge vectors it is ``Z'^T ([b_e^T X b_f] o [b_e^T S^{-1} b_f]) Z'`` -- two
``m x m`` products with the sparse ``m x N`` matrix of the ``b_e``, a Hadamard product, then ``Z'`` on
both sides. With the sparse local basis of :mod:`.basis` (a few dozen edges per stress) that last step
is ``O(m^2)`` instead of the ``O(m^2 d)`` of a dense basis; a dense basis is taken as the identity on
``d - 1`` of its rows (:class:`_TraceFree`), which halves its products. The conic solver's
``(n-3)^2 x d`` coefficient matrix never exists. What remains per iteration is dense ``N x N`` work
on ``X`` and ``S`` (two Cholesky factors, ``S^{-1}``, two products) and the Cholesky factor of the
``d x d`` Schur complement; the steps to the boundary of the cone come from Lanczos above
:data:`DENSE_MAX_N`.

Why it can certify infeasibility: both the primal (``X = I/N``) and the dual (``lambda`` below
``lambda_min``) starts are strictly feasible and stay so, so ``lambda + tr(X S)`` bounds the optimum
from above at every iterate; once that bound is below the numerical-rank threshold ``n eps`` of the
best-scaled stress (:func:`~.problem.rank_threshold`), no stress of numerical rank ``n - 3`` exists.
The SDP of :mod:`.sdp` is the reference it is tested against.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg import lapack as _lapack

from formplan.formation.stress.problem import Progress, StressProblem, StressSolution, rank_threshold

#: Fraction of the corrector's step to the boundary of the cone taken (primal and dual separately):
#: ``STEP_FRACTION + STEP_FRACTION_GAIN * min(predictor's steps)``, closer to the boundary the better the
#: predictor did (SDPT3's rule).
STEP_FRACTION = 0.9
STEP_FRACTION_GAIN = 0.09

#: Up to this size every matrix is dense and the step to the boundary of the cone comes from a dense
#: eigensolver; above, ``dS`` is sparse and the step comes from Lanczos on ``L^{-1} D L^{-T}``.
DENSE_MAX_N = 200

#: Up to this size the rows ``b_e`` are multiplied as a dense matrix.
SMALL_N = 24

#: With a sparse basis the ``m x m`` Hadamard product ``H`` of the Schur complement is formed this many
#: columns at a time and multiplied by the basis at once, so it never exists whole (a block stays in
#: cache; the whole is ``8 m^2`` bytes).
HADAMARD_BLOCK = 128

#: The iteration stops once the duality gap has shrunk by less than this factor over
#: :data:`STALL_ITERATIONS` iterations with the relative gap already below :data:`STALL_REL_GAP`:
#: round-off then dominates the steps.
STALL_FACTOR = 0.5
STALL_ITERATIONS = 3
STALL_REL_GAP = 1e-4


class _TraceFree:
    """A basis ``Z'`` of the trace-free equilibrium stresses ``{Z c : tau @ c = 0}`` and its products.

    For a dense orthonormal ``Z`` a Householder reflection of ``tau`` gives an orthonormal ``Z_h``
    (``m x p``), and ``Z' = Z_h T`` with ``T = Z_h[R]^{-1}`` for ``p`` rows ``R`` picked by the partial
    pivoting of an LU factorisation (which keeps ``T`` well conditioned): ``Z'`` is the identity on the
    rows ``R`` and ``Y = Z_h[R^c] T`` on the other ``b = m - p``. With the
    edges ordered ``R^c`` first (:attr:`perm`), the congruence ``Z'^T H Z'`` then costs about half the
    products of the dense ``Z_h^T H Z_h``. For a sparse ``Z`` one coefficient (a pivot with a large trace
    and a short support) is eliminated: ``Z' = Z_o - z_0 rho^T``, kept as the sparse ``Z_o`` and the
    rank-one term so ``Z'`` stays sparse.

    Parameters
    ----------
    z:
        ``(m, d)`` basis of the equilibrium stresses, dense orthonormal or ``scipy.sparse``.
    tau:
        ``(d,)`` trace of each basis stress.
    rows:
        Dense ``Z``: make ``Z'`` the identity on ``p`` rows (else ``Z' = Z_h``, for problems so small that
        the factorisation costs more than it saves).

    Attributes
    ----------
    perm:
        ``(m,)`` order of the edges every edge-indexed array of the solve uses (dense ``Z``; ``None``
        for a sparse one, whose edges keep their order).
    """

    def __init__(self, z, tau: np.ndarray, rows: bool = True) -> None:
        d = z.shape[1]
        self.d = d
        self.sparse = sp.issparse(z)
        self.perm = None
        self.y = None
        if self.sparse:
            zc = sp.csc_array(z)
            big = np.flatnonzero(np.abs(tau) >= 0.5 * np.max(np.abs(tau)))
            k0 = int(big[np.argmin(np.diff(zc.indptr)[big])])
            self.k0 = k0
            self.others = np.delete(np.arange(d), k0)
            self.rho = tau[self.others] / tau[k0]
            self.zo = zc[:, self.others].tocsc()
            self.zot = self.zo.T.tocsr()
            self.z0 = zc[:, [k0]].toarray().ravel()
            self.s0 = np.flatnonzero(self.z0)  # the pivot's support
        else:
            v = tau / np.linalg.norm(tau)
            v = v.copy()
            v[0] += np.sign(v[0]) if v[0] != 0 else 1.0
            v /= np.linalg.norm(v)
            self.v = v  # Z_h = Z (I - 2 v v^T) without its first column, a rank-one update of Z
            zh = z[:, 1:] - 2.0 * np.outer(z @ v, v[1:])
            if rows and d > 1:
                # p rows of Z_h that carry the identity: the pivots of an LU factorisation Z_h = P L U,
                # so that Y = L_21 L_11^{-1} and T = U^{-1} L_11^{-1}
                perm, low, up = sla.lu(zh, p_indices=True)
                self.perm = np.argsort(perm)  # row k of L U is row perm[k] of Z_h
                self.perm = np.concatenate([self.perm[d - 1:], self.perm[:d - 1]])
                self.b = len(self.perm) - (d - 1)
                self.low, self.up = low[:d - 1], up
                self.y = np.ascontiguousarray(sla.solve_triangular(
                    self.low, low[d - 1:].T, trans="T", lower=True, unit_diagonal=True).T)  # (b, p)
                zh = zh[self.perm]
            else:
                self.b = 0
            self.zh = np.ascontiguousarray(zh)  # orthonormal, in the solve's edge order
        self.p = d - 1

    def mv(self, y: np.ndarray) -> np.ndarray:
        """``Z' y`` (m,)."""
        if self.sparse:
            return self.zo @ y - self.z0 * float(self.rho @ y)
        if self.y is None:
            return self.zh @ y
        return np.concatenate([self.y @ y, y])

    def rmv(self, v: np.ndarray) -> np.ndarray:
        """``Z'^T v`` (p,)."""
        if self.sparse:
            return self.zot @ v - self.rho * float(self.z0 @ v)
        if self.y is None:
            return self.zh.T @ v
        b = self.b
        return v[b:] + self.y.T @ v[:b]

    def residual_norm(self, v: np.ndarray) -> float:
        """``||Z_h^T v||`` (dense ``Z``): the norm in the orthonormal basis ``Z_h`` of the same space."""
        return float(np.linalg.norm(self.zh.T @ v))

    def congruence_blocks(self, h_top: np.ndarray, h_rr: np.ndarray) -> np.ndarray:
        """``Z'^T H Z'`` (p, p) from the rows ``H[:b]`` (b, m) and the block ``H[b:, b:]`` (p, p) of a
        symmetric ``H`` (dense ``Z`` with rows: ``Z' = [Y; I]``, so ``H[b:, :b]`` is not needed)."""
        b, y = self.b, self.y
        a = y.T @ h_top  # (p, m) = [Y^T H_bb, Y^T H_br]
        m0 = a[:, :b] @ y
        m0 += a[:, b:]
        m0 += a[:, b:].T
        m0 += h_rr
        return m0

    def congruence(self, h: np.ndarray) -> np.ndarray:
        """``Z'^T H Z'`` (p, p) for a symmetric dense ``H`` (m, m) (dense ``Z``; a sparse one takes
        :meth:`congruence_hadamard`)."""
        if self.y is not None:
            return self.congruence_blocks(h[:self.b], h[self.b:, self.b:])
        return self.zh.T @ (h @ self.zh)

    def congruence_hadamard(self, rows, xt: np.ndarray, sit: np.ndarray) -> np.ndarray:
        """``Z'^T H Z'`` (p, p) of ``H = (A X A^T) o (A S^{-1} A^T)`` (sparse ``Z``), ``H`` formed by blocks.

        Parameters
        ----------
        rows:
            ``(m, N)`` matrix ``A`` of the rows ``b_e`` (sparse or dense).
        xt, sit:
            ``(N, m)`` C-contiguous ``(A X)^T`` and ``(A S^{-1})^T``.
        """
        m, s0, z0 = xt.shape[1], self.s0, self.z0[self.s0]
        w = np.empty((m, self.p))  # H Z_o, a block of rows at a time (H symmetric)
        for e0 in range(0, m, HADAMARD_BLOCK):
            e1 = min(m, e0 + HADAMARD_BLOCK)
            hc = rows @ np.ascontiguousarray(xt[:, e0:e1])  # (m, block) columns of H
            hc *= rows @ np.ascontiguousarray(sit[:, e0:e1])
            w[e0:e1] = (self.zot @ hc).T
        m0 = self.zot @ w  # Z_o^T H Z_o
        # the rank-two correction, from the columns of H on the pivot's support
        hc = rows @ np.ascontiguousarray(xt[:, s0])
        hc *= rows @ np.ascontiguousarray(sit[:, s0])
        hz0 = hc @ z0  # H z_0
        v = self.zot @ hz0 - 0.5 * float(z0 @ hz0[s0]) * self.rho
        m0 -= np.outer(v, self.rho)
        m0 -= np.outer(self.rho, v)
        return m0

    def coefficients(self, y: np.ndarray) -> np.ndarray:
        """The coefficients ``c`` (d,) of ``Z' y`` in the full basis."""
        if self.sparse:
            c = np.zeros(self.d)
            c[self.others] = y
            c[self.k0] = -float(self.rho @ y)
            return c
        if self.y is not None:  # T y
            y = sla.solve_triangular(self.up, sla.solve_triangular(self.low, y, lower=True, unit_diagonal=True))
        c = np.concatenate([[0.0], y])
        return c - 2.0 * self.v * float(self.v[1:] @ y)


class _StepLength:
    """Largest ``t`` with ``L L^T + t D >= 0`` for a dense Cholesky factor ``L`` (``inf`` when ``D >= 0``).

    Up to :data:`DENSE_MAX_N`: the smallest eigenvalue of ``L^{-1} D L^{-T}``, formed with the inverse
    factor (two matrix products; the inverse is computed once per factor and shared by the predictor's
    and the corrector's steps, which is several times faster than two triangular solves per step)
    and found by LAPACK's ``dsyevr`` for that one eigenvalue. Above, Lanczos on ``L^{-1} D L^{-T}``
    started from the extreme eigenvector of the previous call (the directions of successive
    iterations are alike). :meth:`fraction` is the step the iteration takes.
    """

    def __init__(self, n: int) -> None:
        self.n = n  # matrix size
        self.v0 = np.random.default_rng(0).normal(size=n)
        self.chol: np.ndarray | None = None
        self.inv: np.ndarray | None = None
        self.full = {False: True, True: True}  # by fraction < 1: was the last such step a full one?

    def factor(self, chol: np.ndarray) -> None:
        """Use the lower Cholesky factor ``chol`` for the following calls."""
        self.chol = chol
        self.inv = None

    def fraction(self, base: np.ndarray, dmat, fraction: float, tol: float = 1e-6) -> float:
        """The step ``min(1, fraction t)``, ``t`` the largest with ``base + t D >= 0``.

        While the steps of a kind (predictor, ``fraction = 1``, or corrector) are full -- a dual step
        usually is -- the full step is checked first by one Cholesky test of ``base + D / fraction``,
        several times cheaper than the eigenvalue; above :data:`SMALL_N` only, where it pays.

        Parameters
        ----------
        base:
            ``(N, N)`` the matrix whose factor :meth:`factor` was given (``X`` or ``S``).
        dmat:
            ``(N, N)`` symmetric direction ``D``, dense or sparse.
        fraction:
            Fraction of the step to the boundary taken, in ``(0, 1]``.
        tol:
            Relative tolerance of the Lanczos eigenvalue (above :data:`DENSE_MAX_N`).
        """
        key = fraction < 1.0
        if self.full[key] and self.n > SMALL_N:
            dd = dmat.toarray() if sp.issparse(dmat) else dmat
            if not _lapack.dpotrf(base + dd / fraction, lower=1)[1]:
                return 1.0
        out = min(1.0, fraction * self(dmat, tol))
        self.full[key] = out >= 1.0
        return out

    def __call__(self, dmat, tol: float = 1e-6) -> float:
        n, chol = self.n, self.chol
        if n <= DENSE_MAX_N:
            if self.inv is None:
                self.inv = _lapack.dtrtri(chol, lower=1)[0]  # the factor's upper triangle is zero
            dd = dmat.toarray() if sp.issparse(dmat) else dmat
            t = self.inv @ dd @ self.inv.T
            emin = float(_lapack.dsyevr(0.5 * (t + t.T), compute_v=0, range="I", il=1, iu=1)[0][0])
        else:
            trsv = sla.get_blas_funcs("trsv", (chol,))
            lt = np.asfortranarray(chol)

            def mv(v: np.ndarray) -> np.ndarray:
                a = trsv(lt, v.reshape(-1), lower=1, trans=1)  # L^{-T} v
                return trsv(lt, dmat @ a, lower=1, trans=0)    # L^{-1} D L^{-T} v

            op = spla.LinearOperator((n, n), matvec=mv, dtype=float)
            vals, vecs = spla.eigsh(op, k=1, which="SA", tol=tol, ncv=min(n, 24), v0=self.v0,
                                    maxiter=20 * n)
            self.v0 = vecs[:, 0]
            # Lanczos approaches the extreme eigenvalue from inside the spectrum: allow for the rest
            emin = float(vals[0]) * (1.0 + 10 * tol)
        return np.inf if emin >= 0 else -1.0 / emin


def _bracket_step(base: np.ndarray, dmat, levels: int = 4) -> float:
    """A lower bound within ``2^-levels`` of ``min(1, t_max)``, ``t_max`` the largest ``t`` with
    ``base + t D >= 0`` (``base`` positive definite, dense), by Cholesky tests of the trial points."""
    dd = dmat.toarray() if sp.issparse(dmat) else dmat
    if not _lapack.dpotrf(base + dd, lower=1)[1]:
        return 1.0
    lo, hi = 0.0, 1.0
    for _ in range(levels):
        mid = 0.5 * (lo + hi)
        if _lapack.dpotrf(base + mid * dd, lower=1)[1]:
            hi = mid
        else:
            lo = mid
    return lo


def _schur_solver(schur: np.ndarray):
    """``v -> schur^{-1} v`` by Cholesky (LAPACK directly: the small solves are overhead-bound), or by
    the pseudo-inverse when round-off has made ``schur`` indefinite."""
    low, info = _lapack.dpotrf(schur, lower=1, clean=1)
    if info:
        return np.linalg.pinv(schur, hermitian=True).__matmul__

    def solve_(v: np.ndarray) -> np.ndarray:
        return _lapack.dpotrs(low, v, lower=1)[0]

    return solve_


def _inner(a: np.ndarray, b) -> float:
    """``tr(A B)`` of a dense and a (sparse or dense) symmetric matrix."""
    return float(b.multiply(a).sum()) if sp.issparse(b) else float(np.sum(a * b))


def solve(problem: StressProblem, *, progress: Progress | None = None, rel_gap: float = 1e-7,
          max_iter: int = 100, start: np.ndarray | None = None) -> StressSolution:
    """Solve the design SDP by the primal-dual interior point.

    Dual form: maximise ``lambda`` s.t. ``S = C + B(w0 + Z' y) - lambda I >= 0`` with
    ``B(w) = sum_e w_e b_e b_e^T``, where ``w0`` meets the trace normalisation and ``Z'`` spans the
    trace-free equilibrium stresses; primal: ``X >= 0``, ``tr X = 1``, ``tr(B(z'_k) X) = 0``. The Schur
    complement is assembled edge-wise as ``Z'^T (B_X o B_S) Z'`` with ``B_X = [b_e^T X b_f] = A X A^T``
    (``A`` the ``m x N`` matrix whose rows are the ``b_e``).

    Parameters
    ----------
    problem:
        The design problem (dense or sparse basis ``z``).
    progress:
        Called as ``progress(iteration, lambda, duality_gap)`` after each iteration's checks.
    rel_gap:
        Stop when the duality gap is below ``max(rel_gap |lambda|, n eps)`` (and the primal residual
        below 1e-8): the margin is then known to ``rel_gap`` relative, or to the numerical-rank
        threshold when it is smaller than that. When round-off stalls the gap first (see
        :data:`STALL_FACTOR`), the solve stops there and the gap it reached is reported.
    max_iter:
        Iteration limit; reaching it gives status ``"max_iterations"``.
    start:
        ``(d,)`` coefficients of the starting stress in the problem's basis, with ``tau @ start = n - 3``
        (default: the least-norm one).

    Returns
    -------
    StressSolution
        With the primal matrix ``x`` (``N x N``) and the final duality gap.
    """
    pb = problem
    n, z = pb.n, pb.z
    nk = n - 3
    floor = rank_threshold(n, 1.0)
    tau = pb.tau
    basis = _TraceFree(z, tau, rows=pb.dim > SMALL_N)
    p = basis.p
    # every edge-indexed array below is in the basis' edge order
    i, j = (pb.i, pb.j) if basis.perm is None else (pb.i[basis.perm], pb.j[basis.perm])
    m = len(i)
    inc = pb.rows(i, j)  # (m, N): row e is b_e
    big_n = inc.shape[1]
    eye = np.eye(big_n)
    dense = big_n <= DENSE_MAX_N
    # products with the rows: sparse, but dense where the matrix is so small that the sparse products'
    # fixed cost dominates
    inc_op = inc.toarray() if big_n <= SMALL_N else inc
    nb = basis.b if basis.y is not None else 0
    inc_top, inc_rest = inc_op[:nb], inc_op[nb:]  # the edges R^c and R of a dense basis with rows
    # every product b_e[c] b_e[c'] of a row's entries, as (edge, flat index c N + c', value)
    coo = inc.tocoo()
    order = np.argsort(coo.row, kind="stable")
    er, ec, ev = coo.row[order], coo.col[order], coo.data[order]
    first = np.searchsorted(er, np.arange(m + 1))
    pe, pc1, pc2, pv = [], [], [], []
    for a in range(2):
        for b in range(2):
            has = (first[1:] - first[:-1]) > max(a, b)
            ka, kb = first[:-1][has] + a, first[:-1][has] + b
            pe.append(er[ka])
            pc1.append(ec[ka])
            pc2.append(ec[kb])
            pv.append(ev[ka] * ev[kb])
    pe, pc1, pc2, pv = (np.concatenate(x) for x in (pe, pc1, pc2, pv))
    flat = pc1 * big_n + pc2

    def omega_dense(w: np.ndarray) -> np.ndarray:  # sum_e w_e b_e b_e^T, (N, N)
        return np.bincount(flat, weights=w[pe] * pv, minlength=big_n * big_n).reshape(big_n, big_n)

    def omega_sp(w: np.ndarray) -> sp.csr_array:
        return sp.csr_array((w[pe] * pv, (pc1, pc2)), shape=(big_n, big_n))

    def gvec(g: np.ndarray) -> np.ndarray:  # b_e^T G b_e per edge
        return np.bincount(pe, weights=pv * g.ravel()[flat], minlength=m)

    def gather(ag: np.ndarray) -> np.ndarray:  # B = [b_e^T G b_f] from A G (G symmetric), (m, m)
        return inc_op @ np.ascontiguousarray(ag.T)

    def gvec_product(aa: np.ndarray, ab: np.ndarray) -> np.ndarray:
        """``b_e^T (A B) b_e`` per edge from ``A_rows A`` and ``A_rows B`` (``B`` symmetric)."""
        return np.einsum("ek,ek->e", aa, ab)

    c0 = nk * tau / float(tau @ tau) if start is None else np.asarray(start, dtype=float)
    w0 = np.asarray(z @ c0).ravel()
    if basis.perm is not None:
        w0 = w0[basis.perm]
    c_mat = omega_dense(w0) + pb.constant
    c_mat = 0.5 * (c_mat + c_mat.T)

    def ds_of(dy: np.ndarray):  # -sum_k dy_k F_k
        w = basis.mv(dy[:p])
        if dense:
            return omega_dense(w) - dy[p] * eye
        return (omega_sp(w) - dy[p] * sp.identity(big_n, format="csr")).tocsr()

    def times(dmat, x_mat: np.ndarray) -> np.ndarray:  # dS X, dS symmetric sparse or dense
        return dmat @ x_mat

    step_x, step_s = _StepLength(big_n), _StepLength(big_n)
    b = np.zeros(p + 1)
    b[p] = 1.0
    y = np.zeros(p + 1)
    if dense:
        lam_c = float(sla.eigh(c_mat, eigvals_only=True, subset_by_index=[0, 0])[0])
    else:
        lam_c = float(spla.eigsh(c_mat, k=1, which="SA", tol=1e-3, return_eigenvectors=False,
                                 v0=np.random.default_rng(1).normal(size=big_n))[0])  # reproducible start
    y[p] = lam_c - 1.0
    x = eye / big_n
    s_mat = c_mat - y[p] * eye
    status, infeasible, it = "max_iterations", False, 0
    last_ub, last = np.inf, (x, y, s_mat)
    gaps: list[float] = []
    for it in range(1, max_iter + 1):
        ls, info = sla.lapack.dpotrf(s_mat, lower=True, clean=True)
        lx, info_x = sla.lapack.dpotrf(x, lower=True, clean=True)
        if info or info_x:
            # Lost definiteness near the end. The last iterates were strictly feasible, so the optimum
            # lies in [lambda, lambda + gap]: a positive lambda is a certified margin (status "optimal"
            # when the gap is small, "feasible" otherwise); a bound at the level of round-off means the
            # optimum is zero -- the graph is numerically not universally rigid.
            x, y, s_mat = last
            lam_last = float(y[p])
            if last_ub <= floor:
                status, infeasible = "infeasible", True
            elif lam_last > floor:
                status = "optimal" if last_ub - lam_last <= STALL_REL_GAP * lam_last else "feasible"
            else:
                status = "numerical error (lost positive definiteness)"
            break
        s_inv, _ = sla.lapack.dpotri(ls, lower=True)
        step_x.factor(lx)
        step_s.factor(ls)
        s_inv += s_inv.T  # the upper triangle was zero (clean factor)
        s_inv.flat[::big_n + 1] *= 0.5
        gap = float(np.sum(x * s_mat))
        lam = float(y[p])
        last_ub, last = lam + gap, (x, y, s_mat)
        gaps.append(gap)
        gx = gvec(x)
        ax = np.concatenate([-basis.rmv(gx), [float(np.trace(x))]])
        r_p = b - ax
        # the residual's norm in an orthonormal basis where Z' has one (the same test whatever the rows)
        feas = float(np.linalg.norm(r_p)) if basis.y is None else float(np.hypot(basis.residual_norm(gx), r_p[p]))
        if feas <= 1e-8:
            if gap <= max(floor, rel_gap * abs(lam)):
                status = "optimal"
                break
            if lam + gap <= floor:
                status, infeasible = "infeasible", True
                break
            if (lam > 0 and gap <= STALL_REL_GAP * lam and len(gaps) > STALL_ITERATIONS
                    and gap > STALL_FACTOR * gaps[-1 - STALL_ITERATIONS]):
                status = "optimal"
                break
        if progress is not None:
            progress(it, lam, gap)
        mu_c = gap / big_n
        inc_x, inc_si = inc_op @ x, inc_op @ s_inv  # (m, N): rows b_e^T X, b_e^T S^{-1}
        schur = np.empty((p + 1, p + 1))
        if basis.y is not None:
            # H = [b_e^T X b_f] o [b_e^T S^-1 b_f] on the rows R^c and the block R x R only
            xt, sit = np.ascontiguousarray(inc_x.T), np.ascontiguousarray(inc_si.T)  # (N, m)
            h_top = inc_top @ xt
            h_top *= inc_top @ sit
            h_rr = inc_rest @ np.ascontiguousarray(xt[:, nb:])
            h_rr *= inc_rest @ np.ascontiguousarray(sit[:, nb:])
            schur[:p, :p] = basis.congruence_blocks(h_top, h_rr)
            del h_top, h_rr
        elif basis.sparse:
            schur[:p, :p] = basis.congruence_hadamard(inc_op, np.ascontiguousarray(inc_x.T),
                                                      np.ascontiguousarray(inc_si.T))
        else:
            hmat = gather(inc_x)
            hmat *= gather(inc_si)
            schur[:p, :p] = basis.congruence(hmat)
            del hmat
        cross = -basis.rmv(gvec_product(inc_x, inc_si))
        schur[:p, p] = cross
        schur[p, :p] = cross
        schur[p, p] = float(np.sum(x * s_inv))
        schur_solve = _schur_solver(schur)

        # predictor (sigma = 0): dX_a = -X - X dS_a S^{-1}
        dy_a = schur_solve(b)
        ds_a = ds_of(dy_a)
        dx_a = -x - times(ds_a, x).T @ s_inv
        dx_a = 0.5 * (dx_a + dx_a.T)
        if dense:
            # the predictor's steps only set the centring (Mehrotra's sigma): a bracket by Cholesky tests
            # is accurate enough there and several times cheaper than the eigenvalue
            ap = _bracket_step(x, dx_a)
            ad = _bracket_step(s_mat, ds_a)
        else:
            ap = step_x.fraction(x, dx_a, 1.0, 1e-3)
            ad = step_s.fraction(s_mat, ds_a, 1.0, 1e-3)
        mu_aff = (gap + ap * float(np.sum(dx_a * s_mat)) + ad * _inner(x, ds_a)
                  + ap * ad * _inner(dx_a, ds_a)) / big_n
        # Mehrotra's sigma = (mu_aff / mu)^e with SDPT3's e = max(1, 3 min(steps)^2): more centring
        # after a short predictor step (SDPT3 drops to e = 1 once mu < 1e-6; here e stays)
        sigma = min(1.0, max(mu_aff, 0.0) / mu_c) ** max(1.0, 3.0 * min(ap, ad) ** 2)
        frac = STEP_FRACTION + STEP_FRACTION_GAIN * min(ap, ad)
        # corrector: phi = (sigma mu I - dX_a dS_a) S^{-1}
        r_phi = sigma * mu_c * eye - times(ds_a, dx_a).T
        a_phi = np.concatenate([-basis.rmv(gvec_product(inc_op @ r_phi, inc_si)), [float(np.sum(r_phi * s_inv))]])
        dy = schur_solve(r_p - (a_phi - ax))
        ds = ds_of(dy)
        dx = (r_phi - times(ds, x).T) @ s_inv - x
        dx = 0.5 * (dx + dx.T)
        ap = step_x.fraction(x, dx, frac)
        ad = step_s.fraction(s_mat, ds, frac)
        x = x + ap * dx
        x = 0.5 * (x + x.T)
        y = y + ad * dy
        s_mat = c_mat + omega_dense(basis.mv(y[:p]))
        s_mat = 0.5 * (s_mat + s_mat.T) - y[p] * eye
    c_full = c0 + basis.coefficients(y[:p])
    lam = float(y[p])
    gap_final = float(np.sum(x * s_mat))
    return StressSolution(np.asarray(z @ c_full).ravel(), lam, status, "ipm", it,
                          infeasible or lam <= floor, x, gap_final)
