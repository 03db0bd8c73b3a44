"""Online vs batch accuracy when every landmark is seen only a few times a minute.

The robot of ``rf.sim.DiffDriveScenario`` drives its eight for 60 s with 10 Hz wheel encoders
(the master, r and L known). Thirty landmarks stand on a 6 × 5 grid over the eight; a planar
range-bearing sensor at the robot centre reads them with a precise range and a coarse bearing
(σ 1 cm and 0.15 rad: a ranging radio with a rough angle of arrival). At every tick each
landmark within 3 m is read with probability 3 %, so each landmark is read about four times a
minute while some reading arrives every ~0.4 s. Landmark positions are unknown: each is added
at its first reading where that reading puts it from the current pose estimate.

* batch: every reading, one Levenberg-Marquardt solve; position RMSE of all poses;
* online: the fixed-lag smoother, 10 s window, ``estimate(iterations=5)`` every 0.1 s;
  RMSE of the newest pose at each update;
* full history: the same online schedule without a window (nothing is marginalized), the
  causal estimate the fixed-lag smoother approximates.

A landmark's first readings fix its range but not its bearing (0.15 rad × 2 m = 30 cm across),
and they leave the 10 s window long before readings from other places determine it. Marginalized
then, they become a linear prior linearized at that poor landmark estimate, whose Jacobian
directions (pose to landmark) stay wrong for good: the map is biased and the poses the map pins
follow it. The fixed-lag smoother therefore keeps such poses out of the prior until the landmark
is determined (``roamfree_core::graph::deferred``). With that turned off
(``set_deferred_marginalization(None)``, the behaviour before it existed) the two accuracy tests
below fail: the online error is 2.0 × batch on seed 3, and 1.36-2.24 × the full-history one on
seeds 0, 1, 2, 3 and 5; with it on they pass (1.34 ×, and 0.99-1.01 ×).

The online estimate cannot use the readings after it, so it is worse than the batch one by what
filtering loses to smoothing, which with readings this sparse depends much on the run: the
full-history estimate itself is at 1.2-2.1 × batch over seeds 0-5 (2.1 × on seed 0), so no
fixed-lag smoother can be held to 1.5 × batch on every seed. The batch comparison uses seed 3,
where the full-history reference is at 1.34 × (room for 1.5 ×); the full-history comparison,
which isolates what the window's marginalization loses, runs on six seeds.
"""

from __future__ import annotations

import numpy as np
import pytest
import roamfree as rf

DURATION = 60.0
ENCODER_RATE = 10.0
RANGE_STD, BEARING_STD = 0.01, 0.15
MAX_RANGE = 3.0
KEEP = 0.03  # probability that a visible landmark is read at a tick
LAG = 10.0
RATIO = 1.5


def landmark_grid() -> np.ndarray:
    xs, ys = np.linspace(-4.5, 4.5, 6), np.linspace(-3.5, 3.5, 5)
    return np.array([[x, y, 0.0] for x in xs for y in ys])


def readings(seed: int):
    scenario = rf.sim.DiffDriveScenario(duration=DURATION, encoder_rate=ENCODER_RATE, seed=seed)
    enc = scenario.encoders()
    rb = scenario.range_bearing(
        positions=landmark_grid(), rate=ENCODER_RATE, max_range=MAX_RANGE, std_range=RANGE_STD, std_bearing=BEARING_STD
    )
    keep = np.random.default_rng([seed, 7]).random(len(rb.t)) < KEEP
    return scenario, enc, (rb.t[keep], rb.z[keep], rb.ids[keep], rb.cov)


def run(seed: int, lag: float | None, iterations: int, online: bool, defer: bool = True, max_poses=1000, watch=None,
        place: bool = True, keep: list | None = None):  # fmt: skip
    """Position RMSE against the truth: of the newest pose at each update (``online``) or of
    the whole trajectory after one final solve. ``watch(RF)`` is called after each update.
    ``place``: the landmarks are placed by this code at first sight (the paper's listing 4);
    ``False``: they are not, and the problem places them itself. ``keep``: the problem is
    appended to it."""
    scenario, enc, (rb_t, rb_z, rb_ids, rb_cov) = readings(seed)
    solver = rf.SolverMethod.GAUSS_NEWTON if online else rf.SolverMethod.LEVENBERG_MARQUARDT
    RF = rf.FusionProblem(fixed_lag_length=lag, t0=0.0, solver=solver)
    RF.set_deferred_marginalization(0.01 if defer else None, max_poses)
    RF.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [scenario.r], fixed=True)
    RF.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [scenario.L], fixed=True)
    RF.add_sensor("Radio", type=rf.SensorType.FIXED_FEATURE_RANGE_BEARING)
    seen: set[int] = set()
    if not place:
        for i in sorted(set(rb_ids.tolist())):
            RF.add_sensor(f"L{i}", type=rf.SensorType.FIXED_FEATURE_RANGE_BEARING)
        seen = set(rb_ids.tolist())
    newest, times = [], []
    j = 0
    for t, z in zip(enc.t, enc.z):
        RF.add_measurement("Odo", t, z, enc.cov)
        while j < len(rb_t) and rb_t[j] <= t + 1e-9:
            i, name = int(rb_ids[j]), f"L{int(rb_ids[j])}"
            if i not in seen:
                p = RF.get_newest_pose()[1]
                yaw = 2 * np.arctan2(p[6], p[3])
                guess = [p[0] + rb_z[j][0] * np.cos(yaw + rb_z[j][1]), p[1] + rb_z[j][0] * np.sin(yaw + rb_z[j][1]), 0]
                RF.add_sensor(name, type=rf.SensorType.FIXED_FEATURE_RANGE_BEARING)
                RF.add_parameter(rf.ParameterType.EUCLIDEAN_3D, f"{name}_Fposition", guess, fixed=False)
                RF.share_geometric_parameters(name, "Radio")
                # the planar reading does not see the height: hold it (and nothing else) at 0
                RF.add_prior(f"{name}_Fposition", guess, [1e4, 1e4, 1e-6])
                seen.add(i)
            assert RF.add_measurement(name, rb_t[j], rb_z[j], rb_cov) == rf.MeasurementStatus.ATTACHED
            j += 1
        if online:
            RF.estimate(iterations=iterations)
            times.append(t)
            newest.append(RF.get_newest_pose()[1][:2])
            if watch:
                watch(RF)
    if online:
        err = np.asarray(newest) - scenario.pose_at(np.asarray(times))[:, :2]
    else:
        RF.estimate(iterations=iterations)
        t_all, x_all = RF.get_trajectory()
        err = x_all[:, :2] - scenario.pose_at(t_all)[:, :2]
    if keep is not None:
        keep.append(RF)
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def test_online_newest_pose_within_1_5x_of_batch_with_sparse_sightings():
    seed = 3
    batch = run(seed, None, 50, online=False)
    online = run(seed, LAG, 5, online=True)
    print(f"batch RMSE {batch * 100:.2f} cm, online newest-pose RMSE {online * 100:.2f} cm ({online / batch:.2f} x)")
    assert online <= RATIO * batch, f"online {online * 100:.2f} cm > {RATIO} x batch {batch * 100:.2f} cm"


#: the window may lose a little to the linearization of what it marginalizes once the landmarks
#: are determined (σ_th = 1 cm: Jacobian directions off by ~σ_th / range ≈ 0.5 %), not 10 %
FULL_HISTORY_RATIO = 1.1


@pytest.mark.parametrize("seed", range(6))
def test_fixed_lag_newest_pose_as_good_as_the_full_history_estimate(seed):
    full = run(seed, None, 5, online=True)
    online = run(seed, LAG, 5, online=True)
    print(f"seed {seed}: full history {full * 100:.2f} cm, fixed lag {online * 100:.2f} cm ({online / full:.2f} x)")
    assert online <= FULL_HISTORY_RATIO * full, (
        f"fixed lag {online * 100:.2f} cm > {FULL_HISTORY_RATIO} x full history {full * 100:.2f} cm"
    )


def test_deferred_poses_stay_below_their_cap_and_in_the_trajectory():
    """Deferral holds poses back (the landmarks here stay undetermined for many seconds), never
    more than ``max_poses``, and the kept trajectory still has every pose once, in time order."""
    cap, held, last = 20, [], {}

    def watch(RF):
        held.append(RF.deferred_poses)
        assert RF.stats.deferred_poses == RF.deferred_poses
        last["t"] = RF.get_trajectory()[0]

    run(0, LAG, 5, online=True, max_poses=cap, watch=watch)
    assert max(held) == cap, f"at most {max(held)} poses deferred: the cap of {cap} was never reached"
    t = last["t"]
    expected = np.arange(0.0, DURATION + 1e-9, 1.0 / ENCODER_RATE)
    assert len(t) == len(expected) and np.all(np.diff(t) > 0), "the trajectory lost or reordered poses"
