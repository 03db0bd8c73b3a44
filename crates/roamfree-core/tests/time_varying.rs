//! Time-varying parameters (`params`): the interpolation kernels against closed forms, the
//! manifold combination against slerp, and every parameter factor (sensor edges over sample
//! sets, priors, random walk, Gauss-Markov) through the generic Jacobian check, on every domain
//! a parameter can have.

use std::f64::consts::PI;

use nalgebra::{UnitQuaternion, Vector3};
use roamfree_core::manifold::Domain;
use roamfree_core::params::{combine, lanczos, PriorResidual, ProcessResidual, TimeDependency};
use roamfree_core::sensors::{registry, EdgeLayout, PoseInputs, Slot};
use roamfree_core::solve::{AutoDiffFactor, Variable, Whitener};
use roamfree_core::testing::{check_factor_jacobians, random_point, SampleRng};

const LB3: TimeDependency = TimeDependency::LimitedBandwidth { bandwidth: 0.5, a: 3 };
const LINEAR: TimeDependency = TimeDependency::LinearInterpolation { spacing: 0.25 };

#[test]
fn lanczos_kernel_is_one_at_zero_zero_at_other_integers_and_compact() {
    for a in [2, 3, 4] {
        assert_eq!(lanczos(0.0, a), 1.0);
        for k in 1..=a as i32 + 2 {
            assert!(lanczos(k as f64, a).abs() < 1e-15 && lanczos(-(k as f64), a).abs() < 1e-15);
        }
        assert_eq!(lanczos(a as f64 + 0.01, a), 0.0);
        // sinc(u) sinc(u/a) by hand at u = 0.5
        let want = (PI * 0.5).sin() / (PI * 0.5) * (PI * 0.5 / a as f64).sin() / (PI * 0.5 / a as f64);
        assert!((lanczos(0.5, a) - want).abs() < 1e-15);
    }
}

#[test]
fn weights_pick_the_sample_at_sample_times_and_sum_to_one_between() {
    for time in [LB3, LINEAR] {
        assert_eq!(time.weights(4.0), vec![(4, 1.0)]);
        for x in [0.1, 2.5, -3.7, 10.99] {
            let w = time.weights(x);
            assert!((w.iter().map(|p| p.1).sum::<f64>() - 1.0).abs() < 1e-14);
            let n = if time == LB3 { 6 } else { 2 };
            assert_eq!(w.len(), n, "{time:?} at {x}");
            assert!(w.iter().all(|(k, _)| (*k as f64 - x).abs() < 3.0 + 1e-9));
        }
    }
}

#[test]
fn linear_interpolation_is_exact_for_linear_signals_and_lanczos_tracks_a_slow_sine() {
    // b(t) = 2 − 0.3 t sampled every 0.25 s
    let signal = |t: f64| 2.0 - 0.3 * t;
    for t in [0.1, 0.37, 1.9, 3.0] {
        let w = LINEAR.weights(t / 0.25);
        let got: f64 = w.iter().map(|(k, w)| w * signal(*k as f64 * 0.25)).sum();
        assert!((got - signal(t)).abs() < 1e-14);
    }
    // a 0.05 Hz sine through samples at 2f = 1 Hz (bandwidth 0.5 Hz): Lanczos-3's pass-band
    // ripple leaves at most 0.53 % of the amplitude (computed independently with numpy's sinc:
    // 5.23e-3 with the weights normalized, 6.06e-3 without)
    let sine = |t: f64| (2.0 * PI * 0.05 * t).sin();
    let mut worst: f64 = 0.0;
    for i in 0..200 {
        let t = 5.0 + i as f64 * 0.05;
        let w = LB3.weights(t);
        let got: f64 = w.iter().map(|(k, w)| w * sine(*k as f64)).sum();
        worst = worst.max((got - sine(t)).abs());
    }
    assert!(worst < 5.3e-3, "Lanczos-3 error on a slow sine: {worst}");
}

#[test]
fn combining_two_quaternion_samples_is_slerp() {
    let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
    let q0 = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), 0.4);
    let q1 = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), 1.3);
    let s = |q: &UnitQuaternion<f64>| vec![q.w, q.i, q.j, q.k];
    for u in [0.0, 0.2, 0.5, 0.9] {
        let got = combine(Domain::SO3, &[&s(&q0), &s(&q1)], &[1.0 - u, u]);
        let want = q0.slerp(&q1, u);
        let got = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(got[0], got[1], got[2], got[3]));
        assert!(got.angle_to(&want) < 1e-12, "u = {u}");
    }
    // R^n: the weighted mean
    let got = combine(Domain::Euclidean(2), &[&[1.0, 2.0], &[3.0, -2.0], &[5.0, 0.0]], &[0.2, 0.5, 0.3]);
    assert!((got[0] - 3.2).abs() < 1e-14 && (got[1] + 0.6).abs() < 1e-14);
}

fn variables(domains: &[Domain], rng: &mut SampleRng) -> Vec<Variable> {
    domains.iter().map(|d| Variable::new(*d, random_point(*d, rng), false)).collect()
}

#[test]
fn parameter_factors_pass_the_generic_jacobian_check_on_every_domain() {
    let mut rng = SampleRng::new(7);
    for domain in [Domain::Euclidean(1), Domain::Euclidean(3), Domain::Euclidean(9), Domain::SO3, Domain::SE3] {
        let n = domain.tangent_dim();
        let weights = LB3.weights(2.3).into_iter().map(|w| w.1).collect::<Vec<_>>();
        let vars = variables(&vec![domain; weights.len()], &mut rng);
        let refs: Vec<&Variable> = vars.iter().collect();
        let ids: Vec<usize> = (0..vars.len()).collect();
        let prior = PriorResidual { domain, prior: random_point(domain, &mut rng), weights: weights.clone() };
        let factor = AutoDiffFactor::new(prior, ids, Whitener::from_covariance(&rng.spd_matrix(n, 0.1), n).unwrap());
        check_factor_jacobians(&factor, &refs, 1e-6).unwrap();
        for gauss_markov in [None, Some((random_point(domain, &mut rng), 0.8))] {
            let pair = variables(&[domain, domain], &mut rng);
            let refs: Vec<&Variable> = pair.iter().collect();
            let process = ProcessResidual { domain, gauss_markov };
            let factor = AutoDiffFactor::new(
                process,
                vec![0, 1],
                Whitener::from_covariance(&rng.spd_matrix(n, 0.1), n).unwrap(),
            );
            check_factor_jacobians(&factor, &refs, 1e-6).unwrap();
        }
    }
}

#[test]
fn a_sensor_edge_over_interpolated_placement_passes_the_generic_jacobian_check() {
    // a velocity reading whose misalignment (SO3) and displacement (R^3) are time-varying
    let mut rng = SampleRng::new(11);
    let x0 = random_point(Domain::SE3, &mut rng);
    let mut x1 = x0.clone();
    x1[0] += 0.03;
    x1[1] -= 0.01;
    let pose_vars = vec![Variable::new(Domain::SE3, x0, false), Variable::new(Domain::SE3, x1, false)];
    let lin = LINEAR.weights(1.3).into_iter().map(|w| w.1).collect::<Vec<_>>();
    let lb = LB3.weights(1.3).into_iter().map(|w| w.1).collect::<Vec<_>>();
    let mut all = pose_vars;
    all.extend(variables(&vec![Domain::Euclidean(3); lin.len()], &mut rng));
    all.extend(variables(&vec![Domain::SO3; lb.len()], &mut rng));
    let slots = vec![Slot { domain: Domain::Euclidean(3), weights: lin }, Slot { domain: Domain::SO3, weights: lb }];
    let layout = EdgeLayout { poses: PoseInputs::Nodes(vec![10.0, 10.05]), slots };
    let odometer = registry::find("GENERIC_ODOMETER").unwrap();
    let ids: Vec<usize> = (0..all.len()).collect();
    let factor = odometer.factor(rng.normal_vector(6, 0.5), layout, ids, Whitener::identity(6));
    let refs: Vec<&Variable> = all.iter().collect();
    check_factor_jacobians(factor.as_ref(), &refs, 1e-6).unwrap();
}

#[test]
fn a_timed_edge_with_latency_passes_the_generic_jacobian_check() {
    let mut rng = SampleRng::new(21);
    let xa = random_point(Domain::SE3, &mut rng);
    let xb = Domain::SE3.plus(&xa, &rng.normal_vector(6, 0.05));
    let vars = [
        Variable::new(Domain::SE3, xa, false),
        Variable::new(Domain::SE3, xb, false),
        Variable::new(Domain::Euclidean(3), rng.normal_vector(3, 0.3), false),
        Variable::new(Domain::SO3, rng.unit_quaternion().to_vec(), false),
        Variable::new(Domain::Euclidean(1), vec![0.013], false),
    ];
    let slots = [Domain::Euclidean(3), Domain::SO3, Domain::Euclidean(1)]
        .into_iter()
        .map(|domain| Slot { domain, weights: vec![1.0] })
        .collect();
    let layout =
        EdgeLayout { poses: PoseInputs::Interpolated { t: 5.03, t_a: 5.0, t_b: 5.02, with_delay: true }, slots };
    let gps = registry::find("ABSOLUTE_POSITION").unwrap();
    let factor = gps.factor(rng.normal_vector(3, 1.0), layout, (0..5).collect(), Whitener::identity(3));
    let refs: Vec<&Variable> = vars.iter().collect();
    check_factor_jacobians(factor.as_ref(), &refs, 1e-6).unwrap();
}

#[test]
fn a_timed_reading_is_exact_at_its_own_time_less_the_latency_and_only_there() {
    // poses at t_a = 5.0 and t_b = 5.5 on a straight line at 2 m/s along x, level: x(t) = 2 (t − 5)
    let xa = vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    let xb = vec![1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    let (t, delay) = (5.3, 0.1);
    let gps = registry::find("ABSOLUTE_POSITION").unwrap();
    let residual_for = |z: f64| {
        let slots = [Domain::Euclidean(3), Domain::SO3, Domain::Euclidean(1)]
            .into_iter()
            .map(|domain| Slot { domain, weights: vec![1.0] })
            .collect();
        let layout = EdgeLayout { poses: PoseInputs::Interpolated { t, t_a: 5.0, t_b: 5.5, with_delay: true }, slots };
        let factor = gps.factor(vec![z, 0.0, 0.0], layout, (0..5).collect(), Whitener::identity(3));
        let vars = [
            Variable::new(Domain::SE3, xa.clone(), false),
            Variable::new(Domain::SE3, xb.clone(), false),
            Variable::new(Domain::Euclidean(3), vec![0.0; 3], true),
            Variable::new(Domain::SO3, vec![1.0, 0.0, 0.0, 0.0], true),
            Variable::new(Domain::Euclidean(1), vec![delay], false),
        ];
        let refs: Vec<&Variable> = vars.iter().collect();
        factor.residual(&refs)[0]
    };
    // a reading stamped t was taken at t − d = 5.2 s, where the robot was at x = 0.4
    assert!(residual_for(2.0 * (t - delay - 5.0)).abs() < 1e-12);
    // not at t + d (x = 0.8), nor at t (x = 0.6): a sign error in the latency model fails here
    assert!((residual_for(2.0 * (t + delay - 5.0)) + 0.4).abs() < 1e-12);
    assert!((residual_for(2.0 * (t - 5.0)) + 0.2).abs() < 1e-12);
}

#[test]
fn a_timed_reading_attaches_to_the_poses_around_its_own_time_less_the_latency() {
    use nalgebra::DMatrix;
    use roamfree_core::graph::Outcome;
    use roamfree_core::{FusionProblem, ProblemConfig};
    let mut p = FusionProblem::new(ProblemConfig::default()).unwrap();
    p.add_sensor("odo", "GENERIC_ODOMETER", true).unwrap();
    p.add_sensor("gps", "ABSOLUTE_POSITION", false).unwrap();
    p.add_parameter("gps_delay", Domain::Euclidean(1), &[0.05], true).unwrap();
    for k in 1..=300 {
        p.add_measurement("odo", k as f64 * 0.02, &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], &DMatrix::identity(6, 6)).unwrap();
    }
    // stamped 5.03, taken 50 ms earlier: between the poses at 4.96 and 4.98
    let outcome = p.add_measurement("gps", 5.03, &[4.98, 0.0, 0.0], &DMatrix::identity(3, 3)).unwrap();
    match outcome {
        Outcome::Attached { pose_times, .. } => {
            assert!((pose_times[0] - 4.96).abs() < 1e-9 && (pose_times[1] - 4.98).abs() < 1e-9, "{pose_times:?}")
        }
        other => panic!("{other:?}"),
    }
}
