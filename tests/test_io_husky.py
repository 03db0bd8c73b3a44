"""The real ROS 1 bag of robot_localization's Husky test (shared data
``robot_localization_bags/husky_test1``), read through roamfree.io and checked against what
its README states: topics, counts, rates, duration, frames, the rotated IMU mount, the GPS
track (first fix = ENU origin) and the wheel-odometry path. The README's CSV exports, read with
the CSV reader, must give the same readings as the bag.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import roamfree as rf
from roamfree.io import BagReader, CsvSpec, LocalEnu, TopicSpec, bag_topics, read_csv
from roamfree.quaternions import quat_to_rot

FOLDER = Path("robot_localization_bags") / "husky_test1"


def _data_folder() -> Path:
    """``$ROAMFREE_DATA``, else ``shared/data`` beside the repository (or beside one of its
    parent folders, for a worktree)."""
    candidates = [Path(os.environ["ROAMFREE_DATA"])] if os.environ.get("ROAMFREE_DATA") else []
    repo = Path(__file__).resolve().parents[1]
    candidates += [p / "shared" / "data" for p in repo.parents]
    for c in candidates:
        if (c / FOLDER / "test1.bag").is_file():
            return c / FOLDER
    pytest.skip(
        f"husky_test1 not found (looked in {', '.join(str(c / FOLDER) for c in candidates)}); set ROAMFREE_DATA"
    )


ODOM, IMU, FIX = "/husky_velocity_controller/odom", "/imu/data", "/fix"


@pytest.fixture(scope="module")
def husky():
    folder = _data_folder()
    specs = [
        TopicSpec(ODOM, "Odo", "GENERIC_ODOMETER"),
        TopicSpec(IMU, "Gyro", "ANGULAR_VELOCITY"),
        TopicSpec(IMU, "Acc", "LINEAR_ACCELERATION"),
        TopicSpec(FIX, "GPS", "ABSOLUTE_POSITION"),
    ]
    reader = BagReader(folder / "test1.bag", specs)
    by: dict[str, list] = {}
    stream_times = []
    for r in reader.readings():
        by.setdefault(r.sensor, []).append(r)
        stream_times.append(r.t)
    t = {k: np.array([r.t for r in v]) for k, v in by.items()}
    z = {k: np.array([r.z for r in v]) for k, v in by.items()}
    return SimpleNamespace(folder=folder, reader=reader, t=t, z=z, by=by, stream_times=stream_times)


def test_topics_counts_rates_and_duration(husky):
    folder = husky.folder
    reader = husky.reader
    t = husky.t
    assert bag_topics(folder / "test1.bag") == {
        FIX: ("sensor_msgs/msg/NavSatFix", 989),
        ODOM: ("nav_msgs/msg/Odometry", 3952),
        IMU: ("sensor_msgs/msg/Imu", 11865),
    }
    assert len(t["Gyro"]) == len(t["Acc"]) == 11865 and len(t["Odo"]) == 3952 and len(t["GPS"]) == 989
    assert all(c.skipped == {} for c in reader.counts.values())  # every fix has status 1
    # README: IMU 30 Hz (dt 33.3 ms), odometry 10 Hz, GPS 2.5 Hz, 395.3 s
    assert np.median(np.diff(t["Gyro"])) == pytest.approx(1 / 30, abs=0.5e-3)
    assert np.median(np.diff(t["Odo"])) == pytest.approx(0.1, abs=2e-3)
    assert np.median(np.diff(t["GPS"])) == pytest.approx(0.4, abs=2e-3)
    everything = np.concatenate(list(t.values()))
    assert everything.max() - everything.min() == pytest.approx(395.3, abs=0.1)
    assert reader.counts["Odo"].frames == {"frame_id": "odom", "child_frame_id": "base_link"}
    assert reader.counts["Acc"].frames == {"frame_id": "imu_link"}
    assert reader.counts["GPS"].frames == {"frame_id": "/gps"}


def test_readings_come_in_time_order(husky):
    """The bag is in receive order and the IMU's header stamps lag theirs by ~36 ms (README CSV:
    stamp_s vs bag_time_s); the reader's stream is in header-stamp order all the same."""
    stream = husky.stream_times
    assert len(stream) == 11865 * 2 + 3952 + 989
    assert stream == sorted(stream)


def test_rotated_imu_sees_gravity_on_y_and_the_readme_mount_puts_it_up(husky):
    """README: gravity on +y, mean a ≈ (0.01, 9.79, 0.00) m/s² at the start; the mount is yaw −90°,
    roll +90° (base_link → imu_link), so R_OS a_S is (0, 0, +g) in base_link."""
    t = husky.t
    z = husky.z
    start = t["Acc"] < t["Acc"][0] + 10.0
    mean = z["Acc"][start].mean(axis=0)
    np.testing.assert_allclose(mean, [0.01, 9.79, 0.00], atol=0.03)
    q_OS = rf.rpy_degrees_to_quaternion(90.0, 0.0, -90.0)
    in_base = quat_to_rot(q_OS) @ mean
    assert in_base[2] == pytest.approx(9.79, abs=0.03)
    assert math.hypot(in_base[0], in_base[1]) < 0.03


def test_gps_track_first_fix_is_the_enu_origin(husky):
    """README: first fix 42.375812 N, 71.147395 W; the track spans ~57 m × 146 m and returns to
    within ~13 m of its start; altitude wanders over ~42 m (−28 m to +14 m)."""
    reader = husky.reader
    z = husky.z
    origin = reader.origin
    assert origin.latitude == pytest.approx(42.375812, abs=1e-9)
    assert origin.longitude == pytest.approx(-71.14739466666667, abs=1e-9)
    np.testing.assert_array_equal(z["GPS"][0], [0.0, 0.0, 0.0])
    span = z["GPS"].max(axis=0) - z["GPS"].min(axis=0)
    assert span[0] == pytest.approx(57.0, abs=1.0) and span[1] == pytest.approx(146.0, abs=1.0)
    assert span[2] == pytest.approx(42.0, abs=1.0)
    assert np.linalg.norm(z["GPS"][-1, :2] - z["GPS"][0, :2]) == pytest.approx(13.0, abs=1.0)


def test_wheel_odometry_path_length_and_speed(husky):
    """README: 359 m of wheel-odometry path, mean speed 0.91 m/s; vy, vz, ωx, ωy always 0."""
    t = husky.t
    z = husky.z
    by = husky.by
    length = float(np.sum(np.abs(z["Odo"][:-1, 0]) * np.diff(t["Odo"])))
    assert length == pytest.approx(359.0, abs=1.0)
    assert z["Odo"][:, 0].mean() == pytest.approx(0.91, abs=0.01)
    np.testing.assert_array_equal(z["Odo"][:, [1, 2, 3, 4]], 0.0)
    # constant_fields.csv: twist variances 0.001 except ωz 0.03
    np.testing.assert_array_equal(np.diag(by["Odo"][0].cov), [0.001] * 5 + [0.03])


def test_csv_exports_give_the_same_readings_as_the_bag(husky):
    folder = husky.folder
    t = husky.t
    z = husky.z
    by = husky.by
    gps = read_csv(
        CsvSpec(
            folder / "fix.csv",
            "GPS",
            time="stamp_s",
            z=["latitude_deg", "longitude_deg", "altitude_m"],
            units=["deg", "deg", "m"],
            variance_columns=["var_e", "var_n", "var_u"],
            geodetic=True,
        ),
        enu=LocalEnu(),
    )
    np.testing.assert_allclose(gps.t, t["GPS"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(gps.z, z["GPS"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(gps.cov[0], by["GPS"][0].cov, rtol=1e-12)
    imu = read_csv(
        CsvSpec(folder / "imu_data.csv", "Acc", time="stamp_s", z=["ax_m_s2", "ay_m_s2", "az_m_s2"], cov=[0.009604] * 3)
    )
    np.testing.assert_allclose(imu.t, t["Acc"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(imu.z, z["Acc"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.diag(by["Acc"][0].cov), [0.009604] * 3, rtol=1e-12)  # constant_fields.csv
