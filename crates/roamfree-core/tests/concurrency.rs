//! Readings from several threads while a loop estimates (the snapshot solve), under the Rust test
//! harness: the problem behind a `Mutex`, the solve on a snapshot outside the lock
//! (`begin_estimate` / `run` / `finish_estimate`), so that adders are never blocked for a whole
//! solve. Every reading must be accounted for; no `unsafe` anywhere (the types are `Send` and
//! `Sync` by construction, which this file would not compile without).

use std::sync::{Arc, Mutex};
use std::thread;

use nalgebra::DMatrix;
use roamfree_core::graph::{RejectReason, MAX_STRETCH};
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
    // the window is bounded: 2 s of 50 Hz poses, stretched to at most MAX_STRETCH times that
    // while updates stop at their iteration cap (the slide waits for a converged one)
    let bound = (MAX_STRETCH * 2.0 * 50.0) as usize + 2;
    assert!(p.graph().pose_count() <= bound, "{} poses, bound {bound}", p.graph().pose_count());
}

/// A robot driving straight along x at 1 m/s, whose exact odometry is the master, with GPS fixes
/// `gps` (all from the truth, y = 0), and a first pose guessed 1 m off in y (free).
fn offset_start() -> FusionProblem {
    let config = ProblemConfig { x0: vec![0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0], x0_fixed: false, ..Default::default() };
    let mut p = FusionProblem::new(config).unwrap();
    p.add_sensor("odo", "GENERIC_ODOMETER", true).unwrap();
    p.add_sensor("gps", "ABSOLUTE_POSITION", false).unwrap();
    p
}

fn drive_straight(p: &mut FusionProblem, from: usize, to: usize, with_gps: bool) {
    let odo_cov = DMatrix::identity(6, 6) * 1e-4;
    for k in from..=to {
        let t = k as f64 * 0.1;
        p.add_measurement("odo", t, &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], &odo_cov).unwrap();
        if with_gps && k % 5 == 0 {
            p.add_measurement("gps", t, &[t, 0.0, 0.0], &(DMatrix::identity(3, 3) * 1e-4)).unwrap();
        }
    }
}

#[test]
fn poses_added_during_a_solve_move_with_the_solution_instead_of_staying_stale() {
    let mut p = offset_start();
    drive_straight(&mut p, 1, 100, true);
    // the live estimate is dead reckoning from the wrong start: 1 m off in y
    assert!((p.newest_pose().1[1] - 1.0).abs() < 1e-9);
    let mut job = p.begin_estimate(20).unwrap();
    // two seconds of readings arrive while the solver runs: their poses are predicted from the
    // pre-solve newest pose, 1 m off
    drive_straight(&mut p, 101, 120, false);
    let result = job.run();
    p.finish_estimate(job, result).unwrap();
    let (t, newest) = p.newest_pose();
    assert_eq!(t, 12.0);
    // re-anchored on the solved pose at 10 s: on the true line, where the solve put the rest
    assert!(newest[1].abs() < 1e-3 && (newest[0] - 12.0).abs() < 1e-3, "{newest:?}");
    let at_ten = p.graph().pose_at(10.0).unwrap();
    assert!(at_ten[1].abs() < 1e-3, "{at_ten:?}");
}

#[test]
fn consensus_cannot_switch_on_the_edges_of_a_sensor_disabled_during_the_solve() {
    let mut p = FusionProblem::new(ProblemConfig::default()).unwrap();
    p.add_sensor("odo", "GENERIC_ODOMETER", true).unwrap();
    p.add_sensor("gps", "ABSOLUTE_POSITION", false).unwrap();
    drive_straight(&mut p, 1, 50, false);
    // ten GPS fixes, the last two (the recent ones consensus checks) 3 m off the odometry
    for k in 1..=10 {
        let t = k as f64 * 0.5;
        let y = if k > 8 { 3.0 } else { 0.0 };
        p.add_measurement("gps", t, &[t, y, 0.0], &(DMatrix::identity(3, 3) * 1e-2)).unwrap();
    }
    p.set_consensus("gps", Some(25.0)).unwrap();
    p.estimate(10).unwrap();
    let gps_factors = |p: &FusionProblem| -> Vec<bool> {
        let graph = p.graph();
        graph
            .factors()
            .factors
            .iter()
            .filter(|(id, _)| graph.sensor_of_factor(**id).is_some_and(|s| graph.sensors().get(s).name() == "gps"))
            .map(|(_, e)| e.enabled)
            .collect()
    };
    assert_eq!(gps_factors(&p).len(), 10);
    assert!(gps_factors(&p).iter().any(|on| !on), "consensus took some out");
    // a threshold so loose that everything agrees: this solve would give them back...
    p.set_consensus("gps", Some(1e12)).unwrap();
    let mut job = p.begin_estimate(5).unwrap();
    // ...but the user disables the sensor while it runs
    p.set_sensor_enabled("gps", false).unwrap();
    let result = job.run();
    p.finish_estimate(job, result).unwrap();
    assert!(gps_factors(&p).iter().all(|on| !on), "a disabled sensor's edges stay out of the cost");
    // enabled again, the edges consensus accepted come back
    p.set_sensor_enabled("gps", true).unwrap();
    assert!(gps_factors(&p).iter().all(|on| *on));
}
