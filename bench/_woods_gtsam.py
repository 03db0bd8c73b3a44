"""The Woods model as a GTSAM graph (the peer of ``real_logs.py``), built from native factors.

Variables are the **laser** poses ``s_k = x_k ∘ T`` (``T = Pose2(d, 0, 0)``, the laser d ahead
of the robot frame O) and the landmarks ``l_j`` (Point2). With the pose of the sensor as the
variable, GTSAM's ``BearingRangeFactor2D(s_k, l_j)`` is exactly the lever-armed range-bearing
residual of ``_woods.cost`` (bearing and range of ``l_j`` seen from s_k), under the same
Huber kernel on the reading's Mahalanobis distance (GTSAM's robust loss of the whitened norm,
``k|e| − k²/2`` beyond k, is ``½ ρ(s)``). Robot poses are read back as ``x_k = s_k ∘ T⁻¹``.

Odometry: ``BetweenFactorPose2(s_k, s_{k+1}, T⁻¹ M_k T)`` with ``M_k = Exp(dt [v_k, 0, ω_k])``,
the arc the reading drives (the same integration as roamfree's predictor). Its residual
``Log(M_s⁻¹ s_k⁻¹ s_{k+1}) = Ad_{T⁻¹} Log(M_k⁻¹ x_k⁻¹ x_{k+1})`` is the robot-frame one moved
by the adjoint, so its covariance is ``Ad Σ Adᵀ`` and the Mahalanobis distance is the robot
frame's. roamfree's odometer residual is the twist ``Log(x_k⁻¹ x_{k+1})/dt − ξ_k`` instead;
with ``Δ = M_k Exp(η)``, ``Log(Δ)/dt − ξ_k = J_r(dt ξ_k)⁻¹ η/dt + O(η²)`` (``J_r`` the right
Jacobian of SE(2)'s Exp), so ``Σ = dt² J_r Σ_ξ J_rᵀ`` makes the two costs agree to first order
in the residual; the difference left is measured by ``real_logs.py`` (costs of both models at
the same values).
"""

from __future__ import annotations

import time

import numpy as np
from _woods import DT, WoodsLog, landmark_from_reading

PRIOR_STD = 1e-6  # x0 is held (roamfree holds it exactly)


def gtsam():
    import gtsam as g

    return g


def X(k: int) -> int:
    return gtsam().symbol("x", k)


def L(j: int) -> int:
    return gtsam().symbol("l", j)


class WoodsFactors:
    """Factory of the native GTSAM factors of the Woods model (noise models built once)."""

    def __init__(self, log: WoodsLog, huber: float | None):
        g = gtsam()
        self.log = log
        self.T = g.Pose2(log.d, 0.0, 0.0)
        self.T_inv = self.T.inverse()
        self.ad = self.T_inv.AdjointMap()
        self.twist_cov = np.diag(log.twist_cov)
        base = g.noiseModel.Diagonal.Sigmas(np.sqrt([log.b_var, log.r_var]))
        self.rb_noise = (
            base if huber is None else g.noiseModel.Robust.Create(g.noiseModel.mEstimator.Huber.Create(huber), base)
        )
        self.prior_noise = g.noiseModel.Isotropic.Sigma(3, PRIOR_STD)

    def sensor_pose(self, pose) -> object:
        """s = x ∘ T of a planar robot pose [x, y, θ]."""
        return gtsam().Pose2(*pose).compose(self.T)

    def robot_pose(self, s) -> np.ndarray:
        x = s.compose(self.T_inv)
        return np.array([x.x(), x.y(), x.theta()])

    def odometry_delta(self, k: int):
        """M_s of the reading of step k, laser frame: T⁻¹ Exp(dt [v, 0, ω]) T."""
        g = gtsam()
        return self.T_inv.compose(g.Pose2.Expmap(np.array([self.log.v[k], 0.0, self.log.w[k]]) * DT)).compose(self.T)

    def odometry(self, k: int):
        """BetweenFactorPose2 s_k → s_{k+1} of the reading of step k."""
        g = gtsam()
        xi = np.array([self.log.v[k], 0.0, self.log.w[k]]) * DT
        jr = g.Pose2.ExpmapDerivative(xi)
        cov = self.ad @ (DT**2 * jr @ self.twist_cov @ jr.T) @ self.ad.T
        return g.BetweenFactorPose2(X(k), X(k + 1), self.odometry_delta(k), g.noiseModel.Gaussian.Covariance(cov))

    def range_bearing(self, i: int):
        g = gtsam()
        k, j = int(self.log.rb_k[i]), int(self.log.rb_id[i])
        rng, bearing = self.log.rb_z[i]
        return g.BearingRangeFactor2D(X(k), L(j), g.Rot2(bearing), float(rng), self.rb_noise)

    def prior(self):
        g = gtsam()
        return g.PriorFactorPose2(X(0), self.sensor_pose(self.log.truth[0]), self.prior_noise)

    def landmark_guess(self, s_k, i: int) -> np.ndarray:
        return landmark_from_reading(self.log, self.robot_pose(s_k), self.log.rb_z[i])


def batch_graph(log: WoodsLog, huber: float | None, initial_poses=None):
    """The whole log's graph and its initial values: dead reckoning (or ``initial_poses``,
    planar robot poses) and each landmark where its first reading puts it."""
    g = gtsam()
    f = WoodsFactors(log, huber)
    graph = g.NonlinearFactorGraph()
    values = g.Values()
    graph.add(f.prior())
    s = f.sensor_pose(log.truth[0])
    values.insert(X(0), s)
    seen = set()
    for k in range(log.steps):
        if k > 0:
            graph.add(f.odometry(k - 1))
            s = f.sensor_pose(initial_poses[k]) if initial_poses is not None else s.compose(f.odometry_delta(k - 1))
            values.insert(X(k), s)
        sl = log.readings_at(k)
        for i in range(sl.start, sl.stop):
            j = int(log.rb_id[i])
            if j not in seen:
                values.insert(L(j), f.landmark_guess(s, i))
                seen.add(j)
            graph.add(f.range_bearing(i))
    return graph, values, f


def split_graphs(log: WoodsLog, huber: float | None):
    """(odometry graph, range-bearing graph): the parts of the model, to price them apart."""
    g = gtsam()
    f = WoodsFactors(log, huber)
    odo, rb = g.NonlinearFactorGraph(), g.NonlinearFactorGraph()
    for k in range(log.steps - 1):
        odo.add(f.odometry(k))
    for i in range(len(log.rb_k)):
        rb.add(f.range_bearing(i))
    return odo, rb, f


def values_of(f: WoodsFactors, X_planar: np.ndarray, landmarks: dict):
    """GTSAM values (laser poses, landmarks) of planar robot poses and landmarks."""
    g = gtsam()
    values = g.Values()
    for k, pose in enumerate(X_planar):
        values.insert(X(k), f.sensor_pose(pose))
    for j, lj in landmarks.items():
        values.insert(L(j), np.asarray(lj, dtype=float)[:2])
    return values


def read_values(f: WoodsFactors, values, steps: int, landmark_ids) -> tuple[np.ndarray, dict]:
    """Planar robot poses (steps, 3) and landmarks {j: [x, y]} out of GTSAM values."""
    P = np.array([f.robot_pose(values.atPose2(X(k))) for k in range(steps)])
    return P, {j: np.asarray(values.atPoint2(L(j))) for j in landmark_ids}


def run_online(log: WoodsLog, kind: str, lag: float | None = 10.0, huber: float | None = 1.345, rec=None, track=False):
    """A GTSAM smoother fed step by step, one ``update`` per 0.1 s step (see ``real_logs.py``).

    ``kind``: ``"batch"`` (BatchFixedLagSmoother, Levenberg-Marquardt to GTSAM's default
    convergence every update), ``"isam2"`` (IncrementalFixedLagSmoother, default ISAM2Params)
    or ``"isam2-full"`` (no marginalization, relinearized every update with threshold 0.001:
    the causal full-history reference). Landmark timestamps are refreshed every update, so
    they are never marginalized (roamfree's landmarks are constant parameters, never
    marginalized either). The timed section is ``update`` plus ``calculateEstimate``.
    """
    g = gtsam()
    f = WoodsFactors(log, huber)
    if kind == "batch":
        smoother = g.BatchFixedLagSmoother(lag, g.LevenbergMarquardtParams())
    else:
        params = g.ISAM2Params()
        if kind == "isam2-full":
            params.relinearizeSkip = 1
            params.setRelinearizeThreshold(0.001)
            lag = 1e9
        smoother = g.IncrementalFixedLagSmoother(lag, params)
    seen = set()
    s_prev = None
    for k in range(log.steps):
        graph, values, stamps = g.NonlinearFactorGraph(), g.Values(), {}
        t = float(log.t[k])
        if k == 0:
            graph.add(f.prior())
            s = f.sensor_pose(log.truth[0])
        else:
            graph.add(f.odometry(k - 1))
            s = s_prev.compose(f.odometry_delta(k - 1))
        values.insert(X(k), s)
        stamps[X(k)] = t
        sl = log.readings_at(k)
        for i in range(sl.start, sl.stop):
            j = int(log.rb_id[i])
            if j not in seen:
                values.insert(L(j), f.landmark_guess(s, i))
                seen.add(j)
            graph.add(f.range_bearing(i))
        for j in seen:
            stamps[L(j)] = t
        start = time.perf_counter()
        result = smoother.update(graph, values, stamps)
        est = smoother.calculateEstimate()
        elapsed = time.perf_counter() - start
        s_prev = est.atPose2(X(k))
        rec.ks.append(k)
        rec.newest.append(f.robot_pose(s_prev))
        rec.add.append(0.0)
        rec.solve.append(elapsed)
        rec.iterations.append(result.getIterations())
        rec.capped.append(kind == "batch" and result.getIterations() >= 100)
        if track:
            for j in seen:
                rec.landmark_history.setdefault(j, []).append((k, np.asarray(est.atPoint2(L(j)))))
        yield
    est = smoother.calculateEstimate()
    rec.landmarks = {j: np.asarray(est.atPoint2(L(j))) for j in seen}
    return rec
