"""``roamfree calibrate`` and ``roamfree track`` with the configurations shipped in examples/ on
three real logs recorded by others (``../shared/data``, or ``$ROAMFREE_DATA``), each judged
against an independent reference from that folder's README or data, and against dead
reckoning (the master sensor alone, from the same first pose, initial parameters):

* UTIAS Lost in the Woods: the laser's lever arm (README: d = 0.219 m) recovered from 0, the
  odometry's speed scale against the Vicon ground truth's, the trajectory and the 17 landmark
  positions against Vicon;
* Victoria Park: the Ackermann parameters against the README's geometry, the fused track
  against the (failing) GPS;
* Husky test1.bag: the IMU mount rotation (README: roll +90°, yaw −90°) recovered from
  identity with the gyro bias, the fused track's distance to the GPS fixes against wheel
  odometry alone.

The numbers are in docs/real-data.md. Where the full log is slow (Victoria Park: 26 min of
40 Hz odometry; the trackers' replays) a shortened segment is used, as each test says.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from roamfree.api import rpy_degrees_to_quaternion
from roamfree.cli import main
from roamfree.config import read_config
from roamfree.config.yaml_io import dump_yaml, read_yaml
from roamfree.quaternions import quat_mul, quat_to_rot

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

WOODS = Path("utias_lost_in_the_woods")
VICTORIA = Path("victoria_park")
HUSKY = Path("robot_localization_bags") / "husky_test1" / "test1.bag"


def data(relative: Path) -> Path:
    """``$ROAMFREE_DATA/relative``, else ``shared/data/relative`` beside the repository (or beside
    one of its parent folders, for a worktree); a skip that names where it looked."""
    candidates = [Path(os.environ["ROAMFREE_DATA"])] if os.environ.get("ROAMFREE_DATA") else []
    candidates += [p / "shared" / "data" for p in Path(__file__).resolve().parents[1].parents]
    for c in candidates:
        if (c / relative).exists():
            return c / relative
    pytest.skip(f"{relative} not found (looked in {', '.join(str(c) for c in candidates)}); set ROAMFREE_DATA")


def parameter(summary: dict, name: str) -> dict:
    return next(p for p in summary["parameters"] if p["name"] == name)


def undetermined(summary: dict) -> set[str]:
    return {p for f in summary["not_determined"] if f["kind"] != "correlated" for p in f["parameters"]}


# --- UTIAS Lost in the Woods ---------------------------------------------------------------------


def vicon_speed_scale(folder: Path) -> float:
    """Vicon's forward displacement over the odometry's integrated speed, over the steps where
    Vicon tracked the robot at both ends (README: 2.6 % of steps are not valid)."""
    g = np.genfromtxt(folder / "groundtruth.csv", delimiter=",", names=True)
    o = np.genfromtxt(folder / "odometry.csv", delimiter=",", names=True)
    valid = (g["valid"][1:] == 1) & (g["valid"][:-1] == 1)
    forward = np.diff(g["x_m"]) * np.cos(g["theta_rad"][:-1]) + np.diff(g["y_m"]) * np.sin(g["theta_rad"][:-1])
    integrated = o["v_m_s"][:-1] * np.diff(o["t_s"])
    return float(forward[valid].sum() / integrated[valid].sum())


@pytest.fixture(scope="module")
def woods_calibration(tmp_path_factory):
    """``roamfree calibrate examples/woods.yaml`` on the whole log (1261 s): its output folder."""
    folder = data(WOODS)
    out = tmp_path_factory.mktemp("woods") / "calibrate"
    code = main(["calibrate", str(EXAMPLES / "woods.yaml"), str(folder), "--out", str(out), "--quiet", "--no-report"])
    assert code == 0
    return folder, out


def test_woods_calibration_recovers_the_laser_lever_arm_and_the_speed_scale(woods_calibration):
    """17 landmarks unknown at start (initialized at first sight), the lever arm from 0."""
    folder, out = woods_calibration
    s = json.loads((out / "summary.json").read_text())
    lever = parameter(s, "Laser_displacement")
    assert lever["initial"] == [0.0, 0.0, 0.0]
    # README: d = 0.219 m along the robot's x axis; the issue asks for 2 cm, starting from 0
    assert abs(lever["value"][0] - 0.219) < 0.02, lever
    assert 0 < lever["sigma"][0] < 0.02 and abs(lever["value"][1]) < 0.02
    # the speed scale (the diff-drive r of unicycle input, examples/woods.yaml) against Vicon's
    # forward displacement: within 1 % (Vicon's own scale: 1.017; the estimate's 1σ is 0.2 %)
    r = parameter(s, "Odo_r")
    assert abs(r["value"][0] - vicon_speed_scale(folder)) < 0.01, r
    assert {"Laser_displacement", "Odo_r", "Odo_L"}.isdisjoint(undetermined(s))
    # against Vicon (the first pose is Vicon's): a few cm, where dead reckoning drifts metres
    ate, dr = s["metrics"]["ate"]["rmse"], s["metrics"]["ate_dead_reckoning"]["rmse"]
    assert ate < 0.1 and dr > 1.0, (ate, dr)
    # the landmarks against their surveyed positions: the range σ is 3 cm
    assert s["metrics"]["features"]["count"] == 17 and s["metrics"]["features"]["rms"] < 0.1
    # the calibrated file configures the next run: the lever arm with its 1σ
    calibrated = read_config(out / "calibrated.yaml")
    assert calibrated.sensors["Laser"].displacement.value == pytest.approx(lever["value"], abs=1e-9)
    assert calibrated.sensors["Laser"].displacement.sigma == pytest.approx(lever["sigma"], rel=0.01)


def test_evo_reads_the_woods_trajectory_and_agrees_with_vicon(woods_calibration, tmp_path):
    """``evo_ape`` on the calibrated trajectory (TUM) against Vicon (written as TUM from
    groundtruth.csv, its valid rows), projected on the plane as the ground truth is planar: its
    RMSE is the one roamfree reports."""
    import shutil
    import subprocess
    import sys

    from roamfree.io import write_tum

    evo_ape = shutil.which("evo_ape") or str(Path(sys.executable).parent / "evo_ape")
    if not Path(evo_ape).exists():
        pytest.skip("evo is not installed (pip install evo)")
    folder, out = woods_calibration
    g = np.genfromtxt(folder / "groundtruth.csv", delimiter=",", names=True)
    g = g[g["valid"] == 1]
    poses = np.zeros((len(g), 7))
    poses[:, 0], poses[:, 1] = g["x_m"], g["y_m"]
    poses[:, 3], poses[:, 6] = np.cos(g["theta_rad"] / 2), np.sin(g["theta_rad"] / 2)
    write_tum(tmp_path / "vicon.tum", g["t_s"], poses)
    result = subprocess.run(
        [evo_ape, "tum", str(tmp_path / "vicon.tum"), str(out / "trajectory.tum"), "--project_to_plane", "xy",
         "--no_warnings"],  # fmt: skip
        capture_output=True, text=True, timeout=300, env={**os.environ, "MPLBACKEND": "Agg"},
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    rmse = float(next(line.split()[-1] for line in result.stdout.splitlines() if line.strip().startswith("rmse")))
    ours = json.loads((out / "summary.json").read_text())["metrics"]["ate"]["rmse"]
    assert rmse == pytest.approx(ours, rel=0.02) and rmse < 0.1, (rmse, ours)


def test_woods_tracking_online_with_the_calibrated_sensors(woods_calibration, capsys, tmp_path):
    """The online smoother (10 s window) on the first 120 s (a shortened segment, for the suite's
    time), with the lever arm and the odometry scales of the calibration held, and the landmarks
    unknown at start: initialized at first sight and estimated in the window. (Calibrating the
    lever arm from 0 inside a 10 s window is not asked of the tracker: docs/real-data.md.)"""
    folder, out = woods_calibration
    calibrated = read_config(out / "calibrated.yaml")
    raw, _ = read_yaml(EXAMPLES / "woods.yaml")
    raw["sensors"]["Laser"]["displacement"] = list(calibrated.sensors["Laser"].displacement.value)
    for name in ("r", "L"):
        raw["sensors"]["Odo"]["parameters"][name] = calibrated.sensors["Odo"].parameters[name].value
    config = tmp_path / "woods_calibrated_sensors.yaml"
    config.write_text(dump_yaml(raw))
    code = main(["track", str(config), str(folder), "--out", str(tmp_path / "t"), "--quiet", "--no-report",
                 "--duration", "120"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    s = json.loads((tmp_path / "t" / "summary.json").read_text())
    online, dr = s["metrics"]["ate_online"]["rmse"], s["metrics"]["ate_dead_reckoning"]["rmse"]
    # the range σ is 3 cm: the online poses within 10 cm, where dead reckoning drifts a metre
    assert online < 0.1 and dr > 0.5, (online, dr)
    assert s["metrics"]["features"]["rms"] < 0.1


# --- Victoria Park ---------------------------------------------------------------------------------

#: README (original/info.txt): wheelbase L = 2.83 m
WHEELBASE = 2.83


@pytest.fixture(scope="module")
def victoria_calibration(tmp_path_factory):
    """``roamfree calibrate examples/victoria_park.yaml`` on the first 300 s of the log (a
    shortened segment: the whole 26 min batch takes minutes): its output folder."""
    folder = data(VICTORIA)
    out = tmp_path_factory.mktemp("vp") / "calibrate"
    argv = ["calibrate", str(EXAMPLES / "victoria_park.yaml"), str(folder), "--out", str(out), "--quiet",
            "--no-report", "--duration", "300"]  # fmt: skip
    assert main(argv) == 0
    return folder, out


def test_victoria_park_calibration_of_the_ackermann_parameters(victoria_calibration):
    _, out = victoria_calibration
    s = json.loads((out / "summary.json").read_text())
    wheelbase = parameter(s, "Car_wheelbase")
    # the bicycle model ignores that the encoder wheel is 0.76 m off the centreline (README):
    # the wheelbase it finds is the README's within 5 %
    assert abs(wheelbase["value"][0] - WHEELBASE) < 0.05 * WHEELBASE, wheelbase
    assert abs(parameter(s, "Car_kv")["value"][0] - 1.0) < 0.05  # a speed gain, a few % at most
    assert "Car_wheelbase" not in undetermined(s)
    fused = s["metrics"]["distance_to_GPS"]["horizontal_median"]
    dr = s["metrics"]["distance_to_GPS_dead_reckoning"]["horizontal_median"]
    # the receiver's σ is about 2 m, with jumps (the median is robust to them)
    assert fused < 4.0 and dr > 5 * fused, (fused, dr)


def test_victoria_park_tracking_online_with_the_calibrated_car(victoria_calibration, capsys, tmp_path):
    """``roamfree track --hold-parameters`` with the calibrated file, on the first 200 s
    (shortened segment): the online smoother (20 s window) with the calibrated Ackermann
    parameters held. (Estimating them inside the window is not stable: docs/real-data.md.)"""
    folder, out = victoria_calibration
    code = main(["track", str(out / "calibrated.yaml"), str(folder), "--out", str(tmp_path / "t"), "--quiet",
                 "--no-report", "--duration", "200", "--hold-parameters"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    s = json.loads((tmp_path / "t" / "summary.json").read_text())
    before, after = read_config(out / "calibrated.yaml"), read_config(tmp_path / "t" / "calibrated.yaml")
    for name in ("kv", "delta0", "wheelbase"):  # held: as calibrated
        held = after.sensors["Car"].parameters[name].value
        assert held == pytest.approx(before.sensors["Car"].parameters[name].value, rel=1e-9)
    fused = s["metrics"]["distance_to_GPS"]["horizontal_median"]
    dr = s["metrics"]["distance_to_GPS_dead_reckoning"]["horizontal_median"]
    # the receiver's σ is about 2 m (the median is robust to its jumps)
    assert fused < 4.0 and dr > 2 * fused, (fused, dr)


# --- Husky test1.bag -------------------------------------------------------------------------------

#: README: the IMU rotated +90° about x, then (extrinsically) −90° about z
MOUNT_RPY_DEG = (90.0, 0.0, -90.0)


def rotation_error_deg(q_nominal, q_estimate) -> np.ndarray:
    """δθ (°) with q_estimate = q_nominal ⊗ exp(δθ): about the sensor's own axes, as the
    calibrated file's ``sigma_deg``."""
    qn = np.asarray(q_nominal, dtype=float)
    d = quat_mul(np.array([qn[0], -qn[1], -qn[2], -qn[3]]), np.asarray(q_estimate, dtype=float))
    d = d if d[0] >= 0 else -d
    s = np.linalg.norm(d[1:])
    return np.degrees(2 * np.arctan2(s, d[0]) * d[1:] / s) if s > 0 else np.zeros(3)


def gyro_rotation_axis(bag: Path) -> np.ndarray:
    """The axis the IMU turns about (in its own frame), from its rates alone: the principal
    direction of the rates above 0.2 rad/s (the robot turns about its up axis). Independent of
    the estimate: the CSV export of the same messages beside the bag."""
    imu = np.genfromtxt(bag.parent / "imu_data.csv", delimiter=",", names=True)
    w = np.stack([imu["wx_rad_s"], imu["wy_rad_s"], imu["wz_rad_s"]], axis=1)
    axis = np.linalg.svd(w[np.abs(w).max(axis=1) > 0.2], full_matrices=False)[2][0]
    return axis * np.sign(axis[1])


@pytest.fixture(scope="module")
def husky_calibration(tmp_path_factory):
    """``roamfree calibrate examples/husky.yaml`` on the whole bag (395 s): its output folder."""
    bag = data(HUSKY)
    out = tmp_path_factory.mktemp("husky") / "calibrate"
    argv = ["calibrate", str(EXAMPLES / "husky.yaml"), str(bag), "--out", str(out), "--quiet", "--no-report"]
    assert main([*argv, "--split-check"]) == 0
    return bag, out


def test_husky_calibration_recovers_the_imu_mount_and_the_gyro_bias(husky_calibration):
    """The whole bag (395 s), read directly; the mount started from identity.

    The README's mount is the launch file's nominal one (roll +90°, yaw −90°). Its tilt — where
    the IMU's up axis is — the gyro determines (it sees the turns): recovered within 2° of the
    nominal and within 1° of the axis the rates turn about. Its rotation about the up axis only
    the accelerometer sees, through the robot's small accelerations: this log determines it to
    about 1.5° (1σ), and the estimate is within 3σ of the nominal (docs/real-data.md: about 3°
    off it, so the issue's 2° is met for the tilt, not for this angle).

    That 1σ is the information matrix's, and the split check shows it is not the real
    uncertainty: the two halves of the bag, calibrated apart, put the angle about the up axis
    18° apart, five of their combined σ (docs/real-data.md), and the check says so; the gyro
    bias, which every turn shows, they agree on."""
    bag, out = husky_calibration
    s = json.loads((out / "summary.json").read_text())
    mount = parameter(s, "Gyro_misalignment")
    assert np.allclose(mount["initial"], 0.0)  # roll, pitch, yaw (°): identity
    delta = rotation_error_deg(rpy_degrees_to_quaternion(*MOUNT_RPY_DEG), mount["quaternion"])
    sigma = np.asarray(mount["sigma"])
    assert abs(delta[0]) < 2.0 and abs(delta[2]) < 2.0, (mount["value"], delta)  # the tilt (IMU x, z)
    assert abs(delta[1]) < 3 * sigma[1] and sigma[1] < 2.0, (delta, sigma)  # about the up axis (IMU y)
    up = quat_to_rot(mount["quaternion"]).T @ np.array([0.0, 0.0, 1.0])  # O's z in the IMU frame
    assert np.degrees(np.arccos(min(1.0, up @ gyro_rotation_axis(bag)))) < 1.0
    assert "Gyro_misalignment" not in undetermined(s)
    # the gyro bias about the IMU's x and z axes against the mean rates about them over the bag
    # (the robot turns about y, up, and returns near its start), within 3σ of both
    bias = parameter(s, "Gyro_bias")
    imu = np.genfromtxt(bag.parent / "imu_data.csv", delimiter=",", names=True)
    for k, column in ((0, "wx_rad_s"), (2, "wz_rad_s")):
        mean, sem = imu[column].mean(), imu[column].std() / np.sqrt(len(imu))
        assert abs(bias["value"][k] - mean) < 3 * np.hypot(bias["sigma"][k], sem), (k, bias, mean, sem)
    split = {f["name"]: f for f in s["split_check"]}
    about_up = split["Gyro_misalignment"]
    assert not about_up["consistent"] and abs(about_up["z"][1]) > 3 and abs(about_up["difference"][1]) > 5, about_up
    assert split["Gyro_bias"]["consistent"], split["Gyro_bias"]
    fused = s["metrics"]["distance_to_GPS"]["horizontal_rms"]
    dr = s["metrics"]["distance_to_GPS_dead_reckoning"]["horizontal_rms"]
    # the receiver's horizontal σ is 0.8-1.7 m; wheel odometry alone drifts tens of metres
    assert fused < 2.5 and dr > 5 * fused, (fused, dr)


def test_husky_tracking_online_with_the_calibrated_file(husky_calibration, capsys, tmp_path):
    """``roamfree track`` with the calibrated file ``roamfree calibrate`` wrote (its parameters
    go on being estimated in the window, from the calibrated values), on the first 120 s of the
    bag (shortened segment)."""
    bag, out = husky_calibration
    code = main(["track", str(out / "calibrated.yaml"), str(bag), "--out", str(tmp_path / "t"), "--quiet",
                 "--no-report", "--duration", "120"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    s = json.loads((tmp_path / "t" / "summary.json").read_text())
    fused = s["metrics"]["distance_to_GPS"]["horizontal_rms"]
    dr = s["metrics"]["distance_to_GPS_dead_reckoning"]["horizontal_rms"]
    # the receiver's horizontal σ is 0.8-1.7 m
    assert fused < 2.5 and dr > 5 * fused, (fused, dr)
