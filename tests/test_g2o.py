"""Pose graphs from g2o files through the Python API and the CLI.

References that roamfree does not compute: the optimum costs are the "GTSAM error at optimum"
column of the pose-graph README (§5b, 6 significant digits, so the tolerance is half a unit of
the last digit); the cost at given poses is cross-checked against ``gtsam``'s ``graph.error`` of
the same file read by ``gtsam.readG2o`` (skipped with a message when ``gtsam`` is not
importable), on files with edges i > j among them (smallGrid3D: 33, MIT: 20); first poses
are parsed from the file here, independently of the reader.

Data: ``$ROAMFREE_DATA/pose_graphs`` or ``<repository>/../shared/data/pose_graphs``.
"""

from __future__ import annotations

import math
import os
import pathlib
import threading
import time

import numpy as np
import pytest
import roamfree as rf
from roamfree.cli import main as cli_main

ROOT = pathlib.Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def data() -> pathlib.Path:
    base = os.environ.get("ROAMFREE_DATA")
    folder = (pathlib.Path(base) if base else ROOT.parent / "shared" / "data") / "pose_graphs"
    if not (folder / "README.md").exists():
        pytest.skip(f"pose-graph data not found in {folder} (set ROAMFREE_DATA to the shared data folder)")
    return folder


def first_vertex(path: pathlib.Path) -> tuple[int, np.ndarray]:
    """The first VERTEX line, parsed here: [x y θ] or [x y z qw qx qy qz] (file: qx qy qz qw)."""
    for line in path.read_text().splitlines():
        f = line.split()
        if f and f[0].startswith("VERTEX"):
            v = np.array([float(x) for x in f[2:]])
            if f[0] == "VERTEX_SE3:QUAT":
                q = v[[6, 3, 4, 5]]
                v = np.concatenate([v[:3], q / np.linalg.norm(q)])
            return int(f[1]), v
    raise AssertionError(f"no VERTEX line in {path}")


@pytest.mark.parametrize("method", [rf.SolverMethod.LEVENBERG_MARQUARDT, rf.SolverMethod.DOGLEG])
@pytest.mark.parametrize(
    ("name", "optimum", "half_unit"), [("tinyGrid3D.g2o", 9.31391, 5e-6), ("smallGrid3D.g2o", 517.925, 5e-4)]
)
def test_the_trust_region_methods_reach_gtsams_optimum(data, name, optimum, half_unit, method):
    problem = rf.g2o.load(data / name)
    stats = problem.optimize(solver=method, max_iterations=100)
    assert stats.method == method.value
    assert isinstance(stats, rf.SolveStats)
    assert abs(stats.final_cost - optimum) <= half_unit, stats
    assert stats.termination in ("cost_converged", "step_converged"), stats
    assert abs(problem.cost() - stats.final_cost) <= 1e-12 * optimum
    ids, poses = problem.poses()
    assert poses.shape == (problem.vertex_count, 7) and ids.shape == (problem.vertex_count,)
    np.testing.assert_allclose(np.linalg.norm(poses[:, 3:], axis=1), 1.0, atol=1e-12)
    first_id, first_pose = first_vertex(data / name)
    assert ids[0] == first_id and problem.fixed_ids == [first_id]
    np.testing.assert_allclose(poses[0], first_pose, atol=1e-15, err_msg="the gauge pose is held fixed")


def test_planar_poses_are_x_y_theta_with_wrapped_heading(data):
    problem = rf.g2o.load(data / "intel.g2o")
    assert (problem.dimension, problem.vertex_count, problem.edge_count) == (2, 1728, 2512)
    stats = problem.optimize(max_iterations=100)
    assert abs(stats.final_cost - 22.5021) <= 5e-5, stats
    ids, poses = problem.poses()
    assert poses.shape == (1728, 3) and list(ids[:3]) == [0, 1, 2]
    assert np.all(poses[:, 2] > -math.pi) and np.all(poses[:, 2] <= math.pi)


@pytest.mark.parametrize("name", ["intel.g2o", "smallGrid3D.g2o"])
def test_save_then_load_gives_the_same_graph(data, tmp_path, name):
    problem = rf.g2o.load(data / name)
    problem.optimize(max_iterations=2)
    out = tmp_path / name
    problem.save(out)
    again = rf.g2o.load(out)
    (ids, poses), (ids2, poses2) = problem.poses(), again.poses()
    np.testing.assert_array_equal(ids, ids2)
    np.testing.assert_allclose(poses2, poses, rtol=4e-16, atol=4e-16)
    assert (again.vertex_count, again.edge_count) == (problem.vertex_count, problem.edge_count)
    assert again.cost() == pytest.approx(problem.cost(), rel=1e-12)
    # the edges are written as read: saving the initial poses gives the file's cost back
    problem.reset()
    problem.save(out)
    assert rf.g2o.load(out).cost() == pytest.approx(rf.g2o.load(data / name).cost(), rel=1e-12)


@pytest.mark.parametrize(
    "name", ["tinyGrid3D.g2o", "smallGrid3D.g2o", "intel.g2o", "M3500.g2o", "MIT.g2o", "parking-garage.g2o"]
)
def test_cost_is_gtsams_error_at_the_file_vertices_and_after_a_solve(data, name):
    try:
        import gtsam
    except ImportError:
        pytest.skip("gtsam is not importable: pip install gtsam to cross-check the cost against GTSAM")
    is3d = "3D" in name or name == "parking-garage.g2o"
    graph, initial = gtsam.readG2o(str(data / name), is3d)
    problem = rf.g2o.load(data / name)
    assert problem.cost() == pytest.approx(graph.error(initial), rel=1e-9)
    problem.optimize(max_iterations=3)
    ids, poses = problem.poses()
    values = gtsam.Values()
    for i, x in zip(ids, poses):
        if is3d:
            values.insert(int(i), gtsam.Pose3(gtsam.Rot3.Quaternion(*x[3:]), x[:3]))
        else:
            values.insert(int(i), gtsam.Pose2(*x))
    assert problem.cost() == pytest.approx(graph.error(values), rel=1e-9)


def write(tmp_path, text: str) -> pathlib.Path:
    path = tmp_path / "graph.g2o"
    path.write_text(text)
    return path


def test_bad_files_get_one_clear_error(data, tmp_path):
    with pytest.raises(FileNotFoundError, match="no such file"):
        rf.g2o.load(tmp_path / "missing.g2o")
    bad = write(tmp_path, "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 x 1 0 0 1 0 1\n")
    with pytest.raises(ValueError, match=r"graph.g2o: line 3: EDGE_SE2: value 3 \(theta\) 'x' is not a number"):
        rf.g2o.load(bad)
    with pytest.raises(
        ValueError, match=r"line \d+: edge 1 -> 2: information matrix is not positive definite.*5021 of 16869"
    ):
        rf.g2o.load(data / "cubicle.g2o")
    with pytest.raises(ValueError, match="unknown option"):
        rf.g2o.load(bad, indefinite_information="CLAMP")


def test_indefinite_information_can_be_repaired_on_request(data):
    for option in (rf.g2o.IndefiniteInformation.NEAREST_PSD, rf.g2o.IndefiniteInformation.BLOCK_DIAGONAL):
        problem = rf.g2o.load(data / "cubicle.g2o", indefinite_information=option)
        assert problem.repaired_edges == 5021
        assert math.isfinite(problem.cost()) and problem.cost() > 0


def test_unknown_tags_are_counted_and_fix_sets_the_gauge(tmp_path):
    path = write(
        tmp_path,
        "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_XY 5 1 2\nFIX 1\nEDGE_SE2 0 1 1.5 0 0 1 0 0 1 0 1\n",
    )
    problem = rf.g2o.load(path)
    assert problem.skipped == {"VERTEX_XY": 1} and problem.fixed_ids == [1]
    stats = problem.optimize(max_iterations=10)
    ids, poses = problem.poses()
    # vertex 1 fixed at (1, 0, 0); vertex 0 moves to 1.5 m behind it
    np.testing.assert_allclose(poses, [[-0.5, 0, 0], [1, 0, 0]], atol=1e-9)
    assert stats.final_cost < 1e-18


def test_optimize_releases_the_gil(data):
    # sphere2500: ~0.2 s of solving on an idle 2-core machine (M3500 now takes 0.04 s, too short)
    problem = rf.g2o.load(data / "sphere2500.g2o")
    ticks = []
    worker = threading.Thread(target=lambda: problem.optimize(max_iterations=100))
    start = time.perf_counter()
    worker.start()
    while worker.is_alive():
        ticks.append(time.perf_counter())
        time.sleep(0.001)
    duration = time.perf_counter() - start
    gaps = np.diff([start, *ticks, time.perf_counter()])
    assert duration > 0.05, "the solve is too short to tell"
    assert gaps.max() < 0.5 * duration, f"the main thread stalled for {gaps.max():.3f} s of {duration:.3f} s"


def test_cli_prints_the_stats_and_writes_the_result(data, tmp_path, capsys):
    out = tmp_path / "out.g2o"
    assert cli_main(["posegraph", str(data / "tinyGrid3D.g2o"), "--out", str(out), "--max-iterations", "50"]) == 0
    text = capsys.readouterr().out
    for field in ("initial cost", "final cost", "iterations", "time", "stop reason"):
        assert field in text, text
    final = float(text.split("final cost")[1].split()[0])
    assert abs(final - 9.31391) <= 5e-6
    assert rf.g2o.load(out).cost() == pytest.approx(final, rel=1e-9)


@pytest.mark.parametrize("case", ["missing", "malformed", "indefinite"])
def test_cli_reports_bad_input_in_one_line(data, tmp_path, capsys, case):
    path = {
        "missing": tmp_path / "missing.g2o",
        "malformed": write(tmp_path, "VERTEX_SE3:QUAT 0 0 0 0 0 0 0\n"),
        "indefinite": data / "cubicle.g2o",
    }[case]
    assert cli_main(["posegraph", str(path)]) == 1
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("roamfree posegraph: error: "), captured.err
    assert "Traceback" not in captured.err and captured.out == ""


def test_trace_replays_the_solve_iteration_by_iteration(data):
    problem = rf.g2o.load(data / "tinyGrid3D.g2o")
    start = problem.poses()[1].copy()
    rows = problem.trace(max_iterations=100)
    np.testing.assert_array_equal(problem.poses()[1], start, err_msg="the trace leaves the poses at the start")
    assert [r["iteration"] for r in rows] == list(range(1, len(rows) + 1))
    costs = [r["cost"] for r in rows]
    assert all(b <= a for a, b in zip(costs, costs[1:])), costs
    assert all(r["termination"] == "max_iterations" for r in rows[:-1])
    stats = problem.optimize(max_iterations=100)
    assert (rows[-1]["iteration"], rows[-1]["termination"]) == (stats.iterations, stats.termination)
    assert rows[-1]["cost"] == stats.final_cost
    parts = problem.time_parts(repeats=3)
    assert set(parts) == {"linearize", "cost", "iteration"} and all(v > 0 for v in parts.values())
