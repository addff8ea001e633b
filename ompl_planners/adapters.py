"""OMPL validity checker and motion validator around any checker with the footprint protocol.

The protocol (duck-typed; ``ompl_planners`` never imports the application) is an object with

- ``is_valid(v) -> bool`` for one ``(d,)`` state vector,
- ``is_valid_batch(V) -> (k,) bool`` for ``(k, d)`` state vectors,
- optionally ``clearance(v) -> float`` [m] (signed distance to the nearest obstacle),
  ``clearance_batch(V) -> (k,)`` [m] (the same for ``(k, d)`` state vectors) and
  ``clearance_and_direction(v) -> (float, (2,) unit vector away from the nearest obstacle)``.

State vectors are the flat coordinates of :class:`ompl_planners.spaces.SpaceMetric`
(``[x, y, heading, scale(, scale_y)]`` for a formation pose space, ``[x, y]`` in the plane).
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np
from ompl import base as ob

from ompl_planners.spaces import SpaceMetric


class CheckerProtocol(Protocol):
    """What the adapters need from a validity checker."""

    def is_valid(self, v: np.ndarray) -> bool: ...

    def is_valid_batch(self, v: np.ndarray) -> np.ndarray: ...


class ValidityChecker(ob.StateValidityChecker):
    """``ob.StateValidityChecker`` that asks ``checker.is_valid`` about each state.

    Parameters
    ----------
    si:
        The space information the checker is installed on.
    checker:
        Any object with the checker protocol (module docstring).
    metric:
        Converter between OMPL states and vectors; built from ``si`` if omitted.
    """

    def __init__(self, si: ob.SpaceInformation, checker: Any, metric: SpaceMetric | None = None) -> None:
        super().__init__(si)
        self.checker = checker
        self.metric = metric or SpaceMetric(si.getStateSpace())
        self.calls = 0
        #: Whether ``clearance`` reports the checker's clearance (else it returns 0).
        self.has_clearance = callable(getattr(checker, "clearance", None))
        exact = getattr(checker, "clearance_and_direction", None)
        if callable(exact):  # the exact field direction for APF-RRT* (ompl_planners.apfrrtstar.CheckerClearance)
            self.clearance_and_direction = exact

    def isValid(self, state: ob.State) -> bool:  # noqa: N802 (OMPL's name)
        self.calls += 1
        return bool(self.checker.is_valid(self.metric.to_array(state)))

    def clearance(self, state: ob.State) -> float:
        """Signed clearance [m] of ``state`` from ``checker.clearance`` (0 if the checker has none)."""
        fn = getattr(self.checker, "clearance", None)
        return float(fn(self.metric.to_array(state))) if fn is not None else 0.0


class BatchMotionValidator(ob.MotionValidator):
    """``ob.MotionValidator`` that checks a whole edge with one ``is_valid_batch`` call.

    With a ``resolution``, the motion from ``s1`` to ``s2`` is sampled at
    ``ceil(d(s1, s2) / resolution)`` equal steps along the space's geodesic
    (``SpaceMetric.interpolate``, identical to OMPL's interpolation), ``s1`` excluded and ``s2``
    included, as OMPL's ``DiscreteMotionValidator`` does. With ``resolution=None`` the checker's own
    ``motion_valid(a, b)`` decides (the application's definition of a checked motion, e.g. "no
    robot moves more than half its radius between two checked poses").

    Parameters
    ----------
    si:
        The space information.
    checker:
        Any object with the checker protocol.
    resolution:
        Largest metric distance between two checked states [metre-equivalents], positive; or
        ``None`` to use ``checker.motion_valid``.
    metric:
        Converter; built from ``si`` if omitted.
    """

    def __init__(self, si: ob.SpaceInformation, checker: Any, resolution: float | None,
                 metric: SpaceMetric | None = None) -> None:
        if resolution is None:
            if not callable(getattr(checker, "motion_valid", None)):
                raise ValueError("resolution: None needs a checker with motion_valid(a, b)")
        elif not (resolution > 0 and math.isfinite(resolution)):
            raise ValueError(f"resolution: must be a positive number or None, got {resolution!r}")
        super().__init__(si)
        self.checker = checker
        self.resolution = None if resolution is None else float(resolution)
        self.metric = metric or SpaceMetric(si.getStateSpace())
        self.calls = 0
        self.states_checked = 0

    def check_vectors(self, a: np.ndarray, b: np.ndarray) -> bool:
        """True when every sample of the motion ``a -> b`` (``(d,)`` vectors) is valid."""
        self.calls += 1
        if self.resolution is None:
            return bool(self.checker.motion_valid(a, b))
        dist = float(self.metric.distance(a, b))
        n = max(1, int(math.ceil(dist / self.resolution)))
        pts = self.metric.interpolate(a, b, np.arange(1, n + 1) / n)
        self.states_checked += n
        return bool(np.all(self.checker.is_valid_batch(pts)))

    def checkMotion(self, s1: ob.State, s2: ob.State) -> bool:  # noqa: N802 (OMPL's name)
        return self.check_vectors(self.metric.to_array(s1), self.metric.to_array(s2))

    def planar_obstacles(self):
        """The checker's :class:`~ompl_planners.apfrrtstar.planar.PlanarObstacles` when it decides motions
        itself (``resolution=None``) and has ``planar_obstacles()``, else ``None``: what lets APF-RRT* check
        this validator's motions in its compiled loop."""
        fn = getattr(self.checker, "planar_obstacles", None)
        return fn() if self.resolution is None and callable(fn) else None


def install_checker(si: ob.SpaceInformation, checker: Any, resolution: float | None,
                    metric: SpaceMetric | None = None) -> tuple[ValidityChecker, BatchMotionValidator]:
    """Install the state validity checker and batch motion validator for ``checker`` on ``si``.

    Returns both objects: keep them alive as long as ``si`` (OMPL holds them by pointer).
    ``si.setup()`` is called so the motion validator stays the one installed.

    Parameters
    ----------
    si:
        The space information to install them on.
    checker:
        Any object with the checker protocol (module docstring).
    resolution:
        Largest metric distance between two checked states of a motion [metre-equivalents], or
        ``None`` to let ``checker.motion_valid`` decide (see :class:`BatchMotionValidator`).
    metric:
        Converter between OMPL states and vectors; built from ``si`` if omitted.
    """
    metric = metric or SpaceMetric(si.getStateSpace())
    svc = ValidityChecker(si, checker, metric)
    mv = BatchMotionValidator(si, checker, resolution, metric)
    si.setStateValidityChecker(svc)
    si.setMotionValidator(mv)
    si.setup()
    return svc, mv


def clearances(checker: Any, states: np.ndarray) -> np.ndarray:
    """``(k,)`` clearances [m] of ``(k, d)`` state vectors.

    Parameters
    ----------
    checker:
        An object with ``clearance_batch(V)`` (used when present) or ``clearance(v)`` (asked state by
        state otherwise); see the module docstring.
    states:
        ``(k, d)`` state vectors.
    """
    batch = getattr(checker, "clearance_batch", None)
    if batch is not None:
        return np.asarray(batch(states), float)
    return np.array([float(checker.clearance(s)) for s in states])
