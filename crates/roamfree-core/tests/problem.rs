//! The façade `FusionProblem`: the graph-management rules documented in `graph/mod.rs`, the
//! accounting of every reading (ARCHITECTURE.md invariant 4), bad input (invariant 5: the right
//! error variant, nothing changed, still solvable), and an end-to-end batch calibration of a
//! differential-drive robot whose readings are simulated here by hand.
//!
//! Expected values are computed independently in this file: the diff-drive motion by the
//! paper's equation 3 and planar trigonometry, the attachment by the documented rules on
//! binary-exact timestamps (0, 0.25, 0.5, …, so that ties really are ties).

mod common;

use common::{planar_pose, pose_difference};
use nalgebra::DMatrix;
use roamfree_core::graph::{Outcome, RejectReason, SensorCounts};
use roamfree_core::manifold::{Domain, DomainError};
use roamfree_core::solve::{CovarianceError, SolverMethod, SolverOptions};
use roamfree_core::{Error, FusionProblem, ProblemConfig};

const RADIUS: f64 = 0.15;
const BASELINE: f64 = 0.5;
const DT: f64 = 0.25;

fn cov(n: usize, variance: f64) -> DMatrix<f64> {
    DMatrix::identity(n, n) * variance
}

/// Start pose: at (1, 2) heading 0.3 rad.
fn start_pose() -> Vec<f64> {
    planar_pose(1.0, 2.0, 0.3)
}

/// A wheeled robot: diff-drive master `odo` (r, L fixed), a GPS with a lever arm, a visual
/// odometer (order 1), a marker camera (order 0, one parameter), and a second diff-drive
/// `spare` whose parameters were never added.
fn robot() -> FusionProblem {
    let config = ProblemConfig { t0: 0.0, x0: start_pose(), x0_fixed: true, ..ProblemConfig::default() };
    let mut p = FusionProblem::new(config).unwrap();
    p.add_sensor("odo", "DIFF_DRIVE_KINEMATIC", true).unwrap();
    p.add_parameter("odo_r", Domain::Euclidean(1), &[RADIUS], true).unwrap();
    p.add_parameter("odo_L", Domain::Euclidean(1), &[BASELINE], true).unwrap();
    p.add_sensor("gps", "ABSOLUTE_POSITION", false).unwrap();
    p.set_sensor_displacement("gps", &[0.2, 0.1, 0.4], true).unwrap();
    p.add_sensor("vo", "GENERIC_ODOMETER", false).unwrap();
    p.add_parameter("marker_Fposition", Domain::Euclidean(3), &[4.0, 1.0, 0.5], false).unwrap();
    p.add_sensor("marker", "FIXED_FEATURE_POSITION", false).unwrap();
    p.add_sensor("spare", "DIFF_DRIVE_KINEMATIC", false).unwrap();
    p
}

/// Wheel speeds (ω_l, ω_r) for body speed v and turn rate ω: equation 3 inverted.
fn wheel_speeds(v: f64, w: f64) -> [f64; 2] {
    [(v - w * BASELINE / 2.0) / RADIUS, (v + w * BASELINE / 2.0) / RADIUS]
}

fn drive(p: &mut FusionProblem, t: f64) -> Outcome {
    p.add_measurement("odo", t, &wheel_speeds(0.8, 0.4), &cov(2, 1e-4)).unwrap()
}

/// A robot with master poses at 0, 0.25, 0.5.
fn robot_with_three_poses() -> FusionProblem {
    let mut p = robot();
    drive(&mut p, DT);
    drive(&mut p, 2.0 * DT);
    p
}

fn attached_times(outcome: &Outcome) -> Vec<f64> {
    match outcome {
        Outcome::Attached { pose_times, .. } => pose_times.clone(),
        other => panic!("expected Attached, got {other:?}"),
    }
}

/// Everything a failed call must leave as it was.
#[derive(Debug, PartialEq)]
struct Snapshot {
    trajectory: (Vec<f64>, Vec<Vec<f64>>),
    counts: Vec<(String, SensorCounts)>,
    parameters: Vec<(String, Vec<f64>, bool, Domain)>,
    variables: usize,
    factors: usize,
}

fn snapshot(p: &FusionProblem) -> Snapshot {
    Snapshot {
        trajectory: p.trajectory(),
        counts: p.sensor_names().into_iter().map(|s| (s.clone(), p.counts(&s).unwrap().clone())).collect(),
        parameters: p
            .parameter_names()
            .into_iter()
            .map(|n| {
                let (v, f, d) =
                    (p.get_parameter(&n).unwrap(), p.is_parameter_fixed(&n).unwrap(), p.parameter_domain(&n).unwrap());
                (n, v, f, d)
            })
            .collect(),
        variables: p.graph().factors().variables.len(),
        factors: p.graph().factors().factors.len(),
    }
}

// --- master readings create poses ----------------------------------------------------------

/// The documented prediction by hand: constant body twist over dt, in the plane. The body
/// travels along an arc: in its initial axes, forward (sin θ/θ, (1 − cos θ)/θ) · v_forward dt
/// and left (−(1 − cos θ)/θ, sin θ/θ) · v_left dt, θ = ω dt.
fn planar_step(x: f64, y: f64, yaw: f64, v_forward: f64, v_left: f64, w: f64, dt: f64) -> (f64, f64, f64) {
    let theta = w * dt;
    let (a, b) =
        if theta.abs() < 1e-9 { (1.0, theta / 2.0) } else { (theta.sin() / theta, (1.0 - theta.cos()) / theta) };
    let (fx, fy) = ((a * v_forward - b * v_left) * dt, (b * v_forward + a * v_left) * dt);
    let (s, c) = yaw.sin_cos();
    (x + c * fx - s * fy, y + s * fx + c * fy, yaw + theta)
}

#[test]
fn a_master_reading_creates_the_pose_its_wheel_speeds_predict() {
    let mut p = robot();
    let (left, right) = (4.0, 6.0);
    let outcome = p.add_measurement("odo", DT, &[left, right], &cov(2, 1e-4)).unwrap();
    assert_eq!(attached_times(&outcome), vec![0.0, DT]);
    // equation 3: v = r/2 (ω_r + ω_l) = 0.75 m/s, ω = r/L (ω_r − ω_l) = 0.6 rad/s
    let (v, w) = (RADIUS / 2.0 * (right + left), RADIUS / BASELINE * (right - left));
    let (x, y, yaw) = planar_step(1.0, 2.0, 0.3, v, 0.0, w, DT);
    let (t, newest) = p.newest_pose();
    assert_eq!(t, DT);
    assert!(pose_difference(&newest, &planar_pose(x, y, yaw)) < 1e-12, "{newest:?} vs ({x}, {y}, {yaw})");
    // the next reading integrates from the new pose
    p.add_measurement("odo", 2.0 * DT, &[right, left], &cov(2, 1e-4)).unwrap();
    let (x2, y2, yaw2) = planar_step(x, y, yaw, v, 0.0, -w, DT);
    assert!(pose_difference(&p.newest_pose().1, &planar_pose(x2, y2, yaw2)) < 1e-12);
    assert_eq!(p.trajectory().0, vec![0.0, DT, 2.0 * DT]);
    assert_eq!(p.counts("odo").unwrap().attached, 2);
}

#[test]
fn a_displaced_and_yawed_master_moves_the_robot_frame_by_the_rigid_body_transport() {
    let mut p = robot();
    let (sx, sy, yaw_os) = (0.3, -0.1, 0.4);
    p.set_sensor_displacement("odo", &[sx, sy, 0.0], true).unwrap();
    p.set_sensor_misalignment("odo", &[(yaw_os / 2.0f64).cos(), 0.0, 0.0, (yaw_os / 2.0f64).sin()], true).unwrap();
    let [left, right] = [5.0, 7.0];
    p.add_measurement("odo", DT, &[left, right], &cov(2, 1e-4)).unwrap();
    // sensor twist (v, 0, 0), (0, 0, ω); robot: ω_O = ω, v_O = R_z(β) (v, 0, 0) − ω × S
    let (v, w) = (RADIUS / 2.0 * (right + left), RADIUS / BASELINE * (right - left));
    let (v_forward, v_left) = (v * yaw_os.cos() + w * sy, v * yaw_os.sin() - w * sx);
    let (x, y, yaw) = planar_step(1.0, 2.0, 0.3, v_forward, v_left, w, DT);
    assert!(pose_difference(&p.newest_pose().1, &planar_pose(x, y, yaw)) < 1e-12);
}

#[test]
fn a_master_reading_not_newer_than_the_newest_pose_is_rejected_and_counted() {
    let mut p = robot_with_three_poses();
    let before = snapshot(&p);
    for t in [2.0 * DT, DT + 0.1, 0.0] {
        let outcome = p.add_measurement("odo", t, &wheel_speeds(1.0, 0.0), &cov(2, 1e-4)).unwrap();
        assert_eq!(outcome, Outcome::Rejected(RejectReason::MasterNotNewer));
    }
    let counts = p.counts("odo").unwrap();
    assert_eq!((counts.attached, counts.waiting, counts.rejected_total()), (2, 0, 3));
    let reason = RejectReason::MasterNotNewer.to_string();
    assert!(reason.contains("not newer"), "{reason}");
    assert_eq!(counts.rejected.get(&RejectReason::MasterNotNewer), Some(&3));
    let after = snapshot(&p);
    assert_eq!(
        (after.trajectory, after.variables, after.factors),
        (before.trajectory, before.variables, before.factors)
    );
}

// --- other readings attach by their order --------------------------------------------------

#[test]
fn an_order_0_reading_attaches_to_the_nearest_pose_and_to_the_earlier_on_a_tie() {
    let mut p = robot_with_three_poses();
    let gps = |p: &mut FusionProblem, t: f64| p.add_measurement("gps", t, &[1.0, 2.0, 0.4], &cov(3, 1e-2)).unwrap();
    for (t, want) in [(0.0, 0.0), (0.1, 0.0), (0.125, 0.0), (0.126, DT), (0.375, DT), (0.4, 2.0 * DT), (0.5, 2.0 * DT)]
    {
        assert_eq!(attached_times(&gps(&mut p, t)), vec![want], "reading at t = {t}");
    }
    let marker = p.add_measurement("marker", 0.2, &[1.0, 0.0, 0.0], &cov(3, 1e-2)).unwrap();
    assert_eq!(attached_times(&marker), vec![DT]);
    assert_eq!(p.counts("gps").unwrap().attached, 7);
}

#[test]
fn an_order_1_reading_attaches_to_the_interval_that_contains_it() {
    let mut p = robot_with_three_poses();
    let vo = |p: &mut FusionProblem, t: f64| {
        p.add_measurement("vo", t, &[0.8, 0.0, 0.0, 0.0, 0.0, 0.4], &cov(6, 1e-2)).unwrap()
    };
    // (t_{k−1}, t_k] contains t; at or before the first pose: the first interval
    for (t, want) in [(0.0, [0.0, DT]), (0.1, [0.0, DT]), (DT, [0.0, DT]), (0.3, [DT, 2.0 * DT]), (0.5, [DT, 2.0 * DT])]
    {
        assert_eq!(attached_times(&vo(&mut p, t)), want.to_vec(), "reading at t = {t}");
    }
}

/// Timestamps of the poses a factor is attached to (matched by value: poses differ).
fn factor_pose_times(p: &FusionProblem, factor: usize) -> Vec<f64> {
    let (times, values) = p.trajectory();
    let graph = p.graph().factors();
    graph.factors[&factor]
        .factor
        .variables()
        .iter()
        .filter_map(|id| values.iter().position(|v| *v == graph.variable(*id).value).map(|k| times[k]))
        .collect()
}

#[test]
fn readings_newer_than_the_newest_pose_wait_and_attach_when_it_appears() {
    let mut p = robot_with_three_poses();
    let gps = p.add_measurement("gps", 0.6, &[1.0, 2.0, 0.4], &cov(3, 1e-2)).unwrap();
    let vo = p.add_measurement("vo", 0.7, &[0.8, 0.0, 0.0, 0.0, 0.0, 0.4], &cov(6, 1e-2)).unwrap();
    let late = p.add_measurement("gps", 1.1, &[1.0, 2.0, 0.4], &cov(3, 1e-2)).unwrap();
    assert_eq!((gps, vo, late), (Outcome::Waiting, Outcome::Waiting, Outcome::Waiting));
    assert_eq!(p.counts("gps").unwrap().waiting, 2);
    let factors_before = p.graph().factors().factors.len();

    drive(&mut p, 3.0 * DT);
    // the estimate cycle attaches what waited
    assert_eq!(p.counts("gps").unwrap().waiting, 2);
    p.estimate(1).unwrap();
    // gps at 0.6 → nearest of {0.5, 0.75} is 0.5; vo at 0.7 → (0.5, 0.75]; gps at 1.1 still waits
    let gps_counts = p.counts("gps").unwrap().clone();
    assert_eq!((gps_counts.attached, gps_counts.waiting), (1, 1));
    let vo_counts = p.counts("vo").unwrap().clone();
    assert_eq!((vo_counts.attached, vo_counts.waiting), (1, 0));
    assert_eq!(p.graph().factors().factors.len(), factors_before + 3);
    let mut attached: Vec<(String, Vec<f64>)> = p
        .graph()
        .factors()
        .factors
        .keys()
        .filter(|id| **id >= factors_before)
        .map(|id| (p.graph().factors().factors[id].factor.kind().to_string(), factor_pose_times(&p, *id)))
        .collect();
    attached.sort_by(|a, b| a.0.cmp(&b.0));
    assert_eq!(
        attached,
        vec![
            ("ABSOLUTE_POSITION".to_string(), vec![2.0 * DT]),
            ("DIFF_DRIVE_KINEMATIC".to_string(), vec![2.0 * DT, 3.0 * DT]),
            ("GENERIC_ODOMETER".to_string(), vec![2.0 * DT, 3.0 * DT]),
        ]
    );

    drive(&mut p, 4.0 * DT);
    drive(&mut p, 5.0 * DT);
    p.estimate(1).unwrap();
    let gps_counts = p.counts("gps").unwrap();
    assert_eq!((gps_counts.attached, gps_counts.waiting, gps_counts.rejected_total()), (2, 0, 0));
}

#[test]
fn an_order_1_reading_at_the_start_waits_for_the_second_pose() {
    let mut p = robot();
    let outcome = p.add_measurement("vo", 0.0, &[0.8, 0.0, 0.0, 0.0, 0.0, 0.4], &cov(6, 1e-2)).unwrap();
    assert_eq!(outcome, Outcome::Waiting);
    drive(&mut p, DT);
    p.estimate(1).unwrap();
    let counts = p.counts("vo").unwrap();
    assert_eq!((counts.attached, counts.waiting), (1, 0));
}

// --- bad input --------------------------------------------------------------------------------

type Call = Box<dyn Fn(&mut FusionProblem) -> Result<(), Error>>;
/// Whether an error is the one a bad call must give.
type ExpectedError = fn(&Error) -> bool;

fn measurement(sensor: &'static str, t: f64, z: Vec<f64>, c: DMatrix<f64>) -> Call {
    Box::new(move |p| p.add_measurement(sensor, t, &z, &c).map(|_| ()))
}

fn nan_cov(n: usize) -> DMatrix<f64> {
    let mut c = cov(n, 1e-2);
    c[(1, 1)] = f64::NAN;
    c
}

fn asymmetric_cov() -> DMatrix<f64> {
    let mut c = cov(3, 1e-2);
    c[(0, 1)] = 1e-3;
    c
}

fn indefinite_cov() -> DMatrix<f64> {
    DMatrix::from_row_slice(3, 3, &[1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0])
}

/// Every bad call, with a check that the error is the right one.
fn bad_calls() -> Vec<(&'static str, Call, ExpectedError)> {
    let z3 = vec![1.0, 2.0, 0.4];
    vec![
        (
            "z too short",
            measurement("gps", 0.3, vec![1.0, 2.0], cov(3, 1e-2)),
            |e| matches!(e, Error::WrongReadingSize { ref expected, got: 2, .. } if expected == &vec![3]),
        ),
        (
            "z too long for the master",
            measurement("odo", 1.0, vec![1.0, 2.0, 3.0], cov(2, 1e-2)),
            |e| matches!(e, Error::WrongReadingSize { ref expected, got: 3, .. } if expected == &vec![2]),
        ),
        ("NaN in z", measurement("gps", 0.3, vec![1.0, f64::NAN, 0.4], cov(3, 1e-2)), |e| {
            matches!(e, Error::NonFiniteReading { index: 1, .. })
        }),
        ("inf in z", measurement("odo", 1.0, vec![f64::INFINITY, 0.0], cov(2, 1e-2)), |e| {
            matches!(e, Error::NonFiniteReading { index: 0, .. })
        }),
        ("NaN t", measurement("gps", f64::NAN, z3.clone(), cov(3, 1e-2)), |e| matches!(e, Error::NonFiniteTime { .. })),
        ("infinite t", measurement("odo", f64::INFINITY, vec![1.0, 1.0], cov(2, 1e-2)), |e| {
            matches!(e, Error::NonFiniteTime { .. })
        }),
        ("t before t0", measurement("gps", -0.1, z3.clone(), cov(3, 1e-2)), |e| {
            matches!(e, Error::TimeBeforeStart { .. })
        }),
        ("non-symmetric covariance", measurement("gps", 0.3, z3.clone(), asymmetric_cov()), |e| {
            matches!(e, Error::ReadingCovariance { source: CovarianceError::NotSymmetric { .. }, .. })
        }),
        ("indefinite covariance", measurement("gps", 0.3, z3.clone(), indefinite_cov()), |e| {
            matches!(e, Error::ReadingCovariance { source: CovarianceError::NotPositiveDefinite, .. })
        }),
        ("zero covariance", measurement("odo", 1.0, vec![1.0, 1.0], cov(2, 0.0)), |e| {
            matches!(e, Error::ReadingCovariance { source: CovarianceError::NotPositiveDefinite, .. })
        }),
        ("wrong covariance shape", measurement("gps", 0.3, z3.clone(), cov(2, 1e-2)), |e| {
            matches!(
                e,
                Error::ReadingCovariance { source: CovarianceError::WrongShape { expected: 3, rows: 2, cols: 2 }, .. }
            )
        }),
        ("wrong covariance shape for the master", measurement("odo", 1.0, vec![1.0, 1.0], cov(3, 1e-2)), |e| {
            matches!(
                e,
                Error::ReadingCovariance { source: CovarianceError::WrongShape { expected: 2, rows: 3, cols: 3 }, .. }
            )
        }),
        ("NaN in the master's covariance", measurement("odo", 1.0, vec![1.0, 1.0], nan_cov(2)), |e| {
            matches!(e, Error::ReadingCovariance { source: CovarianceError::NotFinite { row: 1, col: 1 }, .. })
        }),
        ("NaN in covariance", measurement("gps", 0.3, z3.clone(), nan_cov(3)), |e| {
            matches!(e, Error::ReadingCovariance { source: CovarianceError::NotFinite { row: 1, col: 1 }, .. })
        }),
        (
            "unknown sensor reading",
            measurement("lidar", 0.3, z3.clone(), cov(3, 1e-2)),
            |e| matches!(e, Error::UnknownSensor { sensor: s } if s == "lidar"),
        ),
        (
            "missing parameter",
            measurement("spare", 0.3, vec![1.0, 1.0], cov(2, 1e-2)),
            |e| matches!(e, Error::MissingParameter { parameter, .. } if parameter == "spare_r"),
        ),
        ("unknown sensor placement", Box::new(|p| p.set_sensor_displacement("lidar", &[0.0; 3], true)), |e| {
            matches!(e, Error::UnknownSensor { sensor: _ })
        }),
        ("unknown sensor to share from", Box::new(|p| p.share_geometric_parameters("marker", "lidar")), |e| {
            matches!(e, Error::UnknownSensor { sensor: _ })
        }),
        (
            "sharing geometry after readings",
            Box::new(|p| p.share_geometric_parameters("gps", "vo")),
            |e| matches!(e, Error::ShareAfterReadings { sensor } if sensor == "gps"),
        ),
        (
            "unknown parameter read",
            Box::new(|p| p.get_parameter("odo_gain").map(|_| ())),
            |e| matches!(e, Error::UnknownParameter { parameter: n } if n == "odo_gain"),
        ),
        ("unknown parameter set", Box::new(|p| p.set_parameter("odo_gain", &[1.0])), |e| {
            matches!(e, Error::UnknownParameter { parameter: _ })
        }),
        ("unknown parameter fixed", Box::new(|p| p.set_parameter_fixed("odo_gain", false)), |e| {
            matches!(e, Error::UnknownParameter { parameter: _ })
        }),
        (
            "duplicate sensor",
            Box::new(|p| p.add_sensor("gps", "ABSOLUTE_POSITION", false)),
            |e| matches!(e, Error::DuplicateSensor { sensor: s } if s == "gps"),
        ),
        (
            "duplicate parameter",
            Box::new(|p| p.add_parameter("odo_r", Domain::Euclidean(1), &[0.2], false)),
            |e| matches!(e, Error::DuplicateParameter { parameter: n } if n == "odo_r"),
        ),
        (
            "parameter named like a placement",
            Box::new(|p| p.add_parameter("gps_displacement", Domain::Euclidean(3), &[0.0; 3], false)),
            |e| matches!(e, Error::DuplicateParameter { parameter: _ }),
        ),
        (
            "parameter of the wrong domain for its sensor",
            Box::new(|p| p.add_parameter("spare_L", Domain::Euclidean(3), &[0.5; 3], false)),
            |e| matches!(e, Error::ParameterDomain { expected: Domain::Euclidean(1), got: Domain::Euclidean(3), .. }),
        ),
        ("parameter value of the wrong size", Box::new(|p| p.set_parameter("odo_r", &[0.1, 0.2])), |e| {
            matches!(e, Error::InvalidValue { source: DomainError::WrongSize { expected: 1, got: 2 }, .. })
        }),
        (
            "parameter value NaN",
            Box::new(|p| p.add_parameter("spare_r", Domain::Euclidean(1), &[f64::NAN], false)),
            |e| matches!(e, Error::InvalidValue { source: DomainError::NotFinite { .. }, .. }),
        ),
        ("zero-norm misalignment", Box::new(|p| p.set_sensor_misalignment("gps", &[0.0; 4], false)), |e| {
            matches!(e, Error::InvalidValue { source: DomainError::ZeroNormQuaternion, .. })
        }),
        ("non-unit misalignment", Box::new(|p| p.set_sensor_misalignment("gps", &[2.0, 0.0, 0.0, 0.0], false)), |e| {
            matches!(e, Error::InvalidValue { source: DomainError::NonUnitQuaternion { .. }, .. })
        }),
        ("misalignment of 3 values", Box::new(|p| p.set_sensor_misalignment("gps", &[1.0, 0.0, 0.0], false)), |e| {
            matches!(e, Error::InvalidValue { source: DomainError::WrongSize { expected: 4, got: 3 }, .. })
        }),
        ("NaN displacement", Box::new(|p| p.set_sensor_displacement("gps", &[0.0, f64::NAN, 0.0], false)), |e| {
            matches!(e, Error::InvalidValue { source: DomainError::NotFinite { index: 1, .. }, .. })
        }),
        (
            "second master",
            Box::new(|p| p.add_sensor("wheels", "GENERIC_ODOMETER", true)),
            |e| matches!(e, Error::SecondMaster { sensor, existing } if sensor == "wheels" && existing == "odo"),
        ),
        ("non-kinematic master", Box::new(|p| p.add_sensor("gnss", "ABSOLUTE_POSITION", true)), |e| {
            matches!(e, Error::NotKinematic { .. })
        }),
        ("constraint std of the wrong length", Box::new(|p| p.set_constraint_std("odo", &[0.1, 0.1])), |e| {
            matches!(e, Error::InvalidConstraintStd { expected: 4, .. })
        }),
        ("negative constraint std", Box::new(|p| p.set_constraint_std("odo", &[0.1, -0.1, 0.1, 0.1])), |e| {
            matches!(e, Error::InvalidConstraintStd { expected: 4, .. })
        }),
    ]
}

#[test]
fn every_bad_input_gives_its_error_and_leaves_the_problem_unchanged_and_solvable() {
    for (what, call, is_expected) in bad_calls() {
        let mut p = robot_with_three_poses();
        p.add_measurement("gps", 0.5, &[1.0, 2.0, 0.4], &cov(3, 1e-2)).unwrap();
        p.add_measurement("gps", 0.6, &[1.0, 2.0, 0.4], &cov(3, 1e-2)).unwrap(); // waiting
        let before = snapshot(&p);
        let error = call(&mut p).expect_err(what);
        assert!(is_expected(&error), "{what}: unexpected error {error:?}");
        assert!(!error.to_string().is_empty());
        assert_eq!(snapshot(&p), before, "{what}: the problem changed");
        p.estimate(5).unwrap_or_else(|e| panic!("{what}: no longer solvable: {e}"));
        // and it goes on working: the waiting reading attaches with the next pose, at the
        // next estimate
        drive(&mut p, 3.0 * DT);
        p.estimate(1).unwrap();
        assert_eq!(p.counts("gps").unwrap().waiting, 0, "{what}");
    }
}

#[test]
fn a_problem_can_move_between_threads_and_be_shared() {
    // the Python binding releases the GIL around the core: the façade must be Send + Sync
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<FusionProblem>();
    let mut p = robot_with_three_poses();
    let handle = std::thread::spawn(move || {
        p.estimate(3).unwrap();
        p
    });
    assert_eq!(handle.join().unwrap().trajectory().0.len(), 3);
}

#[test]
#[allow(clippy::approx_constant)] // 0.7071: a typed-in, near-unit quaternion on purpose
fn bad_problem_configurations_are_refused() {
    let with = |f: fn(&mut ProblemConfig)| {
        let mut c = ProblemConfig::default();
        f(&mut c);
        FusionProblem::new(c)
    };
    assert!(matches!(with(|c| c.t0 = f64::NAN), Err(Error::InvalidStartTime { .. })));
    assert!(matches!(
        with(|c| c.x0 = vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        Err(Error::InvalidValue { source: DomainError::ZeroNormQuaternion, .. })
    ));
    assert!(matches!(
        with(|c| c.x0 = vec![0.0; 3]),
        Err(Error::InvalidValue { source: DomainError::WrongSize { .. }, .. })
    ));
    // a near-unit start orientation is normalized
    let p = with(|c| c.x0 = vec![0.0, 0.0, 0.0, 0.7071, 0.0, 0.0, 0.7071]).unwrap();
    let q = &p.trajectory().1[0][3..];
    assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-15);
}

#[test]
fn a_sensor_geometry_parameter_added_before_its_sensor_must_have_the_right_domain() {
    let mut p = robot();
    p.add_parameter("cam_Fposition", Domain::Euclidean(1), &[1.0], false).unwrap();
    let before = snapshot(&p);
    let error = p.add_sensor("cam", "FIXED_FEATURE_POSITION", false).unwrap_err();
    assert!(matches!(error, Error::ParameterDomain { .. }), "{error:?}");
    assert_eq!(snapshot(&p), before);
}

#[test]
fn a_master_without_its_parameters_refuses_readings_and_creates_no_pose() {
    let mut p = FusionProblem::new(ProblemConfig::default()).unwrap();
    p.add_sensor("odo", "DIFF_DRIVE_KINEMATIC", true).unwrap();
    p.add_parameter("odo_r", Domain::Euclidean(1), &[RADIUS], true).unwrap();
    let before = snapshot(&p);
    let error = p.add_measurement("odo", DT, &[1.0, 1.0], &cov(2, 1e-4)).unwrap_err();
    assert!(
        matches!(&error, Error::MissingParameter { sensor, parameter } if sensor == "odo" && parameter == "odo_L"),
        "{error:?}"
    );
    assert!(error.to_string().contains("odo_L"), "{error}");
    assert_eq!(snapshot(&p), before);
}

#[test]
fn an_unobservable_free_parameter_is_a_solve_error_with_gauss_newton_and_fine_with_lm() {
    // standing still, the wheel radius has no effect on any error: its column is zero
    let mut p = robot();
    p.set_parameter_fixed("odo_r", false).unwrap();
    for k in 1..=4 {
        p.add_measurement("odo", k as f64 * DT, &[0.0, 0.0], &cov(2, 1e-4)).unwrap();
    }
    let before = snapshot(&p);
    let error = p.estimate(5).unwrap_err();
    // named by the variable where the factorization broke down: the zero column is r's
    assert_eq!(error, Error::NotDetermined { what: "parameter 'odo_r'".to_string() });
    assert!(error.to_string().contains("parameter 'odo_r' is not determined"), "{error}");
    assert_eq!(snapshot(&p), before, "a failed first iteration must not move anything");
    p.set_solver_method(SolverMethod::LevenbergMarquardt);
    p.estimate(5).unwrap();
    assert_eq!(p.get_parameter("odo_r").unwrap(), vec![RADIUS]);
}

// --- end to end: calibrate wheel radius, baseline and a GPS lever arm ----------------------

const TRUE_RADIUS: f64 = 0.15;
const TRUE_BASELINE: f64 = 0.5;
const TRUE_LEVER_ARM: [f64; 3] = [0.3, -0.2, 0.5];

/// A robot driving a varying curve (speed and turn rate change, both turn directions) for
/// `seconds` at 20 Hz, simulated by exact arcs in the plane: wheel speeds from
/// equation 3 inverted, GPS antenna positions p + R S at every second pose.
struct Drive {
    times: Vec<f64>,
    wheel_speeds: Vec<[f64; 2]>,
    poses: Vec<(f64, f64, f64)>,
    gps: Vec<(f64, [f64; 3])>,
}

fn simulate_drive(seconds: f64) -> Drive {
    let dt = 0.05;
    let steps = (seconds / dt).round() as usize;
    let (mut x, mut y, mut yaw) = (0.0, 0.0, 0.0);
    let mut drive = Drive { times: vec![0.0], wheel_speeds: vec![], poses: vec![(x, y, yaw)], gps: vec![] };
    for k in 1..=steps {
        let t = k as f64 * dt;
        let v = 0.6 + 0.3 * (0.7 * t).sin();
        let w = 0.9 * (0.45 * t).sin() + 0.2;
        drive
            .wheel_speeds
            .push([(v - w * TRUE_BASELINE / 2.0) / TRUE_RADIUS, (v + w * TRUE_BASELINE / 2.0) / TRUE_RADIUS]);
        (x, y, yaw) = planar_step(x, y, yaw, v, 0.0, w, dt);
        drive.times.push(t);
        drive.poses.push((x, y, yaw));
        if k % 2 == 0 {
            let [sx, sy, sz] = TRUE_LEVER_ARM;
            let (s, c) = yaw.sin_cos();
            drive.gps.push((t, [x + c * sx - s * sy, y + s * sx + c * sy, sz]));
        }
    }
    drive
}

#[test]
fn batch_calibration_recovers_wheel_radius_baseline_and_lever_arm_from_noise_free_data() {
    let drive = simulate_drive(12.0);
    let config = ProblemConfig {
        solver: SolverOptions { method: SolverMethod::LevenbergMarquardt, ..SolverOptions::default() },
        ..ProblemConfig::default()
    };
    let mut p = FusionProblem::new(config).unwrap();
    p.add_sensor("odo", "DIFF_DRIVE_KINEMATIC", true).unwrap();
    p.add_parameter("odo_r", Domain::Euclidean(1), &[0.12], false).unwrap(); // 20 % off
    p.add_parameter("odo_L", Domain::Euclidean(1), &[0.6], false).unwrap(); // 20 % off
    p.add_sensor("gps", "ABSOLUTE_POSITION", false).unwrap();
    p.set_sensor_displacement("gps", &[0.0, 0.0, 0.0], false).unwrap();
    // GPS readings arrive before the poses they need: they wait, then attach
    for (t, z) in &drive.gps {
        assert_eq!(p.add_measurement("gps", *t, z, &cov(3, 1e-4)).unwrap(), Outcome::Waiting);
    }
    for (t, z) in drive.times[1..].iter().zip(&drive.wheel_speeds) {
        assert!(matches!(p.add_measurement("odo", *t, z, &cov(2, 1e-4)).unwrap(), Outcome::Attached { .. }));
    }
    p.estimate(100).unwrap();
    let gps_counts = p.counts("gps").unwrap();
    assert_eq!((gps_counts.attached, gps_counts.waiting), (drive.gps.len(), 0));
    let stats = p.last_stats().unwrap().clone();
    let radius = p.get_parameter("odo_r").unwrap()[0];
    let baseline = p.get_parameter("odo_L").unwrap()[0];
    let lever_arm = p.get_parameter("gps_displacement").unwrap();
    assert!((radius - TRUE_RADIUS).abs() < 1e-6, "r = {radius} ({stats:?})");
    assert!((baseline - TRUE_BASELINE).abs() < 1e-6, "L = {baseline} ({stats:?})");
    for k in 0..3 {
        assert!((lever_arm[k] - TRUE_LEVER_ARM[k]).abs() < 1e-6, "S = {lever_arm:?} ({stats:?})");
    }
    let (times, poses) = p.trajectory();
    assert_eq!(times, drive.times);
    for (pose, (x, y, yaw)) in poses.iter().zip(&drive.poses) {
        assert!(pose_difference(pose, &planar_pose(*x, *y, *yaw)) < 1e-6, "{pose:?} vs ({x}, {y}, {yaw})");
    }
    assert!(stats.final_cost < 1e-10, "{stats:?}");
}

/// A full (correlated) 3×3 covariance, `A Aᵀ + s I`.
fn correlated_cov(seed: f64, s: f64) -> DMatrix<f64> {
    let a = DMatrix::from_fn(3, 3, |r, c| ((r * 3 + c) as f64 * 0.61 + seed).cos() * 0.1);
    &a * a.transpose() + DMatrix::identity(3, 3) * s
}

#[test]
fn a_repeated_covariance_whitens_as_a_fresh_factorization_and_a_changed_one_is_factored_anew() {
    // GPS readings off the poses (non-zero errors), each with its covariance; the same readings
    // with unit covariance give the raw errors e, and each edge's residual must be L⁻¹ e for
    // the factor L of its own covariance (factored here, independently of the problem)
    let (c1, c2) = (correlated_cov(0.3, 1e-2), correlated_cov(1.1, 4e-2));
    let readings = [(DT, 0.0, &c1), (2.0 * DT, 0.1, &c1), (DT, 0.2, &c2), (2.0 * DT, 0.3, &c1), (0.0, 0.4, &c1)];
    let mut p = robot_with_three_poses();
    let mut raw = robot_with_three_poses();
    for &(t, offset, c) in &readings {
        let z = [1.0 + offset, 2.0 - offset, 0.4 + 2.0 * offset];
        attached_times(&p.add_measurement("gps", t, &z, c).unwrap());
        attached_times(&raw.add_measurement("gps", t, &z, &cov(3, 1.0)).unwrap());
    }
    let (edges, errors) = (p.sensor_residuals("gps").unwrap(), raw.sensor_residuals("gps").unwrap());
    assert_eq!(edges.len(), readings.len());
    // the residuals come in reading-time order: match each reading by its (t, raw error)
    let mut checked = 0;
    for &(t, offset, c) in &readings {
        let l = c.clone().cholesky().unwrap().l();
        let candidates = errors.iter().zip(&edges).filter(|(e, _)| e.t == t);
        let mut matched = false;
        for (e, edge) in candidates {
            let expected = l.solve_lower_triangular(&nalgebra::DVector::from_column_slice(&e.residual)).unwrap();
            let scale = expected.norm().max(1.0);
            if (0..3).all(|i| (edge.residual[i] - expected[i]).abs() <= 1e-12 * scale) {
                matched = true;
            }
        }
        assert!(matched, "reading at t = {t} (offset {offset}): no edge whitened by its own covariance");
        checked += 1;
    }
    assert_eq!(checked, readings.len());
    // the errors differ between readings, so a stale whitener would have been caught
    assert!(errors.iter().all(|e| e.residual.iter().any(|v| v.abs() > 1e-3)));
}

#[test]
fn gauss_newton_solves_a_drive_whose_roll_about_the_gps_line_only_rounding_determines() {
    // a straight drive along x with exact 6-DoF odometry and exact GPS fixes on the x axis,
    // the first pose free and guessed 1 m off in y: turning the whole trajectory about the line
    // of the fixes changes no error, so JᵀJ is singular in exact arithmetic along that roll and
    // its smallest pivot is rounding, positive or not depending on the order of the operations
    // (the supernodal factorization and the simplicial one disagree here; see solve::cholesky).
    // The positions are determined all the same: Gauss-Newton must put every pose on the line.
    let config = ProblemConfig { x0: vec![0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0], x0_fixed: false, ..Default::default() };
    let mut p = FusionProblem::new(config).unwrap();
    p.add_sensor("odo", "GENERIC_ODOMETER", true).unwrap();
    p.add_sensor("gps", "ABSOLUTE_POSITION", false).unwrap();
    p.set_solver_method(SolverMethod::GaussNewton);
    for k in 1..=100 {
        let t = k as f64 * 0.1;
        p.add_measurement("odo", t, &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], &cov(6, 1e-4)).unwrap();
        if k % 5 == 0 {
            p.add_measurement("gps", t, &[t, 0.0, 0.0], &cov(3, 1e-4)).unwrap();
        }
    }
    p.estimate(20).expect("positions are determined; only the roll is rounding");
    // exact readings: the fit is exact up to the solve's convergence; 1e-6 m is 1e-4 of the
    // GPS σ (1 cm)
    for k in 0..=100 {
        let t = k as f64 * 0.1;
        let x = p.graph().pose_at(t).unwrap();
        assert!((x[0] - t).abs() < 1e-6 && x[1].abs() < 1e-6 && x[2].abs() < 1e-6, "t = {t}: {x:?}");
    }
}
