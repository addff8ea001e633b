"""APF-RRT*'s search tree: the node store the planner grows, and the plain-array snapshot it hands out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Tree:
    """A snapshot of a planner's search tree (or of a stock planner's graph, see
    :func:`ompl_planners.planner_tree`).

    Parameters
    ----------
    states:
        ``(N, d)`` node coordinates (flat, see :class:`~ompl_planners.spaces.SpaceMetric`).
    parents:
        ``(N,)`` parent index of each node, ``-1`` for a root (start state).
    costs:
        ``(N,)`` cost-to-come of each node [objective units; metre-equivalents for path length];
        NaN where the planner does not report it.
    clearances:
        ``(N,)`` clearance ``d(x)`` [m] of each node from ``obstacle_info``: exact wherever it is
        within the influence range ``R`` and was queried; above ``R`` it may be exact or NaN (with
        ``clearance_within`` the planner only learns that it exceeds ``R``); NaN where the planner
        did not need it. ``None`` without ``obstacle_info``.
    goal_nodes:
        Indices of nodes that satisfy the goal.
    motions:
        Number of motions (directed edges) of the planner's graph, which for a roadmap is more than
        the tree's edges (OMPL's ``PlannerData`` stores each roadmap edge both ways); ``None``: the
        tree's own edges, one per node with a parent.
    """

    states: np.ndarray
    parents: np.ndarray
    costs: np.ndarray
    clearances: np.ndarray | None
    goal_nodes: np.ndarray
    motions: int | None = None

    def edges(self) -> np.ndarray:
        """``(N - roots, 2, d)`` parent/child coordinate pairs, e.g. for drawing."""
        child = np.flatnonzero(self.parents >= 0)
        return np.stack([self.states[self.parents[child]], self.states[child]], axis=1)

    @property
    def num_motions(self) -> int:
        """Motions of the graph: :attr:`motions` when given, else the tree's edges."""
        return int(self.motions) if self.motions is not None else int(np.sum(self.parents >= 0))


class NodeStore:
    """The tree APF-RRT* grows: node states in one preallocated array, per-node scalars in lists.

    Distances from a point to every node are one numpy call over :attr:`states`; the loop reads
    and writes the other per-node values one at a time, which a Python list does faster than a numpy
    scalar access. The compiled loop copies the tree into arrays and back once per ``solve``.

    Parameters
    ----------
    dim:
        Dimension ``d`` of the flat state vectors.
    capacity:
        Initial number of rows; doubled whenever the tree fills it.

    Attributes
    ----------
    n:
        Number of nodes.
    states:
        ``(capacity, d)`` node coordinates, rows ``[:n]`` in use. Replaced by a larger array when
        the tree grows: read it through the store, do not keep it across :meth:`add`.
    parent:
        Parent index of each node, ``-1`` for a root.
    cost:
        Cost-to-come of each node.
    clearance:
        Exact clearance ``d(x)`` [m] where it was queried, NaN where not.
    clearance_lb:
        A lower bound on ``d(x)`` [m]: Lipschitz from the neighbours, or a query's answer.
    away:
        ``(ux, uy)`` unit direction pushing away from the nearest obstacle, where :attr:`clearance`
        is known.
    children:
        Child indices of each node.
    goal_nodes:
        Indices of the nodes that satisfy the goal.
    """

    def __init__(self, dim: int, capacity: int = 1024) -> None:
        self.n = 0
        self.states = np.empty((capacity, dim))
        self.parent: list[int] = []
        self.cost: list[float] = []
        self.clearance: list[float] = []
        self.clearance_lb: list[float] = []
        self.away: list[tuple[float, float]] = []
        self.children: list[list[int]] = []
        self.goal_nodes: set[int] = set()

    @property
    def dim(self) -> int:
        """Dimension of the state vectors."""
        return int(self.states.shape[1])

    def _grow(self) -> None:
        cap = 2 * self.states.shape[0]
        self.states = np.resize(self.states, (cap, self.states.shape[1]))

    def add(self, x: np.ndarray, parent: int, cost: float, lower_bound: float = -math.inf) -> int:
        """Append node ``x`` under ``parent`` (``-1``: a root) with cost-to-come ``cost`` and a lower
        bound on its clearance; returns its index."""
        if self.n == self.states.shape[0]:
            self._grow()
        i = self.n
        self.states[i] = x
        self.parent.append(int(parent))
        self.cost.append(float(cost))
        self.clearance.append(math.nan)
        self.clearance_lb.append(float(lower_bound))
        self.away.append((1.0, 0.0))
        self.children.append([])
        if parent >= 0:
            self.children[parent].append(i)
        self.n += 1
        return i

    def reparent(self, j: int, parent: int, cost: float) -> None:
        """RRT*'s rewire of node ``j``: make ``parent`` its parent at cost-to-come ``cost``, and shift
        the cost of ``j``'s whole subtree by the change."""
        old = self.parent[j]
        if old >= 0:
            self.children[old].remove(j)
        self.children[parent].append(j)
        self.parent[j] = parent
        costs = self.cost
        delta = cost - costs[j]
        for q in self.subtree(j):
            costs[q] += delta

    def trace(self, i: int) -> np.ndarray:
        """Node indices from the root down to node ``i``."""
        out = []
        while i >= 0:
            out.append(i)
            i = self.parent[i]
        return np.array(out[::-1], dtype=np.int64)

    def subtree(self, i: int) -> list[int]:
        """Node ``i`` and all its descendants."""
        out, stack = [], [i]
        while stack:
            j = stack.pop()
            out.append(j)
            stack.extend(self.children[j])
        return out

    def best_goal_path(self) -> np.ndarray:
        """Node indices root -> cheapest goal node (empty without a goal node)."""
        if not self.goal_nodes:
            return np.zeros(0, dtype=np.int64)
        return self.trace(min(self.goal_nodes, key=self.cost.__getitem__))

    def snapshot(self, clearances: bool) -> Tree:
        """A copy of the tree as a :class:`Tree` (with the clearances when ``clearances``)."""
        n = self.n
        return Tree(states=self.states[:n].copy(), parents=np.array(self.parent, dtype=np.int64),
                    costs=np.array(self.cost, dtype=float),
                    clearances=np.array(self.clearance, dtype=float) if clearances else None,
                    goal_nodes=np.array(sorted(self.goal_nodes), dtype=np.int64))


def unit_ball_volume(d: int) -> float:
    """Lebesgue measure of the unit ball in ``R^d``, ``pi^(d/2) / Gamma(d/2 + 1)``."""
    return math.pi ** (d / 2.0) / math.gamma(d / 2.0 + 1.0)
