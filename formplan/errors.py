"""Typed errors raised by formplan for a user's mistake.

Every error carries a one-line message that names what is wrong; the CLI prints that line
and exits with code 2 (bad input) without a traceback.
"""

from __future__ import annotations


class FormplanError(Exception):
    """Base class of every error formplan raises for bad input."""


class ScenarioError(FormplanError, ValueError):
    """A scenario, map or formation file is malformed or describes an impossible mission.

    Parameters
    ----------
    message:
        What is wrong, in words a user can act on.
    path:
        The key path inside the scenario (``formation.edges[3]``), or ``""`` for the whole file.
    """

    def __init__(self, message: str, path: str = "") -> None:
        self.path = path
        self.problem = message
        super().__init__(f"{path}: {message}" if path else message)


class FormationError(FormplanError, ValueError):
    """A formation (nominal shape, graph, leaders) cannot be used as given."""


class MapError(ScenarioError):
    """A map file (ROS map_server pair or MovingAI grid) cannot be read."""


class SimulationError(FormplanError, ValueError):
    """Simulation settings or inputs that cannot be used."""


class FaultError(FormplanError, ValueError):
    """Fault settings that cannot be used."""


class RadiationError(FormplanError, ValueError):
    """Radiation settings or detector readings that cannot be used (negative, non-finite, out of range)."""


class SearchError(FormplanError, ValueError):
    """Search-mission settings that cannot be used (scenario key ``search``)."""
