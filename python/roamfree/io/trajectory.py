"""Trajectory files: TUM and KITTI, written from and read into roamfree's poses.

roamfree's poses are ``[x y z qw qx qy qz]``: the robot frame O in the world frame W
(position in metres, quaternion (w, x, y, z)). The files hold the same transform T_WO:

* **TUM** (the TUM RGB-D benchmark's format, read by ``evo`` and most SLAM tools): one pose per
  line, ``timestamp tx ty tz qx qy qz qw`` separated by spaces, the quaternion in **(x, y, z, w)**
  order; lines starting with ``#`` are comments.
* **KITTI** (the KITTI odometry benchmark's format): one pose per line, the 12 values of the
  3×4 matrix [R | t] row-major; no time in the file, so the times go to a separate file with one
  time per line (the KITTI ``times.txt``). A rotation matrix is converted to a quaternion with
  w ≥ 0 (q and −q are the same rotation).

Numbers are written in Python's shortest round-trip form, so reading a written file gives the
same floats back (KITTI: up to the matrix ↔ quaternion conversion's rounding).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import ReadError
from .rotations import quat_from_xyzw, quat_to_rot, quat_to_xyzw, rot_to_quat


def _poses(t, poses, what: str) -> tuple[np.ndarray | None, np.ndarray]:
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 2 or poses.shape[1] != 7:
        raise ValueError(f"{what}: poses must be (N, 7) [x y z qw qx qy qz], got shape {poses.shape}")
    if t is not None:
        t = np.asarray(t, dtype=float).reshape(-1)
        if t.shape[0] != poses.shape[0]:
            raise ValueError(f"{what}: {t.shape[0]} times for {poses.shape[0]} poses")
    norms = np.linalg.norm(poses[:, 3:], axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-6):
        i = int(np.argmax(np.abs(norms - 1.0)))
        raise ValueError(f"{what}: pose {i} has a quaternion of norm {norms[i]:.9g}, not unit")
    return t, poses


def _line(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def write_tum(path: str | Path, t, poses) -> Path:
    """Write times (N,) and poses (N, 7) ``[x y z qw qx qy qz]`` as a TUM file."""
    path = Path(path)
    t, poses = _poses(t, poses, str(path))
    xyzw = quat_to_xyzw(poses[:, 3:])
    with path.open("w") as f:
        f.write("# timestamp tx ty tz qx qy qz qw\n")
        for i in range(poses.shape[0]):
            f.write(_line([t[i], *poses[i, :3], *xyzw[i]]) + "\n")
    return path


def _table(path: Path, columns: int, what: str) -> np.ndarray:
    if not path.is_file():
        raise ReadError(f"{path}: no such {what} file")
    rows = []
    with path.open() as f:
        for lineno, line in enumerate(f, start=1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            fields = text.replace(",", " ").split()
            if len(fields) != columns:
                raise ReadError(f"{path}: line {lineno} has {len(fields)} values, a {what} line has {columns}")
            try:
                rows.append([float(v) for v in fields])
            except ValueError:
                raise ReadError(f"{path}: line {lineno}: not numbers: {text!r}") from None
    return np.array(rows, dtype=float).reshape(-1, columns)


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Times (N,) and poses (N, 7) ``[x y z qw qx qy qz]`` of a TUM file (quaternions normalized)."""
    path = Path(path)
    data = _table(path, 8, "TUM")
    q = quat_from_xyzw(data[:, 4:8])
    norms = np.linalg.norm(q, axis=1)
    if np.any(norms < 1e-6):
        raise ReadError(f"{path}: line with a zero quaternion (pose {int(np.argmin(norms))})")
    return data[:, 0].copy(), np.concatenate([data[:, 1:4], q / norms[:, None]], axis=1)


def write_kitti(path: str | Path, poses, t=None, times_path: str | Path | None = None) -> Path:
    """Write poses (N, 7) as a KITTI file, and the times (N,), if given, to ``times_path``
    (default: ``<path stem>_times.txt`` beside it)."""
    path = Path(path)
    t, poses = _poses(t, poses, str(path))
    R = quat_to_rot(poses[:, 3:])
    M = np.concatenate([R, poses[:, :3, None]], axis=2).reshape(-1, 12)
    with path.open("w") as f:
        for row in M:
            f.write(_line(row) + "\n")
    if t is not None:
        times_path = Path(times_path) if times_path is not None else path.with_name(path.stem + "_times.txt")
        with times_path.open("w") as f:
            for v in t:
                f.write(repr(float(v)) + "\n")
    return path


def read_kitti(path: str | Path, times_path: str | Path | None = None) -> tuple[np.ndarray | None, np.ndarray]:
    """Times (N,) (``None`` without a times file) and poses (N, 7) of a KITTI file."""
    path = Path(path)
    M = _table(path, 12, "KITTI").reshape(-1, 3, 4)
    R = M[:, :, :3]
    err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2)) if len(R) else np.zeros(0)
    if np.any(err > 1e-4):
        raise ReadError(
            f"{path}: line {int(np.argmax(err)) + 1}: the 3×3 block is not a rotation (|RᵀR − I| = {err.max():.2g})"
        )
    poses = np.concatenate([M[:, :, 3], rot_to_quat(R)], axis=1)
    t = None
    if times_path is not None:
        t = _table(Path(times_path), 1, "KITTI times")[:, 0]
        if t.shape[0] != poses.shape[0]:
            raise ReadError(f"{times_path}: {t.shape[0]} times for the {poses.shape[0]} poses of {path}")
    return t, poses
