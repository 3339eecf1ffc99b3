"""Task controllers: strict hierarchy (TTC), Optimized Task Control (OTC), soft weighted sum."""

from softprio.control.controllers import (
    DEFAULT_DAMPING,
    OTC,
    Controller,
    SoftWeighted,
    StrictHierarchy,
    Structure,
)
from softprio.control.solve import controller_velocity, damped_pinv, hierarchy_velocity

__all__ = [
    "DEFAULT_DAMPING",
    "OTC",
    "Controller",
    "SoftWeighted",
    "StrictHierarchy",
    "Structure",
    "controller_velocity",
    "damped_pinv",
    "hierarchy_velocity",
]
