"""Unit quaternions in roamfree's order (w, x, y, z), Hamilton, rotating body vectors into the
reference frame: ``R(q) v = q v q*``. One home for the quaternion maths the simulator, the
readers and the reports share; every function broadcasts over leading axes. Files and messages
of other tools write (x, y, z, w): :func:`quat_from_xyzw` and :func:`quat_to_xyzw` convert.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "canonical_quat",
    "quat_conj",
    "quat_exp",
    "quat_from_xyzw",
    "quat_mul",
    "quat_to_rot",
    "quat_to_xyzw",
    "rot_to_quat",
]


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


def rot_to_quat(R) -> np.ndarray:
    """Unit quaternions (…, 4) (w, x, y, z), w ≥ 0, of rotation matrices (…, 3, 3).

    Shepperd's method per matrix: the largest of the four 4·component² is the pivot, so the
    division is always well conditioned.
    """
    R = np.asarray(R, dtype=float)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrices must be (..., 3, 3), got {R.shape}")
    shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    tr = np.trace(R, axis1=1, axis2=2)
    d = np.diagonal(R, axis1=1, axis2=2)
    squares = np.stack([1 + tr, 1 + 2 * d[:, 0] - tr, 1 + 2 * d[:, 1] - tr, 1 + 2 * d[:, 2] - tr], axis=1)
    pivot = np.argmax(squares, axis=1)
    s = 2.0 * np.sqrt(np.maximum(squares[np.arange(len(R)), pivot], 0.0))  # 4 |pivot component|
    q = np.empty((len(R), 4))
    safe = np.where(s > 0, s, 1.0)  # the pivot's s is never 0; the others are discarded
    r21, r12, r02, r20, r10, r01 = R[:, 2, 1], R[:, 1, 2], R[:, 0, 2], R[:, 2, 0], R[:, 1, 0], R[:, 0, 1]
    cases = [
        [s / 4, (r21 - r12) / safe, (r02 - r20) / safe, (r10 - r01) / safe],
        [(r21 - r12) / safe, s / 4, (r01 + r10) / safe, (r02 + r20) / safe],
        [(r02 - r20) / safe, (r01 + r10) / safe, s / 4, (r12 + r21) / safe],
        [(r10 - r01) / safe, (r02 + r20) / safe, (r12 + r21) / safe, s / 4],
    ]
    for k, case in enumerate(cases):
        sel = pivot == k
        q[sel] = np.stack(case, axis=1)[sel]
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1.0
    return q.reshape(*shape, 4)


def quat_exp(rotation_vector) -> np.ndarray:
    """Unit quaternion(s) (w, x, y, z) of rotation vector(s) (..., 3) (axis times angle)."""
    r = np.asarray(rotation_vector, dtype=float)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    # sin(angle/2)/angle -> 1/2 as angle -> 0; np.sinc(x) = sin(pi x)/(pi x)
    scale = 0.5 * np.sinc(angle / (2.0 * np.pi))
    return np.concatenate([np.cos(angle / 2.0), r * scale], axis=-1)


def canonical_quat(q) -> np.ndarray:
    """q and -q are one rotation: return the one with w >= 0."""
    return np.where(q[..., :1] < 0, -q, q)


def quat_from_xyzw(q) -> np.ndarray:
    """(x, y, z, w) → (w, x, y, z)."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)


def quat_to_xyzw(q) -> np.ndarray:
    """(w, x, y, z) → (x, y, z, w)."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)
