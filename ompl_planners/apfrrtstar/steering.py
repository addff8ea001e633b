"""APF-RRT*'s steering: the new point ``x_near + F`` of eqs. (6)-(8), and the field's clearance queries.

:class:`PotentialField` answers the obstacle side of eq. (8): a node's clearance ``d(x)`` and the
unit vector pushing away from its nearest obstacle, asked of the obstacle information once per node
and cached in the :class:`~ompl_planners.apfrrtstar.tree.NodeStore`.

:func:`make_steering` returns the steering rule the planner calls once per iteration,
``steer(x_near, i_near, x_rand, goal_sample) -> (x_new, repelled, step)``. There are two
implementations of the same equations: one on numpy vectors for any space, and one with floats for
the plane ``R^2``, where a 2-vector's numpy operations cost more than the arithmetic they do. Both
are closures over their constants and over the tree's per-node lists, so a call reads no attribute;
build a new one whenever the tree or the settings change (the planner does so in every ``solve``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from ompl import base as ob

from ompl_planners.apfrrtstar.planar import plane_step
from ompl_planners.apfrrtstar.settings import APFRRTstarSettings, ObstacleInfo
from ompl_planners.apfrrtstar.tree import NodeStore
from ompl_planners.spaces import SpaceMetric

#: ``steer(x_near, i_near, x_rand, goal_sample) -> (x_new, repelled, step)``: the new point, whether
#: the repulsion acted, and the step's length ``dist(x_near, x_new)`` in the space's metric.
Steer = Callable[[np.ndarray, int, np.ndarray, bool], tuple[np.ndarray, bool, float]]


class PotentialField:
    """Clearance and push-away direction of the tree's nodes, for the repulsion of eq. (8).

    Parameters
    ----------
    obstacle_info:
        ``clearance_and_direction(v)`` (:class:`~ompl_planners.apfrrtstar.settings.ObstacleInfo`);
        ``clearance(v)`` and ``clearance_within(v, cutoff)`` are used when it has them.
    nodes:
        The tree; each answer is cached in its ``clearance``, ``clearance_lb`` and ``away`` lists.
    influence_range:
        ``R`` of eq. (8) [m]: beyond it only the fact that ``d(x) > R`` matters.
    cutoff_query:
        Use ``clearance_within`` when the obstacle information has it: one query that ignores what
        lies beyond ``R``, which answers the same question as the full query.
    """

    def __init__(self, obstacle_info: ObstacleInfo, nodes: NodeStore, influence_range: float,
                 cutoff_query: bool = True) -> None:
        self.nodes = nodes
        self.influence_range = influence_range
        self._within = getattr(obstacle_info, "clearance_within", None) if cutoff_query else None
        self._distance = getattr(obstacle_info, "clearance", None)
        self._full = obstacle_info.clearance_and_direction

    def clearance(self, i: int) -> float:
        """Clearance of node ``i``: exact (cached with its direction) when within the influence range
        ``R``, else a number above ``R`` (a lower bound when the obstacle information answers
        ``clearance_within``; kept in ``clearance_lb`` so the node is never asked again)."""
        nodes = self.nodes
        d = nodes.clearance[i]
        if d != d:  # NaN: not asked yet (a comparison, cheaper than math.isnan's call)
            R = self.influence_range
            if self._within is not None:  # one query that skips what lies beyond R
                d, u = self._within(nodes.states[i], R)
                d = float(d)
                nodes.clearance_lb[i] = d
                if u is not None:
                    nodes.clearance[i] = d
                    nodes.away[i] = (float(u[0]), float(u[1]))
                return d
            if self._distance is not None:  # the distance alone is cheaper; the direction only matters within R
                d = float(self._distance(nodes.states[i]))
                nodes.clearance_lb[i] = d
                if d > R:
                    nodes.clearance[i] = d
                    return d
            d, u = self._full(nodes.states[i])
            d = float(d)
            nodes.clearance[i] = d
            nodes.clearance_lb[i] = d
            nodes.away[i] = (float(u[0]), float(u[1]))
        return d


class CheckerClearance:
    """Obstacle information from an OMPL validity checker's ``clearance(state)``, for plain OMPL code.

    ``clearance(state)`` is the standard OMPL way for a ``StateValidityChecker`` to report the
    distance to the nearest obstacle (OMPL's ``demos/OptimalPlanning.py`` defines one). The field's
    distance ``d(x)`` is that clearance; its push-away direction is the clearance's gradient in the
    position plane (the first two coordinates), by central finite differences: ``u = grad d / |grad d|``
    with ``d_i'(x) ~ (d(x + h e_i) - d(x - h e_i)) / 2h``. The gradient of a distance field points away
    from the nearest obstacle, which is the direction eq. (8) pushes in. Where the gradient vanishes
    (a ridge between two obstacles) the direction is ``+x``. A checker that also has
    ``clearance_and_direction(v)`` for ``(d,)`` state vectors (:class:`ompl_planners.ValidityChecker`
    has it when the checker it wraps has it) is asked for the exact direction instead.

    Parameters
    ----------
    checker:
        The ``ob.StateValidityChecker`` (a Python subclass overriding ``clearance``).
    si:
        Its space information (states are converted with ``metric``).
    metric:
        The space's numpy metric.
    step:
        Finite-difference step ``h`` [m]; default ``1e-6`` of the space's maximum extent.
    """

    def __init__(self, checker: ob.StateValidityChecker, si: ob.SpaceInformation, metric: SpaceMetric,
                 step: float | None = None) -> None:
        self.checker = checker
        self.metric = metric
        self.step = float(step) if step is not None else 1e-6 * float(si.getMaximumExtent())
        self._state = si.allocState()
        exact = getattr(checker, "clearance_and_direction", None)
        self._exact = exact if callable(exact) else None

    @staticmethod
    def available(checker: Any) -> bool:
        """Whether ``checker`` is a Python validity checker that overrides ``clearance(state)`` (and does
        not say otherwise with a false ``has_clearance``, as an adapter over a checker without one does)."""
        fn = getattr(type(checker), "clearance", None)
        return checker is not None and fn is not None and fn is not ob.StateValidityChecker.clearance and \
            bool(getattr(checker, "has_clearance", True))

    def clearance(self, v: np.ndarray) -> float:
        """The checker's clearance [m] of the state vector ``v``."""
        return float(self.checker.clearance(self.metric.to_state(np.asarray(v, float), self._state)))

    def clearance_and_direction(self, v: np.ndarray) -> tuple[float, np.ndarray]:
        """``d(v)`` and the ``(2,)`` unit vector pushing away from the nearest obstacle (see the class)."""
        if self._exact is not None:
            return self._exact(np.asarray(v, float))
        v = np.asarray(v, float)
        d = self.clearance(v)
        h = self.step
        grad = np.zeros(2)
        for i in range(min(2, len(v))):
            e = np.zeros(len(v))
            e[i] = h
            grad[i] = (self.clearance(v + e) - self.clearance(v - e)) / (2.0 * h)
        n = float(np.hypot(grad[0], grad[1]))
        return d, (grad / n if n > 0.0 else np.array([1.0, 0.0]))


def make_steering(settings: APFRRTstarSettings, metric: SpaceMetric, field: PotentialField | None,
                  plane: bool = False) -> Steer:
    """The steering rule of eqs. (6)-(8) (see :class:`~ompl_planners.APFRRTstar`).

    Parameters
    ----------
    settings:
        The planner's settings (step ``rho = range``, gains, influence range, field variants).
    metric:
        The space's metric (differences, norm, wrapping and clipping to the bounds).
    field:
        The obstacle side of eq. (8), or ``None`` for no repulsion (no obstacle information, or
        ``k_rep = 0``).
    plane:
        Steer with floats; only for the plane ``R^2`` with unit weight (``metric.euclidean`` and
        ``metric.dim == 2``), where it gives the same points as the generic rule.
    """
    return _plane_steering(settings, metric, field) if plane else _steering(settings, metric, field)


def _steering(s: APFRRTstarSettings, m: SpaceMetric, field: PotentialField | None) -> Steer:
    """The new point ``x_near + F`` on numpy vectors, at most one step ``rho`` from ``x_near``."""
    rho, k_att, k_rep, R, d_min = s.range, s.k_att, s.k_rep, s.influence_range, s.min_distance
    sideways = s.repulsion == "sideways"
    cap = None if s.max_repulsion is None else s.max_repulsion * s.range * s.k_att
    difference, norm, wrap, clip, distance = m.difference, m.norm, m.wrap, m.clip, m.distance
    if field is not None:
        clearance, clr_lb, away = field.clearance, field.nodes.clearance_lb, field.nodes.away

    def steer(x_near: np.ndarray, i_near: int, x_rand: np.ndarray, goal_sample: bool):
        diff = difference(x_near, x_rand)
        dist = float(norm(diff))
        if dist == 0.0:
            return x_near.copy(), False, 0.0
        if goal_sample and dist <= rho:
            x = wrap(x_rand)
            return x, False, float(distance(x_near, x))
        step = min(rho, dist)
        force = (k_att * step / dist) * diff  # eq. (7)
        repelled = False
        if field is not None and clr_lb[i_near] <= R:
            d = clearance(i_near)
            if d <= R:
                d = max(d, d_min)
                mag = rho * k_rep * (1.0 / d - 1.0 / R) / d ** 3  # eq. (8), pushing away
                rep = mag * np.array(away[i_near])
                if sideways:
                    att = force[:2]
                    back = float(rep @ att)
                    if back < 0.0 and float(att @ att) > 0.0:
                        rep = rep - (back / float(att @ att)) * att  # drop the part that pushes back
                if cap is not None:
                    nrep = float(np.sqrt(rep @ rep))
                    if nrep > cap:
                        rep = rep * (cap / nrep)  # saturated field
                force[:2] += rep
                repelled = True
        fnorm = float(norm(force))
        if fnorm > rho:
            force *= rho / fnorm
        x = clip(x_near + force)
        return x, repelled, float(distance(x_near, x))

    return steer


def _plane_steering(s: APFRRTstarSettings, m: SpaceMetric, field: PotentialField | None) -> Steer:
    """:func:`_steering` on the plane ``R^2`` (unit weight), with floats instead of 2-vectors: the
    same eqs. (6)-(8) step by step."""
    rho, k_att, rho_k_rep = s.range, s.k_att, s.range * s.k_rep
    R, inv_R, d_min = s.influence_range, 1.0 / s.influence_range, s.min_distance
    sideways = s.repulsion == "sideways"
    cap = None if s.max_repulsion is None else s.max_repulsion * s.range * s.k_att
    lo0, hi0, lo1, hi1 = float(m.low[0]), float(m.high[0]), float(m.low[1]), float(m.high[1])
    if field is not None:
        clearance, nodes = field.clearance, field.nodes
        clr, clr_lb, away = nodes.clearance, nodes.clearance_lb, nodes.away

    def steer(x_near: np.ndarray, i_near: int, x_rand: np.ndarray, goal_sample: bool):
        a0, a1 = x_near.tolist()
        dx, dy = float(x_rand[0]) - a0, float(x_rand[1]) - a1
        dist = abs(complex(dx, dy))  # libm's hypot, as the compiled loop's
        if dist == 0.0:
            return x_near.copy(), False, 0.0
        if goal_sample and dist <= rho:
            return np.array(x_rand, dtype=float), False, dist
        f = k_att * (rho if rho < dist else dist) / dist  # eq. (7)
        fx, fy = f * dx, f * dy
        repelled = False
        if field is not None and clr_lb[i_near] <= R:
            d = clr[i_near]
            if d != d:  # not asked yet
                d = clearance(i_near)
            if d <= R:
                if d < d_min:
                    d = d_min
                mag = rho_k_rep * (1.0 / d - inv_R) / d ** 3  # eq. (8), pushing away
                ux, uy = away[i_near]
                rx, ry = mag * ux, mag * uy
                if sideways:
                    back = rx * fx + ry * fy
                    aa = fx * fx + fy * fy
                    if back < 0.0 and aa > 0.0:
                        rx, ry = rx - (back / aa) * fx, ry - (back / aa) * fy  # drop the part that pushes back
                if cap is not None:
                    nrep = math.sqrt(rx * rx + ry * ry)
                    if nrep > cap:
                        rx, ry = rx * (cap / nrep), ry * (cap / nrep)  # saturated field
                fx, fy = fx + rx, fy + ry
                repelled = True
        x0, x1, step = plane_step(a0, a1, fx, fy, rho, lo0, hi0, lo1, hi1)
        return np.array([x0, x1]), repelled, step

    return steer
