"""The YAML configuration: its schema follows the core's sensor registry, its errors are one line
naming the file, line and field, and a configured problem estimates what the same problem built
through the Python API estimates, from readings written to CSV files.

The simulated robot (``roamfree.sim.DiffDriveScenario``: 50 Hz wheel encoders, a GPS 0.3 m ahead
of the odometric centre at 5 Hz, σ 2 cm) is the test bench; its ground truth judges the results.
"""

from __future__ import annotations

import csv
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest
import roamfree as rf
import yaml
from roamfree import sim
from roamfree.api import SENSOR_SPECS, ParameterSpec, SensorSpec
from roamfree.config import ConfigError, load_config, read_config
from roamfree.config.calibrated import write_calibrated
from roamfree.config.session import T0_LEAD, feature_from_reading

TRUE_R, TRUE_L = 0.159, 0.545
LEVER = (0.3, 0.0, 0.0)
GPS_STD = 0.02


# --- a simulated log as CSV files ------------------------------------------------------------


def write_table(path: Path, header: list[str], rows) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in rows:
            w.writerow([repr(float(v)) for v in row])


def write_diff_drive_log(folder: Path, scenario, gps_rate: float = 5.0, encoders=None) -> dict:
    """odometry.csv (t, wl, wr), gps.csv (t, x, y, z), truth.csv (t, x, y, z, qw, qx, qy, qz)."""
    folder.mkdir(parents=True, exist_ok=True)
    enc = scenario.encoders() if encoders is None else encoders
    gps = scenario.gps(rate=gps_rate, displacement=LEVER, std=GPS_STD)
    write_table(folder / "odometry.csv", ["t", "wl", "wr"], np.c_[enc.t, enc.z])
    write_table(folder / "gps.csv", ["t", "x", "y", "z"], np.c_[gps.t, gps.z])
    gt = scenario.ground_truth()
    write_table(folder / "truth.csv", ["t", "x", "y", "z", "qw", "qx", "qy", "qz"], np.c_[gt.t, gt.poses])
    return {"encoders": enc, "gps": gps, "truth": gt}


def encoders_of(scenario, r: float, L: float, std: float, seed: int = 1):
    """Wheel-speed readings of any planar scenario (interval twists → [ω_l, ω_r] + noise)."""
    v, w = scenario.interval_twist[:, 0], scenario.interval_twist[:, 2]
    z = np.c_[(v - w * L / 2) / r, (v + w * L / 2) / r]
    z = z + std * np.random.default_rng(seed).standard_normal(z.shape)
    return sim.Readings(scenario.tick_times[1:], z, std**2 * np.eye(2), None, "encoders")


DIFF_DRIVE_YAML = """\
name: simulated diff drive
calibrate: {{method: LEVENBERG_MARQUARDT, iterations: 60}}
initial_pose: {{pose: [0, 0, 0, 1, 0, 0, 0]{t0}}}
ground_truth: {{file: truth.csv, time: t, x: x, y: y, z: z, quaternion: [qw, qx, qy, qz]}}
sensors:
  Odo:
    type: DIFF_DRIVE_KINEMATIC
    master: true
    source: {{file: odometry.csv, time: t, z: [wl, wr]}}
    covariance: [{enc_var}, {enc_var}]
    parameters:
      r: {{value: 0.150, fixed: false}}
      L: {{value: 0.500, fixed: false}}
  GPS:
    type: ABSOLUTE_POSITION
    source: {{file: gps.csv, time: t, z: [x, y, z]}}
    covariance: [{gps_var}, {gps_var}, {gps_var}]
    displacement: [0.3, 0.0, 0.0]
"""


def diff_drive_config(folder: Path, enc_std: float = 0.05, extra: str = "", t0: float | None = 0.0) -> Path:
    """The simulated robot's configuration. The simulator's first pose is at its t0 and its first
    encoder reading one tick later, covering the tick before it: ``t0`` says so (None: the
    default, just before the first master reading)."""
    path = folder / "robot.yaml"
    t0_text = "" if t0 is None else f", t0: {t0!r}"
    path.write_text(DIFF_DRIVE_YAML.format(enc_var=enc_std**2, gps_var=GPS_STD**2, t0=t0_text) + extra)
    return path


@pytest.fixture(scope="module")
def eight_log(tmp_path_factory):
    folder = tmp_path_factory.mktemp("eight")
    scenario = sim.DiffDriveScenario(duration=20.0, r=TRUE_R, L=TRUE_L, encoder_rate=50.0, seed=3)
    data = write_diff_drive_log(folder, scenario)
    return folder, scenario, data


def solve(session, iterations: int = 60):
    for r in session.readings():
        session.feed(r)
    session.problem.estimate(iterations)
    return session.problem


# --- the schema follows the registry ----------------------------------------------------------


def _minimal_sensor(name: str, spec) -> dict:
    params = {
        p.suffix: {"value": list(p.typical) if p.dim > 1 else p.typical[0]}
        for p in spec.parameters
        if p.nominal is None
    }
    n = spec.reading_dims[0]
    entry = {"type": name, "parameters": params, "covariance": [1.0] * n,
             "source": {"file": "f.csv", "time": "t", "z": [f"c{i}" for i in range(n)]}}  # fmt: skip
    if spec.kinematic:
        entry["master"] = True
    return entry


@pytest.mark.parametrize("type_name", list(SENSOR_SPECS))
def test_every_registered_sensor_type_is_configurable(type_name):
    """Every type of the registry validates with its required parameters, and the validator names
    the type's own parameters (from the registry) when one is missing or unknown."""
    from roamfree.config import parse_config

    spec = SENSOR_SPECS[type_name]
    master = _minimal_sensor("GENERIC_ODOMETER", SENSOR_SPECS["GENERIC_ODOMETER"])
    sensors = {"S": _minimal_sensor(type_name, spec)}
    if not spec.kinematic:
        sensors["M"] = master
    config = parse_config({"sensors": sensors})
    assert config.sensors["S"].type == type_name
    required = [p for p in spec.parameters if p.nominal is None and not p.from_first_reading]
    for p in spec.parameters:
        if p.from_first_reading:  # may be left out: the core sets it from the first reading
            alone = _minimal_sensor(type_name, spec)
            del alone["parameters"][p.suffix]
            assert p.suffix not in parse_config({"sensors": {**sensors, "S": alone}}).sensors["S"].parameters
    if required:
        del sensors["S"]["parameters"][required[0].suffix]
        with pytest.raises(ConfigError, match=f"needs parameter '{required[0].suffix}'"):
            parse_config({"sensors": sensors})
        sensors["S"] = _minimal_sensor(type_name, spec)
    sensors["S"]["parameters"]["no_such_parameter"] = 1.0
    with pytest.raises(ConfigError) as e:
        parse_config({"sensors": sensors})
    assert "no_such_parameter" in str(e.value)
    for p in spec.parameters:
        assert p.suffix in str(e.value)


def test_a_sensor_model_added_to_the_registry_is_configurable_without_code(monkeypatch):
    """The schema reads the registry when it validates: a model registered later (here a fake
    entry) is accepted with its parameters checked against its own spec."""
    from roamfree.config import parse_config

    fake = SensorSpec(
        "WHEEL_TICKS_TEST", "a test model", "[ticks]", "e = ticks − k·s", (1,), "VELOCITY", False, None, (),
        (ParameterSpec("ticks_per_m", "EUCLIDEAN", 1, None, (1000.0,), False, "ticks per metre"),),
    )  # fmt: skip
    monkeypatch.setitem(SENSOR_SPECS, "WHEEL_TICKS_TEST", fake)
    base = {"M": _minimal_sensor("GENERIC_ODOMETER", SENSOR_SPECS["GENERIC_ODOMETER"])}
    ok = parse_config({"sensors": {**base, "W": {"type": "WHEEL_TICKS_TEST", "parameters": {"ticks_per_m": 980.0}}}})
    assert ok.sensors["W"].parameters["ticks_per_m"].value == 980.0
    with pytest.raises(ConfigError, match="ticks_per_m.*needs 1 value, got 2"):
        parse_config({"sensors": {**base, "W": {"type": "WHEEL_TICKS_TEST", "parameters": {"ticks_per_m": [1, 2]}}}})


# --- one-line errors --------------------------------------------------------------------------

GOOD = """\
sensors:
  Odo:
    type: DIFF_DRIVE_KINEMATIC
    master: true
    source: {file: odometry.csv, time: t, z: [wl, wr]}
    covariance: [0.0025, 0.0025]
    parameters:
      r: {value: 0.15, fixed: false}
      L: 0.5
  GPS:
    type: ABSOLUTE_POSITION
    source: {file: gps.csv, time: t, z: [x, y, z]}
    covariance: [1.0e-4, 1.0e-4, 1.0e-4]
    displacement: [0.3, 0.0, 0.0]
    misalignment: [0, 0, 90]
    robust_kernel: CAUCHY
"""


@pytest.mark.parametrize(
    "old, new, line, path, expected",
    [
        ("L: 0.5", "L: [0.5, 0.6]", 3, "sensors.Odo", "parameter 'L' (baseline"),
        ("CAUCHY", "CAUCHO", 16, "sensors.GPS.robust_kernel", "'HUBER' or 'CAUCHY'"),
        ("[0, 0, 90]", "[0, 90]", 15, "sensors.GPS.misalignment", "[roll, pitch, yaw] in degrees or a quaternion"),
        (
            "type: ABSOLUTE_POSITION",
            "type: ABSOLUTE_POSITON",
            11,
            "sensors.GPS",
            "unknown sensor type 'ABSOLUTE_POSITON'",
        ),
        ("      L: 0.5\n", "", 3, "sensors.Odo", "needs parameter 'L'"),
        ("master: true", "master: false", 1, "(top level)", "exactly one sensor must be the master"),
        ("robust_kernel:", "robust:", 11, "sensors.GPS", "unknown field 'robust' (expected one of:"),
        ("[1.0e-4, 1.0e-4, 1.0e-4]", "[1.0e-4, -1, 1.0e-4]", 13, "sensors.GPS.covariance", "finite and positive"),
        ("z: [x, y, z]", "z: [x, y]", 11, "sensors.GPS", "reading has 3 values; the source gives 2"),
        ("value: 0.15", "value: abc", 8, "sensors.Odo.parameters.r.value", "expected a number"),
        ("{file: gps.csv,", "{fil: gps.csv,", 12, "sensors.GPS.source", "a bag topic (topic: …) or CSV columns"),
    ],
)
def test_a_bad_configuration_is_one_line_naming_file_line_field_and_expectation(
    tmp_path, old, new, line, path, expected
):
    assert old in GOOD
    bad = tmp_path / "bad.yaml"
    bad.write_text(GOOD.replace(old, new, 1))
    with pytest.raises(ConfigError) as e:
        read_config(bad)
    message = str(e.value)
    assert "\n" not in message
    assert message.startswith(f"{bad}:{line}: {path}: "), message
    assert expected in message


def test_good_configuration_and_yaml_syntax_error(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text(GOOD)
    config = read_config(good)
    assert config.master == "Odo"
    assert config.sensors["Odo"].parameters["L"].fixed  # a bare value is a known value
    assert not config.sensors["Odo"].parameters["r"].fixed  # the mapping form is estimated
    broken = tmp_path / "broken.yaml"
    broken.write_text("sensors:\n  Odo: [unclosed\n")
    with pytest.raises(ConfigError, match=r"broken.yaml:\d+: not valid YAML"):
        read_config(broken)
    with pytest.raises(ConfigError, match="no such configuration file"):
        read_config(tmp_path / "missing.yaml")


# --- building and estimating -----------------------------------------------------------------


def test_configured_calibration_matches_the_api_and_the_truth(eight_log):
    """The configured problem is the problem of the README's listing: r, L and the trajectory
    come out the same as through the Python API (same readings, same solver), and within 4σ of
    the truth."""
    folder, scenario, data = eight_log
    session = load_config(diff_drive_config(folder), folder)
    problem = solve(session)
    api = rf.FusionProblem(None, t0=session.t0, x0=[0, 0, 0, 1, 0, 0, 0], solver=rf.SolverMethod.LEVENBERG_MARQUARDT)
    api.add_sensor("Odo", rf.SensorType.DIFF_DRIVE_KINEMATIC, master=True)
    api.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_r", [0.150], fixed=False)
    api.add_parameter(rf.ParameterType.EUCLIDEAN_1D, "Odo_L", [0.500], fixed=False)
    api.add_sensor("GPS", rf.SensorType.ABSOLUTE_POSITION)
    api.set_sensor_displacement("GPS", LEVER, fixed=True)
    events = sorted(
        [(t, 0, "Odo", z, data["encoders"].cov) for t, z in zip(data["encoders"].t, data["encoders"].z)]
        + [(t, 1, "GPS", z, data["gps"].cov) for t, z in zip(data["gps"].t, data["gps"].z)],
        key=lambda e: (e[0], e[1]),
    )
    for t, _, name, z, cov in events:
        api.add_measurement(name, t, z, cov)
    api.estimate(60)
    for name in ("Odo_r", "Odo_L"):
        np.testing.assert_allclose(problem.get_parameter(name), api.get_parameter(name), rtol=1e-9)
    np.testing.assert_allclose(problem.get_trajectory()[1], api.get_trajectory()[1], atol=1e-9)
    for name, truth in (("Odo_r", TRUE_R), ("Odo_L", TRUE_L)):
        sigma = math.sqrt(problem.get_parameter_covariance(name)[0, 0])
        assert abs(problem.get_parameter(name)[0] - truth) < 4 * sigma, name


def test_t0_precedes_the_first_master_reading_and_earlier_readings_are_counted(tmp_path):
    """The core refuses a master reading at t0 and readings before the first master reading have
    no pose: the first pose is put 1 µs before the first master reading and the earlier readings
    are counted, not fed."""
    scenario = sim.DiffDriveScenario(duration=4.0, r=TRUE_R, L=TRUE_L, encoder_rate=50.0, seed=0, t0=100.0)
    data = write_diff_drive_log(tmp_path, scenario)
    # GPS fixes before the encoders start
    rows = np.c_[data["gps"].t, data["gps"].z]
    early = np.c_[[99.0, 99.5], rows[:2, 1:]]
    write_table(tmp_path / "gps.csv", ["t", "x", "y", "z"], np.r_[early, rows])
    session = load_config(diff_drive_config(tmp_path, t0=None), tmp_path)
    first = data["encoders"].t[0]
    assert session.t0 == pytest.approx(first - T0_LEAD, abs=1e-9) and session.t0 < first
    results = [session.feed(r) for r in session.readings()]
    assert session.before_first_master == {"GPS": 2}
    assert all(r == rf.MeasurementStatus.ATTACHED for r in results)
    assert session.problem.get_counts("Odo")["attached"] == len(data["encoders"].t)


def test_calibrated_configuration_round_trips_with_sigma(eight_log, tmp_path):
    """The written configuration validates with the same schema, holds the estimates in place of
    the initial values with their 1σ, keeps the fixed ones, and configures the same problem."""
    folder, _, _ = eight_log
    config_path = diff_drive_config(folder)
    session = load_config(config_path, folder)
    problem = solve(session)
    sigma = {n: np.sqrt(np.diag(problem.get_parameter_covariance(n))) for n in ("Odo_r", "Odo_L")}
    raw = yaml.safe_load(config_path.read_text())
    out = write_calibrated(tmp_path / "calibrated.yaml", session, raw, sigma)
    again = read_config(out)
    for suffix in ("r", "L"):
        p = again.sensors["Odo"].parameters[suffix]
        assert p.value == pytest.approx(problem.get_parameter(f"Odo_{suffix}")[0], rel=1e-9)
        assert p.sigma == pytest.approx(sigma[f"Odo_{suffix}"][0], rel=1e-2)
        assert not p.fixed
    assert again.sensors["GPS"].displacement.fixed and again.sensors["GPS"].displacement.value == [0.3, 0.0, 0.0]
    assert out.read_text().startswith("# Calibrated by 'roamfree calibrate'")


def test_transform_where_and_one_per_split_a_csv(tmp_path):
    """A unicycle (v, ω) file read as diff-drive wheel speeds through a linear transform gives the
    same readings and covariance A Σ Aᵀ; where keeps rows; one_per makes one sensor per key
    placed by the family's displacement."""
    t = np.arange(1, 6) * 0.1
    write_table(tmp_path / "vw.csv", ["t", "v", "w", "ok"], np.c_[t, 0.5 + 0 * t, 0.2 + 0 * t, [1, 1, 0, 1, 1]])
    write_table(
        tmp_path / "lm.csv", ["t", "id", "x", "y", "z"], [[0.1, 1, 1, 0, 0], [0.1, 2, 0, 1, 0], [0.3, 1, 1, 0, 0]]
    )
    (tmp_path / "c.yaml").write_text(
        textwrap.dedent("""\
        sensors:
          Odo:
            type: DIFF_DRIVE_KINEMATIC
            master: true
            source: {file: vw.csv, time: t, z: [v, w], transform: [[1, -0.5], [1, 0.5]], where: {ok: 1}}
            covariance: [0.01, 0.04]
            parameters: {r: 1.0, L: 1.0}
          Cam:
            type: FIXED_FEATURE_POSITION
            source: {file: lm.csv, time: t, z: [x, y, z]}
            one_per: {column: id}
            covariance: [0.01, 0.01, 0.01]
            displacement: {value: [0.1, 0, 0], fixed: false}
            parameters:
              Fposition: {value: {1: [2, 0, 0], 2: [0, 2, 0]}}
        """)
    )
    session = load_config(tmp_path / "c.yaml", tmp_path)
    assert [s.name for s in session.sources.sensors] == ["Odo", "Cam_1", "Cam_2"]
    readings = list(session.readings())
    odo = [r for r in readings if r.sensor == "Odo"]
    assert [r.t for r in odo] == pytest.approx([0.1, 0.2, 0.4, 0.5])
    np.testing.assert_allclose(odo[0].z, [0.5 - 0.1, 0.5 + 0.1])
    A = np.array([[1, -0.5], [1, 0.5]])
    np.testing.assert_allclose(odo[0].cov, A @ np.diag([0.01, 0.04]) @ A.T)
    assert [r.sensor for r in readings if r.sensor != "Odo"] == ["Cam_1", "Cam_2", "Cam_1"]
    p = session.problem
    np.testing.assert_array_equal(p.get_parameter("Cam_2_Fposition"), [0, 2, 0])
    p.set_parameter("Cam_displacement", [0.2, 0, 0])  # the family's placement is every member's
    np.testing.assert_array_equal(p.get_parameter("Cam_1_displacement"), [0.2, 0, 0])
    np.testing.assert_array_equal(p.get_parameter("Cam_2_displacement"), [0.2, 0, 0])


def test_first_sight_inverts_the_feature_models():
    """The first-sight initial value reproduces the reading through the model (docs/sensors.md):
    for a sensor pose and a feature, the reading the model predicts maps back to the feature."""
    from roamfree.quaternions import quat_mul, quat_to_rot

    rng = np.random.default_rng(4)
    for _ in range(20):
        p_s = rng.normal(size=3)
        q = rng.normal(size=4)
        q_ws = q / np.linalg.norm(q)
        F = p_s + rng.normal(size=3) * 3
        local = quat_to_rot(q_ws).T @ (F - p_s)
        np.testing.assert_allclose(feature_from_reading("FIXED_FEATURE_POSITION", p_s, q_ws, local)["Fposition"], F)
        rho, beta = np.linalg.norm(local), math.atan2(local[1], local[0])
        eps = math.atan2(local[2], math.hypot(local[0], local[1]))
        spatial = feature_from_reading("FIXED_FEATURE_RANGE_BEARING", p_s, q_ws, np.array([rho, beta, eps]))
        np.testing.assert_allclose(spatial["Fposition"], F, atol=1e-12)
        qf = rng.normal(size=4)
        qf /= np.linalg.norm(qf)
        z_q = quat_mul(np.array([q_ws[0], *-q_ws[1:]]), qf)
        pose = feature_from_reading("FIXED_FEATURE_POSE", p_s, q_ws, np.r_[local, z_q])
        assert abs(abs(np.dot(pose["Forientation"], qf)) - 1) < 1e-12


def test_features_initialized_at_first_sight_converge_to_the_truth(tmp_path):
    """Landmarks configured first_sight are added at their first reading from the predicted pose;
    the calibration then finds them within 5σ of their true positions."""
    scenario = sim.DiffDriveScenario(duration=15.0, r=TRUE_R, L=TRUE_L, encoder_rate=50.0, seed=5)
    write_diff_drive_log(tmp_path, scenario)
    feats = scenario.features(rate=10.0, max_range=3.0, std=0.02)
    write_table(tmp_path / "features.csv", ["t", "id", "x", "y", "z"], np.c_[feats.t, feats.ids, feats.z])
    extra = textwrap.dedent("""\
          Cam:
            type: FIXED_FEATURE_POSITION
            source: {file: features.csv, time: t, z: [x, y, z]}
            one_per: {column: id}
            covariance: [4.0e-4, 4.0e-4, 4.0e-4]
            parameters:
              Fposition: {value: first_sight, fixed: false}
        """)
    config = diff_drive_config(tmp_path, extra=textwrap.indent(extra, "  "))
    session = load_config(config, tmp_path)
    problem = solve(session)
    truth = scenario.default_feature_positions()
    ids = sorted({int(i) for i in feats.ids})
    assert len(session.first_sighted) == len(ids)
    for i in ids:
        name = f"Cam_{i}_Fposition"
        sigma = np.sqrt(np.diag(problem.get_parameter_covariance(name)))
        assert np.all(np.abs(problem.get_parameter(name) - truth[i]) < 5 * sigma + 1e-9), name


def test_initial_pose_from_the_first_fix_and_the_course(eight_log):
    """from_sensor: the position is the first fix minus the lever arm turned by the heading, the
    heading the course over ground; the pose is then free with a prior."""
    folder, scenario, data = eight_log
    config = diff_drive_config(folder)
    text = config.read_text().replace(
        "initial_pose: {pose: [0, 0, 0, 1, 0, 0, 0], t0: 0.0}", "initial_pose: {from_sensor: GPS, course_distance: 0.3}"
    )
    config.with_name("from_gps.yaml").write_text(text)
    session = load_config(config.with_name("from_gps.yaml"), folder)
    truth = scenario.pose_at(session.t0)
    heading = 2 * math.atan2(session.x0[6], session.x0[3])
    true_heading = 2 * math.atan2(truth[6], truth[3])
    # the course over 0.3 m of a curving path: within a few degrees; the position within the GPS noise
    assert abs(math.remainder(heading - true_heading, 2 * math.pi)) < math.radians(10)
    assert np.linalg.norm(np.asarray(session.x0[:2]) - truth[:2]) < 5 * GPS_STD + 0.3 * math.radians(10)
    problem = solve(session)
    t, X = problem.get_trajectory()
    assert np.sqrt(np.mean(np.sum((X[:, :2] - scenario.pose_at(t)[:, :2]) ** 2, axis=1))) < 0.05


def test_missing_column_and_missing_log_are_config_errors(eight_log, tmp_path):
    folder, _, _ = eight_log
    bad = diff_drive_config(tmp_path)
    bad.write_text(bad.read_text().replace("z: [x, y, z]", "z: [x, y, altitude]"))
    for name in ("odometry.csv", "gps.csv", "truth.csv"):
        (tmp_path / name).write_bytes((folder / name).read_bytes())
    with pytest.raises(ConfigError, match=r"gps.csv: no column 'altitude' \(sensor 'GPS'; columns: t, x, y, z\)"):
        load_config(bad, tmp_path)
    with pytest.raises(ConfigError, match="no such log"):
        load_config(bad, tmp_path / "nowhere")
