"""Bad input (ARCHITECTURE invariants 4 and 5: no reading lost silently; a clear error, never a crash).

Every bad call must

1. raise a Python exception (``ValueError``, ``KeyError`` for an unknown name) whose message
   names the culprit: the
   sensor, parameter or field, and the timestamp where there is one;
2. leave the problem exactly as it was: same sensors, counts, parameters (values and fixed
   flags), trajectory and last statistics;
3. leave it usable with nothing lost: after the bad call the rest of the readings go in, the
   problem solves, and the calibration (r, L and the trajectory) equals that of a twin problem
   that never saw the bad input.

The problem is the standard one (encoders as master, a lever-armed GPS, r and L free from the
paper's guesses) on 20 s of simulated readings; each bad call comes half-way through the log.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import roamfree as rf
from conftest import (
    GPS,
    MASTER,
    assert_same_state,
    encoder_gps_events,
    feed,
    new_encoder_gps_problem,
    snapshot,
)
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

ITERATIONS = 30
HALF_TIME = 10.0
#: a timestamp between two valid ones, printed the same by Python and Rust
BAD_T = 10.5

GPS_Z = [1.0, 2.0, 0.0]
GPS_COV = np.eye(3) * 0.02**2
ODO_Z = [3.0, 3.1]
ODO_COV = np.eye(2) * 0.05**2
E1, E3 = rf.ParameterType.EUCLIDEAN_1D, rf.ParameterType.EUCLIDEAN_3D


@pytest.fixture(scope="module")
def events(short_scenario):
    all_events = encoder_gps_events(short_scenario)
    first = [e for e in all_events if e.t <= HALF_TIME]
    rest = [e for e in all_events if e.t > HALF_TIME]
    return first, rest


@pytest.fixture(scope="module")
def twin_result(events):
    """The calibration of a problem that never saw bad input."""
    first, rest = events
    twin = new_encoder_gps_problem()
    feed(twin, first + rest)
    twin.estimate(iterations=ITERATIONS)
    return _calibration(twin)


def _calibration(problem):
    return {
        "r": problem.get_parameter("Odo_r").copy(),
        "L": problem.get_parameter("Odo_L").copy(),
        "trajectory": problem.get_trajectory()[1].copy(),
        "counts": {name: problem.get_counts(name) for name in (MASTER, GPS)},
    }


def _assert_same_calibration(problem, twin_result):
    got = _calibration(problem)
    # the same data and the same minimum, but a refused-then-repeated call may add a parameter
    # later than in the twin, which reorders the unknowns and so the rounding: equal to 1e-9
    # (1e-7 for the poses; the estimates' own standard deviation is ~1e-4 m)
    np.testing.assert_allclose(got["r"], twin_result["r"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got["L"], twin_result["L"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got["trajectory"], twin_result["trajectory"], rtol=0, atol=1e-7)
    assert got["counts"] == twin_result["counts"]


def _assert_names_culprit(message, culprits):
    for culprit in culprits:
        assert re.search(culprit, message), f"message {message!r} does not name {culprit!r}"


def check_bad_call(events, twin_result, bad_call, exception, culprits, setup=None):
    """Steps 1-3 of the module docstring, for one bad call made half-way through the log."""
    first, rest = events
    problem = new_encoder_gps_problem()
    feed(problem, first)
    if setup is not None:
        setup(problem)
    before = snapshot(problem)
    with pytest.raises(exception) as raised:
        bad_call(problem)
    message = raised.value.args[0] if isinstance(raised.value, KeyError) else str(raised.value)
    _assert_names_culprit(message, culprits)
    assert_same_state(before, snapshot(problem))
    results = feed(problem, rest)
    assert all(r == rf.MeasurementStatus.ATTACHED for r in results)
    problem.estimate(iterations=ITERATIONS)
    _assert_same_calibration(problem, twin_result)


# ---------------------------------------------------------------------------
# Bad readings
# ---------------------------------------------------------------------------

Z = r"\bz\b"
COV = r"cov"
AT_T = re.escape(str(BAD_T))

BAD_READINGS = [
    # id, sensor, t, z, cov, exception, culprits (regular expressions)
    ("z too short", GPS, BAD_T, [1.0, 2.0], GPS_COV, ValueError, [GPS, Z, AT_T]),
    ("z too long", MASTER, BAD_T, [1.0, 2.0, 3.0], ODO_COV, ValueError, [MASTER, Z, AT_T]),
    ("z empty", GPS, BAD_T, [], GPS_COV, ValueError, [GPS, Z, AT_T]),
    ("z a matrix", GPS, BAD_T, [GPS_Z], GPS_COV, ValueError, [GPS, Z, AT_T]),
    ("z not numbers", GPS, BAD_T, ["north", "east", "up"], GPS_COV, ValueError, [GPS, Z, AT_T]),
    ("z ragged", GPS, BAD_T, [1.0, [2.0], 3.0], GPS_COV, ValueError, [GPS, Z, AT_T]),
    ("cov matrix too small", GPS, BAD_T, GPS_Z, np.eye(2), ValueError, [GPS, COV, AT_T]),
    ("cov matrix too large", MASTER, BAD_T, ODO_Z, np.eye(3), ValueError, [MASTER, COV, AT_T]),
    ("cov not square", GPS, BAD_T, GPS_Z, np.ones((3, 2)), ValueError, [GPS, COV, AT_T]),
    ("too many variances", GPS, BAD_T, GPS_Z, [4e-4] * 4, ValueError, [GPS, COV, AT_T]),
    ("too few variances", MASTER, BAD_T, ODO_Z, [4e-4], ValueError, [MASTER, COV, AT_T]),
    ("cov scalar", GPS, BAD_T, GPS_Z, 4e-4, ValueError, [GPS, COV, AT_T]),
    ("cov 3-d", GPS, BAD_T, GPS_Z, np.ones((3, 3, 1)), ValueError, [GPS, COV, AT_T]),
    (
        "cov not symmetric",
        GPS,
        BAD_T,
        GPS_Z,
        [[1, 0, 0], [0.5, 1, 0], [0, 0, 1]],
        ValueError,
        [GPS, COV, "symmetric", AT_T],
    ),
    (
        "cov indefinite",
        GPS,
        BAD_T,
        GPS_Z,
        [[1, 2, 0], [2, 1, 0], [0, 0, 1]],
        ValueError,
        [GPS, COV, "positive definite", AT_T],
    ),
    ("cov singular", MASTER, BAD_T, ODO_Z, [[1, 1], [1, 1]], ValueError, [MASTER, COV, "positive definite", AT_T]),
    ("cov negative definite", GPS, BAD_T, GPS_Z, -GPS_COV, ValueError, [GPS, COV, AT_T]),
    ("cov zero matrix", GPS, BAD_T, GPS_Z, np.zeros((3, 3)), ValueError, [GPS, COV, AT_T]),
    ("zero variance", GPS, BAD_T, GPS_Z, [4e-4, 0.0, 4e-4], ValueError, [GPS, COV, AT_T]),
    ("negative variance", MASTER, BAD_T, ODO_Z, [-2.5e-3, 2.5e-3], ValueError, [MASTER, COV, AT_T]),
    ("NaN in z", GPS, BAD_T, [1.0, math.nan, 0.0], GPS_COV, ValueError, [GPS, Z, AT_T]),
    ("inf in z", MASTER, BAD_T, [math.inf, 3.0], ODO_COV, ValueError, [MASTER, Z, AT_T]),
    ("-inf in z", GPS, BAD_T, [1.0, 2.0, -math.inf], GPS_COV, ValueError, [GPS, Z, AT_T]),
    (
        "NaN in cov matrix",
        GPS,
        BAD_T,
        GPS_Z,
        [[4e-4, 0, 0], [0, 4e-4, 0], [0, 0, math.nan]],
        ValueError,
        [GPS, COV, AT_T],
    ),
    ("inf in cov matrix", MASTER, BAD_T, ODO_Z, [[math.inf, 0], [0, 1]], ValueError, [MASTER, COV, AT_T]),
    ("NaN variance", GPS, BAD_T, GPS_Z, [4e-4, math.nan, 4e-4], ValueError, [GPS, COV, AT_T]),
    ("inf variance", MASTER, BAD_T, ODO_Z, [2.5e-3, math.inf], ValueError, [MASTER, COV, AT_T]),
    ("NaN t", GPS, math.nan, GPS_Z, GPS_COV, ValueError, [GPS, "timestamp"]),
    ("inf t", MASTER, math.inf, ODO_Z, ODO_COV, ValueError, [MASTER, "timestamp"]),
    ("-inf t", GPS, -math.inf, GPS_Z, GPS_COV, ValueError, [GPS, "timestamp"]),
    ("t not a number", GPS, "soon", GPS_Z, GPS_COV, ValueError, [GPS, "timestamp", "soon"]),
    ("t before t0", GPS, -0.5, GPS_Z, GPS_COV, ValueError, [GPS, "-0.5", "t0"]),
    ("master t before t0", MASTER, -0.5, ODO_Z, ODO_COV, ValueError, [MASTER, "-0.5", "t0"]),
    ("unknown sensor", "Sonar", BAD_T, GPS_Z, GPS_COV, KeyError, ["Sonar"]),
    ("sensor name in the wrong case", "gps", BAD_T, GPS_Z, GPS_COV, KeyError, ["gps"]),
]


@pytest.mark.parametrize(
    "sensor, t, z, cov, exception, culprits",
    [case[1:] for case in BAD_READINGS],
    ids=[case[0] for case in BAD_READINGS],
)
def test_bad_reading_is_refused_and_changes_nothing(events, twin_result, sensor, t, z, cov, exception, culprits):
    check_bad_call(events, twin_result, lambda p: p.add_measurement(sensor, t, z, cov), exception, culprits)


# ---------------------------------------------------------------------------
# Bad configuration calls on a problem that already has readings
# ---------------------------------------------------------------------------


def _add_marker_sensor(problem):
    problem.add_sensor("Marker", type=rf.SensorType.FIXED_FEATURE_POSITION)


def _add_magnetometer(problem):
    # its world field h has no nominal value and no reading can set it: it must be added
    problem.add_sensor("Mag", type=rf.SensorType.VECTOR_FIELD)


def _add_fixed_parameter_named_like_a_lever_arm(problem):
    problem.add_parameter(E3, "Cam_displacement", [0.0, 0.0, 0.0], fixed=True)


BAD_CALLS = [
    # id, setup, bad call, exception, culprits
    (
        "unknown sensor: displacement",
        None,
        lambda p: p.set_sensor_displacement("Sonar", [0, 0, 0]),
        KeyError,
        ["Sonar"],
    ),
    (
        "unknown sensor: misalignment",
        None,
        lambda p: p.set_sensor_misalignment("Sonar", [0, 0, 90]),
        KeyError,
        ["Sonar"],
    ),
    ("unknown sensor: share target", None, lambda p: p.share_geometric_parameters("Sonar", GPS), KeyError, ["Sonar"]),
    ("unknown sensor: share source", None, lambda p: p.share_geometric_parameters(GPS, "Sonar"), KeyError, ["Sonar"]),
    ("unknown sensor: counts", None, lambda p: p.get_counts("Sonar"), KeyError, ["Sonar"]),
    ("unknown sensor: constraint std", None, lambda p: p.set_constraint_std("Sonar", [0.01] * 4), KeyError, ["Sonar"]),
    ("unknown parameter: get", None, lambda p: p.get_parameter("Odo_radius"), KeyError, ["Odo_radius"]),
    ("unknown parameter: set", None, lambda p: p.set_parameter("Odo_radius", [0.2]), KeyError, ["Odo_radius"]),
    ("unknown parameter: fix", None, lambda p: p.set_parameter_fixed("Odo_radius", True), KeyError, ["Odo_radius"]),
    ("unknown parameter: is fixed", None, lambda p: p.is_parameter_fixed("Odo_radius"), KeyError, ["Odo_radius"]),
    ("duplicate sensor", None, lambda p: p.add_sensor(GPS, type=rf.SensorType.ABSOLUTE_POSITION), ValueError, [GPS]),
    (
        "duplicate sensor of another type",
        None,
        lambda p: p.add_sensor(GPS, type=rf.SensorType.GENERIC_ODOMETER),
        ValueError,
        [GPS],
    ),
    ("duplicate parameter", None, lambda p: p.add_parameter(E1, "Odo_r", [0.2], fixed=True), ValueError, ["Odo_r"]),
    (
        "duplicate of a sensor's lever arm",
        None,
        lambda p: p.add_parameter(E3, "GPS_displacement", [0, 0, 0]),
        ValueError,
        ["GPS_displacement"],
    ),
    (
        "sensor whose lever arm name is taken",
        _add_fixed_parameter_named_like_a_lever_arm,
        lambda p: p.add_sensor("Cam", type=rf.SensorType.FIXED_FEATURE_POSITION),
        ValueError,
        ["Cam_displacement"],
    ),
    (
        "zero-norm misalignment",
        None,
        lambda p: p.set_sensor_misalignment(GPS, [0, 0, 0, 0]),
        ValueError,
        [GPS, "zero norm"],
    ),
    (
        "far-from-unit misalignment",
        None,
        lambda p: p.set_sensor_misalignment(GPS, [0.5, 0, 0, 0]),
        ValueError,
        [GPS, "unit"],
    ),
    ("non-unit misalignment", None, lambda p: p.set_sensor_misalignment(GPS, [1, 1, 0, 0]), ValueError, [GPS, "unit"]),
    ("NaN misalignment angle", None, lambda p: p.set_sensor_misalignment(GPS, [0, math.nan, 0]), ValueError, [GPS]),
    ("misalignment of 2 values", None, lambda p: p.set_sensor_misalignment(GPS, [1, 0]), ValueError, [GPS]),
    (
        "zero-norm misalignment as parameter",
        None,
        lambda p: p.set_parameter("GPS_misalignment", [0, 0, 0, 0]),
        ValueError,
        ["GPS_misalignment"],
    ),
    ("displacement of 2 values", None, lambda p: p.set_sensor_displacement(GPS, [0.3, 0]), ValueError, [GPS]),
    ("inf displacement", None, lambda p: p.set_sensor_displacement(GPS, [0.3, 0, math.inf]), ValueError, [GPS]),
    (
        "zero-norm quaternion parameter",
        None,
        lambda p: p.add_parameter(rf.ParameterType.QUATERNION, "Cam_q", [0, 0, 0, 0]),
        ValueError,
        ["Cam_q", "zero norm"],
    ),
    (
        "far-from-unit quaternion parameter",
        None,
        lambda p: p.add_parameter(rf.ParameterType.QUATERNION, "Cam_q", [2, 0, 0, 0]),
        ValueError,
        ["Cam_q", "unit"],
    ),
    (
        "quaternion parameter of 3 values",
        None,
        lambda p: p.add_parameter(rf.ParameterType.QUATERNION, "Cam_q", [1, 0, 0]),
        ValueError,
        ["Cam_q"],
    ),
    (
        "zero-norm quaternion in SE3 parameter",
        None,
        lambda p: p.add_parameter(rf.ParameterType.SE3, "Base", [0, 0, 0, 0, 0, 0, 0]),
        ValueError,
        ["Base", "zero norm"],
    ),
    (
        "parameter of the wrong size",
        None,
        lambda p: p.add_parameter(E3, "FM_1_Fposition", [1, 2]),
        ValueError,
        ["FM_1_Fposition"],
    ),
    ("NaN parameter", None, lambda p: p.add_parameter(E1, "Odo_gain", [math.nan]), ValueError, ["Odo_gain"]),
    (
        "wrong domain for a sensor's parameter",
        _add_marker_sensor,
        lambda p: p.add_parameter(E1, "Marker_Fposition", [1.0]),
        ValueError,
        ["Marker_Fposition"],
    ),
    ("set parameter of the wrong size", None, lambda p: p.set_parameter("Odo_r", [0.15, 0.16]), ValueError, ["Odo_r"]),
    ("set parameter to NaN", None, lambda p: p.set_parameter("Odo_L", [math.nan]), ValueError, ["Odo_L"]),
    (
        "unknown parameter type",
        None,
        lambda p: p.add_parameter("EUCLIDEAN_4D", "Odo_x", [1, 2, 3, 4]),
        ValueError,
        ["Odo_x", "EUCLIDEAN_4D"],
    ),
    (
        "reading without its parameter",
        _add_magnetometer,
        lambda p: p.add_measurement("Mag", 5.0, [0.2, 0.0, -0.4], [1e-4] * 3),
        ValueError,
        ["Mag", "Mag_h"],
    ),
    (
        "second master",
        None,
        lambda p: p.add_sensor("Lidar_ICP", type=rf.SensorType.GENERIC_ODOMETER, master=True),
        ValueError,
        # the message must name both the refused sensor and the sensor that is the master
        ["Lidar_ICP", f"'{MASTER}'"],
    ),
    (
        "non-kinematic second master",
        None,
        lambda p: p.add_sensor("GPS2", type=rf.SensorType.ABSOLUTE_POSITION, master=True),
        ValueError,
        ["GPS2"],
    ),
    ("unknown sensor type", None, lambda p: p.add_sensor("Sonar", type="SONAR"), ValueError, ["Sonar", "SONAR"]),
    (
        "constraint std of the wrong size",
        None,
        lambda p: p.set_constraint_std(MASTER, [0.01, 0.01]),
        ValueError,
        [MASTER],
    ),
    (
        "negative constraint std",
        None,
        lambda p: p.set_constraint_std(MASTER, [0.01, -0.01, 0.01, 0.01]),
        ValueError,
        [MASTER],
    ),
    ("zero iterations", None, lambda p: p.estimate(iterations=0), ValueError, ["iterations"]),
    ("negative iterations", None, lambda p: p.estimate(iterations=-3), ValueError, ["iterations"]),
    ("fractional iterations", None, lambda p: p.estimate(iterations=2.7), ValueError, ["iterations", "2.7"]),
    ("iterations None", None, lambda p: p.estimate(iterations=None), ValueError, ["iterations"]),
    (
        "boolean timestamp",
        None,
        lambda p: p.add_measurement("GPS", True, [0.0, 0.0, 0.0], [1e-4] * 3),
        ValueError,
        ["GPS", "True"],
    ),
]


@pytest.mark.parametrize(
    "setup, bad_call, exception, culprits", [case[1:] for case in BAD_CALLS], ids=[case[0] for case in BAD_CALLS]
)
def test_bad_call_is_refused_and_changes_nothing(events, twin_result, setup, bad_call, exception, culprits):
    check_bad_call(events, twin_result, bad_call, exception, culprits, setup=setup)


def test_reading_before_its_parameter_exists_is_refused_then_accepted(events, twin_result):
    """A reading of 'Odo' before 'Odo_r' was added names the missing parameter; once it is
    added, the same reading and all the rest are taken and the calibration is the twin's."""
    first, rest = events
    problem = new_encoder_gps_problem(add_r=False)
    before = snapshot(problem)
    with pytest.raises(ValueError, match="Odo_r"):
        problem.add_measurement(first[0].sensor, first[0].t, first[0].z, first[0].cov)
    assert_same_state(before, snapshot(problem))
    problem.add_parameter(E1, "Odo_r", [0.150], fixed=False)
    feed(problem, first + rest)
    problem.estimate(iterations=ITERATIONS)
    _assert_same_calibration(problem, twin_result)


def test_parameter_of_wrong_domain_is_refused_even_if_added_before_its_sensor(events):
    """The domain of '<sensor>_Fposition' is checked when the parameter comes after the sensor
    (see BAD_CALLS); added before it, the mismatch must be caught too, at add_sensor or at the
    first reading, and must never reach the solver."""
    first, _ = events
    problem = new_encoder_gps_problem()
    feed(problem, first)
    problem.add_parameter(E1, "Marker_Fposition", [1.0], fixed=False)
    try:
        problem.add_sensor("Marker", type=rf.SensorType.FIXED_FEATURE_POSITION)
    except ValueError as refusal:
        assert "Marker_Fposition" in str(refusal)
    else:
        before = snapshot(problem)
        with pytest.raises(ValueError, match="Marker_Fposition"):
            problem.add_measurement("Marker", 5.0, [1.0, 0.0, 0.0], [1e-4] * 3)
        assert_same_state(before, snapshot(problem))
    problem.estimate(iterations=5)


def test_finite_reading_whose_squared_residual_overflows_does_not_poison_the_problem(events, twin_result):
    """z = 1e160 m is finite, so it passes the NaN/inf checks, but its squared residual
    overflows. Either it is refused (naming the sensor), or it must not leave a problem that
    can never be solved again (there is no way to remove a reading)."""
    first, rest = events
    problem = new_encoder_gps_problem()
    feed(problem, first)
    try:
        problem.add_measurement(GPS, 5.0, [1e160, 0.0, 0.0], GPS_COV)
    except ValueError as refusal:
        assert GPS in str(refusal)
        feed(problem, rest)
        problem.estimate(iterations=ITERATIONS)
        _assert_same_calibration(problem, twin_result)
        return
    feed(problem, rest)
    problem.estimate(iterations=ITERATIONS)


# ---------------------------------------------------------------------------
# Bad construction
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, culprits",
    [
        ({"x0": [0, 0, 0, 0, 0, 0, 0]}, ["x0", "zero norm"]),
        ({"x0": [0, 0, 0, 2, 0, 0, 0]}, ["x0", "unit"]),
        ({"x0": [0, 0, 0, 0.5, 0.5, 0, 0]}, ["x0", "unit"]),
        ({"x0": [0, 0, 0, 1, 0, 0]}, ["x0", "7"]),
        ({"x0": [0, math.nan, 0, 1, 0, 0, 0]}, ["x0"]),
        ({"t0": math.nan}, ["t0"]),
        ({"t0": math.inf}, ["t0"]),
        ({"solver": "NEWTON_RAPHSON"}, ["NEWTON_RAPHSON"]),
    ],
)
def test_bad_construction_raises_value_error_naming_the_argument(kwargs, culprits):
    with pytest.raises(ValueError) as raised:
        rf.FusionProblem(**kwargs)
    _assert_names_culprit(str(raised.value), culprits)


@pytest.mark.parametrize("length", [0.0, -5.0, float("nan"), float("inf")])
def test_a_fixed_lag_length_that_is_not_a_positive_duration_is_refused(length):
    with pytest.raises(ValueError, match="fixed_lag_length"):
        rf.FusionProblem(fixed_lag_length=length, t0=0.0, x0=[0, 0, 0, 1, 0, 0, 0])


def test_non_kinematic_master_is_refused_and_a_kinematic_one_then_accepted():
    problem = rf.FusionProblem()
    with pytest.raises(ValueError) as raised:
        problem.add_sensor("GPS", type=rf.SensorType.ABSOLUTE_POSITION, master=True)
    _assert_names_culprit(str(raised.value), ["GPS", "ABSOLUTE_POSITION"])
    assert problem.sensors == {} and problem.parameters == {}
    problem.add_sensor("GPS", type=rf.SensorType.ABSOLUTE_POSITION)
    problem.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    assert set(problem.sensors) == {"GPS", "Odo"}


# ---------------------------------------------------------------------------
# Random garbage readings (hypothesis)
# ---------------------------------------------------------------------------

READING_SIZE = {GPS: 3, MASTER: 2}
FLOATS = st.sampled_from([0.0, 1.0, -1.0, 0.5, 2.0, 4e-4, 1e-3, math.nan, math.inf, -math.inf])
SHAPES = hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4)
GARBAGE = st.one_of(
    hnp.arrays(np.float64, SHAPES, elements=FLOATS),
    st.lists(FLOATS, max_size=5),
    st.lists(st.one_of(FLOATS, st.text(max_size=2), st.none(), st.lists(FLOATS, max_size=2)), max_size=4),
    st.none(),
    st.text(max_size=3),
    FLOATS,
)


def _is_valid_reading(z, cov, n):
    """An independent statement of what a good reading is (None: too close to call)."""
    try:
        z = np.asarray(z, dtype=np.float64)
        cov = np.asarray(cov, dtype=np.float64)
    except (TypeError, ValueError):
        return False
    if z.shape != (n,) or not np.all(np.isfinite(z)):
        return False
    if cov.shape == (n,):
        return bool(np.all(np.isfinite(cov)) and np.all(cov > 0))
    if cov.shape != (n, n) or not np.all(np.isfinite(cov)) or not np.array_equal(cov, cov.T):
        return False
    smallest = np.linalg.eigvalsh(cov).min()
    scale = np.abs(cov).max()
    if smallest > 1e-6 * scale:
        return True
    if smallest < -1e-6 * scale or scale == 0:
        return False
    return None


@pytest.fixture(scope="module")
def garbage_target(events):
    first, _ = events
    problem = new_encoder_gps_problem()
    feed(problem, first)
    return problem, snapshot(problem)


@settings(max_examples=300, deadline=None)
@given(
    sensor=st.sampled_from([GPS, MASTER]),
    t=st.one_of(st.just(5.0), st.sampled_from([math.nan, math.inf, -1.0, "x", None])),
    z=st.one_of(GARBAGE, st.sampled_from([GPS_Z, ODO_Z])),
    cov=st.one_of(GARBAGE, st.sampled_from([GPS_COV, ODO_COV, [4e-4] * 3, [2.5e-3] * 2])),
)
def test_garbage_reading_raises_value_error_and_changes_nothing(garbage_target, sensor, t, z, cov):
    problem, before = garbage_target
    valid_t = t == 5.0
    validity = _is_valid_reading(z, cov, READING_SIZE[sensor]) if valid_t else False
    assume(validity is False)  # a good reading, or one too close to call, is not garbage
    with pytest.raises(ValueError) as raised:
        problem.add_measurement(sensor, t, z, cov)
    assert sensor in str(raised.value)
    assert_same_state(before, snapshot(problem))
