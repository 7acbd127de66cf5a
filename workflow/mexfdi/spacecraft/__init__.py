"""The spacecraft simulator: plant, thrusters, sensors, controller, faults and scenarios.

The public entry points are :func:`simulate`, :class:`Spacecraft`, :class:`Scenario` and
:class:`Fault`.
"""

from mexfdi.spacecraft.faults import LECTURE_FAULTS, Fault, FaultError
from mexfdi.spacecraft.params import Spacecraft
from mexfdi.spacecraft.scenario import Scenario, draw, run_seed
from mexfdi.spacecraft.simulate import CRITERIA, SimulationResult, nominal_torques, simulate

__all__ = [
    "CRITERIA",
    "LECTURE_FAULTS",
    "Fault",
    "FaultError",
    "Scenario",
    "SimulationResult",
    "Spacecraft",
    "draw",
    "nominal_torques",
    "run_seed",
    "simulate",
]
