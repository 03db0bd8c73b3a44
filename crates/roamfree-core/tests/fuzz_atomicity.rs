//! A panic inside the core never leaves a problem half-changed.
//!
//! The reachable internal-error path is a sensor model that panics while its reading becomes a
//! factor (a bug in a model, built in or defined at run time). Here every sensor kind of the
//! robot is wrapped in a model that panics on readings whose first value is [`TRIGGER`], and
//! random sequences of calls mix such readings with good ones, as master readings (the pose
//! they create must be taken back), relative readings (the reference must not move), readings
//! attached at once (nothing added) and readings that wait (rejected as `INTERNAL_ERROR` at the
//! next estimate, the other waiting readings unharmed). After every caught panic the problem is
//! compared with its state before the call ([`fuzz_support::State`]); the counts must add up
//! and the problem must keep solving.

mod fuzz_support;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Arc, Once};

use fuzz_support::{cases, check_counts, check_whole, Model, State, SENSORS};
use nalgebra::DMatrix;
use proptest::prelude::*;
use roamfree_core::graph::{Outcome, RejectReason};
use roamfree_core::sensors::{registry, EdgeLayout, SensorKind, SensorKindRef, SensorSpec, SensorState, Twist};
use roamfree_core::solve::{Factor, SolverMethod, SolverOptions, VarId, Whitener};
use roamfree_core::{FusionProblem, ProblemConfig};

/// A reading whose first value is this makes the faulty models panic.
const TRIGGER: f64 = 13.125;
const MESSAGE: &str = "faulty sensor model (a test's deliberate panic)";

/// A built-in model that panics when it builds the factor of a trigger reading.
struct Faulty {
    inner: SensorKindRef,
    spec: SensorSpec,
}

impl Faulty {
    fn of(kind: &str) -> SensorKindRef {
        let inner = registry::find(kind).unwrap();
        let mut spec = inner.spec().clone();
        spec.name = format!("FAULTY_{kind}").into();
        Arc::new(Faulty { inner, spec })
    }
}

impl SensorKind for Faulty {
    fn spec(&self) -> &SensorSpec {
        &self.spec
    }

    fn sensor_twist(&self, parameters: &[&[f64]], z: &[f64]) -> Option<Twist> {
        self.inner.sensor_twist(parameters, z)
    }

    fn factor(&self, z: Vec<f64>, layout: EdgeLayout, variables: Vec<VarId>, whitener: Whitener) -> Box<dyn Factor> {
        if z[0] == TRIGGER {
            panic!("{MESSAGE}");
        }
        self.inner.factor(z, layout, variables, whitener)
    }

    fn initial_value(&self, suffix: &str, state: &SensorState<f64>, z: &[f64]) -> Option<Vec<f64>> {
        self.inner.initial_value(suffix, state, z)
    }
}

/// The deliberate panics are expected: keep them out of the test output, and every other
/// panic in it.
fn quiet_deliberate_panics() {
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let deliberate = info.payload().downcast_ref::<String>().is_some_and(|m| m == MESSAGE);
            if !deliberate {
                default(info);
            }
        }));
    });
}

fn faulty_robot(window: Option<f64>) -> FusionProblem {
    let config = ProblemConfig {
        fixed_lag_length: window,
        solver: SolverOptions { method: SolverMethod::LevenbergMarquardt, ..SolverOptions::default() },
        ..ProblemConfig::default()
    };
    let mut p = FusionProblem::new(config).unwrap();
    for (name, kind, ..) in SENSORS {
        let faulty = Faulty::of(kind);
        let type_name = faulty.spec().name.to_string();
        p.register_sensor_kind(faulty).unwrap();
        p.add_sensor(name, &type_name, name == "odo").unwrap();
    }
    p.add_parameter("odo_r", roamfree_core::manifold::Domain::Euclidean(1), &[0.15], true).unwrap();
    p.add_parameter("odo_L", roamfree_core::manifold::Domain::Euclidean(1), &[0.5], true).unwrap();
    p
}

/// A good reading of sensor `s` (index into SENSORS), or a trigger one.
fn reading(s: usize, trigger: bool) -> (Vec<f64>, DMatrix<f64>) {
    let (_, _, n, m) = SENSORS[s];
    let mut z = vec![0.1; n];
    if n == 7 {
        z[3..].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
    }
    if s == 0 {
        z = vec![1.0, 1.1];
    }
    if trigger {
        z[0] = TRIGGER;
    }
    (z, DMatrix::identity(m, m) * 1e-2)
}

#[derive(Clone, Debug)]
enum Step {
    /// A reading of sensor `s` at `offset` s from the newest pose (ahead of it: it waits).
    Reading {
        s: usize,
        offset: f64,
        trigger: bool,
    },
    /// Master readings every 0.05 s.
    Drive {
        count: usize,
    },
    Estimate,
}

fn step() -> impl Strategy<Value = Step> {
    prop_oneof![
        5 => (0..SENSORS.len(), prop::sample::select(vec![-0.07, -0.02, 0.0, 0.03, 0.2]), prop::bool::weighted(0.4))
            .prop_map(|(s, offset, trigger)| Step::Reading { s, offset, trigger }),
        3 => (1usize..6).prop_map(|count| Step::Drive { count }),
        2 => Just(Step::Estimate),
    ]
}

/// Make the reading; a panic must leave the problem as it was. Returns whether it panicked.
fn add(p: &mut FusionProblem, model: &mut Model, sensor: &str, t: f64, z: &[f64], cov: &DMatrix<f64>) -> bool {
    let before = State::of(p);
    match catch_unwind(AssertUnwindSafe(|| p.add_measurement(sensor, t, z, cov))) {
        Ok(result) => {
            if result.is_ok() {
                *model.accepted.entry(sensor.to_string()).or_default() += 1;
            } else {
                assert_eq!(before, State::of(p), "an error changed the problem");
            }
            false
        }
        Err(_) => {
            assert_eq!(z[0], TRIGGER, "a panic from a good reading");
            assert_eq!(before, State::of(p), "a panic while adding a {sensor} reading at t={t} changed the problem");
            true
        }
    }
}

fn run(window: Option<f64>, steps: &[Step]) {
    quiet_deliberate_panics();
    let mut p = faulty_robot(window);
    let mut model = Model::default();
    for step in steps {
        let newest = p.graph().newest().0;
        match step {
            Step::Reading { s, offset, trigger } => {
                let (z, cov) = reading(*s, *trigger);
                // a master reading must be after the newest pose to create one
                let t = if *s == 0 { newest + offset.abs().max(0.01) } else { newest + offset };
                add(&mut p, &mut model, SENSORS[*s].0, t, &z, &cov);
            }
            Step::Drive { count } => {
                for k in 1..=*count {
                    let (z, cov) = reading(0, false);
                    assert!(!add(&mut p, &mut model, "odo", newest + 0.05 * k as f64, &z, &cov));
                }
            }
            Step::Estimate => {
                let internal_before: usize = internal_errors(&p);
                let waiting_triggers = p.graph().pending_count();
                // waiting trigger readings are rejected, not lost, and the estimate is not aborted
                let result = catch_unwind(AssertUnwindSafe(|| p.estimate(3)));
                let result = result.expect("a waiting reading's panic escaped the estimate");
                assert!(internal_errors(&p) - internal_before <= waiting_triggers);
                if let Ok(pose) = result {
                    assert!(pose.iter().all(|v| v.is_finite()));
                }
            }
        }
        check_whole(&p);
        check_counts(&p, &model);
    }
    // usable: a good master reading attaches and the problem solves
    let (z, cov) = reading(0, false);
    let t = p.graph().newest().0 + 0.05;
    assert!(matches!(p.add_measurement("odo", t, &z, &cov).unwrap(), Outcome::Attached { .. }));
    let _ = p.estimate(3);
    let mut model_after = model;
    *model_after.accepted.entry("odo".into()).or_default() += 1;
    check_counts(&p, &model_after);
}

fn internal_errors(p: &FusionProblem) -> usize {
    p.sensor_names()
        .iter()
        .map(|s| p.counts(s).unwrap().rejected.get(&RejectReason::InternalError).copied().unwrap_or(0))
        .sum()
}

proptest! {
    #![proptest_config(cases(64))]

    #[test]
    fn a_panic_while_attaching_leaves_the_problem_whole(steps in prop::collection::vec(step(), 1..40)) {
        run(None, &steps);
    }

    #[test]
    fn a_panic_while_attaching_leaves_a_fixed_lag_problem_whole(steps in prop::collection::vec(step(), 1..40)) {
        run(Some(0.5), &steps);
    }
}

/// The three paths, each once, with their counts spelled out.
#[test]
fn each_internal_error_path_keeps_the_counts_and_the_graph() {
    quiet_deliberate_panics();
    let mut p = faulty_robot(None);
    let mut model = Model::default();
    for k in 1..=4 {
        let (z, cov) = reading(0, false);
        add(&mut p, &mut model, "odo", 0.05 * k as f64, &z, &cov);
    }
    // master: the pose the reading created is taken back
    let (z, cov) = reading(0, true);
    assert!(add(&mut p, &mut model, "odo", 0.25, &z, &cov));
    assert_eq!(p.graph().pose_count(), 5);
    assert_eq!(p.graph().newest().0, 0.2);
    // relative: the reference stays at the last counted reading
    let (z, cov) = reading(4, false);
    add(&mut p, &mut model, "vo", 0.1, &z, &cov); // the reference
    let (zt, _) = reading(4, true);
    assert!(add(&mut p, &mut model, "vo", 0.15, &zt, &cov));
    assert!(
        matches!(p.add_measurement("vo", 0.2, &z, &cov).unwrap(), Outcome::Attached { ref pose_times, .. } if pose_times == &[0.1, 0.2])
    );
    *model.accepted.entry("vo".into()).or_default() += 1;
    // waiting: two readings wait for poses, one of them a trigger; the estimate attaches the
    // good one and rejects the other as an internal error
    let (z, cov) = reading(1, false);
    let (zt, _) = reading(1, true);
    assert_eq!(p.add_measurement("gps", 0.31, &zt, &cov).unwrap(), Outcome::Waiting);
    assert_eq!(p.add_measurement("gps", 0.32, &z, &cov).unwrap(), Outcome::Waiting);
    *model.accepted.entry("gps".into()).or_default() += 2;
    for k in 5..=7 {
        let (z, cov) = reading(0, false);
        add(&mut p, &mut model, "odo", 0.05 * k as f64, &z, &cov);
    }
    p.estimate(3).unwrap();
    let gps = p.counts("gps").unwrap();
    assert_eq!((gps.attached, gps.waiting, gps.rejected_total()), (1, 0, 1));
    assert_eq!(gps.rejected.get(&RejectReason::InternalError), Some(&1));
    assert_eq!(p.graph().pending_count(), 0);
    check_counts(&p, &model);
    check_whole(&p);
}
