"""Leader / formation MPC engine: speed-limited reference timing and a CasADi/OSQP MPC.

Takes numpy arrays only; never imports ``formplan`` or ``ompl_planners``.
"""

from mpc.formation_mpc import FormationMPC, MPCSettings, StepResult, polygon_tolerance
from mpc.timing import TimedReference, TimingLimits, shape_matrix, time_parameterize

__all__ = [
    "FormationMPC",
    "MPCSettings",
    "StepResult",
    "polygon_tolerance",
    "TimedReference",
    "TimingLimits",
    "shape_matrix",
    "time_parameterize",
]
