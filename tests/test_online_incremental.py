"""The incremental method (``SolverMethod.INCREMENTAL``) in the fixed-lag smoother, against the
simulator's truth and against Gauss-Newton on the same readings.

The robot of ``rf.sim.DiffDriveScenario`` drives its eight for 30 s with 10 Hz wheel encoders
(the master, r and L known) past a 6 × 5 grid of landmarks whose positions are unknown (the
problem places each where its first reading puts it from the current pose estimate); a planar
range-bearing sensor reads those within 3 m at 5 Hz (σ 2 cm, 0.02 rad). A 5 s window, one
``estimate(iterations=5)`` per tick.

What must hold:

* accuracy: the newest pose's position error, RMS over the run, within 10 % of Gauss-Newton's.
  The two minimise the same readings; the incremental one's Jacobians are stale by at most the
  relinearization threshold (1 cm, 0.01 rad), which moves its answer by a fraction of that per
  unit of the error's own size: ~1 % of the error, so 10 % is a loose bound that a wrong model
  (a stale gradient, a dropped factor) exceeds at once;
* work: an update relinearizes the new edges and those of what moved, a small part of the
  window. Each tick brings one encoder edge and the landmark readings of 0.1 s (about 1-2); the
  pose estimates of the newest few seconds move by more than the threshold as the readings come.
  The median over the run must stay under a quarter of the window's edges (Gauss-Newton: all of
  them, every iteration), and most updates must end after one solve, by the relinearization rule.
"""

from __future__ import annotations

import numpy as np
import roamfree as rf

DURATION = 30.0
RATE = 10.0
LAG = 5.0
RANGE_STD, BEARING_STD = 0.02, 0.02
MAX_RANGE = 3.0
READING_RATE = 5.0


def landmark_grid() -> np.ndarray:
    xs, ys = np.linspace(-4.5, 4.5, 6), np.linspace(-3.5, 3.5, 5)
    return np.array([[x, y, 0.0] for x in xs for y in ys])


def run(solver: rf.SolverMethod, seed: int = 4):
    """Newest-pose position errors (m) at every update, and the stats of every update."""
    scenario = rf.sim.DiffDriveScenario(duration=DURATION, encoder_rate=RATE, seed=seed)
    enc = scenario.encoders()
    rb = scenario.range_bearing(
        positions=landmark_grid(), rate=READING_RATE, max_range=MAX_RANGE, std_range=RANGE_STD, std_bearing=BEARING_STD
    )
    RF = rf.FusionProblem(fixed_lag_length=LAG, t0=0.0, solver=solver, keep_history=False)
    RF.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [scenario.r], fixed=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [scenario.L], fixed=True)
    RF.add_sensor("Radio", type=rf.SensorType.FIXED_FEATURE_RANGE_BEARING)
    for i in sorted(set(rb.ids.tolist())):
        # no position given: the problem places each landmark at its first reading
        RF.add_sensor(f"L{i}", type=rf.SensorType.FIXED_FEATURE_RANGE_BEARING)
    errors, stats, j = [], [], 0
    for t, z in zip(enc.t, enc.z):
        RF.add_measurement("Odo", t, z, enc.cov)
        while j < len(rb.t) and rb.t[j] <= t + 1e-9:
            name = f"L{int(rb.ids[j])}"
            assert RF.add_measurement(name, rb.t[j], rb.z[j], rb.cov) == rf.MeasurementStatus.ATTACHED
            j += 1
        RF.estimate(iterations=5)
        t_newest, x = RF.get_newest_pose()
        errors.append(np.linalg.norm(x[:2] - scenario.pose_at(t_newest)[:2]))
        stats.append(RF.stats)
    return np.asarray(errors), stats


def rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e**2)))


def test_incremental_tracks_as_well_as_gauss_newton_at_a_fraction_of_the_linearizations():
    gauss_newton, _ = run(rf.SolverMethod.GAUSS_NEWTON)
    incremental, stats = run(rf.SolverMethod.INCREMENTAL)
    print(
        f"newest-pose RMS error: Gauss-Newton {rms(gauss_newton) * 100:.2f} cm, incremental {rms(incremental) * 100:.2f} cm"
    )
    assert rms(incremental) <= 1.1 * rms(gauss_newton), (rms(incremental), rms(gauss_newton))

    full = [s for s in stats if s.edges > 0 and s.iterations > 0][int(LAG * RATE) :]  # once the window is full
    share = np.median([s.relinearized_edges / s.edges for s in full])
    one_solve = np.mean([s.iterations == 1 and s.termination == "linearization_converged" for s in full])
    print(f"median share of the edges relinearized {share:.3f}; updates ended after one solve {one_solve:.2f}")
    assert share < 0.25, share
    assert one_solve > 0.5, one_solve
    assert all(s.method == "INCREMENTAL" for s in full)
