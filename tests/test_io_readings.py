"""Readings and their replay order: merge of time-ordered sources (stable ties), the bounded
reorder buffer, laziness on endless streams, and readings fed to a FusionProblem as they are."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import roamfree as rf
from hypothesis import given, settings
from hypothesis import strategies as st
from roamfree.io import ReadError, Reading, ReadingSeries, merge_readings, reorder_within

EYE = np.eye(1)


def stream(sensor: str, times, source: str = ""):
    return [Reading(sensor, float(t), np.array([float(k)]), EYE, source) for k, t in enumerate(times)]


def test_merge_orders_by_time_and_keeps_source_order_at_equal_stamps():
    a = stream("A", [0.0, 1.0, 1.0, 3.0])
    b = stream("B", [1.0, 2.0, 3.0])
    merged = list(merge_readings(a, b))
    assert [(r.sensor, r.t, int(r.z[0])) for r in merged] == [
        ("A", 0.0, 0),
        ("A", 1.0, 1),
        ("A", 1.0, 2),
        ("B", 1.0, 0),
        ("B", 2.0, 1),
        ("A", 3.0, 3),
        ("B", 3.0, 2),
    ]
    # listed the other way round, B comes first at equal stamps
    assert [r.sensor for r in merge_readings(b, a) if r.t == 1.0] == ["B", "A", "A"]


def test_merge_names_a_source_that_goes_back_in_time():
    bad = stream("Gyro", [0.0, 2.0, 1.0], source="imu.csv")
    with pytest.raises(
        ReadError, match=r"imu\.csv: readings are not in time order \(sensor 'Gyro' at t=1\.0 after t=2\.0\)"
    ):
        list(merge_readings(stream("A", [0.0, 5.0]), bad))
    with pytest.raises(ReadError, match=r"source 1: readings are not in time order"):
        list(merge_readings(stream("A", [0.0]), stream("B", [1.0, 0.5])))


def test_merge_and_reorder_are_lazy_on_endless_streams():
    def endless(sensor, dt, latency_pattern=(0.0,)):
        for k in itertools.count():
            yield Reading(sensor, k * dt + latency_pattern[k % len(latency_pattern)], EYE[0], EYE)

    first = list(itertools.islice(merge_readings(endless("A", 0.1), endless("B", 0.25)), 8))
    assert [round(r.t, 9) for r in first] == [0.0, 0.0, 0.1, 0.2, 0.25, 0.3, 0.4, 0.5]
    # jitter of ±0.04 s about a 0.1 s period, sorted with a 0.1 s window
    jittered = endless("C", 0.1, (0.04, -0.04, 0.0))
    sorted_first = [r.t for r in itertools.islice(reorder_within(jittered, 0.1), 50)]
    assert sorted_first == sorted(sorted_first)


def test_reorder_buffers_at_most_the_window():
    """A reading is delivered as soon as one ``window`` later has been read (times in exact
    binary fractions, so that ``newest − window`` has no rounding)."""
    pulled = []

    def source():
        for t in [0.0, 0.75, 0.25, 1.0, 0.875, 2.0, 4.0]:
            pulled.append(t)
            yield Reading("S", t, EYE[0], EYE)

    out = reorder_within(source(), 0.75)
    assert next(out).t == 0.0 and pulled == [0.0, 0.75]
    assert next(out).t == 0.25 and pulled == [0.0, 0.75, 0.25, 1.0]
    assert [r.t for r in out] == [0.75, 0.875, 1.0, 2.0, 4.0]


def test_reorder_rank_breaks_ties_and_a_late_reading_is_an_error():
    readings = [Reading("B", 1.0, EYE[0], EYE), Reading("A", 1.0, EYE[0], EYE), Reading("A", 2.0, EYE[0], EYE)]
    rank = {"A": 0, "B": 1}
    assert [r.sensor for r in reorder_within(readings, 0.5, rank=lambda r: rank[r.sensor])] == ["A", "B", "A"]
    late = stream("S", [0.0, 1.0, 2.0, 0.5], source="bag")
    with pytest.raises(ReadError, match=r"bag: sensor 'S' reading stamped t=0\.5 arrived after readings up to t=1\.0"):
        list(reorder_within(late, 1.0))
    with pytest.raises(ValueError):
        list(reorder_within(late, -1.0))


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.lists(st.integers(0, 20), max_size=15).map(sorted),
        min_size=1,
        max_size=4,
    )
)
def test_merge_is_a_stable_sorted_interleaving(sources):
    streams = [stream(f"S{k}", times) for k, times in enumerate(sources)]
    merged = list(merge_readings(*streams))
    keys = [(r.t, int(r.sensor[1:]), int(r.z[0])) for r in merged]
    # sorted by (time, source rank, index in source): exactly the stable order
    assert keys == sorted(keys)
    assert len(merged) == sum(len(s) for s in sources)


def test_series_from_the_simulator_feeds_a_problem_as_it_is():
    """``problem.add_measurement(*reading[:4])``: the merged readings of the demo's encoders and
    GPS are all attached, in the master-first order the README's example uses."""
    scenario = rf.sim.DiffDriveScenario(duration=5.0, seed=1)
    enc, gps = scenario.encoders(), scenario.gps(displacement=[0.3, 0, 0], std=0.02)
    problem = rf.FusionProblem(fixed_lag_length=None, t0=0.0, x0=[0, 0, 0, 1, 0, 0, 0])
    problem.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [0.159], fixed=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [0.545], fixed=True)
    problem.add_sensor("GPS", type=rf.SensorType.ABSOLUTE_POSITION)
    problem.set_sensor_displacement("GPS", [0.3, 0, 0])
    sources = [
        ReadingSeries.from_arrays("Odo", enc.t, enc.z, enc.cov),
        ReadingSeries.from_arrays("GPS", gps.t, gps.z, gps.cov),
    ]
    results = [problem.add_measurement(*r[:4]) for r in merge_readings(*sources)]
    assert len(results) == len(enc.t) + len(gps.t)
    assert all(r == rf.MeasurementStatus.ATTACHED for r in results), {r.reason for r in results}


def test_series_checks_its_shapes():
    with pytest.raises(ValueError, match="t must be"):
        ReadingSeries("S", np.zeros(3), np.zeros((2, 1)), np.eye(1))
    with pytest.raises(ValueError, match="cov must be"):
        ReadingSeries("S", np.zeros(2), np.zeros((2, 1)), np.zeros((3, 1, 1)))
    per_row = ReadingSeries("S", np.zeros(2), np.zeros((2, 1)), np.stack([np.eye(1), 2 * np.eye(1)]))
    assert [float(r.cov[0, 0]) for r in per_row] == [1.0, 2.0]
