//! Forward-kinematic prediction: every kinematic sensor type as the master creates its poses
//! where planar rigid-body motion puts them, and `predict_pose` runs ahead of the newest pose
//! on actuator set-points (`add_control`, the paper's section 3.3) or, lacking one, on the
//! master's last reading. Bad input to both is refused, naming the culprit, with nothing changed.
//!
//! Expected poses come from the closed-form planar arc written out here (body twist
//! `(v_x, v_y, ω)` held for `dt` from heading ψ), not from the core's `integrate_twist`.

mod common;

use common::{planar_pose, pose_difference};
use nalgebra::DMatrix;
use roamfree_core::manifold::Domain;
use roamfree_core::{Error, FusionProblem, ProblemConfig};

/// Planar state `(x, y, ψ)` after holding the body twist `(vx, vy, ω)` for `dt`: the body
/// velocity turns with the heading, ∫ R(ψ + ω s) [vx, vy] ds in closed form.
fn arc(state: (f64, f64, f64), (vx, vy, w): (f64, f64, f64), dt: f64) -> (f64, f64, f64) {
    let (x, y, psi) = state;
    let phi = w * dt;
    let (forward, sideways) = if phi.abs() < 1e-12 {
        (vx * dt, vy * dt)
    } else {
        ((phi.sin() * vx - (1.0 - phi.cos()) * vy) / w, ((1.0 - phi.cos()) * vx + phi.sin() * vy) / w)
    };
    (x + psi.cos() * forward - psi.sin() * sideways, y + psi.sin() * forward + psi.cos() * sideways, psi + phi)
}

fn pose_of((x, y, psi): (f64, f64, f64)) -> Vec<f64> {
    planar_pose(x, y, psi)
}

fn cov(n: usize) -> DMatrix<f64> {
    DMatrix::identity(n, n) * 1e-4
}

const START: (f64, f64, f64) = (1.0, -2.0, 0.4);

fn problem_with_master(sensor_type: &str, params: &[(&str, f64)]) -> FusionProblem {
    let config = ProblemConfig { t0: 0.0, x0: pose_of(START), ..ProblemConfig::default() };
    let mut p = FusionProblem::new(config).unwrap();
    p.add_sensor("kin", sensor_type, true).unwrap();
    for (suffix, value) in params {
        p.add_parameter(&format!("kin_{suffix}"), Domain::Euclidean(1), &[*value], true).unwrap();
    }
    p
}

/// A kinematic master, its parameters `(suffix, value)`, a reading and the planar body twist
/// `(v_x, v_y, ω)` that reading means, by hand.
type Master = (&'static str, Vec<(&'static str, f64)>, Vec<f64>, (f64, f64, f64));

/// Each new kinematic type as a [`Master`].
fn masters() -> Vec<Master> {
    let (speed, steer, kv, ks, delta0, l) = (2.0, 0.2, 1.1, 0.9, 0.01, 2.5);
    let delta: f64 = ks * steer + delta0;
    let mecanum_r = 0.05;
    let k = 0.45;
    let (vx, vy, w) = (0.5, -0.3, 0.7);
    vec![
        (
            "ACKERMANN_KINEMATIC",
            vec![("kv", kv), ("ks", ks), ("delta0", delta0), ("wheelbase", l)],
            vec![speed, steer],
            (kv * speed, 0.0, kv * speed * delta.tan() / l),
        ),
        (
            // v = slip r/2 (ω_r + ω_l) = 0.8·0.1/2·10, ω = r/B (ω_r − ω_l) = 0.1/0.7·2
            "SKID_STEER_KINEMATIC",
            vec![("r", 0.1), ("B", 0.7), ("slip", 0.8)],
            vec![4.0, 6.0],
            (0.4, 0.0, 0.2 / 0.7),
        ),
        (
            "OMNIDIRECTIONAL_KINEMATIC",
            vec![("r", mecanum_r), ("geometry", k)],
            vec![
                (vx - vy - k * w) / mecanum_r,
                (vx + vy + k * w) / mecanum_r,
                (vx + vy - k * w) / mecanum_r,
                (vx - vy + k * w) / mecanum_r,
            ],
            (vx, vy, w),
        ),
    ]
}

#[test]
fn every_new_kinematic_master_creates_its_poses_on_the_planar_arc() {
    for (sensor_type, params, z, twist) in masters() {
        let mut p = problem_with_master(sensor_type, &params);
        let mut want = START;
        for k in 1..=20 {
            let t = k as f64 * 0.05;
            p.add_measurement("kin", t, &z, &cov(z.len())).unwrap();
            want = arc(want, twist, 0.05);
            let got = p.graph().pose_at(t).unwrap();
            assert!(pose_difference(&got, &pose_of(want)) < 1e-10, "{sensor_type}: pose at {t}: {got:?}");
        }
    }
}

#[test]
fn prediction_follows_the_set_points_and_falls_back_to_the_last_reading() {
    let (r, baseline) = (0.15, 0.5);
    let wheels = |v: f64, w: f64| [(v - w * baseline / 2.0) / r, (v + w * baseline / 2.0) / r];
    let mut p = problem_with_master("DIFF_DRIVE_KINEMATIC", &[("r", r), ("L", baseline)]);
    // poses at 0.1 … 0.5 driving (0.8 m/s, 0.4 rad/s)
    let mut truth = START;
    for k in 1..=5 {
        p.add_measurement("kin", k as f64 * 0.1, &wheels(0.8, 0.4), &cov(2)).unwrap();
        truth = arc(truth, (0.8, 0.0, 0.4), 0.1);
    }
    // no set-point: the last reading carries on, at constant twist
    let coasting = arc(truth, (0.8, 0.0, 0.4), 0.37);
    assert!(pose_difference(&p.predict_pose(0.87).unwrap(), &pose_of(coasting)) < 1e-10);
    assert!(pose_difference(&p.predict_pose(0.5).unwrap(), &pose_of(truth)) < 1e-12, "at the newest pose: itself");

    // set-points at 0.45 (in force at the newest pose), 0.6 and 0.75: piecewise constant
    assert!(p.add_control("kin", 0.45, &wheels(1.0, -0.5)).unwrap());
    assert!(p.add_control("kin", 0.75, &wheels(0.2, 1.5)).unwrap());
    assert!(p.add_control("kin", 0.6, &wheels(0.6, 0.0)).unwrap(), "out of order is fine");
    let mut want = arc(truth, (1.0, 0.0, -0.5), 0.1);
    want = arc(want, (0.6, 0.0, 0.0), 0.15);
    want = arc(want, (0.2, 0.0, 1.5), 0.15);
    let got = p.predict_pose(0.9).unwrap();
    assert!(pose_difference(&got, &pose_of(want)) < 1e-10, "{got:?} vs {want:?}");
    // between set-points: the one in force
    let partway = arc(arc(truth, (1.0, 0.0, -0.5), 0.1), (0.6, 0.0, 0.0), 0.05);
    assert!(pose_difference(&p.predict_pose(0.65).unwrap(), &pose_of(partway)) < 1e-10);
    // prediction adds nothing to the graph
    assert_eq!(p.graph().pose_count(), 6);
}

#[test]
fn set_points_after_a_gap_in_control_start_from_the_last_reading() {
    let (r, baseline) = (0.15, 0.5);
    let mut p = problem_with_master("DIFF_DRIVE_KINEMATIC", &[("r", r), ("L", baseline)]);
    p.add_measurement("kin", 0.1, &[4.0, 6.0], &cov(2)).unwrap();
    let after_reading = arc(START, (0.75, 0.0, 0.6), 0.1);
    // the first set-point comes at 0.3: until then the reading's twist holds
    p.add_control("kin", 0.3, &[6.0, 6.0]).unwrap();
    let want = arc(arc(after_reading, (0.75, 0.0, 0.6), 0.2), (0.9, 0.0, 0.0), 0.2);
    assert!(pose_difference(&p.predict_pose(0.5).unwrap(), &pose_of(want)) < 1e-10);
}

#[test]
fn set_point_memory_stays_bounded_while_driving() {
    let mut p = problem_with_master("DIFF_DRIVE_KINEMATIC", &[("r", 0.15), ("L", 0.5)]);
    for k in 1..=2000 {
        let t = k as f64 * 0.01;
        // a controller at 100 Hz running 0.05 s ahead of the 100 Hz encoders
        p.add_control("kin", t + 0.05, &[5.0, 5.5]).unwrap();
        p.add_measurement("kin", t, &[5.0, 5.5], &cov(2)).unwrap();
        assert!(p.control_count("kin").unwrap() <= 7, "at t={t}: {}", p.control_count("kin").unwrap());
    }
    // a set-point already superseded at the newest pose is not kept
    assert!(!p.add_control("kin", 1.0, &[0.0, 0.0]).unwrap());
    // what is kept still predicts: the last set-points (20.01 … 20.05) are [5.0, 5.5], whose twist
    // v = 0.15/2·10.5, ω = 0.15/0.5·0.5 the prediction must follow from the newest pose
    let x = p.newest_pose().1;
    let psi = 2.0 * x[6].atan2(x[3]);
    let want = arc((x[0], x[1], psi), (0.7875, 0.0, 0.15), 0.3);
    assert!(pose_difference(&p.predict_pose(20.3).unwrap(), &pose_of(want)) < 1e-9);
}

#[test]
fn bad_set_points_and_predictions_are_refused_naming_the_culprit() {
    let mut p = problem_with_master("ACKERMANN_KINEMATIC", &[("wheelbase", 2.5)]);
    p.add_sensor("gps", "ABSOLUTE_POSITION", false).unwrap();
    p.add_sensor("spare", "SKID_STEER_KINEMATIC", false).unwrap();
    // nothing to move with yet: no reading, no set-point
    assert_eq!(p.predict_pose(1.0), Err(Error::NothingToPredictWith { sensor: "kin".into(), from: 0.0 }));
    let refused = [
        (p.add_control("nope", 0.1, &[1.0, 0.0]), "unknown sensor 'nope'"),
        (p.add_control("gps", 0.1, &[1.0, 0.0, 0.0]), "'gps' of type ABSOLUTE_POSITION takes no set-points"),
        (p.add_control("kin", 0.1, &[1.0]), "set-point u must have 2 values"),
        (p.add_control("kin", 0.1, &[1.0, f64::NAN]), "u[1] is not finite"),
        (p.add_control("kin", -1.0, &[1.0, 0.0]), "before t0"),
        (p.add_control("kin", f64::INFINITY, &[1.0, 0.0]), "not finite"),
    ];
    for (result, want) in refused {
        let message = result.unwrap_err().to_string();
        assert!(message.contains(want), "{message:?} should say {want:?}");
    }
    assert_eq!(p.control_count("kin").unwrap(), 0, "refused set-points leave nothing behind");
    // a non-master kinematic sensor takes set-points (they are its own; prediction uses the master's)
    assert!(p.add_control("spare", 0.1, &[1.0, 1.0]).unwrap());
    p.add_measurement("kin", 0.5, &[1.0, 0.1], &cov(2)).unwrap();
    // inside the window: interpolated between the bracketing poses, x(0) ⊞ 0.8 (x(0.5) ⊟ x(0))
    let (times, poses) = p.trajectory();
    assert_eq!(times, vec![0.0, 0.5]);
    let delta: Vec<f64> = Domain::SE3.minus(&poses[1], &poses[0]).iter().map(|d| d * 0.8).collect();
    let want = Domain::SE3.plus(&poses[0], &delta);
    let got = p.predict_pose(0.4).unwrap();
    assert!(got.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-12), "{got:?} vs {want:?}");
    assert_eq!(p.predict_pose(0.5).unwrap(), poses[1]);
    assert!(matches!(p.predict_pose(-0.1), Err(Error::PredictBeforeWindow { .. })));
    assert!(p.predict_pose(f64::NAN).unwrap_err().to_string().contains("predict: the timestamp t=NaN"));
    // a master whose required parameter is missing cannot predict
    let mut q = FusionProblem::new(ProblemConfig::default()).unwrap();
    q.add_sensor("car", "ACKERMANN_KINEMATIC", true).unwrap();
    q.add_control("car", 0.0, &[1.0, 0.0]).unwrap();
    assert_eq!(
        q.predict_pose(1.0),
        Err(Error::MissingParameter { sensor: "car".into(), parameter: "car_wheelbase".into() })
    );
    let mut r = FusionProblem::new(ProblemConfig::default()).unwrap();
    r.add_sensor("gps", "ABSOLUTE_POSITION", false).unwrap();
    assert_eq!(r.predict_pose(1.0), Err(Error::NoMaster));
}
