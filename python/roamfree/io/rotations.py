"""Rotations at the boundaries of roamfree: quaternion orders, matrices, ROS angle covariances.

roamfree's quaternions are (w, x, y, z), Hamilton, rotating the body into the world frame;
ROS messages and TUM files write (x, y, z, w), KITTI writes the rotation matrix. All helpers
broadcast over leading axes.

ROS gives an orientation's covariance over "rotation about X, Y, Z" in the *fixed-axis*
representation (geometry_msgs/PoseWithCovariance), i.e. over the roll, pitch, yaw angles of
R = Rz(yaw) Ry(pitch) Rx(roll) (robot_localization reads it the same way). roamfree wants the
covariance of the body-axis rotation vector δθ of R ⊗ exp(δθ) (docs/sensors.md). Perturbing the
angles, R(a + δa) = R(a) exp(E δa) to first order, with E the map from angle rates to body
angular velocity:

    E(roll, pitch) = [[1,  0,          −sin p       ],
                      [0,  cos r,       sin r cos p ],
                      [0, −sin r,       cos r cos p ]],

so Σ_δθ = E Σ_rpy Eᵀ. At roll = pitch = 0, E = I and the two coincide; E is singular at
pitch = ±90° (gimbal lock), where an angle covariance cannot be converted.
"""

from __future__ import annotations

import numpy as np

from ..quaternions import quat_from_xyzw, quat_mul, quat_to_rot, quat_to_xyzw, rot_to_quat

__all__ = [
    "quat_mul",
    "quat_to_rot",
    "quat_from_xyzw",
    "quat_to_xyzw",
    "rot_to_quat",
    "rpy_from_quat",
    "rpy_rate_matrix",
    "rpy_covariance_to_body",
]


def rpy_from_quat(q) -> np.ndarray:
    """(…, 3) roll, pitch, yaw (rad) of R(q) = Rz(yaw) Ry(pitch) Rx(roll)."""
    R = quat_to_rot(q)
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def rpy_rate_matrix(roll, pitch) -> np.ndarray:
    """E(roll, pitch): body angular velocity = E · (roll, pitch, yaw) rates (module comment)."""
    roll = np.asarray(roll, dtype=float)
    pitch = np.asarray(pitch, dtype=float)
    sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
    one, zero = np.ones_like(sr), np.zeros_like(sr)
    return np.stack(
        [
            np.stack([one, zero, -sp], axis=-1),
            np.stack([zero, cr, sr * cp], axis=-1),
            np.stack([zero, -sr, cr * cp], axis=-1),
        ],
        axis=-2,
    )


def rpy_covariance_to_body(cov_rpy, q) -> np.ndarray:
    """Σ_δθ = E Σ_rpy Eᵀ at orientation ``q`` (w, x, y, z): a ROS orientation covariance as the
    covariance of roamfree's body-axis rotation vector."""
    rpy = rpy_from_quat(q)
    E = rpy_rate_matrix(rpy[..., 0], rpy[..., 1])
    return E @ np.asarray(cov_rpy, dtype=float) @ np.swapaxes(E, -1, -2)
