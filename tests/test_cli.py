"""``roamfree calibrate`` and ``roamfree track`` on a simulated log written as CSV files: the
outputs (TUM and KITTI trajectories that evo reads, the calibrated configuration with 1σ, sensor
statistics, the report), one-line errors with exit status 2, and Ctrl-C keeping what was done.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from roamfree import sim
from roamfree.cli import main
from roamfree.config import read_config
from roamfree.io import read_kitti, read_tum, write_tum
from test_config import TRUE_L, TRUE_R, diff_drive_config, write_diff_drive_log

HUSKY_BAG = Path("robot_localization_bags") / "husky_test1" / "test1.bag"


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    folder = tmp_path_factory.mktemp("log")
    scenario = sim.DiffDriveScenario(duration=20.0, r=TRUE_R, L=TRUE_L, encoder_rate=50.0, seed=7)
    data = write_diff_drive_log(folder, scenario)
    return folder, scenario, data, diff_drive_config(folder)


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("command", ["calibrate", "track"])
def test_help(capsys, command):
    with pytest.raises(SystemExit) as e:
        main([command, "--help"])
    assert e.value.code == 0
    assert "--out" in capsys.readouterr().out
    assert main(["--help"]) == 0
    assert command in capsys.readouterr().out


def test_calibrate_writes_every_output(log, tmp_path, capsys):
    folder, scenario, data, config = log
    out = tmp_path / "calib"
    code, stdout, err = _run(capsys, "calibrate", str(config), str(folder), "--out", str(out), "--quiet")
    assert code == 0, err
    t, X = read_tum(out / "trajectory.tum")
    _, K = read_kitti(out / "trajectory.kitti", out / "trajectory_times.txt")
    np.testing.assert_allclose(K[:, :3], X[:, :3], atol=1e-12)
    assert len(t) == len(data["encoders"].t) + 1  # a pose per master reading, and the first pose
    # the trajectory against the simulator's truth: the GPS is 2 cm
    error = np.linalg.norm(X[:, :3] - scenario.pose_at(t)[:, :3], axis=1)
    assert np.sqrt(np.mean(error**2)) < 0.02
    calibrated = read_config(out / "calibrated.yaml")
    r = calibrated.sensors["Odo"].parameters["r"]
    assert abs(r.value - TRUE_R) < 4 * r.sigma and 0 < r.sigma < 1e-3
    summary = json.loads((out / "summary.json").read_text())
    assert summary["not_determined"] == []
    assert summary["metrics"]["ate"]["rmse"] == pytest.approx(np.sqrt(np.mean(error**2)), rel=0.05)
    assert summary["metrics"]["ate"]["rmse"] < summary["metrics"]["ate_dead_reckoning"]["rmse"]
    sensors = {s["sensor"]: s for s in summary["sensors"]}
    assert sensors["GPS"]["edges_in_cost"] == len(data["gps"].t)
    assert 0.5 < sensors["GPS"]["chi2_per_dof"] < 1.5  # the GPS's σ is the simulator's
    assert (out / "sensors.csv").read_text().splitlines()[0].startswith("sensor,type,")
    assert (out / "report" / "index.html").is_file() and (out / "report" / "residuals.png").is_file()
    assert "Odo_r" in stdout and "ATE vs ground truth" in stdout


def test_evo_reads_the_trajectory_and_agrees(log, tmp_path, capsys):
    evo_ape = shutil.which("evo_ape") or (Path(sys.executable).parent / "evo_ape")
    if not Path(evo_ape).exists():
        pytest.skip("evo is not installed (pip install evo)")
    folder, scenario, _, config = log
    out = tmp_path / "calib"
    assert _run(capsys, "calibrate", str(config), str(folder), "--out", str(out), "--quiet", "--no-report")[0] == 0
    t, X = read_tum(out / "trajectory.tum")
    write_tum(tmp_path / "truth.tum", t, scenario.pose_at(t))
    result = subprocess.run(
        [str(evo_ape), "tum", str(tmp_path / "truth.tum"), str(out / "trajectory.tum"), "--save_results",
         str(tmp_path / "ape.zip"), "--no_warnings"],  # fmt: skip
        capture_output=True, text=True, timeout=120, env={**os.environ, "MPLBACKEND": "Agg"},
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    rmse = float(next(line.split()[-1] for line in result.stdout.splitlines() if line.strip().startswith("rmse")))
    ours = np.sqrt(np.mean(np.sum((X[:, :3] - scenario.pose_at(t)[:, :3]) ** 2, axis=1)))
    assert rmse == pytest.approx(ours, rel=1e-4)


def test_track_replays_online(log, tmp_path, capsys):
    folder, scenario, _, config = log
    out = tmp_path / "track"
    code, stdout, err = _run(capsys, "track", str(config), str(folder), "--out", str(out), "--quiet", "--window", "3")
    assert code == 0, err
    # r and L start from the file's guesses: the run says so, once, and goes on
    assert err.count("warning: Odo_L, Odo_r estimated online from the configuration's guesses") == 1, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "track" and summary["solver"]["window"] == 3.0
    assert summary["estimates"] >= 190  # 10 Hz over 20 s
    t, X = read_tum(out / "online.tum")
    assert len(t) == summary["estimates"]
    error = np.linalg.norm(X[:, :3] - scenario.pose_at(t)[:, :3], axis=1)
    assert np.sqrt(np.mean(error**2)) < 0.03
    assert summary["metrics"]["ate_online"]["rmse"] == pytest.approx(np.sqrt(np.mean(error**2)), rel=0.05)


def test_track_with_a_calibrated_file_or_held_parameters_does_not_warn(log, tmp_path, capsys):
    folder, _, _, config = log
    code, _, err = _run(capsys, "calibrate", str(config), str(folder), "--out", str(tmp_path / "c"), "--quiet",
                        "--no-report")  # fmt: skip
    assert code == 0, err
    for argv in ([str(tmp_path / "c" / "calibrated.yaml")], [str(config), "--hold-parameters"]):
        code, _, err = _run(capsys, "track", argv[0], str(folder), *argv[1:], "--out", str(tmp_path / "t"),
                            "--quiet", "--no-report", "--window", "3", "--duration", "4")  # fmt: skip
        assert code == 0 and "warning" not in err, (argv, err)


def _one_line_error(code: int, err: str, command: str = "calibrate") -> str:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"roamfree {command}: error: ")
    return lines[0]


def test_malformed_configuration_is_one_line_and_exit_2(log, tmp_path, capsys):
    folder, _, _, config = log
    bad = tmp_path / "bad.yaml"
    bad.write_text(config.read_text().replace("type: ABSOLUTE_POSITION", "type: GPS_RECEIVER"))
    line = _one_line_error(*_run(capsys, "calibrate", str(bad), str(folder), "--out", str(tmp_path / "o"))[::2])
    assert "unknown sensor type 'GPS_RECEIVER'" in line and f"{bad}:" in line


def test_missing_csv_column_is_one_line_and_exit_2(log, tmp_path, capsys):
    folder, _, _, config = log
    bad = tmp_path / "bad.yaml"
    bad.write_text(config.read_text().replace("z: [wl, wr]", "z: [wl, w_right]"))
    line = _one_line_error(*_run(capsys, "track", str(bad), str(folder), "--out", str(tmp_path / "o"))[::2], "track")
    assert "odometry.csv: no column 'w_right' (sensor 'Odo'; columns: t, wl, wr)" in line


def _data_folder() -> Path | None:
    candidates = [Path(os.environ["ROAMFREE_DATA"])] if os.environ.get("ROAMFREE_DATA") else []
    candidates += [p / "shared" / "data" for p in Path(__file__).resolve().parents[1].parents]
    return next((c for c in candidates if (c / HUSKY_BAG).is_file()), None)


def test_bag_without_the_configured_topic_is_one_line_and_exit_2(tmp_path, capsys):
    data = _data_folder()
    if data is None:
        pytest.skip(
            "the Husky bag (robot_localization_bags/husky_test1/test1.bag) is not in ../shared/data; set ROAMFREE_DATA"
        )
    config = tmp_path / "bag.yaml"
    config.write_text(
        "sensors:\n  Odo:\n    type: GENERIC_ODOMETER\n    master: true\n"
        "    source: {topic: /odometry/wheels}\n    covariance: message\n"
    )
    line = _one_line_error(
        *_run(capsys, "calibrate", str(config), str(data / HUSKY_BAG), "--out", str(tmp_path / "o"))[::2]
    )
    assert "no topic '/odometry/wheels' (sensor 'Odo'; topics: /fix [sensor_msgs/msg/NavSatFix]" in line


def test_ctrl_c_stops_and_keeps_the_part_done(log, tmp_path):
    """Tracking at real time, interrupted after a few seconds: exit status 130, and the outputs
    hold the part of the log that was replayed."""
    folder, _, _, config = log
    out = tmp_path / "interrupted"
    cmd = [sys.executable, "-m", "roamfree", "track", str(config), str(folder), "--out", str(out), "--quiet",
           "--realtime-factor", "1"]  # fmt: skip
    # a shell without job control starts background jobs with SIGINT ignored, and Python keeps
    # an ignored SIGINT ignored: give the child the terminal's default, as a user's Ctrl-C has
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
    deadline = time.monotonic() + 120
    while not out.is_dir() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)  # the output folder is made when the log is open and the replay starts
    time.sleep(3.0)  # a few seconds of replay at real time
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"].startswith("reading the log")
    t, _ = read_tum(out / "trajectory.tum")
    assert 0.5 < t[-1] - t[0] < 19.0  # some of the 20 s log, not all of it


def test_the_trajectory_error_skips_ground_truth_gaps_and_a_planar_truth_has_no_height():
    """A motion-capture gap is not bridged by the chord between its ends, and a planar ground
    truth (no z column) scores the horizontal error only."""
    from roamfree.commands.metrics import trajectory_error

    gt_t = np.r_[np.arange(0.0, 5.0, 0.1), np.arange(8.0, 10.0, 0.1)]  # lost from 5 to 8 s
    gt = np.zeros((len(gt_t), 7))
    gt[:, 0], gt[:, 3] = gt_t, 1.0  # x = t, along a straight line
    t = np.arange(0.0, 10.0, 0.1)
    est = np.zeros((len(t), 7))
    est[:, 0], est[:, 3] = t, 1.0
    est[(t > 5.0) & (t < 8.0), 1] = 3.0  # far off the line in the gap: not to be scored
    est[:, 2] = 0.4  # a height the planar truth does not have
    planar = trajectory_error(t, est, (gt_t, gt), None, planar=True)
    # the 3 m off the line in the gap would show in the RMS if the gap were bridged
    assert planar["rmse"] == pytest.approx(0.0, abs=1e-9) and planar["poses"] >= 65
    assert trajectory_error(t, est, (gt_t, gt), None)["rmse"] == pytest.approx(0.4, abs=1e-9)
