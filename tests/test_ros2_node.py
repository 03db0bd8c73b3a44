"""The roamfree ROS 2 node against real ROS 2 processes (rclpy from the ros-* wheels, Fast DDS).

Inside a private network namespace with only loopback (``unshare -n``; DDS discovery on
localhost), tests/ros2/run_in_netns.py runs three processes: the node (``python -m
roamfree.ros2.node --spec tests/ros2/diffdrive.py:node_spec``), a replayer publishing the
simulated diff-drive log (JointState encoders and Imu gyro at 50 Hz, NavSatFix at 5 Hz published
0.25 s late, 3 fixes 7 s late, one without a fix) in real time, and a listener recording
``/tf``, the odometry, the parameters and the counts, which fixes ``Odo_r`` through the node's
parameter service 25 s in. This test checks what they recorded against the simulation's ground
truth and against what was sent.

Needs root (for the namespace), rclpy and tf2_msgs (``make test`` installs them). Without them
the test is skipped with the reason — except in CI (``CI`` set), where it fails, so that a CI
run never passes without having run it.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "ros2"))
import diffdrive as dd  # noqa: E402
from roamfree.quaternions import quat_conj, quat_mul  # noqa: E402


def _unavailable() -> str | None:
    probe = "import rclpy, tf2_msgs.msg, diagnostic_msgs.msg, sensor_msgs.msg, nav_msgs.msg"
    if subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode != 0:
        return "rclpy / tf2_msgs are not installed: pip install '.[ros2]' && python -m roamfree.ros2.tf2_msgs_build"
    try:
        done = subprocess.run(["unshare", "-n", "true"], capture_output=True, text=True, timeout=30)
    except FileNotFoundError:
        return "no `unshare` here (util-linux): cannot make a private network namespace"
    if done.returncode != 0:
        return f"`unshare -n` fails here (needs root or user namespaces): {done.stderr.strip()}"
    return None


def _require():
    why = _unavailable()
    if why is None:
        return
    if os.environ.get("CI"):
        pytest.fail(f"the ROS 2 integration test cannot run in CI: {why}")
    pytest.skip(why)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    _require()
    out = tmp_path_factory.mktemp("ros2")
    done = subprocess.run(
        ["unshare", "-n", sys.executable, str(HERE / "ros2" / "run_in_netns.py"), str(out)],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert done.returncode == 0, f"driver failed:\n{done.stdout}\n{done.stderr}"
    result = json.loads((out / "result.json").read_text())
    logs = "\n".join(f"--- {n}\n{text}" for n, text in result["logs"].items())
    assert result["codes"] == {"replay": 0, "listener": 0, "node": 0}, f"exit codes {result['codes']}\n{logs}"
    return result


def _yaw_error(q_est, q_true) -> float:
    dq = quat_mul(quat_conj(np.asarray(q_true)), np.asarray(q_est))
    return abs(math.atan2(2 * (dq[0] * dq[3] + dq[1] * dq[2]), 1 - 2 * (dq[2] ** 2 + dq[3] ** 2)))


def test_counts_account_for_every_message(run):
    sent = run["replay"]["sent"]
    counts = run["listener"]["counts"]
    by_topic = {name.split("@")[1]: c for name, c in counts.items() if name != "received"}
    assert set(by_topic) == set(sent)
    for topic, c in by_topic.items():
        n = {k: int(c[k]) for k in ("messages", "readings", "skipped", "errors", "attached", "waiting", "rejected")}
        assert n["messages"] == sent[topic], f"{topic}: node received {n['messages']} of {sent[topic]}"
        assert n["errors"] == 0, f"{topic}: {c.get('last_error')}"
        assert n["messages"] == n["readings"] + n["skipped"] + n["errors"], (topic, c)
        assert n["readings"] == n["attached"] + n["waiting"] + n["rejected"], (topic, c)
        core = sum(int(c[f"problem.{k}"]) for k in ("attached", "waiting", "rejected"))
        assert core == n["readings"], (topic, c)
    gps = by_topic[dd.TOPIC_GPS]
    # the late fixes (0.25 s) are inside the window and attach; those 7 s old are older than it
    assert int(gps["rejected.OLDER_THAN_WINDOW"]) == run["replay"]["stale"] == int(gps["rejected"])
    assert int(gps["skipped.no fix (status < 0)"]) == run["replay"]["nofix"] == int(gps["skipped"])
    for topic in (dd.TOPIC_ENCODERS, dd.TOPIC_IMU):
        assert int(by_topic[topic]["attached"]) + int(by_topic[topic]["waiting"]) == sent[topic]


def test_tf_tracks_the_ground_truth(run):
    t0 = run["t0"]
    sc = dd.scenario(t0)
    tf = run["listener"]["tf"]
    assert len(tf) >= 0.8 * dd.DURATION * 5.0, f"only {len(tf)} transforms in {dd.DURATION} s at 5 Hz"
    assert {(r[2], r[3]) for r in tf} == {("world", "base_link")}
    # the first 5 s: the window fills and r, L leave their initial guesses
    rows = [r for r in tf if t0 + dd.WINDOW <= r[1] <= sc.t_end]
    assert len(rows) >= 0.8 * (dd.DURATION - dd.WINDOW) * 5.0
    stamps = np.array([r[1] for r in rows])
    est = np.array([r[4:11] for r in rows])
    truth = sc.pose_at(stamps)
    err = np.linalg.norm(est[:, :3] - truth[:, :3], axis=1)
    yaw = np.array([_yaw_error(e[3:], g[3:]) for e, g in zip(est, truth)])
    rms = float(np.sqrt(np.mean(err**2)))
    print(
        f"tf: {len(rows)} transforms, position error RMS {rms:.4f} m, max {err.max():.4f} m, yaw RMS "
        f"{np.sqrt(np.mean(yaw**2)):.4f} rad"
    )
    # a single fix's position error has RMS √3 σ; the fused estimate must not be worse, and
    # a 3-D Gaussian error beyond 5 σ has probability ~1e-5 per sample
    assert rms <= math.sqrt(3) * dd.GPS_STD
    assert err.max() <= 5 * dd.GPS_STD
    # heading from one fix's lever arm alone has σ ≈ σ_gps / lever arm
    assert np.sqrt(np.mean(yaw**2)) <= dd.GPS_STD / dd.GPS_LEVER_ARM[0]


def test_pose_is_predicted_to_now(run):
    """publish_at 'now': the pose is predicted to the node's clock after each solve, just before
    it is published, so it arrives a delivery delay after its stamp — not a solve (~0.05-0.1 s
    here) plus a message latency behind, as the newest pose node would be."""
    tf = run["listener"]["tf"]
    lag = np.array([r[0] - r[1] for r in tf])
    print(f"receive − stamp: median {np.median(lag):.4f} s, max {lag.max():.4f} s")
    assert lag.min() >= -0.005  # one clock for all processes: a stamp is never from the future
    assert np.median(lag) <= 0.05
    assert lag.max() <= 1.0 / 5.0  # within one estimation period


def test_odometry_matches_tf_and_has_a_covariance(run):
    odo = run["listener"]["odometry"]
    tf = {round(r[1], 6): r for r in run["listener"]["tf"]}
    # one of each per cycle (the listener may stop between the two of the last cycle)
    assert abs(len(odo) - len(tf)) <= 1
    for o in odo[:-1]:  # (the last one's transform may not have been received)
        r = tf[round(o["t"], 6)]
        if o["t"] < run["t0"] + dd.WINDOW:  # while the window fills, see test_tf_tracks_the_ground_truth
            continue
        assert o["frames"] == ["world", "base_link"]
        assert np.allclose(o["pose"], r[4:11])
        cov = np.array(o["covariance"]).reshape(6, 6)
        assert np.allclose(cov, cov.T)
        np.linalg.cholesky(cov[:2, :2] + 1e-15 * np.eye(2))
        # the fused position is better determined than a single fix
        assert np.all(np.sqrt(np.diag(cov)[:2]) < dd.GPS_STD)


def test_online_calibration_and_runtime_switch(run):
    sp = run["listener"]["set_parameters"]
    assert sp[0]["name"] == "parameters.Odo_r.fixed" and sp[0]["successful"], sp
    assert sp[1]["name"] == "sensors.NoSuchSensor.enabled" and not sp[1]["successful"], sp
    params = run["listener"]["parameters"]
    t_fix = run["t0"] + sp[0]["when"]
    before = [p for p in params if p["received"] < t_fix - 0.5]
    after = [p for p in params if p["received"] > t_fix + 0.5]
    assert before and after
    assert all(p["Odo_r"]["message"] == "estimated" for p in before)
    assert all(p["Odo_r"]["message"] == "fixed" for p in after)
    # a fixed parameter no longer moves
    assert len({p["Odo_r"]["value[0]"] for p in after}) == 1
    last = params[-1]
    r = float(last["Odo_r"]["value[0]"])
    L, sigma_L = float(last["Odo_L"]["value[0]"]), float(last["Odo_L"]["sigma[0]"])
    print(f"r = {r:.6f} (true {dd.TRUE_R}), L = {L:.6f} ± {sigma_L:.6f} (true {dd.TRUE_L})")
    # the calibration removes at least 90 % of the initial error (9 mm in r, 45 mm in L) ...
    assert abs(r - dd.TRUE_R) < 0.1 * abs(dd.INITIAL_R - dd.TRUE_R)
    assert abs(L - dd.TRUE_L) < 0.1 * abs(dd.INITIAL_L - dd.TRUE_L)
    # ... and L's error is consistent with its published standard deviation
    assert abs(L - dd.TRUE_L) < 5 * sigma_L
    # the calibrated configuration written at shutdown holds the same values
    calibrated = yaml.safe_load(run["calibrated"])["parameters"]
    assert calibrated["Odo_r"] == {"value": [r], "fixed": True}
    assert calibrated["Odo_L"]["fixed"] is False
    assert abs(calibrated["Odo_L"]["value"][0] - L) < 5 * sigma_L
