"""The report: the run record's checks, residual statistics on hand-made residuals, and the page
and figures written from records whose numbers are known by construction; then a record filled
from a real FusionProblem run, as the command line will do."""

from __future__ import annotations

import math

import numpy as np
import pytest
import roamfree as rf
from matplotlib.image import imread
from roamfree.io import ReadingSeries, merge_readings
from roamfree.quaternions import quat_to_rot
from roamfree.report import ParameterHistory, RunRecord, SensorResiduals, residual_statistics, write_report

ESTIMATE_RGB = np.array([0x1F, 0x5F, 0xA8]) / 255.0  # the estimate's colour in figures.py


def circle(n: int = 100, radius: float = 5.0):
    t = 100.0 + 0.1 * np.arange(n)
    a = np.linspace(0, 2 * np.pi, n)
    poses = np.zeros((n, 7))
    poses[:, 0], poses[:, 1] = radius * np.cos(a), radius * np.sin(a)
    poses[:, 3], poses[:, 6] = np.cos((a + np.pi / 2) / 2), np.sin((a + np.pi / 2) / 2)
    return t, poses


def has_colour(png, rgb, tol=0.08, min_pixels=50) -> bool:
    img = imread(png)[..., :3]
    return int(np.sum(np.all(np.abs(img - rgb) < tol, axis=-1))) >= min_pixels


def test_residual_statistics_by_hand():
    s = residual_statistics(np.array([[1.0, -1.0], [2.0, 0.0], [0.0, 3.5]]))
    assert s.count == 3 and s.dimension == 2
    assert s.chi2_per_dof == pytest.approx((1 + 1 + 4 + 0 + 0 + 12.25) / 6)
    assert s.mean == pytest.approx((1.0, 2.5 / 3))
    assert s.max_abs == 3.5
    assert s.beyond_3sigma == pytest.approx(1 / 6)
    assert residual_statistics(None) is None and residual_statistics(np.zeros((0, 3))) is None


def test_standard_normal_residuals_have_unit_chi2_per_dof():
    r = np.random.default_rng(0).normal(size=(1000, 3))
    s = residual_statistics(r)
    # χ²/dof of 3000 N(0,1) components: mean 1, σ √(2/3000) = 0.026; 3 σ
    assert s.chi2_per_dof == pytest.approx(1.0, abs=0.078)
    assert s.beyond_3sigma < 0.01


def test_record_checks_its_shapes():
    t, poses = circle(5)
    with pytest.raises(ValueError, match="run mode"):
        RunRecord("x", "live", t, poses)
    with pytest.raises(ValueError, match="5 times for 4 poses"):
        RunRecord("x", "batch", t, poses[:4])
    with pytest.raises(ValueError, match="sigmas"):
        ParameterHistory("r", [[1.0, 2.0]], sigmas=[[1.0]])
    with pytest.raises(ValueError, match="initial has 1 values, the estimate 2"):
        ParameterHistory("r", [1.0, 2.0], initial=[1.0])
    with pytest.raises(ValueError, match="absolute readings of 'GPS'"):
        RunRecord("x", "batch", t, poses, absolute_readings={"GPS": (t, np.zeros((3, 3)))})


def test_page_with_ground_truth_parameters_and_sensors(tmp_path):
    t, gt = circle()
    est = gt.copy()
    est[:, :3] += [0.3, 0.4, 0.0]  # every pose 0.5 m off: ATE RMSE = max = 0.5 m unaligned
    gps = (t[::10], gt[::10, :3] + 0.1)
    residuals = np.array([[1.0, -1.0, 0.0], [2.0, 0.0, 1.0]])  # χ²/dof = 7/6
    record = RunRecord(
        "Circle <test>",
        "batch",
        t,
        est,
        ground_truth=(t, gt),
        absolute_readings={"GPS": gps},
        parameters=[
            ParameterHistory("Odo_r", [0.1591], sigmas=[0.0002], initial=[0.150], truth=[0.159]),
            ParameterHistory(
                "Gyro_bias", [[0.01, -0.02, 0.0]], sigmas=[[1e-3, 1e-3, 2e-3]], components=["x", "y", "z"]
            ),
        ],
        sensors=[
            SensorResiduals.from_counts(
                "GPS",
                "ABSOLUTE_POSITION",
                {"attached": 10, "waiting": 0, "rejected": 2, "rejected_reasons": {"gated (χ² > 11.34)": 2}},
                normalized=residuals,
                robust_kernel="CAUCHY k=2.385",
                gate=11.34,
            ),
            SensorResiduals("Odo", "DIFF_DRIVE_KINEMATIC", attached=99, disabled=3),
        ],
        metadata={"config": "robot.yaml", "note": "<script>alert(1)</script>"},
    )
    page = write_report(record, tmp_path / "out")
    html = page.read_text()
    assert page.name == "index.html"
    for png in ("trajectory.png", "position_error.png", "parameters.png", "residuals.png"):
        assert (tmp_path / "out" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f'src="{png}"' in html
    assert "ATE RMSE <b>0.5 m</b>, max 0.5 m" in html
    assert "without alignment" in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html and "<script>" not in html
    assert "Circle &lt;test&gt;" in html
    assert f"{7 / 6:.3g}" in html  # GPS χ²/dof
    assert "gated (χ² &gt; 11.34): 2" in html
    assert "CAUCHY k=2.385" in html and "gate χ² 11.34" in html and "disabled 3" in html
    assert "Gyro_bias y" in html and "0.1591" in html and "0.15" in html
    # (estimate − truth)/σ of Odo_r: (0.1591 − 0.159)/0.0002 = 0.5
    assert '<td class="num">0.5</td>' in html
    assert has_colour(tmp_path / "out" / "trajectory.png", ESTIMATE_RGB)
    assert has_colour(tmp_path / "out" / "residuals.png", np.array([0xC2, 0x3B, 0x3B]) / 255.0, min_pixels=20)


def test_aligned_error_and_a_page_without_ground_truth(tmp_path):
    t, gt = circle()
    est = gt.copy()
    est[:, :3] += [0.3, 0.4, 0.0]
    aligned = write_report(
        RunRecord("a", "batch", t, est, ground_truth=(t, gt), alignment="se3"), tmp_path / "a"
    ).read_text()
    assert "after SE3 alignment" in aligned and "ATE RMSE <b>0.5" not in aligned
    plain = write_report(RunRecord("b", "online", t, est), tmp_path / "b")
    html = plain.read_text()
    assert "Error against ground truth" not in html and not (tmp_path / "b" / "position_error.png").exists()
    assert not (tmp_path / "b" / "parameters.png").exists() and (tmp_path / "b" / "trajectory.png").exists()
    apart = write_report(RunRecord("c", "batch", t, est, ground_truth=(t + 1e4, gt)), tmp_path / "c").read_text()
    assert "does not overlap the estimate in time" in apart


def test_online_parameter_history(tmp_path):
    t, poses = circle()
    k = np.arange(1, 21)
    values = 0.159 + 0.009 * np.exp(-k / 4.0)
    sigmas = 0.01 / np.sqrt(k)
    p = ParameterHistory("Odo_r", values, sigmas=sigmas[:, None], times=t[0] + 0.5 * k, initial=[0.150], truth=[0.159])
    assert p.online
    write_report(RunRecord("online", "online", t, poses, parameters=[p]), tmp_path)
    assert has_colour(tmp_path / "parameters.png", ESTIMATE_RGB)


def test_report_of_a_fusion_problem_run(tmp_path):
    """The calibration of the README's example, filled into a record the way the command line
    will: the page's ATE is the RMSE of the trajectory against the simulator's truth, computed
    here, and the GPS residuals (whitened by their 2 cm σ, computed here from the estimate since
    the core does not expose residuals yet) are consistent: χ²/dof within 3 σ of 1 for 60 dof."""
    scenario = rf.sim.DiffDriveScenario(duration=20.0, seed=0)
    enc, gps = scenario.encoders(), scenario.gps(displacement=[0.3, 0, 0], std=0.02)
    problem = rf.FusionProblem(fixed_lag_length=None, t0=0.0, solver=rf.SolverMethod.LEVENBERG_MARQUARDT)
    problem.add_sensor("Odo", type=rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [0.150])
    problem.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [0.500])
    problem.add_sensor("GPS", type=rf.SensorType.ABSOLUTE_POSITION)
    problem.set_sensor_displacement("GPS", [0.3, 0, 0])
    sources = [
        ReadingSeries.from_arrays("Odo", enc.t, enc.z, enc.cov),
        ReadingSeries.from_arrays("GPS", gps.t, gps.z, gps.cov),
    ]
    for r in merge_readings(*sources):
        problem.add_measurement(*r[:4])
    problem.estimate(50)
    t, X = problem.get_trajectory()
    truth = scenario.pose_at(t)
    nearest = np.abs(t[None, :] - gps.t[:, None]).argmin(axis=1)  # order 0: the nearest pose
    predicted = X[nearest, :3] + quat_to_rot(X[nearest, 3:]) @ np.array([0.3, 0, 0])
    residuals = (predicted - gps.z) / 0.02
    record = RunRecord(
        "calibration",
        "batch",
        t,
        X,
        ground_truth=(t, truth),
        absolute_readings={"GPS": (gps.t, gps.z)},
        parameters=[
            ParameterHistory(
                n,
                problem.get_parameter(n),
                np.sqrt(np.diag(problem.get_parameter_covariance(n))),
                initial=[g],
                truth=[v],
            )
            for n, g, v in (("Odo_r", 0.150, 0.159), ("Odo_L", 0.500, 0.545))
        ],
        sensors=[
            SensorResiduals.from_counts("Odo", "DIFF_DRIVE_KINEMATIC", problem.get_counts("Odo")),
            SensorResiduals.from_counts("GPS", "ABSOLUTE_POSITION", problem.get_counts("GPS"), normalized=residuals),
        ],
    )
    html = write_report(record, tmp_path).read_text()
    rmse = math.sqrt(np.mean(np.sum((X[:, :3] - truth[:, :3]) ** 2, axis=1)))
    assert f"ATE RMSE <b>{rmse:.4g} m</b>" in html
    stats = residual_statistics(residuals)
    assert stats.count == len(gps.t) == 20
    assert stats.chi2_per_dof == pytest.approx(1.0, abs=3 * math.sqrt(2 / 60))
    assert f"{stats.chi2_per_dof:.3g}" in html
