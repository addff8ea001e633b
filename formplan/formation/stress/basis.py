r"""Bases of the equilibrium stresses ``{w : Omega(w) [r 1] = 0}`` of a framework.

Two constructions of the same space:

* :func:`dense_basis` -- orthonormal, from a column-pivoted QR of the equilibrium map
  (``O(m^2 n)`` work, dense ``m x d`` result): exact and well conditioned, the choice for small ``n``.
* :func:`local_basis` -- sparse, one or a few stresses per robot, each supported on the edges near
  that robot. Robots are visited in order of distance from the centroid; when robot ``v`` is visited,
  its ``k_v`` edges to robots visited before it add ``k_v - 2`` new self-stresses (its two equilibrium
  equations take two of the ``k_v`` edge tensions) whenever the robots before it form a rigid
  framework. Each new stress is found in a small patch -- ``v``, its earlier neighbours and their
  earlier neighbours up to a few hops -- as the null space of the patch's equilibrium map, restricted
  to stresses that load ``v``'s own new edges. New stresses load edges no earlier stress loads, so the
  columns are independent by construction (the basis is triangular in the visiting order).

The local basis has ``O(n)`` non-zeros and turns the interior point's ``O(m^2 d)`` Schur complement
into ``O(m^2)`` work (see :mod:`.ipm`). It is complete -- it spans every equilibrium stress -- exactly
when its size equals ``m - rank(E)``; :func:`local_basis` counts the framework's infinitesimal motions
to know ``rank(E)`` (:func:`motion_count`) and reports whether it is complete.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

#: Hops around a robot the local patches grow to before a robot's missing stresses are given up on.
MAX_HOPS = 4

#: A patch stress counts as new when its tensions on the robot's own new edges have at least this norm
#: (patch null vectors have unit norm): smaller ones are round-off combinations of earlier stresses.
LEAD_TOL = 1e-3


def equilibrium_map(r: np.ndarray, i: np.ndarray, j: np.ndarray, *, sparse: bool = True):
    """The ``(2n, m)`` equilibrium map ``E``: ``E w`` stacks the net force ``sum_j w_ij (r_j - r_i)`` per robot.

    Parameters
    ----------
    r:
        ``(n, 2)`` shape (any affine image gives the same null space).
    i, j:
        ``(m,)`` edge endpoints.
    sparse:
        Return a ``scipy.sparse.csc_array`` (default) or a dense array.
    """
    n, m = r.shape[0], len(i)
    dvec = r[j] - r[i]
    cols = np.arange(m)
    rows = np.concatenate([2 * i, 2 * i + 1, 2 * j, 2 * j + 1])
    vals = np.concatenate([dvec[:, 0], dvec[:, 1], -dvec[:, 0], -dvec[:, 1]])
    e = sp.csc_array((vals, (rows, np.tile(cols, 4))), shape=(2 * n, m))
    return e if sparse else e.toarray()


def dense_basis(r: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Orthonormal basis ``Z`` (``m x d``) of the equilibrium stresses, by column-pivoted QR of ``E^T``.

    The first ``rank`` columns of the QR factor span the row space of ``E``, the rest its null space;
    the rank is numerical, with the threshold ``max(2n, m) eps |R_11|`` of an SVD-based rank.
    """
    m = len(i)
    if m == 0:
        return np.zeros((0, 0))
    e_mat = equilibrium_map(r, i, j, sparse=False)
    qf, rr, _ = sla.qr(e_mat.T, mode="full", pivoting=True)
    diag = np.abs(np.diag(rr))
    tol = max(e_mat.shape) * np.finfo(float).eps * (diag[0] if diag.size else 1.0) * 10
    rank = int(np.sum(diag > tol))
    return np.ascontiguousarray(qf[:, rank:])


def motion_count(r: np.ndarray, i: np.ndarray, j: np.ndarray, *, rtol: float = 1e-10) -> int:
    """Number of infinitesimal motions of the framework, ``2n - rank(E)`` (3 for a rigid one).

    The motions are the null space of ``K = E E^T`` (``2n x 2n``, sparse): its eigenvalues near zero
    are found by shift-invert Lanczos and counted below ``rtol * lambda_max(K)``.
    """
    n = r.shape[0]
    e = equilibrium_map(r, i, j)
    k = (e @ e.T).tocsc()
    if 2 * n <= 400:
        ev = np.linalg.eigvalsh(k.toarray())
        return int(np.sum(ev <= rtol * max(ev[-1], 1e-300)))
    top = float(spla.eigsh(k, k=1, which="LA", return_eigenvectors=False, tol=1e-3)[0])
    shift = -1e-6 * top
    lu = spla.splu(k - shift * sp.identity(2 * n, format="csc"))
    op = spla.LinearOperator(k.shape, matvec=lu.solve, dtype=float)
    want = 6
    while True:
        nu = spla.eigsh(op, k=min(want, 2 * n - 2), which="LA", return_eigenvectors=False, tol=1e-10)
        ev = shift + 1.0 / nu  # eigenvalues of K nearest to the shift
        count = int(np.sum(ev <= rtol * top))
        if count < len(ev) or want >= 2 * n - 2:
            return count
        want *= 2


def _csr_rows(indptr: np.ndarray, data: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Concatenated CSR row contents for ``rows``."""
    if len(rows) == 0:
        return data[:0]
    return np.concatenate([data[indptr[u]:indptr[u + 1]] for u in rows])


def local_basis(r: np.ndarray, i: np.ndarray, j: np.ndarray,
                order: np.ndarray | None = None) -> tuple[sp.csc_array, int]:
    """A sparse basis of (a subspace of) the equilibrium stresses, built robot by robot.

    Parameters
    ----------
    r:
        ``(n, 2)`` shape, ideally whitened (the patches' null spaces are computed in these coordinates).
    i, j:
        ``(m,)`` edge endpoints.
    order:
        Visiting order (a permutation of ``range(n)``); default by distance from the centroid.

    Returns
    -------
    z:
        ``(m, d_found)`` sparse basis, columns of unit norm.
    missing:
        How many stresses the patches could not find: the sum over robots of ``k_v - 2`` minus those
        found. It is not a count of missing stresses of the framework (a robot's edges may stiffen a
        flexible predecessor instead of adding a stress); compare ``d_found`` with ``m - rank(E)``.
    """
    n, m = r.shape[0], len(i)
    if order is None:
        order = np.argsort(np.linalg.norm(r - r.mean(axis=0), axis=1), kind="stable")
    pos = np.empty(n, dtype=np.int64)
    pos[order] = np.arange(n)
    later = np.where(pos[i] > pos[j], i, j)
    # adjacency with edge ids, both directions
    src = np.concatenate([i, j])
    dst = np.concatenate([j, i])
    eid = np.concatenate([np.arange(m), np.arange(m)])
    perm = np.lexsort((dst, src))
    src, dst, eid = src[perm], dst[perm], eid[perm]
    indptr = np.searchsorted(src, np.arange(n + 1))
    back_of = [[] for _ in range(n)]
    for e_, v_ in enumerate(later.tolist()):
        back_of[v_].append(e_)
    mark = -np.ones(n, dtype=np.int64)
    in_patch = np.zeros(n, dtype=bool)  # the current patch's nodes (set membership without sorting)
    is_back = np.zeros(m, dtype=bool)  # the current robot's own new edges
    rows_out: list[np.ndarray] = []
    vals_out: list[np.ndarray] = []
    missing = 0
    for v in order.tolist():
        back = np.array(back_of[v], dtype=np.int64)
        want = len(back) - 2
        if want <= 0:
            continue
        pv = pos[v]
        nodes = np.array([v], dtype=np.int64)
        in_patch[v] = True
        is_back[back] = True
        frontier = nodes
        got, best = 0, None
        for hop in range(MAX_HOPS):
            nb = _csr_rows(indptr, dst, frontier)
            nb = np.unique(nb[pos[nb] < pv])
            fresh = nb[~in_patch[nb]]
            if len(fresh) == 0 and hop > 0:
                break  # the patch cannot grow: keep what the last one found
            nodes = np.concatenate([nodes, fresh])
            in_patch[fresh] = True
            frontier = fresh
            mark[nodes] = np.arange(len(nodes))
            # edges among the patch's nodes (both ends visited no later than v)
            cand = _csr_rows(indptr, eid, nodes)
            other = _csr_rows(indptr, dst, nodes)
            owner = np.repeat(nodes, indptr[nodes + 1] - indptr[nodes])
            keep = (mark[other] >= 0) & (owner < other)
            pe = cand[keep]
            a, b = mark[i[pe]], mark[j[pe]]
            mark[nodes] = -1
            k = len(nodes)
            if len(pe) <= 2 * k - 3:
                continue
            dvec = r[j[pe]] - r[i[pe]]
            emat = np.zeros((2 * k, len(pe)))
            cols = np.arange(len(pe))
            emat[2 * a, cols] += dvec[:, 0]
            emat[2 * a + 1, cols] += dvec[:, 1]
            emat[2 * b, cols] -= dvec[:, 0]
            emat[2 * b + 1, cols] -= dvec[:, 1]
            _, sv, vt = np.linalg.svd(emat, full_matrices=True)
            rank = int(np.sum(sv > max(emat.shape) * np.finfo(float).eps * sv[0] * 10))
            null = vt[rank:].T
            if null.shape[1] == 0:
                continue
            isnew = is_back[pe]
            _, ls, lv = np.linalg.svd(null[isnew], full_matrices=False)
            got = int(np.sum(ls > LEAD_TOL)) if ls.size else 0
            best = (pe, null @ lv[:got].T)
            if got >= want:
                break
        in_patch[nodes] = False
        is_back[back] = False
        if best is not None:
            pe, comb = best
            for c in range(min(comb.shape[1], want)):
                col = comb[:, c]
                big = np.abs(col) > 1e-15 * np.abs(col).max()
                rows_out.append(pe[big])
                vals_out.append(col[big] / np.linalg.norm(col[big]))
            got = min(comb.shape[1], want)
        missing += max(0, want - got)
    d = len(rows_out)
    if d == 0:
        return sp.csc_array((m, 0)), missing
    indptr_z = np.concatenate([[0], np.cumsum([len(x) for x in rows_out])])
    z = sp.csc_array((np.concatenate(vals_out), np.concatenate(rows_out), indptr_z), shape=(m, d))
    z.sort_indices()
    return z, missing
