"""roamfree: generic multi-sensor fusion for robot pose tracking and sensor self-calibration.

Describe the robot's sensors, feed time-stamped readings, and get the maximum-a-posteriori
trajectory and calibration parameters from a factor graph (after the ROAMFREE design of
Cucci & Matteucci, JOSER 2014). See :mod:`roamfree.api` for frames, units and conventions.
"""

import os

# The core's allocator (mimalloc, linked into ``_core``) returns freed pages to the system 10 ms
# after they were freed. An online update frees and allocates the same few megabytes every 0.1 s,
# so at 10 Hz every update faulted them back in, each page zeroed by the kernel: a sixth of the
# update's time. Held for a second, they are reused across updates, and what a finished batch
# solve freed still goes back. mimalloc reads this when ``_core`` loads, so it is set first; a
# value already in the environment wins.
os.environ.setdefault("MIMALLOC_PURGE_DELAY", "1000")

from . import g2o, sim  # noqa: E402  (after the allocator's setting)
from .api import (  # noqa: E402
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
