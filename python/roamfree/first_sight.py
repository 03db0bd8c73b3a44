"""Features placed at first sight: the inverse of the ``FIXED_FEATURE_*`` reading models.

A feature sensor reads a feature (a landmark's position, a marker's pose) from the robot; the
feature's parameters (``<sensor>_Fposition``, and ``<sensor>_Forientation`` for a pose) are
unknowns with no value before the feature is seen. The paper's listing 4 places a new marker by
hand at the current pose; here the first reading places it where that reading says it is, seen
from the current pose estimate (docs/sensors.md has the models, S the sensor frame):

* ``FIXED_FEATURE_POSITION``, z = R_WSᵀ (F − p_S):  F = p_S + R_WS z;
* ``FIXED_FEATURE_RANGE_BEARING``, z = (ρ, β[, ε]):  F = p_S + R_WS ρ (cos ε cos β, cos ε sin β, sin ε),
  with ε = 0 when the reading has no elevation (a planar scanner);
* ``FIXED_FEATURE_POSE``, z = (R_WSᵀ (F − p_S), q_SF):  F = p_S + R_WS z_p, q_WF = q_WS ⊗ q_SF;

where p_S = p + R_WO S and q_WS = q_WO ⊗ q_OS come from the robot pose (p, q_WO) and the
sensor's displacement S and misalignment q_OS. Both :class:`roamfree.FusionProblem` (a feature
sensor whose parameters were never added) and the configuration layer (``value: first_sight``)
use these functions.
"""

from __future__ import annotations

import math

import numpy as np

from .quaternions import quat_mul, quat_to_rot

#: the feature sensors, and the parameters a first reading places
FEATURE_PARAMETERS = {
    "FIXED_FEATURE_POSITION": ("Fposition",),
    "FIXED_FEATURE_RANGE_BEARING": ("Fposition",),
    "FIXED_FEATURE_POSE": ("Fposition", "Forientation"),
}


def sensor_pose(problem, sensor: str, pose) -> tuple[np.ndarray, np.ndarray]:
    """(p_S, q_WS) of ``sensor`` for the robot pose ``pose``: ``p_S = p + R S``, ``q_WS = q ⊗ q_OS``."""
    pose = np.asarray(pose, dtype=float)
    d = problem.get_parameter(f"{sensor}_displacement")
    q_os = problem.get_parameter(f"{sensor}_misalignment")
    return pose[:3] + quat_to_rot(pose[3:7]) @ d, quat_mul(pose[3:7], q_os)


def feature_from_reading(sensor_type: str, p_s, q_ws, z) -> dict[str, np.ndarray]:
    """The feature parameters that explain reading ``z`` from the sensor pose (p_S, q_WS)
    (module comment), by parameter suffix."""
    R = quat_to_rot(q_ws)
    if sensor_type == "FIXED_FEATURE_RANGE_BEARING":
        rho, beta = z[0], z[1]
        eps = z[2] if len(z) > 2 else 0.0
        local = rho * np.array([math.cos(eps) * math.cos(beta), math.cos(eps) * math.sin(beta), math.sin(eps)])
        return {"Fposition": p_s + R @ local}
    if sensor_type == "FIXED_FEATURE_POSITION":
        return {"Fposition": p_s + R @ z[:3]}
    if sensor_type == "FIXED_FEATURE_POSE":
        return {"Fposition": p_s + R @ z[:3], "Forientation": quat_mul(q_ws, z[3:7])}
    raise ValueError(f"first_sight is not defined for {sensor_type}")
