"""Consistency of the fixed-lag smoother over the whole run: Monte-Carlo NEES of the newest pose.

The robot of ``rf.sim.DiffDriveScenario`` drives its eight past a 6 × 5 grid of landmarks
whose positions are unknown: each is added at its first reading where that reading puts it from
the current pose estimate. The master is a ``GENERIC_ODOMETER`` at 10 Hz reading the true body
twist of each interval plus white Gaussian noise on all six components, with the covariance it
is given: the model is then exactly the simulation's, in every degree of freedom. (The wheel
encoders' no-slip constraints would not do: the simulated robot never slips, so their σ makes
the covariance conservative by construction and the NEES comes out near 2 of 3 — measured.) A
planar range-bearing sensor at the robot centre reads every landmark within 3 m at 2 Hz (σ 5 cm,
0.05 rad). The fixed-lag smoother (3 s window, ``estimate(iterations=5)`` every 0.2 s) runs over
12 s, so the window slides ~45 times and every landmark's information passes through marginal
priors: what the test checks is what those priors keep.

At every ``EVERY``-th update u of run r the newest pose's error e (against the simulator's
truth, on the tangent of ``get_pose_covariance``, 6-D: dof n = 6) is weighed by its reported
covariance P: ``ε_{r,u} = eᵀ P⁻¹ e``.

The bounds. If the estimator is consistent (unbiased, P its error covariance, Gaussian), the
ε_{r,u} of R independent runs are χ²(n) and ``R ε̄_u = Σ_r ε_{r,u}`` is χ²(nR): the average over
runs at one update lies in ``[χ²_{nR}(α/2), χ²_{nR}(1 − α/2)] / R`` with probability 1 − α
(Bar-Shalom, Li & Kirubarajan 2001, § 5.4). Here R = 20, nR = 120, α = 1 %: [4.19, 8.18]. The
mean of ε̄_u over the U sampled updates is an average of U variables with that distribution,
correlated in time; its variance is at most the variance of one (Cauchy-Schwarz), so it is held
to the same interval (conservative). And the updates are held to it one by one, allowing 10 %
of them outside (1 % expected, more since neighbouring updates are correlated).

What makes it fail: a covariance that is too small for the error (information counted twice,
e.g. a marginal prior whose information is scaled up, or readings weighed with a too-small σ)
pushes ε̄ above 8.18; a biased estimate (a prior linearized at a wrong point and pinning the
poses to it) does too; a covariance too large (information dropped) pulls ε̄ below 4.19.
Quantiles by the Wilson-Hilferty approximation (relative error below 10⁻³ at 120 dof).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import roamfree as rf

RUNS = 20
DURATION = 12.0
ODOMETER_RATE = 10.0
#: σ of the odometer's [v_x, v_y, v_z] (m/s) and [ω_x, ω_y, ω_z] (rad/s)
ODOMETER_STD = np.array([0.05, 0.02, 0.02, 0.02, 0.02, 0.05])
READING_RATE = 2.0
RANGE_STD, BEARING_STD = 0.05, 0.05
MAX_RANGE = 3.0
LAG = 3.0
ITERATIONS = 5
UPDATE_EVERY = 2  # odometer ticks per update (0.2 s)
EVERY = 2  # NEES at every 2nd update (0.4 s)
START = 1.0  # s: the first sample (the window has a few poses)
DOF = 6
ALPHA = 0.01
OUTSIDE = 0.10


def chi2_quantile(p: float, dof: int) -> float:
    """Wilson-Hilferty: χ²_k(p) ≈ k (1 − 2/(9k) + z_p √(2/(9k)))³, z_p the normal quantile."""
    z = math.sqrt(2.0) * _erfinv(2.0 * p - 1.0)
    c = 2.0 / (9.0 * dof)
    return dof * (1.0 - c + z * math.sqrt(c)) ** 3


def _erfinv(y: float) -> float:
    # Newton on erf from a rough start: quadratic convergence, a few steps suffice
    x = 0.0
    for _ in range(60):
        x -= (math.erf(x) - y) / (2.0 / math.sqrt(math.pi) * math.exp(-x * x))
    return x


def landmark_grid() -> np.ndarray:
    xs, ys = np.linspace(-4.5, 4.5, 6), np.linspace(-3.5, 3.5, 5)
    return np.array([[x, y, 0.0] for x in xs for y in ys])


def tangent_error(x, truth) -> np.ndarray:
    """[dp, dθ] with x = [truth_p + dp, truth_q ⊗ exp(dθ)] (the covariance's tangent)."""
    dp = x[:3] - truth[:3]
    qw, qv = truth[3], -truth[4:]  # conj(truth)
    w2, v2 = x[3], x[4:]
    q = np.concatenate([[qw * w2 - qv @ v2], qw * v2 + w2 * qv + np.cross(qv, v2)])
    q = q if q[0] >= 0 else -q
    n = np.linalg.norm(q[1:])
    dtheta = np.zeros(3) if n < 1e-15 else 2 * np.arctan2(n, q[0]) * q[1:] / n
    return np.concatenate([dp, dtheta])


def run(seed: int, solver: rf.SolverMethod = rf.SolverMethod.GAUSS_NEWTON, fej: bool | None = None) -> list[float]:
    """ε of the newest pose at every EVERY-th update after START of one run, by ``solver``
    (first-estimate Jacobians as ``fej`` says; ``None``: the library's default)."""
    scenario = rf.sim.DiffDriveScenario(duration=DURATION, encoder_rate=ODOMETER_RATE, seed=1000 + seed)
    odo_t = scenario.tick_times[1:]
    v, w = scenario.body_twist_at(odo_t)
    noise = np.random.default_rng([seed, 11]).standard_normal((len(odo_t), 6)) * ODOMETER_STD
    odo_z = np.hstack([v, w]) + noise
    odo_cov = ODOMETER_STD**2
    rb = scenario.range_bearing(
        positions=landmark_grid(), rate=READING_RATE, max_range=MAX_RANGE, std_range=RANGE_STD, std_bearing=BEARING_STD
    )
    RF = rf.FusionProblem(fixed_lag_length=LAG, t0=0.0, keep_history=False, solver=solver)
    if fej is not None:
        RF.first_estimate_jacobians = fej
    RF.add_sensor("Odo", type=rf.SensorType.GENERIC_ODOMETER, master=True)
    RF.add_sensor("Radio", type=rf.SensorType.FIXED_FEATURE_RANGE_BEARING)
    seen: set[int] = set()
    nees, j, update = [], 0, 0
    for tick, (t, z) in enumerate(zip(odo_t, odo_z), start=1):
        RF.add_measurement("Odo", float(t), z, odo_cov)
        while j < len(rb.t) and rb.t[j] <= t + 1e-9:
            i, name = int(rb.ids[j]), f"L{int(rb.ids[j])}"
            if i not in seen:
                p = RF.get_newest_pose()[1]
                yaw = 2 * np.arctan2(p[6], p[3])
                guess = [p[0] + rb.z[j][0] * np.cos(yaw + rb.z[j][1]), p[1] + rb.z[j][0] * np.sin(yaw + rb.z[j][1]), 0]
                RF.add_sensor(name, type=rf.SensorType.FIXED_FEATURE_RANGE_BEARING)
                RF.add_parameter(rf.ParameterType.EUCLIDEAN_3D, f"{name}_Fposition", guess, fixed=False)
                RF.share_geometric_parameters(name, "Radio")
                # the planar reading does not see the height: hold it (and nothing else) at 0
                RF.add_prior(f"{name}_Fposition", guess, [1e4, 1e4, 1e-6])
                seen.add(i)
            assert RF.add_measurement(name, rb.t[j], rb.z[j], rb.cov) == rf.MeasurementStatus.ATTACHED
            j += 1
        if tick % UPDATE_EVERY:
            continue
        RF.estimate(iterations=ITERATIONS)
        update += 1
        if t >= START - 1e-9 and update % EVERY == 0:
            t_newest, x = RF.get_newest_pose()
            P = RF.get_pose_covariance(t_newest)
            e = tangent_error(x, scenario.pose_at(t_newest))
            nees.append(float(e @ np.linalg.solve(P, e)))
    return nees


#: the methods the bounds hold for: Gauss-Newton as set up by default, and the incremental
#: method with its linearization points pinned at the first estimates (solve/relinearization.rs)
CONFIGURATIONS = {
    "gauss-newton": (rf.SolverMethod.GAUSS_NEWTON, None),
    "incremental-first-estimates": (rf.SolverMethod.INCREMENTAL, True),
}


@pytest.mark.parametrize("configuration", sorted(CONFIGURATIONS))
def test_newest_pose_nees_over_the_whole_run_is_within_the_chi_square_bounds(configuration):
    solver, fej = CONFIGURATIONS[configuration]
    eps = np.array([run(seed, solver, fej) for seed in range(RUNS)])  # (runs, sampled updates)
    low = chi2_quantile(ALPHA / 2, DOF * RUNS) / RUNS
    high = chi2_quantile(1 - ALPHA / 2, DOF * RUNS) / RUNS
    per_update = eps.mean(axis=0)
    overall = float(per_update.mean())
    outside = float(np.mean((per_update < low) | (per_update > high)))
    print(
        f"NEES (dof {DOF}, {RUNS} runs, {eps.shape[1]} updates each): mean {overall:.2f}, bounds [{low:.2f}, {high:.2f}], "
        f"per-update min {per_update.min():.2f} max {per_update.max():.2f}, {outside * 100:.0f} % outside"
    )
    assert low < overall < high, f"average NEES {overall:.2f} outside [{low:.2f}, {high:.2f}]"
    assert outside <= OUTSIDE, (
        f"{outside * 100:.0f} % of the updates have their average NEES outside [{low:.2f}, {high:.2f}]: "
        f"{np.round(per_update, 2).tolist()}"
    )
