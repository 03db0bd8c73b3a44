"""Shared pieces of the simulator (:mod:`roamfree.sim`): quaternion helpers in (w, x, y, z)
order, argument validation whose errors name the argument, and the :class:`Readings`
container. Pure numpy; see :mod:`roamfree.sim` for the conventions.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np

# Relative tolerance (in encoder ticks) for deciding that a time is a tick.
_TICK_TOL = 1e-9
# Allowed deviation of a quaternion norm from 1 before it is rejected.
_QUAT_NORM_TOL = 1e-3


# --------------------------------------------------------------------------
# Quaternion helpers, all (w, x, y, z), Hamilton, broadcasting over leading axes
# --------------------------------------------------------------------------


def quat_mul(a, b):
    """Hamilton product a (x) b of quaternions (w, x, y, z); broadcasts."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conj(q):
    """Conjugate (inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_to_rot(q):
    """Rotation matrix R(q) with R v = q v q*; q of shape (..., 4) -> (..., 3, 3).

    The quaternion is normalised first, so slightly non-unit input is fine.
    """
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def rot_to_quat(R):
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (3, 3).

    Shepperd's method: pick the largest of the four squared components as the
    pivot so the division is always well conditioned.
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f"R must have shape (3, 3), got {R.shape}")
    tr = np.trace(R)
    diag = np.diag(R)
    # 4 * component^2 for w, x, y, z
    squares = np.array([1 + tr, 1 + 2 * diag[0] - tr, 1 + 2 * diag[1] - tr, 1 + 2 * diag[2] - tr])
    i = int(np.argmax(squares))
    s = 2.0 * math.sqrt(max(squares[i], 0.0))  # = 4 * |component i|
    if i == 0:
        q = [s / 4, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif i == 1:
        q = [(R[2, 1] - R[1, 2]) / s, s / 4, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif i == 2:
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, s / 4, (R[1, 2] + R[2, 1]) / s]
    else:
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, s / 4]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def yaw_to_quat(yaw):
    """Quaternion of a rotation by ``yaw`` about +z; the yaw is wrapped to
    (-pi, pi] first so that w >= 0. Shape (...,) -> (..., 4)."""
    yaw = np.asarray(yaw, dtype=float)
    half = 0.5 * _wrap_angle(yaw)
    zeros = np.zeros_like(half)
    return np.stack([np.cos(half), zeros, zeros, np.sin(half)], axis=-1)


def _wrap_angle(a):
    """Wrap angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


# --------------------------------------------------------------------------
# Argument validation: every error names the offending argument
# --------------------------------------------------------------------------


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _finite(name: str, value) -> float:
    if not _is_real(value) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _positive(name: str, value) -> float:
    value = _finite(name, value)
    if value <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return value


def _non_negative(name: str, value) -> float:
    value = _finite(name, value)
    if value < 0:
        raise ValueError(f"{name} must be non-negative, got {value!r}")
    return value


def _vector(name: str, value, n: int) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a {n}-vector of numbers, got {value!r}") from None
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a {n}-vector, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr


def _unit_quat(name: str, value) -> np.ndarray:
    q = _vector(name, value, 4)
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > _QUAT_NORM_TOL:
        raise ValueError(f"{name} must be a unit quaternion (w, x, y, z), got norm {norm:.6g}")
    return q / norm


def _points(name: str, value) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an (M, 3) array of numbers") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (M, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def _sensor_name(name) -> str:
    if not isinstance(name, str) or not name:
        raise ValueError(f"name must be a non-empty string, got {name!r}")
    return name


# --------------------------------------------------------------------------
# Result containers
# --------------------------------------------------------------------------


# eq=False: element-wise array comparison has no single truth value.
@dataclasses.dataclass(frozen=True, eq=False)
class Readings:
    """Time-stamped measurements of one sensor.

    t    : (K,) reading times
    z    : (K, d) measurements
    cov  : (d, d) measurement covariance to pass to the estimator
    ids  : (K,) int feature ids, only for feature readings, else None
    name : sensor name (also selects the noise sub-stream)
    """

    t: np.ndarray
    z: np.ndarray
    cov: np.ndarray
    ids: np.ndarray | None = None
    name: str = ""

    def __len__(self) -> int:
        return len(self.t)
