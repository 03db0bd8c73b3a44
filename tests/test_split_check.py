"""``roamfree calibrate --split-check``: the log's two halves calibrated apart, and the parameters
they disagree on beyond their 1σ named (roamfree.commands.split_check).

A simulated differential-drive log with GPS (CSV): with the simulator's noise the halves agree
with each other and with the simulator's true r and L; with the wheel speeds of the second half
read 10 % high (a wheel radius that changed half way, which a constant r cannot explain) the
check names Odo_r."""

from __future__ import annotations

import json

import numpy as np
import pytest
from roamfree import sim
from roamfree.cli import main
from roamfree.commands.split_check import Z_LIMIT, _rotation_difference_deg
from roamfree.quaternions import quat_mul
from test_config import TRUE_L, TRUE_R, diff_drive_config, write_diff_drive_log

DURATION = 30.0


def _calibrate(folder, out, capsys):
    code = main(["calibrate", str(diff_drive_config(folder)), str(folder), "--out", str(out), "--quiet",
                 "--no-report", "--split-check"])  # fmt: skip
    stdout, err = capsys.readouterr()
    assert code == 0, err
    return json.loads((out / "summary.json").read_text()), stdout


@pytest.fixture(scope="module")
def scenario():
    return sim.DiffDriveScenario(duration=DURATION, r=TRUE_R, L=TRUE_L, encoder_rate=50.0, seed=11)


def test_the_halves_of_a_consistent_log_agree_and_recover_the_truth(scenario, tmp_path, capsys):
    write_diff_drive_log(tmp_path / "log", scenario)
    summary, stdout = _calibrate(tmp_path / "log", tmp_path / "out", capsys)
    split = {f["name"]: f for f in summary["split_check"]}
    assert set(split) == {"Odo_r", "Odo_L"}
    for name, truth in (("Odo_r", TRUE_R), ("Odo_L", TRUE_L)):
        f = split[name]
        assert f["consistent"] and abs(f["z"][0]) <= Z_LIMIT, f
        # each half on its own against the simulator's value, within 4σ of that half
        for value, sigma in ((f["first"], f["sigma_first"]), (f["second"], f["sigma_second"])):
            assert abs(value[0] - truth) < 4 * sigma[0], (name, value, sigma)
        # the difference is the difference of the two estimates
        assert f["difference"][0] == pytest.approx(f["second"][0] - f["first"][0])
    assert "split check: the two halves of the log agree within 3σ on 2 of 2 parameters" in stdout


def test_a_wheel_radius_that_changes_half_way_is_named(scenario, tmp_path, capsys):
    enc = scenario.encoders()
    z = np.array(enc.z, dtype=float)
    z[enc.t > DURATION / 2] *= 1.10  # the second half's wheels turn 10 % faster for the same motion
    write_diff_drive_log(tmp_path / "log", scenario, encoders=sim.Readings(enc.t, z, enc.cov, None, "encoders"))
    summary, stdout = _calibrate(tmp_path / "log", tmp_path / "out", capsys)
    r = next(f for f in summary["split_check"] if f["name"] == "Odo_r")
    assert not r["consistent"] and abs(r["z"][0]) > Z_LIMIT, r
    # the first half is the simulator's r; the second sees ω 10 % high for the same speed, so a
    # smaller r (r/1.1 on its own; its first pose, from the whole-log solution, pulls it up)
    assert abs(r["first"][0] - TRUE_R) < 4 * r["sigma_first"][0], r
    assert TRUE_R / 1.10 - 4 * r["sigma_second"][0] < r["second"][0] < TRUE_R - 10 * r["sigma_second"][0], r
    assert "! Odo_r: the log's two halves give estimates" in stdout


def test_rotation_difference_is_the_right_tangent_vector():
    """qb = qa ⊗ exp(δθ) with δθ = 3° about x, qa 40° about z: δθ comes back in degrees."""
    qa = np.array([np.cos(np.radians(20)), 0.0, 0.0, np.sin(np.radians(20))])
    qd = np.array([np.cos(np.radians(1.5)), np.sin(np.radians(1.5)), 0.0, 0.0])
    np.testing.assert_allclose(_rotation_difference_deg(qa, quat_mul(qa, qd)), [3.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(_rotation_difference_deg(qa, -quat_mul(qa, qd)), [3.0, 0.0, 0.0], atol=1e-9)
