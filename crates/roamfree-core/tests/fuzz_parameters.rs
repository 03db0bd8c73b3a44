//! Property-based fuzzing of the parameter entry points: parameters created, shared, replaced
//! (constant and time-varying, every domain, every Lanczos size and rate, in range or not) in
//! any order with readings in between. Besides the invariants of `fuzz_support` (no panic, an
//! `Err` changes nothing, counts add up, placements keep their domains), every parameter a
//! sensor reads keeps the domain the sensor reads, so that the readings after any sequence
//! attach and solve.

mod fuzz_support;

use fuzz_support::{apply, cases, check_counts, domain, robot, time_dependency, value_for, Call, Model, PARAMETERS};
use nalgebra::DMatrix;
use proptest::prelude::*;
use roamfree_core::manifold::Domain;
use roamfree_core::solve::SolverMethod;

fn parameter_call() -> impl Strategy<Value = Call> {
    let name = 0..PARAMETERS.len();
    prop_oneof![
        3 => (name.clone(), domain(), any::<bool>()).prop_flat_map(|(n, d, fixed)| {
            value_for(d).prop_map(move |value| Call::AddParameter { name: n, domain: d, value, fixed })
        }),
        3 => (name.clone(), domain(), time_dependency(), any::<bool>()).prop_flat_map(|(n, d, time, random_walk)| {
            value_for(d).prop_map(move |value| Call::AddTimeVarying { name: n, domain: d, value, time, random_walk })
        }),
        3 => (name.clone(), name.clone()).prop_map(|(from, to)| Call::Share { from, to }),
        1 => (name, value_for(Domain::Euclidean(3))).prop_map(|(name, value)| Call::SetParameter { name, value }),
        1 => (0..5usize, 0..5usize).prop_map(|(sensor, from)| Call::SharePlacement { sensor, from }),
        2 => Just(Call::Master { dt: 0.1, z: vec![1.0, 1.1], cov: DMatrix::identity(2, 2) * 1e-4, repeat: 5 }),
        1 => (0..5usize).prop_map(|sensor| {
            let (_, _, n, m) = fuzz_support::SENSORS[sensor];
            let mut z = vec![0.1; n];
            if n == 7 {
                z[3..].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
            }
            Call::Reading { sensor, offset: -0.05, z, normalize: true, cov: DMatrix::identity(m, m) * 1e-2 }
        }),
        1 => Just(Call::Estimate { iterations: 3 }),
    ]
}

proptest! {
    #![proptest_config(cases(64))]

    #[test]
    fn parameters_keep_the_domains_their_sensors_read(calls in prop::collection::vec(parameter_call(), 1..30)) {
        let mut p = robot(None, false, SolverMethod::LevenbergMarquardt);
        let mut model = Model::default();
        for c in &calls {
            apply(&mut p, &mut model, c);
            check_counts(&p, &model);
        }
        for s in p.graph().sensors().iter() {
            for spec in s.spec().parameters.iter() {
                let name = spec.name_for(s.name());
                if let Ok(d) = p.parameter_domain(&name) {
                    prop_assert_eq!(d, spec.domain, "{} read by {}", name, s.name());
                }
            }
        }
        // and readings of every sensor still go in without a panic
        for (sensor, ..) in fuzz_support::SENSORS.iter().enumerate() {
            let (_, _, n, m) = fuzz_support::SENSORS[sensor];
            let mut z = vec![0.1; n];
            if n == 7 {
                z[3..].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
            }
            let reading = Call::Reading { sensor, offset: 0.0, z, normalize: true, cov: DMatrix::identity(m, m) * 1e-2 };
            apply(&mut p, &mut model, &reading);
        }
        check_counts(&p, &model);
    }
}
