"""The UTIAS "Lost in the Woods" log for the real-log benchmark: readings, ground truth, the cost.

Data: ``utias_lost_in_the_woods/`` under the shared data folder (its README gives the columns,
units and noise figures). One time index k, t_k = 0.1 k s. The robot is planar: pose
``(x, y, θ)`` of the robot frame O in the Vicon world frame W; landmark j at ``l_j = (lx, ly)``.

Readings and the model every method of ``real_logs.py`` shares:

* odometry ``(v_k, ω_k)`` (forward and rotational speed of O) is the speed over
  ``(t_k, t_{k+1}]``: against Vicon its rotational-speed error is σ 0.067 rad/s that way and
  0.088 rad/s over ``(t_{k-1}, t_k]``, so the reading of step k is fed with the timestamp
  ``t_{k+1}`` (a master reading covers the interval that ends at its timestamp). Its residual
  is roamfree's ``GENERIC_ODOMETER`` one, the constant body twist between consecutive poses
  minus the reading,

      e_k = Log(x_k⁻¹ x_{k+1}) / dt − [v_k, 0, ω_k]           (SE(2) log: [v_x, v_y, ω])

  with variances ``[v_var, VY_STD², om_var]``; the unicycle does not measure v_y, which is 0
  for a robot that does not skid (``VY_STD`` = 0.01 m/s, the no-slip constraint σ of
  roamfree's wheeled sensors). In 3-D roamfree also reads ``v_z = ω_x = ω_y = 0`` with
  ``PLANAR_STD`` = 0.01 (m/s, rad/s), which holds its poses in the plane of x0 (those terms
  are zero for planar poses and are left out of :func:`cost`).
* range-bearing ``(ρ, β)`` to landmark j at step k, from the laser at ``d`` ahead of O:
  ``s = p + R(θ) [d, 0]``, ``f = R(θ)ᵀ (l_j − s)``, ``e = [|f| − ρ, wrap(atan2(f_y, f_x) − β)]``
  with variances ``[r_var, b_var]`` under Huber's kernel on the reading's Mahalanobis
  distance: ``½ ρ_k(s)``, ``ρ_k(s) = s`` for ``s ≤ k²``, ``2k√s − k²`` beyond (k = 1.345).

:func:`cost` evaluates this cost (½ Σ, roamfree's convention and GTSAM's ``graph.error``) at
any planar values, so that every method's solution is judged by one function.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DT = 0.1
#: σ of the lateral speed the unicycle odometry does not measure (m/s)
VY_STD = 0.01
#: σ of v_z, ω_x, ω_y (m/s, rad/s): the planar components roamfree's 3-D odometer reads as 0
PLANAR_STD = 0.01
HUBER_K = 1.345
FOLDER = "utias_lost_in_the_woods"


def data_folder(explicit: str | None = None) -> Path:
    """The Woods folder: ``explicit``, else ``$ROAMFREE_DATA``, else ``<repo>/../shared/data``."""
    repo = Path(__file__).resolve().parents[1]
    candidates = [Path(explicit)] if explicit else []
    if os.environ.get("ROAMFREE_DATA"):
        candidates.append(Path(os.environ["ROAMFREE_DATA"]))
    candidates.append(repo.parent / "shared" / "data")
    for c in candidates:
        if (c / FOLDER / "odometry.csv").is_file():
            return c / FOLDER
    looked = ", ".join(str(c / FOLDER) for c in candidates)
    raise FileNotFoundError(f"the Woods log was not found (looked in {looked}); set ROAMFREE_DATA or --data")


@dataclass
class WoodsLog:
    """Steps 0 … K−1 of the log (all arrays indexed by k unless said otherwise)."""

    t: np.ndarray  #: (K,) t_k = 0.1 k (s)
    v: np.ndarray  #: (K,) forward speed over (t_k, t_{k+1}] (m/s)
    w: np.ndarray  #: (K,) rotational speed over (t_k, t_{k+1}] (rad/s)
    rb_k: np.ndarray  #: (M,) step of each range-bearing reading, ascending
    rb_id: np.ndarray  #: (M,) its landmark index (1 … 17)
    rb_z: np.ndarray  #: (M, 2) [range (m), bearing (rad)]
    truth: np.ndarray  #: (K, 3) Vicon [x, y, θ]
    valid: np.ndarray  #: (K,) Vicon had the robot
    landmarks: dict  #: landmark index → true [x, y] (m)
    d: float  #: laser ahead of O (m)
    r_var: float
    b_var: float
    v_var: float
    om_var: float

    @property
    def steps(self) -> int:
        return len(self.t)

    @property
    def odometry_cov(self) -> np.ndarray:
        """Variances of roamfree's 6-D odometer reading [v_x, v_y, v_z, ω_x, ω_y, ω_z]."""
        p = PLANAR_STD**2
        return np.array([self.v_var, VY_STD**2, p, p, p, self.om_var])

    @property
    def twist_cov(self) -> np.ndarray:
        """Variances of the planar twist reading [v_x, v_y, ω]."""
        return np.array([self.v_var, VY_STD**2, self.om_var])

    def readings_at(self, k: int) -> slice:
        """The range-bearing rows of step k."""
        return slice(int(np.searchsorted(self.rb_k, k, "left")), int(np.searchsorted(self.rb_k, k, "right")))


def load(folder: Path, duration: float | None = None) -> WoodsLog:
    """The log, or its first ``duration`` seconds (steps with t_k ≤ duration)."""
    odo = np.loadtxt(folder / "odometry.csv", delimiter=",", skiprows=1)
    gt = np.loadtxt(folder / "groundtruth.csv", delimiter=",", skiprows=1)
    rb = np.loadtxt(folder / "range_bearing.csv", delimiter=",", skiprows=1)
    lm = np.loadtxt(folder / "landmarks.csv", delimiter=",", skiprows=1)
    params = {}
    for line in (folder / "parameters.csv").read_text().splitlines()[1:]:
        name, value = line.split(",")[:2]
        params[name] = float(value)
    k = odo[:, 0].astype(int)
    if not (np.array_equal(k, np.arange(len(k))) and np.array_equal(gt[:, 0].astype(int), k)):
        raise ValueError(f"{folder}: odometry.csv and groundtruth.csv must list the steps 0, 1, 2, … once each")
    steps = len(k) if duration is None else min(len(k), int(math.floor(duration / DT + 1e-9)) + 1)
    order = np.argsort(rb[:, 0], kind="stable")
    rb = rb[order]
    rb = rb[rb[:, 0] < steps]
    return WoodsLog(
        t=np.arange(steps) * DT,
        v=odo[:steps, 2],
        w=odo[:steps, 3],
        rb_k=rb[:, 0].astype(int),
        rb_id=rb[:, 2].astype(int),
        rb_z=rb[:, 3:5].copy(),
        truth=gt[:steps, 2:5].copy(),
        valid=gt[:steps, 5] > 0.5,
        landmarks={int(row[0]): row[1:3].copy() for row in lm},
        d=params["d"],
        r_var=params["r_var"],
        b_var=params["b_var"],
        v_var=params["v_var"],
        om_var=params["om_var"],
    )


# --- planar geometry ---------------------------------------------------------------------


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def se2_log(dx, dy, dth):
    """SE(2) log of the relative poses (dx, dy, dθ) (translation in the first pose's frame):
    the body twist × dt, [v_x, v_y, ω] dt."""
    dth = wrap(dth)
    half = 0.5 * dth
    small = np.abs(half) < 1e-9
    # V(θ)⁻¹ = (θ/2) [[cot(θ/2), 1], [−1, cot(θ/2)]]
    a = np.where(small, 1.0 - dth**2 / 12.0, half / np.tan(np.where(small, 1.0, half)))
    return a * dx + half * dy, -half * dx + a * dy, dth


def se2_exp(ux, uy, w):
    """Relative pose (dx, dy, dθ) reached by the body twist × dt [ux, uy, w] (inverse of se2_log)."""
    small = abs(w) < 1e-9
    s = 1.0 - w * w / 6.0 if small else math.sin(w) / w
    c = w / 2.0 if small else (1.0 - math.cos(w)) / w
    return s * ux - c * uy, c * ux + s * uy, w


def compose(pose, rel):
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    return np.array([x + c * rel[0] - s * rel[1], y + s * rel[0] + c * rel[1], float(wrap(th + rel[2]))])


def dead_reckoning(log: WoodsLog) -> np.ndarray:
    """(K, 3) poses integrated from the true first pose by the odometry (exact on arcs)."""
    X = np.empty((log.steps, 3))
    X[0] = log.truth[0]
    for k in range(1, log.steps):
        X[k] = compose(X[k - 1], se2_exp(log.v[k - 1] * DT, 0.0, log.w[k - 1] * DT))
    return X


def laser_origin(log: WoodsLog, pose) -> np.ndarray:
    x, y, th = pose
    return np.array([x + log.d * math.cos(th), y + log.d * math.sin(th)])


def landmark_from_reading(log: WoodsLog, pose, z) -> np.ndarray:
    """Where the reading z = [ρ, β] taken at ``pose`` puts the landmark (first-sight guess)."""
    s = laser_origin(log, pose)
    a = pose[2] + z[1]
    return s + z[0] * np.array([math.cos(a), math.sin(a)])


def planar(poses7) -> np.ndarray:
    """(N, 3) [x, y, yaw] of roamfree poses [x y z qw qx qy qz] (yaw of the rotation matrix)."""
    P = np.atleast_2d(np.asarray(poses7, dtype=float))
    w, x, y, z = P[:, 3], P[:, 4], P[:, 5], P[:, 6]
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.column_stack([P[:, 0], P[:, 1], yaw])


def pose7(pose) -> list:
    x, y, th = pose
    return [float(x), float(y), 0.0, math.cos(th / 2), 0.0, 0.0, math.sin(th / 2)]


# --- the shared cost ---------------------------------------------------------------------


def cost(log: WoodsLog, X: np.ndarray, landmarks: dict, huber: float | None = HUBER_K) -> dict:
    """½ Σ of the model's cost at planar poses X (K, 3) and landmarks {id: [x, y]}, by part."""
    X = np.asarray(X, dtype=float)
    x0, y0, t0 = X[:-1, 0], X[:-1, 1], X[:-1, 2]
    dx, dy = X[1:, 0] - x0, X[1:, 1] - y0
    c, s = np.cos(t0), np.sin(t0)
    ux, uy, w = se2_log(c * dx + s * dy, -s * dx + c * dy, X[1:, 2] - t0)
    n = len(X) - 1
    e = np.column_stack([ux / DT - log.v[:n], uy / DT, w / DT - log.w[:n]])
    odometry = 0.5 * float(np.sum(e**2 / log.twist_cov))
    P = X[log.rb_k]
    L = np.array([landmarks[i] for i in log.rb_id])
    c, s = np.cos(P[:, 2]), np.sin(P[:, 2])
    ex = L[:, 0] - P[:, 0] - log.d * c
    ey = L[:, 1] - P[:, 1] - log.d * s
    fx, fy = c * ex + s * ey, -s * ex + c * ey
    r = np.hypot(fx, fy) - log.rb_z[:, 0]
    b = wrap(np.arctan2(fy, fx) - log.rb_z[:, 1])
    sq = r**2 / log.r_var + b**2 / log.b_var
    if huber is not None:
        sq = np.where(sq <= huber**2, sq, 2 * huber * np.sqrt(sq) - huber**2)
    range_bearing = 0.5 * float(np.sum(sq))
    return {"odometry": odometry, "range_bearing": range_bearing, "total": odometry + range_bearing}


# --- errors against the ground truth ------------------------------------------------------


def position_errors(log: WoodsLog, ks, X) -> np.ndarray:
    """Position errors (m) of the planar poses X at steps ks, Vicon-valid steps only."""
    ks = np.asarray(ks, dtype=int)
    X = np.asarray(X, dtype=float)
    keep = log.valid[ks]
    return np.hypot(*(X[keep, :2] - log.truth[ks[keep], :2]).T)


def ate(errors) -> float:
    """Absolute trajectory error: the RMS of the position errors (no alignment: x0 is Vicon's)."""
    return float(np.sqrt(np.mean(np.square(errors))))


def landmark_errors(log: WoodsLog, landmarks: dict) -> np.ndarray:
    return np.array([np.linalg.norm(np.asarray(landmarks[i])[:2] - log.landmarks[i]) for i in sorted(landmarks)])
