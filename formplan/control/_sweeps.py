"""The followers' loss-free message rounds compiled (numba): :meth:`FollowerLaw.sweeps` with dense weights.

Each round is eq. (5) for every follower from its neighbours' current states, a few multiply-adds per
link; in numpy each round was several calls on arrays of a handful of rows (~40 us a round, four rounds a
step). The sums run over the senders in index order, as :func:`numpy.einsum` sums them, and the formula is
:meth:`FollowerLaw.sweeps`' term for term, so the compiled and numpy rounds agree to rounding (tested).

Imported (and compiled, or loaded from numba's cache) at the first loss-free exchange.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _row_sum(w, a, x):
    """``sum_j w[a, j] x[j]`` for ``(n, 2)`` ``x``, in index order."""
    sx = 0.0
    sy = 0.0
    for j in range(w.shape[1]):
        sx += w[a, j] * x[j, 0]
        sy += w[a, j] * x[j, 1]
    return sx, sy


@njit(cache=True, nogil=True)
def sweeps(w, gamma, followers, gain, relaxation, p, v, rounds):
    """``rounds`` relaxed Jacobi sweeps of eq. (5) with ``p`` frozen; the followers' rows of ``v`` are
    overwritten with each round's result (see :meth:`formplan.control.FollowerLaw.sweeps`)."""
    nf = w.shape[0]
    p_term = np.empty((nf, 2))
    for a in range(nf):
        sx, sy = _row_sum(w, a, p)
        i = followers[a]
        p_term[a, 0] = gain * (sx - gamma[a] * p[i, 0])
        p_term[a, 1] = gain * (sy - gamma[a] * p[i, 1])
    new = np.empty((nf, 2))
    for _ in range(rounds):
        for a in range(nf):
            sx, sy = _row_sum(w, a, v)
            new[a, 0] = (p_term[a, 0] + sx) / gamma[a]
            new[a, 1] = (p_term[a, 1] + sy) / gamma[a]
        for a in range(nf):
            i = followers[a]
            if relaxation == 1.0:
                v[i, 0], v[i, 1] = new[a, 0], new[a, 1]
            else:
                v[i, 0] = (1.0 - relaxation) * v[i, 0] + relaxation * new[a, 0]
                v[i, 1] = (1.0 - relaxation) * v[i, 1] + relaxation * new[a, 1]
