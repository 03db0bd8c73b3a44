//! Readings from several threads while a loop estimates (issue 4, point 4), under the Rust test
//! harness: the problem behind a `Mutex`, the solve on a snapshot outside the lock
//! (`begin_estimate` / `run` / `finish_estimate`), so that adders are never blocked for a whole
//! solve. Every reading must be accounted for; no `unsafe` anywhere (the types are `Send` and
//! `Sync` by construction, which this file would not compile without).

use std::sync::{Arc, Mutex};
use std::thread;

use nalgebra::DMatrix;
use roamfree_core::graph::RejectReason;
use roamfree_core::manifold::Domain;
use roamfree_core::{FusionProblem, ProblemConfig};

#[test]
fn four_threads_add_readings_while_a_loop_estimates_and_nothing_is_lost() {
    let config = ProblemConfig { fixed_lag_length: Some(2.0), keep_history: false, ..Default::default() };
    let mut p = FusionProblem::new(config).unwrap();
    p.add_sensor("odo", "GENERIC_ODOMETER", true).unwrap();
    for k in 0..3 {
        p.add_sensor(&format!("gps{k}"), "ABSOLUTE_POSITION", false).unwrap();
    }
    p.add_sensor("marker", "FIXED_FEATURE_POSITION", false).unwrap();
    p.add_parameter("marker_Fposition", Domain::Euclidean(3), &[5.0, 1.0, 0.0], false).unwrap();
    let problem = Arc::new(Mutex::new(p));
    let dt = 0.02;
    let steps = 1000; // 20 s at 50 Hz
    let mut handles = Vec::new();
    // the master: a robot driving at 1 m/s along x, turning slowly
    {
        let problem = Arc::clone(&problem);
        handles.push(thread::spawn(move || {
            for k in 1..=steps {
                let z = [1.0, 0.0, 0.0, 0.0, 0.0, 0.05];
                problem.lock().unwrap().add_measurement("odo", k as f64 * dt, &z, &DMatrix::identity(6, 6)).unwrap();
                thread::yield_now();
            }
        }));
    }
    // three GPS threads at 5 Hz each, offset in time
    for g in 0..3 {
        let problem = Arc::clone(&problem);
        handles.push(thread::spawn(move || {
            for k in 0..(steps / 10) {
                let t = (k * 10 + g * 3 + 1) as f64 * dt;
                let z = [t, 0.0, 0.0];
                let cov = DMatrix::identity(3, 3) * 1e-2;
                problem.lock().unwrap().add_measurement(&format!("gps{g}"), t, &z, &cov).unwrap();
                thread::yield_now();
            }
        }));
    }
    let mut estimates = 0;
    while handles.iter().any(|h| !h.is_finished()) {
        let mut job = problem.lock().unwrap().begin_estimate(2).unwrap();
        let result = job.run(); // no lock held: the adders run meanwhile
        problem.lock().unwrap().finish_estimate(job, result).unwrap();
        estimates += 1;
    }
    for h in handles {
        h.join().unwrap();
    }
    let mut p = problem.lock().unwrap();
    assert!(estimates > 0);
    // the estimate cycle owns the window: the last one attaches what waits and slides it
    p.estimate(2).unwrap();
    let odo = p.counts("odo").unwrap();
    assert_eq!(odo.attached, steps);
    for g in 0..3 {
        let c = p.counts(&format!("gps{g}")).unwrap();
        // each reading is attached, waiting, or rejected with a reason (too old for the window
        // if its thread fell 2 s behind the master)
        assert_eq!(c.attached + c.waiting + c.rejected_total(), steps / 10, "gps{g}: {c:?}");
        assert!(c.rejected.keys().all(|r| *r == RejectReason::OlderThanWindow), "{c:?}");
    }
    // the window is bounded: 2 s of 50 Hz poses
    assert!(p.graph().pose_count() <= 2 * 50 + 2);
}
