"""The Python face of the sensor library: every core type is an ``rf.SensorType``, nominal
parameters appear on ``add_sensor``, quaternion readings are validated and take the
covariance of their rotation axes, range-bearing readings may have 2 or 3 values; and the
simulator and the estimator model every sensor alike (noise-free readings at the true
trajectory cost nothing)."""

import numpy as np
import pytest
import roamfree as rf
from roamfree import _core

NEW_TYPES = {
    "ABSOLUTE_POSE": (7, 0, []),
    "ABSOLUTE_ORIENTATION": (4, 0, []),
    "ABSOLUTE_VELOCITY": (3, 1, []),
    "LINEAR_VELOCITY": (3, 1, ["gain", "bias"]),
    "ANGULAR_VELOCITY": (3, 1, ["gain", "bias"]),
    "LINEAR_ACCELERATION": (3, 2, ["gain", "bias", "gravity"]),
    "VECTOR_FIELD": (3, 0, ["A", "b", "h"]),
    "FIXED_FEATURE_POSE": (7, 0, ["Fposition", "Forientation"]),
    "FIXED_FEATURE_RANGE_BEARING": (2, 0, ["Fposition"]),
}


def test_every_core_sensor_type_is_in_the_python_enum_and_the_new_ones_are_as_specified():
    order = {"POSE": 0, "VELOCITY": 1, "ACCELERATION": 2, "RELATIVE": 0}
    core = {
        d["name"]: (d["reading_dims"][0], order[d["order"]], [p["suffix"] for p in d["parameters"]])
        for d in _core.sensor_types()
    }
    assert set(core) == {t.value for t in rf.SensorType}
    for name, spec in NEW_TYPES.items():
        assert core[name] == spec, name
        assert rf.SensorType[name].value == name


def test_nominal_parameters_appear_with_the_sensor():
    problem = rf.FusionProblem()
    problem.add_sensor("Acc", rf.SensorType.LINEAR_ACCELERATION)
    problem.add_sensor("Mag", rf.SensorType.VECTOR_FIELD)
    params = problem.parameters
    np.testing.assert_array_equal(params["Acc_gain"], [1, 1, 1])
    np.testing.assert_array_equal(params["Acc_bias"], [0, 0, 0])
    np.testing.assert_array_equal(params["gravity"], [9.80665])
    np.testing.assert_array_equal(params["Mag_A"], np.eye(3).ravel())
    assert "Mag_h" not in params
    assert problem.is_parameter_fixed("Acc_bias") and problem.is_parameter_fixed("gravity")
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "Acc_bias", [0.1, 0, 0])
    assert not problem.is_parameter_fixed("Acc_bias")
    with pytest.raises(ValueError, match="Mag_h"):
        problem.add_measurement("Mag", 0.0, [20.0, 0.0, -40.0], [0.1] * 3)
    problem.add_parameter(rf.ParameterType.MATRIX_3D, "Mag_A", np.eye(3).ravel() * 1.1)
    np.testing.assert_allclose(problem.get_parameter("Mag_A"), np.eye(3).ravel() * 1.1)


@pytest.mark.parametrize(
    "sensor_type, z",
    [
        (rf.SensorType.ABSOLUTE_POSE, [1.0, 2.0, 3.0, 0, 0, 0, 0]),
        (rf.SensorType.ABSOLUTE_ORIENTATION, [0, 0, 0, 0]),
        (rf.SensorType.ABSOLUTE_ORIENTATION, [2.0, 0, 0, 0]),
    ],
)
def test_quaternion_readings_must_be_unit(sensor_type, z):
    problem = rf.FusionProblem()
    problem.add_sensor("S", sensor_type)
    n = len(z) - 1
    with pytest.raises(ValueError, match=r"sensor 'S' at t=0\.5: the quaternion .*unit quaternion"):
        problem.add_measurement("S", 0.5, z, [1e-4] * n)
    assert problem.get_counts("S")["attached"] == 0


def test_quaternion_readings_take_the_covariance_of_their_rotation_axes():
    problem = rf.FusionProblem()
    problem.add_sensor("Mocap", rf.SensorType.ABSOLUTE_POSE)
    pose = [0, 0, 0, 1, 0, 0, 0]
    assert problem.add_measurement("Mocap", 0.0, pose, [1e-4] * 6) == rf.MeasurementStatus.ATTACHED
    assert problem.add_measurement("Mocap", 0.0, pose, np.eye(6) * 1e-4) == rf.MeasurementStatus.ATTACHED
    with pytest.raises(ValueError, match="6 variances"):
        problem.add_measurement("Mocap", 0.0, pose, [1e-4] * 7)
    with pytest.raises(ValueError, match="covariance|6"):
        problem.add_measurement("Mocap", 0.0, pose, np.eye(7) * 1e-4)
    # a pose of the wrong length is a size error, whatever the covariance
    with pytest.raises(ValueError, match="must have 7 values"):
        problem.add_measurement("Mocap", 0.0, pose[:6], np.eye(6) * 1e-4)


def test_range_bearing_takes_two_or_three_values():
    problem = rf.FusionProblem()
    problem.add_sensor("Lidar", rf.SensorType.FIXED_FEATURE_RANGE_BEARING)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_3D, "Lidar_Fposition", [2.0, 1.0, 0.0])
    assert problem.add_measurement("Lidar", 0.0, [2.2, 0.46], [1e-3] * 2) == rf.MeasurementStatus.ATTACHED
    assert problem.add_measurement("Lidar", 0.0, [2.2, 0.46, 0.0], [1e-3] * 3) == rf.MeasurementStatus.ATTACHED
    with pytest.raises(ValueError, match="2 or 3 values"):
        problem.add_measurement("Lidar", 0.0, [2.2, 0.46, 0.0, 1.0], [1e-3] * 4)


# ---------------------------------------------------------------------------
# The simulator and the estimator agree on every model
# ---------------------------------------------------------------------------

LEVER_ARM = (0.2, -0.1, 0.3)
MOUNT = rf.rpy_degrees_to_quaternion(10, -15, 25)
GAIN = (1.05, 0.95, 1.02)
BIAS = (0.01, -0.02, 0.03)
A = np.array([[1.1, 0.05, 0.0], [0.02, 0.9, -0.03], [0.0, 0.04, 1.2]])


def _generated(scenario):
    """(type, readings, parameters to add, placement) of every sensor the simulator makes,
    noise-free, with the parameters it was simulated with."""
    F = scenario.default_feature_positions()
    Q = scenario.default_feature_orientations()
    place = dict(displacement=LEVER_ARM, misalignment=MOUNT)
    gain_bias = {"gain": GAIN, "bias": BIAS}

    def first(r):
        return rf.sim.Readings(r.t[r.ids == 0], r.z[r.ids == 0], r.cov, None, r.name)

    return [
        ("ABSOLUTE_POSITION", scenario.gps(rate=10, displacement=LEVER_ARM, std=0), {}, {"displacement": LEVER_ARM}),
        ("GENERIC_ODOMETER", scenario.odometer(std_v=0, std_w=0, **place), {}, place),
        ("FIXED_FEATURE_POSITION", first(scenario.features(std=0, **place)), {"Fposition": F[0]}, place),
        ("ABSOLUTE_POSE", scenario.absolute_pose(std_position=0, std_orientation=0, **place), {}, place),
        ("ABSOLUTE_ORIENTATION", scenario.absolute_orientation(misalignment=MOUNT, std=0), {}, {"misalignment": MOUNT}),
        (
            "ABSOLUTE_VELOCITY",
            scenario.absolute_velocity(displacement=LEVER_ARM, std=0),
            {},
            {"displacement": LEVER_ARM},
        ),
        ("LINEAR_VELOCITY", scenario.linear_velocity(std=0, gain=GAIN, bias=BIAS, **place), gain_bias, place),
        (
            "ANGULAR_VELOCITY",
            scenario.gyroscope(misalignment=MOUNT, std=0, gain=GAIN, bias=BIAS),
            gain_bias,
            {"misalignment": MOUNT},
        ),
        (
            "LINEAR_ACCELERATION",
            scenario.accelerometer(std=0, gain=GAIN, bias=BIAS, gravity=9.79, **place),
            dict(gain_bias, gravity=[9.79]),
            place,
        ),
        (
            "VECTOR_FIELD",
            scenario.magnetometer(misalignment=MOUNT, A=A, b=BIAS, h=(1.5, 21.0, -42.0), std=0),
            {"A": A.ravel(), "b": BIAS, "h": (1.5, 21.0, -42.0)},
            {"misalignment": MOUNT},
        ),
        (
            "FIXED_FEATURE_POSE",
            first(scenario.feature_pose(std_position=0, std_orientation=0, **place)),
            {"Fposition": F[0], "Forientation": Q[0]},
            place,
        ),
        (
            "FIXED_FEATURE_RANGE_BEARING",
            first(scenario.range_bearing(std_range=0, std_bearing=0, **place)),
            {"Fposition": F[0]},
            place,
        ),
        ("DISPLACEMENT", scenario.displacement(std_position=0, std_orientation=0, **place), {}, place),
        (
            "FIXED_FEATURE_RANGE_BEARING",
            first(scenario.range_bearing(with_elevation=True, std_range=0, std_bearing=0, std_elevation=0, **place)),
            {"Fposition": F[0]},
            place,
        ),
    ]


def test_noise_free_simulated_readings_cost_nothing_at_the_true_trajectory():
    """With noise-free encoders the predicted poses are the true ones (the master's prediction
    integrates the constant twist exactly), so the cost before the first step is that of every
    other sensor's noise-free readings at the truth: zero if the simulator and the estimator
    model the sensor alike. Weighted with sigma = 1e-3, a model mismatch of 1e-4 would cost
    0.5 * 1e-2 per component."""
    scenario = rf.sim.DiffDriveScenario(duration=4.0, seed=0)
    encoders = scenario.true_wheel_speeds()
    generated = _generated(scenario)
    # the wheeled masters other than the differential drive have vehicles of their own in
    # roamfree.sim (AckermannScenario, SkidSteerScenario, OmniScenario: tests/test_sim_kinematics.py)
    own_vehicles = {"DIFF_DRIVE_KINEMATIC", "ACKERMANN_KINEMATIC", "SKID_STEER_KINEMATIC", "OMNIDIRECTIONAL_KINEMATIC"}
    assert {g[0] for g in generated} == {t.value for t in rf.SensorType} - own_vehicles
    for sensor_type, readings, params, placement in generated:
        problem = rf.FusionProblem(solver=rf.SolverMethod.LEVENBERG_MARQUARDT)
        problem.add_sensor("Odo", rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
        problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [scenario.r], fixed=True)
        problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [scenario.L], fixed=True)
        problem.add_sensor("S", rf.SensorType(sensor_type))
        if "displacement" in placement:
            problem.set_sensor_displacement("S", placement["displacement"])
        if "misalignment" in placement:
            problem.set_sensor_misalignment("S", placement["misalignment"])
        for suffix, value in params.items():
            name = suffix if suffix == "gravity" else f"S_{suffix}"
            domain = {9: rf.ParameterType.MATRIX_3D, 4: rf.ParameterType.QUATERNION}.get(
                len(value), rf.ParameterType.EUCLIDEAN_ND
            )
            problem.add_parameter(domain, name, value, fixed=True)
        for t, z in zip(encoders.t, encoders.z):
            problem.add_measurement("Odo", t, z, [1e-4, 1e-4])
        n = rf.api._core.covariance_dim(sensor_type, readings.z.shape[1])
        for t, z in zip(readings.t, readings.z):
            problem.add_measurement("S", t, z, [1e-6] * n)
        counts = problem.get_counts("S")
        # a relative sensor's first reading is its reference, accounted for as rejected
        reference = 1 if sensor_type == "DISPLACEMENT" else 0
        assert counts["attached"] == len(readings) - reference > 3 and counts["rejected"] == reference, (
            sensor_type,
            counts,
        )
        problem.estimate(iterations=1)
        # the accelerometer's period average matches the central difference of the poses to
        # second order in the per-tick change of the twist: ~1e-6 m/s^2 here, i.e. a cost of
        # about 0.5 * 600 * (1e-6 / 1e-3)^2 = 3e-4 (a first-order slip, ~1e-3 m/s^2, would
        # cost hundreds)
        bound = 5e-3 if sensor_type == "LINEAR_ACCELERATION" else 1e-6
        assert problem.stats.initial_cost < bound, (sensor_type, problem.stats.initial_cost)
