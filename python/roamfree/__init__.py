"""roamfree: generic multi-sensor fusion for robot pose tracking and sensor self-calibration.

Describe the robot's sensors, feed time-stamped readings, and get the maximum-a-posteriori
trajectory and calibration parameters from a factor graph (after the ROAMFREE design of
Cucci & Matteucci, JOSER 2014). See :mod:`roamfree.api` for frames, units and conventions.
"""

from . import g2o, sim
from .api import (
    ROAMFREE,
    FusionProblem,
    MeasurementResult,
    MeasurementStatus,
    ParameterType,
    ProcessModel,
    RejectReason,
    RobustKernel,
    SensorSpec,
    SensorType,
    SolverError,
    SolverMethod,
    SolveStats,
    TimeDependency,
    rpy_degrees_to_quaternion,
)
from .custom_sensor import CustomParameter, CustomSensorType

__all__ = [
    "ConfigError",
    "CustomParameter",
    "CustomSensorType",
    "ROAMFREE",
    "FusionProblem",
    "MeasurementResult",
    "MeasurementStatus",
    "ParameterType",
    "ProcessModel",
    "RejectReason",
    "RobustKernel",
    "SensorSpec",
    "SensorType",
    "SolverError",
    "SolverMethod",
    "SolveStats",
    "TimeDependency",
    "g2o",
    "load_config",
    "rpy_degrees_to_quaternion",
    "sim",
]
__version__ = "0.1.0"


def __getattr__(name: str):
    # the configuration layer (pydantic) loads on first use: ``import roamfree`` stays light
    if name in ("ConfigError", "load_config"):
        from . import config

        return getattr(config, name)
    raise AttributeError(f"module 'roamfree' has no attribute '{name}'")
