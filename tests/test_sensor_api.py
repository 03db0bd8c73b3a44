"""The Python face of issue 3's sensors: every core type is an ``rf.SensorType``, nominal
parameters appear on ``add_sensor``, quaternion readings are validated and take the
covariance of their rotation axes, range-bearing readings may have 2 or 3 values."""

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
    core = {name: (dim, order, suffixes) for name, dim, order, suffixes, _ in _core.sensor_types()}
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
