"""softprio: learned time-varying task priorities for redundant robots."""

from softprio.errors import (
    ConfigError,
    DemonstrationError,
    InputError,
    ModelError,
    OptimizationError,
    PointNote,
    SoftprioError,
    StartConfigurationWarning,
)

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "DemonstrationError",
    "InputError",
    "ModelError",
    "OptimizationError",
    "PointNote",
    "SoftprioError",
    "StartConfigurationWarning",
    "__version__",
]
