r"""Adding short edges to a formation's graph until a valid stress exists, its margin reaches a floor, or
a goal holds (the followers settle within a time, say).

Candidates are local: each robot's :data:`CANDIDATE_K` nearest robots within :data:`CANDIDATE_RADIUS`
times the median edge length of the graph as given. A robot with fewer than 3 neighbours first gets
its nearest candidates. Then each round scores every candidate at once by the first-order gain of the
design SDP's optimum per unit weight on it -- no re-solve per candidate. At the optimum the
Lagrangian is stationary in every existing edge weight,

.. math::  b_e^T X b_e = E_e^T \mu + \nu \qquad (e \in E),

with ``X`` the optimal primal matrix (a weighted sum of the eigenvectors of the smallest eigenvalues:
the first-order perturbation of ``lambda_min``), ``b_e`` the edge's vector in the LMI and ``E_e`` its
column of the equilibrium map. The multipliers ``mu, nu`` follow by least squares, and a candidate's
reduced gradient ``|b_c^T X b_c - E_c^T mu - nu|`` is the rate at which a small weight on it raises the
optimum. The best few candidates (at most one per robot) are added and the design is solved again;
the followers objective starts from the previous round's scaling of ``Omega_ff``. With a goal (a
settling time, say), every candidate at once is tried first, so that an unreachable goal is reported
after one solve; when it is reached, the added set is halved while the goal holds, keeping the
candidates the stress weighs most (at most :data:`PRUNE_PROBES` solves). Where every candidate at once
is too large to try, the rounds add twice the edges of the round before.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree

from formplan.errors import FormationError
from formplan.formation.formation import Formation
from formplan.formation.stress.basis import equilibrium_map
from formplan.formation.stress.blas import blas_threads
from formplan.formation.stress.errors import StressInfeasibleError, StressSolverError
from formplan.formation.stress.problem import StressProblem, StressSolution, check_graph
from formplan.formation.stress.solve import FOLLOWER_REWEIGHTS, StressDesign, design_problem, follower_scale, warm_start

#: Each robot's candidate partners: its this many nearest robots ...
CANDIDATE_K = 16
#: ... no farther than this many times the median edge length of the graph as given.
CANDIDATE_RADIUS = 2.0
#: A goal that has not improved by 1 % over this many rounds stops the repair.
PATIENCE = 3
#: With a goal (``measure``) each round adds this many times the edges of the round before: a goal such
#: as a settling time can need a sizeable fraction of the candidates, which equal batches would add
#: only over many solves.
GOAL_GROWTH = 2
#: The all-candidates trial runs only up to this many edges (its Schur complement is edges x edges).
SATURATE_MAX_EDGES = 5000
#: When every candidate at once reaches the goal, the repair halves the added set this many times at most
#: (keeping the edges the stress weighs most) while the goal still holds.
PRUNE_PROBES = 3

#: ``progress(round, edges_added, what)``, called once per round.
RepairProgress = Callable[[int, int, str], None]


@dataclass(frozen=True)
class EdgeRepair:
    """What :func:`repair` added and where it ended.

    Parameters
    ----------
    edges:
        The added edges ``(i, j)``, ``i < j``, in the order they were chosen.
    design:
        The verified design of the repaired graph (the best one seen when the goal was not reached),
        or ``None`` when no valid stress was found.
    reached:
        The goal (a valid stress, the margin floor, ``measure <= target``) holds for ``design``.
    reason:
        Why the repair stopped short (``None`` when it reached the goal).
    median_edge, longest_edge:
        Median length of the graph's edges as given and longest added edge [m] (0 when none).
    best:
        The best value of ``measure`` seen (``nan`` without a measure).
    rounds, solves:
        Scoring rounds and design solves spent.
    """

    edges: list[tuple[int, int]]
    design: StressDesign | None
    reached: bool
    reason: str | None
    median_edge: float
    longest_edge: float
    best: float
    rounds: int
    solves: int

    @property
    def longest_ratio(self) -> float:
        """The longest added edge over the median edge of the graph as given."""
        return self.longest_edge / self.median_edge if self.median_edge > 0 else float("nan")


def median_edge_length(formation: Formation) -> float:
    """Median length of the ``formation``'s edges [m] (0 without edges)."""
    e = formation.edges
    if len(e) == 0:
        return 0.0
    return float(np.median(np.linalg.norm(formation.r[e[:, 0]] - formation.r[e[:, 1]], axis=1)))


def candidate_edges(formation: Formation, *, k: int = CANDIDATE_K, radius: float = CANDIDATE_RADIUS,
                    reference: float | None = None) -> np.ndarray:
    """``(c, 2)`` local non-edges ``i < j`` of ``formation``: each robot with its ``k`` nearest robots
    within ``radius`` times ``reference`` (default: the median edge length), sorted by length."""
    n = formation.n
    ref = median_edge_length(formation) if reference is None else reference
    if ref <= 0:  # no edges yet: the median nearest-neighbour spacing instead
        d, _ = cKDTree(formation.r).query(formation.r, k=2)
        ref = float(np.median(d[:, 1]))
    kk = min(k + 1, n)
    dist, idx = cKDTree(formation.r).query(formation.r, k=kk, distance_upper_bound=radius * ref * (1 + 1e-12))
    rows = np.repeat(np.arange(n), kk)
    cols = idx.ravel()
    keep = (cols < n) & (cols != rows)
    pairs = np.sort(np.column_stack([rows[keep], cols[keep]]), axis=1)
    pairs = np.unique(pairs, axis=0)
    if len(pairs):
        have = formation.adjacency()
        pairs = pairs[~have[pairs[:, 0], pairs[:, 1]]]
    length = np.linalg.norm(formation.r[pairs[:, 0]] - formation.r[pairs[:, 1]], axis=1) if len(pairs) else np.zeros(0)
    return pairs[np.argsort(length, kind="stable")].astype(np.int64).reshape(-1, 2)


def edge_scores(pb: StressProblem, sol: StressSolution, cand: np.ndarray) -> np.ndarray:
    """``(c,)`` first-order gain of the optimum per unit weight on each candidate edge (module docstring)."""
    x = sol.x

    def gvec(i: np.ndarray, j: np.ndarray) -> np.ndarray:
        b = pb.rows(i, j)
        return np.asarray((b @ x) * b.toarray()).sum(axis=1) if b.shape[0] else np.zeros(0)

    n = pb.n
    e = equilibrium_map(pb.r, pb.i, pb.j)                  # (2n, m)
    lhs = sp.hstack([e.T, sp.csc_array(np.ones((len(pb.i), 1)))]).tocsr()
    mult = spla.lsqr(lhs, gvec(pb.i, pb.j), atol=1e-14, btol=1e-14, iter_lim=20 * n)[0]
    ci, cj = cand[:, 0], cand[:, 1]
    ec = equilibrium_map(pb.r, ci, cj)
    return np.abs(gvec(ci, cj) - (ec.T @ mult[:-1]) - mult[-1])


def _spread(cand: np.ndarray, order: np.ndarray, count: int, n: int) -> list[int]:
    """Up to ``count`` candidates in ``order``, each robot in at most ``ceil(2 count / n)`` of them."""
    cap = max(1, -(-2 * count // n))
    used = np.zeros(n, dtype=np.int64)
    out: list[int] = []
    for c in order:
        a, b = int(cand[c, 0]), int(cand[c, 1])
        if used[a] >= cap or used[b] >= cap:
            continue
        out.append(int(c))
        used[a] += 1
        used[b] += 1
        if len(out) >= count:
            break
    return out


def repair(formation: Formation, *, min_margin: float = 0.0, objective: str = "margin",
           measure: Callable[[StressDesign], float] | None = None, target: float = float("inf"),
           max_edges: int | None = None, k: int = CANDIDATE_K, radius: float = CANDIDATE_RADIUS,
           batch: int | None = None, method: str = "ipm", progress: RepairProgress | None = None,
           threads: int | None = 1, initial: StressDesign | None = None) -> EdgeRepair:
    """Add local edges until a valid stress exists with margin ``>= min_margin`` and ``measure <= target``.

    Parameters
    ----------
    formation:
        The formation to repair.
    min_margin:
        Normalised margin the design must reach (default: just feasible).
    objective:
        Design objective of every solve (:data:`~.problem.OBJECTIVES`).
    measure, target:
        An optional goal on the design, e.g. the distributed followers' settling time [s]: the repair
        goes on until ``measure(design) <= target``.
    max_edges:
        Give up after this many added edges (default: no limit but the candidates).
    k, radius:
        Candidate partners per robot and their reach relative to the median edge (see
        :func:`candidate_edges`).
    batch:
        Edges added in the first round (default ``max(1, n // 20)``); with a goal each round adds
        :data:`GOAL_GROWTH` times the one before. A robot takes part in at most ``ceil(2 size / n)`` of
        a round's edges, so that they spread over the formation.
    method:
        Back-end of the solves.
    progress:
        Called as ``progress(round, edges_added, what)`` once per round.
    threads:
        BLAS threads during the solves (see :func:`blas_threads`).
    initial:
        The design of ``formation`` as given with this objective, when the caller has it already (it is
        not solved again).

    Returns
    -------
    EdgeRepair
        Also when the goal was not reached (``reached`` False, ``reason`` says why).
    """
    n = formation.n
    max_edges = np.iinfo(np.int64).max if max_edges is None else int(max_edges)
    batch = max(1, n // 20) if batch is None else max(1, int(batch))
    median = median_edge_length(formation)
    solves = 0

    def extended(extra: list[tuple[int, int]]) -> Formation:
        e = np.array(extra, dtype=np.int64).reshape(-1, 2)
        return Formation(formation.r, np.vstack([formation.edges, e]), formation.leaders, formation.robot_radius)

    def solve(fm: Formation, warm: StressDesign | None = None, reweights: int = 2
              ) -> tuple[StressDesign | None, StressProblem | None, StressSolution | None]:
        nonlocal solves
        try:
            check_graph(fm)
        except FormationError:
            return None, None, None
        scale = follower_scale(warm) if objective == "followers" and warm is not None else None
        pb = StressProblem.from_formation(fm, objective=objective, scale=scale)
        start = None
        k_old = 0 if warm is None else len(warm.edges)
        if warm is not None and k_old <= len(fm.edges) and np.array_equal(fm.edges[:k_old], warm.edges):
            # the earlier stress, zero on the new edges, is a stress of this graph too
            start = warm_start(pb, np.r_[warm.weights, np.zeros(len(fm.edges) - k_old)])
        solves += 1
        try:
            # with a goal, the followers objective's reweighting stops once the design meets it
            d = design_problem(fm, pb, method=method, reweights=FOLLOWER_REWEIGHTS if scale is None else reweights,
                               start=start, enough=reached if measure is not None else None)
            return d, d.certificate[1], d.certificate[0]
        except StressInfeasibleError as exc:
            cert = exc.certificate
            return None, pb, (cert[0] if cert is not None and cert[0].x is not None else None)
        except StressSolverError:
            return None, pb, None

    def key(d: StressDesign) -> float:  # lower is better
        return float(measure(d)) if measure is not None else -d.margin

    def reached(d: StressDesign | None) -> bool:
        return d is not None and d.margin >= min_margin and (measure is None or key(d) <= target)

    def shown(v: float) -> str:
        return f"{v:.4g}" if measure is not None else f"margin {-v:.4g}"

    added: list[tuple[int, int]] = []
    with blas_threads(threads):
        # a robot with fewer than 3 neighbours can never be determined: its nearest candidates first
        deg = np.bincount(formation.edges.ravel(), minlength=n)
        for v in np.flatnonzero(deg < 3):
            while deg[v] < 3:
                cand = candidate_edges(extended(added), k=n, radius=np.inf, reference=median)
                mine = cand[(cand[:, 0] == v) | (cand[:, 1] == v)]
                if len(mine) == 0:
                    break
                a, b = (int(t) for t in mine[0])
                added.append((a, b))
                deg[a] += 1
                deg[b] += 1
        if initial is not None and not added and initial.certificate is not None:
            design, (sol, pb) = initial, initial.certificate
        else:
            design, pb, sol = solve(extended(added))
        best_edges, best_design = list(added), design
        best = key(design) if design is not None else float("inf")
        stale, rounds, reason = 0, 0, None
        cand = candidate_edges(extended(added), k=k, radius=radius, reference=median)
        saturated: tuple[StressDesign, list[tuple[int, int]]] | None = None
        room = len(formation.edges) + len(added) + len(cand) <= SATURATE_MAX_EDGES
        if measure is not None and not reached(design) and room:
            # what every local candidate at once achieves bounds what any subset can (the margin objective
            # grows with the feasible set; the followers objective nearly so): stop early when it falls short
            every = added + [tuple(map(int, c)) for c in cand]
            full, _, _ = solve(extended(every), design, FOLLOWER_REWEIGHTS)
            allowed = len(every) <= max_edges
            if full is not None and key(full) < best and allowed:
                best, best_design, best_edges = key(full), full, every
            if reached(full) and allowed:
                saturated = (full, every)
                # fewer edges: keep the candidates the saturated stress leans on most, halving while it holds
                lean = np.abs(full.weights[len(formation.edges) + len(added):])
                keep = [every[len(added) + c] for c in np.argsort(-lean, kind="stable")]
                for _ in range(PRUNE_PROBES):
                    keep = keep[: len(keep) // 2]
                    if not keep:
                        break
                    trial, _, _ = solve(extended(added + keep), full)
                    if not reached(trial):
                        break
                    saturated = (trial, added + keep)
                    best, best_design, best_edges = key(trial), trial, added + keep
                reason = "done"  # the goal is reached; no rounds needed
            elif reached(full):
                pass  # reachable, but only with more edges than allowed: the rounds will say so
            else:
                what = "no valid stress" if full is None else f"the best is {shown(key(full))}"
                reason = (f"no local edge set reaches it: with all {len(cand)} candidates (each robot's {k} nearest "
                          f"within {radius:g} x the median edge, {median:.3g} m) {what}")
        while reason is None and not reached(design):
            if len(added) >= max_edges:
                reason = f"{len(added)} edges added, the limit"
                break
            cand = candidate_edges(extended(added), k=k, radius=radius, reference=median)
            if len(cand) == 0:
                reason = (f"no local candidate left (each robot's {k} nearest robots within {radius:g} x the "
                          f"median edge, {median:.3g} m, are all neighbours already)")
                break
            rounds += 1
            if sol is not None:
                order = np.argsort(-edge_scores(pb, sol, cand), kind="stable")
            else:
                order = np.arange(len(cand))  # no certificate yet: shortest first
            size = batch * (GOAL_GROWTH ** (rounds - 1) if measure is not None else 1)
            pick = _spread(cand, order, min(size, max_edges - len(added)), n)
            added.extend((int(cand[c, 0]), int(cand[c, 1])) for c in pick)
            design, pb, sol = solve(extended(added), design)
            if design is not None:
                now = key(design)
                stale = 0 if now < best - 0.01 * abs(best) else stale + 1
                if now < best or reached(design):
                    best_design, best, best_edges = design, min(now, best), list(added)
            if progress is not None:
                what = ("no valid stress yet" if design is None else
                        f"margin {design.margin:.3g}" + (f", goal {key(design):.4g}" if measure is not None else ""))
                progress(rounds, len(added), what)
            if design is not None and stale >= PATIENCE and (measure is not None or min_margin > 0):
                reason = (f"the best-scoring local edges stopped helping ({PATIENCE} rounds without a 1 % gain; "
                          f"best {shown(best)} with {len(best_edges)} edges added)")
                break
    if reason is None:
        best_design, best_edges = design, list(added)
    elif saturated is not None:  # every candidate at once (or the halves kept) reaches the goal
        (best_design, best_edges), reason = saturated, None
    longest = max((float(np.linalg.norm(formation.r[a] - formation.r[b])) for a, b in best_edges), default=0.0)
    value = key(best_design) if measure is not None and best_design is not None else float("nan")
    return EdgeRepair(best_edges, best_design, reason is None, reason, median, longest, value, rounds, solves)


def suggest_edges(formation: Formation, *, max_edges: int | None = None, min_margin: float = 0.0,
                  k: int = CANDIDATE_K, radius: float = CANDIDATE_RADIUS,
                  progress: RepairProgress | None = None) -> list[tuple[int, int]]:
    """Propose short local edges that make the formation admit a valid stress (with margin ``>= min_margin``).

    See :func:`repair` (this is its edge list, for the margin objective).

    Parameters
    ----------
    formation:
        The formation to repair.
    max_edges:
        At most this many added edges (``None``: no limit).
    min_margin:
        The normalised margin the repaired design must reach.
    k, radius:
        Candidate edges: each robot's ``k`` nearest robots within ``radius`` times the median edge.
    progress:
        Called after each round with the repair's progress (the CLI draws a tqdm bar from it).

    Raises
    ------
    StressInfeasibleError
        When no repair within ``max_edges`` local edges was found.
    """
    rep = repair(formation, min_margin=min_margin, max_edges=max_edges, k=k, radius=radius, progress=progress)
    if not rep.reached:
        margin = rep.design.margin if rep.design is not None else float("nan")
        raise StressInfeasibleError([f"no repair found: {rep.reason}"], margin, None)
    return rep.edges
