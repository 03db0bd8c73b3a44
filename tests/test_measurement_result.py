"""``MeasurementResult`` (built by the core for every reading): equal to its status, equal to
another result with the same fields, hashed like its status, immutable, picklable, and matched
by its three fields in a ``case`` pattern."""

import pickle

import pytest
import roamfree as rf

ATTACHED, REJECTED = rf.MeasurementStatus.ATTACHED, rf.MeasurementStatus.REJECTED


def attached(*times):
    return rf.MeasurementResult(ATTACHED, None, times)


def test_a_result_equals_its_status_and_no_other():
    r = attached(1.0, 1.02)
    assert r == ATTACHED and r == "ATTACHED" and ATTACHED == r
    assert r != REJECTED and r != "REJECTED" and not (r == REJECTED)
    assert not (r != ATTACHED)
    assert r != 1 and r is not None


def test_results_are_equal_when_all_fields_are():
    assert attached(1.0, 1.02) == attached(1.0, 1.02)
    assert attached(1.0, 1.02) != attached(1.0, 1.03)
    reason = rf.RejectReason.GATED
    assert rf.MeasurementResult(REJECTED, reason) != rf.MeasurementResult(REJECTED, rf.RejectReason.OLDER_THAN_WINDOW)
    assert rf.MeasurementResult(REJECTED, reason) == rf.MeasurementResult(REJECTED, reason)


def test_equal_objects_hash_equal():
    assert hash(attached(1.0)) == hash(ATTACHED) == hash(attached(2.0))
    assert len({attached(1.0), attached(1.0)}) == 1


def test_fields_defaults_and_immutability():
    r = rf.MeasurementResult(rf.MeasurementStatus.WAITING)
    assert (r.status, r.reason, r.pose_times) == (rf.MeasurementStatus.WAITING, None, ())
    assert attached(1.0, 2.0).pose_times == (1.0, 2.0)
    with pytest.raises(AttributeError):
        r.status = ATTACHED


def test_pickle_and_match():
    r = attached(0.5, 0.52)
    back = pickle.loads(pickle.dumps(r))
    assert type(back) is rf.MeasurementResult and back == r and back.pose_times == (0.5, 0.52)
    # what a `case MeasurementResult(status, reason, times)` pattern binds, in this order
    assert rf.MeasurementResult.__match_args__ == ("status", "reason", "pose_times")
    assert repr(r) == f"MeasurementResult(status={ATTACHED!r}, reason=None, pose_times=(0.5, 0.52))"


def test_add_measurement_returns_the_results():
    RF = rf.FusionProblem(t0=0.0)
    RF.add_sensor("gps", type=rf.SensorType.ABSOLUTE_POSITION)
    waiting = RF.add_measurement("gps", 0.5, [0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
    assert waiting == rf.MeasurementStatus.WAITING and waiting.pose_times == () and waiting.reason is None
