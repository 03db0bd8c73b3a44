"""roamfree.sim's kinematic vehicles (sim/vehicles.py, sim/trajectories.py) against references
written here.

* the generic planar-twist scenario: a constant twist gives the closed-form circle, a purely
  sideways one a straight line sideways;
* every vehicle's ground truth moves with the twist its own noise-free readings mean, by the
  vehicle's forward kinematics written out here (bicycle model, skid-steer with slip, mecanum
  and three-wheel omni from wheel geometry) and the trajectory's velocity taken by finite
  differences of ``pose_at`` (not from the integrator);
* the documented noise: exactly ``std * N(0, 1)`` on top of the truth, reproducible,
  independent between sensor names, with the right covariance;
* bad arguments raise ValueError naming the argument.
"""

from __future__ import annotations

import numpy as np
import pytest
from roamfree import sim


def _heading(poses):
    return 2.0 * np.arctan2(poses[..., 6], poses[..., 3])


def _body_velocity(scenario, t, h=1e-6):
    """Body-frame [v_x, v_y, omega] of the true trajectory at t, by central differences."""
    before, after = scenario.pose_at(t - h), scenario.pose_at(t + h)
    world = (after[:, :2] - before[:, :2]) / (2 * h)
    psi = _heading(scenario.pose_at(t))
    c, s = np.cos(psi), np.sin(psi)
    vx, vy = c * world[:, 0] + s * world[:, 1], -s * world[:, 0] + c * world[:, 1]
    dpsi = np.angle(np.exp(1j * (_heading(after) - _heading(before))))
    return np.stack([vx, vy, dpsi / (2 * h)], axis=-1)


def _midpoints(scenario, every=7):
    return scenario.tick_times[:-1][::every] + 0.5 * scenario.dt


# --- the generic scenario ---------------------------------------------------------------


def test_a_constant_twist_drives_the_closed_form_circle():
    vx, vy, w = 0.8, 0.3, 0.5
    scenario = sim.PlanarTwistScenario(twist=lambda t: (vx, vy, w), duration=10.0, rate=10.0)
    t = np.linspace(0.0, 10.0, 37)
    poses = scenario.pose_at(t)
    # ∫ R(w s) [vx, vy] ds = [(sin wt vx − (1 − cos wt) vy)/w, ((1 − cos wt) vx + sin wt vy)/w]
    want_x = (np.sin(w * t) * vx - (1 - np.cos(w * t)) * vy) / w
    want_y = ((1 - np.cos(w * t)) * vx + np.sin(w * t) * vy) / w
    np.testing.assert_allclose(poses[:, 0], want_x, atol=1e-12)
    np.testing.assert_allclose(poses[:, 1], want_y, atol=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (_heading(poses) - w * t))), 0.0, atol=1e-12)
    assert np.all(poses[:, 2] == 0) and np.all(poses[:, 4:6] == 0)


def test_a_sideways_twist_moves_sideways_without_turning():
    scenario = sim.PlanarTwistScenario(twist=lambda t: (0.0, -0.5, 0.0), duration=4.0, rate=5.0)
    np.testing.assert_allclose(scenario.pose_at(4.0), [0.0, -2.0, 0.0, 1.0, 0.0, 0.0, 0.0], atol=1e-12)


def test_the_twist_is_held_per_interval_at_its_midpoint_value():
    scenario = sim.PlanarTwistScenario(twist=lambda t: (1.0 + t, 0.0 * t, 0.1 * t), duration=2.0, rate=4.0)
    np.testing.assert_allclose(
        scenario.twist_at([0.1, 0.25, 0.26, 2.0]), [[1.125, 0, 0.0125]] * 2 + [[1.375, 0, 0.0375], [2.875, 0, 0.1875]]
    )


# --- every vehicle: the truth moves as its noise-free readings say -------------------------


def _ackermann_twist(scenario):
    speed, steer = scenario.true_readings().T
    v = scenario.kv * speed
    return np.stack([v, 0 * v, v * np.tan(scenario.ks * steer + scenario.delta0) / scenario.wheelbase], axis=-1)


def _skid_steer_twist(scenario):
    left, right = scenario.true_wheel_speeds().T
    v = scenario.slip * scenario.r / 2 * (right + left)
    return np.stack([v, 0 * v, scenario.r / scenario.B * (right - left)], axis=-1)


def _omni_twist(scenario):
    z = scenario.true_wheel_speeds()
    r, g = scenario.r, scenario.geometry
    if scenario.layout == "mecanum":
        fl, fr, rl, rr = z.T
        return np.stack(
            [r / 4 * (fl + fr + rl + rr), r / 4 * (-fl + fr + rl - rr), r / (4 * g) * (-fl + fr - rl + rr)], axis=-1
        )
    # three wheels: solve the 3x3 system built from the wheel positions and drive directions
    rows = [[-np.sin(th), np.cos(th), g] for th in np.radians([90.0, 210.0, 330.0])]
    return np.linalg.solve(np.array(rows), (r * z).T).T


VEHICLES = [
    (sim.AckermannScenario(duration=20.0, seed=3), _ackermann_twist),
    (sim.SkidSteerScenario(duration=20.0, seed=3), _skid_steer_twist),
    (sim.OmniScenario(duration=20.0, seed=3, layout="mecanum"), _omni_twist),
    (sim.OmniScenario(duration=20.0, seed=3, layout="omni3", geometry=0.25), _omni_twist),
]


@pytest.mark.parametrize("scenario,forward_kinematics", VEHICLES, ids=["ackermann", "skid", "mecanum", "omni3"])
def test_ground_truth_moves_with_the_twist_of_the_noise_free_readings(scenario, forward_kinematics):
    twist = forward_kinematics(scenario)
    np.testing.assert_allclose(twist, scenario.interval_twist, atol=1e-10)
    every = 7
    np.testing.assert_allclose(_body_velocity(scenario, _midpoints(scenario, every)), twist[::every], atol=1e-6)
    # and the motion is rich enough to calibrate from: it moves and turns both ways
    assert twist[:, 0].max() > 0.3 and twist[:, 2].min() < -0.1 and twist[:, 2].max() > 0.1


def test_vehicles_start_from_rest_and_the_car_crosses_its_low_speed_steering_regime():
    car = sim.AckermannScenario(duration=10.0)
    speed = car.true_readings()[:, 0]
    assert speed[0] < 0.01 and np.any(speed < 0.1) and speed.max() > 2.0
    assert np.abs(car.true_readings()[:, 1]).max() < 0.6  # rad: a car's steering range


def test_a_stopping_car_stands_still_while_its_steering_keeps_moving():
    car = sim.AckermannScenario(duration=20.0, stop=(8.0, 4.0))
    still = car.pose_at(np.linspace(8.0, 12.0, 9))
    np.testing.assert_allclose(still - still[0], 0.0, atol=1e-12)
    at_rest = (car.tick_times[1:] > 8.0) & (car.tick_times[1:] <= 12.0)
    speed, steer = car.true_readings()[at_rest].T
    assert np.all(speed == 0) and np.ptp(steer) > 0.2
    assert car.true_readings()[car.tick_times[1:] > 15.0, 0].min() > 1.0, "it drives off again"


def test_omni_base_moves_sideways_too():
    base = sim.OmniScenario(duration=20.0)
    assert np.abs(base.interval_twist[:, 1]).max() > 0.3


# --- noise --------------------------------------------------------------------------------


def test_noise_is_std_times_a_reproducible_private_standard_normal():
    car = sim.AckermannScenario(duration=30.0, seed=5)
    clean = car.readings(std_speed=0.0, std_steer=0.0)
    noisy = car.readings(std_speed=0.05, std_steer=0.003)
    unit = car.readings(std_speed=1.0, std_steer=1.0)
    np.testing.assert_allclose(noisy.z - clean.z, (unit.z - clean.z) * [0.05, 0.003], atol=1e-12)
    np.testing.assert_array_equal(noisy.z, car.readings().z)  # defaults, and reproducible
    np.testing.assert_array_equal(noisy.cov, np.diag([0.05**2, 0.003**2]))
    np.testing.assert_array_equal(clean.z, car.true_readings())
    assert not np.array_equal(car.readings(name="other").z, noisy.z)
    # over 600 draws the sample std is within 10 % of the stated one (a 3.5-sigma band)
    std = (unit.z - clean.z).std(axis=0)
    assert np.all(np.abs(std - 1.0) < 0.1), std


@pytest.mark.parametrize(
    "scenario", [sim.SkidSteerScenario(duration=30.0), sim.OmniScenario(duration=30.0, layout="omni3")]
)
def test_wheel_encoders_carry_the_stated_noise(scenario):
    readings = scenario.encoders(std=0.05)
    residual = readings.z - scenario.true_wheel_speeds()
    assert np.all(np.abs(residual.std(axis=0) / 0.05 - 1.0) < 0.1)
    np.testing.assert_array_equal(readings.cov, 0.05**2 * np.eye(residual.shape[1]))
    np.testing.assert_array_equal(readings.t, scenario.tick_times[1:])


def test_gps_reads_the_lever_armed_antenna_on_pose_times():
    base = sim.OmniScenario(duration=10.0)
    fixes = base.gps(rate=5.0, displacement=(0.2, 0.1, 0.3), std=0.0)
    poses = base.pose_at(fixes.t)
    psi = _heading(poses)
    want = poses[:, :3] + np.stack(
        [0.2 * np.cos(psi) - 0.1 * np.sin(psi), 0.2 * np.sin(psi) + 0.1 * np.cos(psi), 0.3 + 0 * psi], axis=-1
    )
    np.testing.assert_allclose(fixes.z, want, atol=1e-12)
    assert set(fixes.t) <= set(base.tick_times)


# --- bad arguments ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "make,word",
    [
        (lambda: sim.OmniScenario(layout="tricycle"), "layout"),
        (lambda: sim.OmniScenario(r=-0.05), "r"),
        (lambda: sim.AckermannScenario(duration=0.0), "duration"),
        (lambda: sim.SkidSteerScenario(seed=-1), "seed"),
        (lambda: sim.SkidSteerScenario().encoders(std=-1.0), "std"),
        (lambda: sim.AckermannScenario().gps(rate=3.0), "rate"),
        (lambda: sim.AckermannScenario().readings(std_steer=float("nan")), "std_steer"),
        (lambda: sim.PlanarTwistScenario().ground_truth(), "twist"),
        (lambda: sim.SkidSteerScenario(duration=5.0).pose_at(6.0), "t"),
    ],
)
def test_bad_arguments_raise_naming_the_argument(make, word):
    with pytest.raises(ValueError, match=word):
        make()
