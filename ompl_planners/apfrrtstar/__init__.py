"""Goal-biased APF-RRT*: the improved RRT* of the paper (Algorithm 1, eqs. (6)-(8)) as an OMPL planner.

:mod:`~ompl_planners.apfrrtstar.planner` is the planner and its loop, :mod:`~ompl_planners.apfrrtstar.steering`
the steering of eqs. (6)-(8) with the field's clearance queries, :mod:`~ompl_planners.apfrrtstar.tree` the
tree it grows and the snapshot it hands out, :mod:`~ompl_planners.apfrrtstar.settings` its parameters and the
protocols of the help it accepts, :mod:`~ompl_planners.apfrrtstar.planar` the loop compiled for a disc robot
among polygons and discs on the plane.
"""

from ompl_planners.apfrrtstar.planar import PlanarObstacles
from ompl_planners.apfrrtstar.planner import APFRRTstar
from ompl_planners.apfrrtstar.settings import APFRRTstarSettings, ExtensionAdapter, ObstacleInfo, resolve_scale
from ompl_planners.apfrrtstar.steering import CheckerClearance, PotentialField, Steer, make_steering
from ompl_planners.apfrrtstar.tree import NodeStore, Tree

__all__ = [
    "APFRRTstar",
    "APFRRTstarSettings",
    "CheckerClearance",
    "ExtensionAdapter",
    "NodeStore",
    "ObstacleInfo",
    "PlanarObstacles",
    "PotentialField",
    "resolve_scale",
    "Steer",
    "Tree",
    "make_steering",
]
