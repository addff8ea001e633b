"""Search missions: find a source nobody has located, with the formation as the instrument.

:mod:`~formplan.search.area` puts the search region on a grid of reachable centres;
:mod:`~formplan.search.policy` chooses the next formation pose (expected information per second, or
the lawnmower baseline); :mod:`~formplan.search.run` drives the legs, reads the detectors and keeps
the posterior (:class:`~formplan.sensing.SourcePosterior`) until the stopping rule holds.
"""

from formplan.scenario.spec import SearchSpec as SearchSettings
from formplan.search.area import SearchArea, points_in_polygon
from formplan.search.policy import (Candidates, DosePenalty, InformationPolicy, LawnmowerPolicy, information_gain,
                                    lawnmower_waypoints)
from formplan.search.run import Leg, SearchResult, run_search, surround_pose

__all__ = [
    "Candidates",
    "DosePenalty",
    "InformationPolicy",
    "LawnmowerPolicy",
    "Leg",
    "SearchArea",
    "SearchResult",
    "SearchSettings",
    "information_gain",
    "lawnmower_waypoints",
    "points_in_polygon",
    "run_search",
    "surround_pose",
]
