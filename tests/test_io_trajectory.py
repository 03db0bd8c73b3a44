"""Trajectory files (TUM, KITTI) and what other tools make of them: round trips, the quaternion
order on disk, and evo reading our TUM output with the APE we compute by hand."""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from roamfree.io import ReadError, read_kitti, read_tum, write_kitti, write_tum
from roamfree.report.alignment import absolute_trajectory_error


def yaw_pose(x, y, z, yaw):
    return [x, y, z, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def test_tum_layout_is_time_position_then_xyzw(tmp_path):
    t = [1.5, 2.0]
    poses = [yaw_pose(1, 2, 3, math.pi / 2), [0, 0, 0, 0.5, 0.5, 0.5, 0.5]]
    path = write_tum(tmp_path / "traj.txt", t, poses)
    lines = [line.split() for line in path.read_text().splitlines() if not line.startswith("#")]
    s = math.sqrt(0.5)
    assert [float(v) for v in lines[0]] == pytest.approx([1.5, 1, 2, 3, 0, 0, s, s], abs=1e-15)
    assert [float(v) for v in lines[1]] == [2.0, 0, 0, 0, 0.5, 0.5, 0.5, 0.5]
    t2, p2 = read_tum(path)
    np.testing.assert_array_equal(t2, t)
    np.testing.assert_allclose(p2, poses, atol=1e-15)


def test_kitti_layout_is_the_3x4_matrix_and_a_times_file(tmp_path):
    poses = [yaw_pose(1, 2, 3, math.pi / 2)]
    path = write_kitti(tmp_path / "poses.txt", poses, t=[7.25])
    values = [float(v) for v in path.read_text().split()]
    # R = Rz(90°): rows [0 -1 0 | 1], [1 0 0 | 2], [0 0 1 | 3]
    np.testing.assert_allclose(values, [0, -1, 0, 1, 1, 0, 0, 2, 0, 0, 1, 3], atol=1e-15)
    assert (tmp_path / "poses_times.txt").read_text().split() == ["7.25"]
    t, back = read_kitti(path, tmp_path / "poses_times.txt")
    np.testing.assert_array_equal(t, [7.25])
    np.testing.assert_allclose(back, poses, atol=1e-15)
    assert read_kitti(path)[0] is None


unit_quat = (
    st.lists(st.floats(-1, 1), min_size=4, max_size=4)
    .filter(lambda v: np.linalg.norm(v) > 0.1)
    .map(lambda v: list(np.asarray(v) / np.linalg.norm(v)))
)
pose = st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), unit_quat).map(
    lambda p: [p[0], p[1], p[2], *p[3]]
)


@settings(max_examples=40, deadline=None)
@given(
    poses=st.lists(pose, min_size=1, max_size=20),
    t0=st.floats(0, 2e9),
)
def test_round_trips(tmp_path_factory, poses, t0):
    d = tmp_path_factory.mktemp("traj")
    t = t0 + 0.1 * np.arange(len(poses))
    poses = np.array(poses)
    t2, p2 = read_tum(write_tum(d / "a.tum", t, poses))
    np.testing.assert_array_equal(t2, t)  # shortest round-trip repr: the same floats
    np.testing.assert_array_equal(p2[:, :3], poses[:, :3])
    np.testing.assert_allclose(p2[:, 3:], poses[:, 3:], atol=1e-15)
    t3, p3 = read_kitti(write_kitti(d / "a.kitti", poses, t=t, times_path=d / "t.txt"), d / "t.txt")
    np.testing.assert_array_equal(t3, t)
    np.testing.assert_array_equal(p3[:, :3], poses[:, :3])
    sign = np.where(poses[:, 3:4] < 0, -1.0, 1.0)  # KITTI keeps the rotation, w >= 0
    assert np.all(
        np.minimum(np.abs(p3[:, 3:] - sign * poses[:, 3:]), np.abs(p3[:, 3:] + sign * poses[:, 3:])).max(axis=1) < 1e-12
    )


def test_bad_files_are_one_line_errors(tmp_path):
    with pytest.raises(ReadError, match=r"no such TUM file"):
        read_tum(tmp_path / "none.txt")
    bad = tmp_path / "bad.txt"
    bad.write_text("# header\n1 2 3 4 0 0 0 1\n1 2 3\n")
    with pytest.raises(ReadError, match=r"bad\.txt: line 3 has 3 values, a TUM line has 8"):
        read_tum(bad)
    bad.write_text("1 2 3 4 0 0 0 x\n")
    with pytest.raises(ReadError, match=r"line 1: not numbers"):
        read_tum(bad)
    bad.write_text("1 0 0 0  0 2 0 0  0 0 1 0\n")
    with pytest.raises(ReadError, match=r"line 1: the 3×3 block is not a rotation"):
        read_kitti(bad)
    times = tmp_path / "t.txt"
    times.write_text("1\n2\n")
    bad.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(ReadError, match=r"2 times for the 1 poses"):
        read_kitti(bad, times)
    with pytest.raises(ValueError, match=r"not unit"):
        write_tum(tmp_path / "o.txt", [0.0], [[0, 0, 0, 2, 0, 0, 0]])
    with pytest.raises(ValueError, match=r"2 times for 1 poses"):
        write_tum(tmp_path / "o.txt", [0.0, 1.0], [[0, 0, 0, 1, 0, 0, 0]])


# --- evo -----------------------------------------------------------------------------------


def _evo_ape() -> str:
    exe = shutil.which("evo_ape") or str(Path(sys.executable).with_name("evo_ape"))
    if not Path(exe).exists():
        pytest.skip("evo is not installed (pip install evo, or pip install roamfree[test]); its TUM check is skipped")
    return exe


def _run_evo(tmp_path, *args) -> dict[str, float]:
    env = dict(os.environ, HOME=str(tmp_path), MPLBACKEND="Agg")  # evo keeps its settings in ~/.evo
    out = subprocess.run([_evo_ape(), "tum", *args], capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
    assert out.returncode == 0, out.stderr + out.stdout
    return {
        m.group(1): float(m.group(2))
        for m in re.finditer(r"^\s*(max|mean|median|min|rmse)\s+([-0-9.e]+)\s*$", out.stdout, re.M)
    }


def _figure_eight(n: int = 200):
    t = 1.7e9 + 0.1 * np.arange(n)
    s = np.linspace(0, 2 * np.pi, n)
    x, y, z = 10 * np.sin(s), 5 * np.sin(2 * s), 0.5 * np.sin(3 * s)
    yaw = np.arctan2(np.gradient(y), np.gradient(x))
    poses = np.array([yaw_pose(x[i], y[i], z[i], yaw[i]) for i in range(n)])
    return t, poses


def test_evo_reads_our_tum_files_and_prints_the_ape_we_compute(tmp_path):
    """Each estimate position is off by 0.1 m or 0.3 m, alternately, in directions that rotate:
    the unaligned APE (evo's default: translation part) has RMSE √((0.1² + 0.3²)/2), max 0.3,
    mean 0.2, by construction."""
    t, gt = _figure_eight()
    k = np.arange(len(t))
    norm = np.where(k % 2 == 0, 0.1, 0.3)
    direction = np.stack(
        [np.cos(0.7 * k), np.sin(0.7 * k) * np.cos(0.3 * k), np.sin(0.7 * k) * np.sin(0.3 * k)], axis=1
    )
    est = gt.copy()
    est[:, :3] += norm[:, None] * direction
    write_tum(tmp_path / "ground_truth.txt", t, gt)
    write_tum(tmp_path / "estimate.txt", t, est)
    stats = _run_evo(tmp_path, "ground_truth.txt", "estimate.txt")
    # evo prints 6 decimals: agreement to their rounding
    assert stats["rmse"] == pytest.approx(math.sqrt((0.1**2 + 0.3**2) / 2), abs=1e-6)
    assert stats["max"] == pytest.approx(0.3, abs=1e-6)
    assert stats["min"] == pytest.approx(0.1, abs=1e-6)
    assert stats["mean"] == pytest.approx(0.2, abs=1e-6)


def test_evo_aligned_ape_agrees_with_our_umeyama(tmp_path):
    """An estimate in another world frame (rotated 30° about a tilted axis and shifted) with
    noise: evo's SE(3)-aligned APE (-a) and ours are the same alignment problem solved by two
    implementations; they must agree to evo's 6 printed decimals."""
    t, gt = _figure_eight()
    rng = np.random.default_rng(3)
    angle, axis = math.radians(30), np.array([0.2, -0.3, 1.0]) / np.linalg.norm([0.2, -0.3, 1.0])
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K
    est = gt.copy()
    est[:, :3] = (gt[:, :3] + rng.normal(scale=0.05, size=(len(t), 3))) @ R.T + [3.0, -1.0, 2.0]
    write_tum(tmp_path / "ground_truth.txt", t, gt)
    write_tum(tmp_path / "estimate.txt", t, est)
    stats = _run_evo(tmp_path, "ground_truth.txt", "estimate.txt", "-a")
    ours = absolute_trajectory_error(t, est, t, gt, alignment="se3")
    assert ours.unmatched == 0
    assert stats["rmse"] == pytest.approx(ours.rmse, abs=1e-6)
    assert stats["max"] == pytest.approx(ours.max, abs=1e-6)
    # and what is left is the noise: the RMSE of a 3-D N(0, 0.05²) error is √3·0.05, estimated
    # from 600 squared components (relative σ √(2/600)/2 = 2.9 %): within 3 σ
    assert ours.rmse == pytest.approx(math.sqrt(3) * 0.05, rel=0.09)
