//! Jacobians against central finite differences taken through ⊞ (architecture invariant 3), by
//! the one generic checker `roamfree_core::testing::check_factor_jacobians`, beyond the generic
//! sensor suite (`tests/sensor_registry.rs`): straight-line motion (⊟ between poses at the
//! identity, where `log` switches to its series), every single variable fixed or free, the
//! whitening, the steering regimes of the Ackermann model, both omnidirectional layouts, the
//! kinematic predictor of orders 0–2, two SE(3) residuals written in the tests (prior, between),
//! and the checker's own ability to fail.

mod common;

use common::{PoseBetween, PosePrior};
use nalgebra::{DMatrix, DVector};
use roamfree_core::manifold::{Domain, Scalar};
use roamfree_core::sensors::{predict_sensor_state, registry, SensorKindRef};
use roamfree_core::solve::{AutoDiffFactor, Factor, Residual, Variable, Whitener};
use roamfree_core::testing::sensors::{factor_for, random_reading, random_values};
use roamfree_core::testing::{check_factor_jacobians, random_point, SampleRng};

const TOLERANCE: f64 = 1e-6;

/// How the consecutive poses of a case move.
#[derive(Clone, Copy, Debug)]
enum Motion {
    /// Random body twist: turning, climbing, rolling.
    Random,
    /// Straight line, same orientation at every pose: ⊟ between poses is at the identity,
    /// where `log` switches to its series.
    Straight,
}

/// `n` poses `gap`-spaced in time, starting from a random pose.
fn random_poses(rng: &mut SampleRng, n: usize, motion: Motion) -> (Vec<f64>, Vec<Vec<f64>>) {
    let mut t = rng.range(0.0, 100.0);
    let mut times = vec![t];
    let mut poses = vec![random_point(Domain::SE3, rng)];
    for _ in 1..n {
        let dt = rng.range(0.02, 0.1);
        t += dt;
        let last = poses.last().unwrap().clone();
        let q = roamfree_core::manifold::so3::from_slice(&last[3..7]);
        let body_velocity = nalgebra::Vector3::new(rng.range(0.3, 2.0), rng.normal() * 0.2, rng.normal() * 0.1);
        let world_step = roamfree_core::manifold::so3::rotate(&q, &(body_velocity * dt));
        let rotation_step: Vec<f64> = match motion {
            Motion::Random => rng.normal_vector(3, 1.0).iter().map(|w| w * dt).collect(),
            Motion::Straight => vec![0.0; 3],
        };
        let increment =
            [world_step.x, world_step.y, world_step.z, rotation_step[0], rotation_step[1], rotation_step[2]];
        poses.push(Domain::SE3.plus(&last, &increment));
        times.push(t);
    }
    (times, poses)
}

struct Case {
    factor: Box<dyn Factor>,
    variables: Vec<Variable>,
}

/// A factor of `kind` over random poses, placement and parameters, with a random correlated
/// covariance; variable `i` is fixed when `fixed(i)`.
fn random_case(kind: &SensorKindRef, seed: u64, motion: Motion, fixed: impl Fn(usize) -> bool) -> Case {
    case_with_reading(kind, seed, motion, None, fixed)
}

/// As [`random_case`], with the reading `reading` instead of a random one if given.
fn case_with_reading(
    kind: &SensorKindRef,
    seed: u64,
    motion: Motion,
    reading: Option<Vec<f64>>,
    fixed: impl Fn(usize) -> bool,
) -> Case {
    let mut rng = SampleRng::new(seed);
    let spec = kind.spec();
    let n_poses = spec.order.pose_count();
    let (times, poses) = random_poses(&mut rng, n_poses, motion);
    let z = reading.unwrap_or_else(|| random_reading(kind.as_ref(), spec.reading_dims[0], &mut rng));
    let reference = poses[if n_poses == 3 { 1 } else { n_poses - 1 }].clone();
    let values = random_values(kind.as_ref(), &reference, &mut rng);
    let (_, mut variables) = factor_for(kind.as_ref(), &z, &times, &poses, &values);
    for (i, v) in variables.iter_mut().enumerate() {
        v.fixed = fixed(i);
    }
    let n = spec.error_dim(z.len());
    let covariance = rng.spd_matrix(n, 0.1);
    let whitener = Whitener::from_covariance(&covariance, n).expect("a random SPD covariance");
    let factor = with_whitener(kind, &z, &times, &poses, &values, whitener);
    Case { factor, variables }
}

/// The factor of [`factor_for`] with another whitener.
fn with_whitener(
    kind: &SensorKindRef,
    z: &[f64],
    times: &[f64],
    poses: &[Vec<f64>],
    values: &[Vec<f64>],
    whitener: Whitener,
) -> Box<dyn Factor> {
    let spec = kind.spec();
    let mut domains = vec![Domain::Euclidean(3), Domain::SO3];
    domains.extend(spec.parameters.iter().map(|p| p.domain));
    let slots = domains.into_iter().map(|domain| roamfree_core::sensors::Slot { domain, weights: vec![1.0] }).collect();
    let layout =
        roamfree_core::sensors::EdgeLayout { poses: roamfree_core::sensors::PoseInputs::Nodes(times.to_vec()), slots };
    kind.factor(z.to_vec(), layout, (0..poses.len() + values.len()).collect(), whitener)
}

fn check(case: &Case) {
    let refs: Vec<&Variable> = case.variables.iter().collect();
    check_factor_jacobians(case.factor.as_ref(), &refs, TOLERANCE).unwrap();
}

fn kind(name: &str) -> SensorKindRef {
    registry::find(name).unwrap()
}

#[test]
fn every_sensor_type_has_correct_jacobians_without_rotation_between_poses() {
    for kind in registry::builtin() {
        for seed in 100..104 {
            check(&random_case(kind, seed, Motion::Straight, |_| false));
        }
    }
}

#[test]
fn fixed_variables_get_no_jacobian_block_and_free_ones_stay_correct() {
    for kind in registry::builtin() {
        let count = kind.spec().order.pose_count() + 2 + kind.spec().parameters.len();
        for fixed_one in 0..count {
            check(&random_case(kind, 200 + fixed_one as u64, Motion::Random, |i| i == fixed_one));
            check(&random_case(kind, 300 + fixed_one as u64, Motion::Random, |i| i != fixed_one));
        }
        // all fixed: no block at all, residual still there
        let case = random_case(kind, 400, Motion::Random, |_| true);
        check(&case);
        let refs: Vec<&Variable> = case.variables.iter().collect();
        assert!(case.factor.linearize(&refs).jacobians.iter().all(|j| j.is_none()));
    }
}

#[test]
fn whitened_residual_is_the_inverse_cholesky_factor_times_the_error() {
    for kind in registry::builtin() {
        let spec = kind.spec();
        let mut rng = SampleRng::new(7);
        let (times, poses) = random_poses(&mut rng, spec.order.pose_count(), Motion::Random);
        let z = random_reading(kind.as_ref(), spec.reading_dims[0], &mut rng);
        let values = random_values(kind.as_ref(), poses.last().unwrap(), &mut rng);
        let (raw, variables) = factor_for(kind.as_ref(), &z, &times, &poses, &values);
        let refs: Vec<&Variable> = variables.iter().collect();
        let n = raw.residual_dim();
        let covariance = SampleRng::new(70).spd_matrix(n, 0.1);
        let factor =
            with_whitener(kind, &z, &times, &poses, &values, Whitener::from_covariance(&covariance, n).unwrap());
        let error = raw.residual(&refs);
        let r = factor.residual(&refs);
        // ‖r‖² must be the squared Mahalanobis distance eᵀ Σ⁻¹ e
        let information = covariance.clone().try_inverse().unwrap();
        let mahalanobis = (error.transpose() * &information * &error)[(0, 0)];
        assert!(
            (r.norm_squared() - mahalanobis).abs() <= 1e-9 * mahalanobis.max(1.0),
            "{}: ‖r‖² = {} but eᵀΣ⁻¹e = {mahalanobis}",
            spec.name,
            r.norm_squared()
        );
        // and the Jacobians are whitened alike: JᵀJ = J_eᵀ Σ⁻¹ J_e with J_e from the unit whitener
        let (white, plain) = (factor.linearize(&refs), raw.linearize(&refs));
        let (jw, je) = (white.jacobians[0].as_ref().unwrap(), plain.jacobians[0].as_ref().unwrap());
        let want = je.transpose() * &information * je;
        assert!((jw.transpose() * jw - &want).amax() <= 1e-8 * want.amax().max(1.0));
    }
}

#[test]
fn ackermann_jacobians_are_correct_in_every_steering_regime() {
    // forwards, in reverse, at the minimum steering speed on either side, at rest, full lock
    let readings = [[3.0, 0.3], [-2.0, -0.4], [0.1, 0.2], [0.0999, 0.2], [0.0, 0.5], [-0.05, -0.6], [8.0, 0.0]];
    let ackermann = kind("ACKERMANN_KINEMATIC");
    for (k, z) in readings.iter().enumerate() {
        for seed in 0..3 {
            check(&case_with_reading(&ackermann, 600 + 10 * k as u64 + seed, Motion::Random, Some(z.to_vec()), |_| {
                false
            }));
        }
    }
}

#[test]
fn omnidirectional_jacobians_are_correct_for_both_wheel_layouts() {
    let omni = kind("OMNIDIRECTIONAL_KINEMATIC");
    for wheels in [3usize, 4] {
        for seed in 0..6 {
            let z: Vec<f64> = (0..wheels).map(|i| 2.0 - i as f64 * 1.3).collect();
            check(&case_with_reading(&omni, 700 + seed, Motion::Random, Some(z), |_| false));
        }
    }
}

#[test]
fn range_bearing_jacobians_are_correct_in_both_forms() {
    let rb = kind("FIXED_FEATURE_RANGE_BEARING");
    for seed in 0..8 {
        check(&case_with_reading(&rb, 800 + seed, Motion::Random, Some(vec![4.0, 0.3]), |_| false));
        check(&case_with_reading(&rb, 900 + seed, Motion::Random, Some(vec![4.0, -2.9, 0.2]), |_| false));
    }
}

// --- the kinematic predictor, all orders --------------------------------------------------

/// Every field of the predicted sensor state as a residual, so that the predictor of order
/// 0, 1 and 2 (two of which no sensor type uses yet) is differentiated and checked as a whole.
struct SensorStateResidual {
    pose_times: Vec<f64>,
}

impl Residual for SensorStateResidual {
    fn dim(&self) -> usize {
        19
    }

    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        let n = self.pose_times.len();
        let poses: Vec<&[T]> = x[..n].iter().map(|v| v.as_slice()).collect();
        let s = predict_sensor_state(&poses, &self.pose_times, &x[n], &x[n + 1]);
        let q = s.orientation;
        let mut out: Vec<T> = vec![q.w, q.i, q.j, q.k];
        for v in [s.position, s.velocity, s.angular_velocity, s.acceleration, s.angular_acceleration] {
            out.extend(v.iter().copied());
        }
        DVector::from_vec(out)
    }

    fn name(&self) -> &'static str {
        "SENSOR_STATE"
    }
}

#[test]
fn predicted_sensor_state_of_every_order_has_correct_jacobians() {
    for n_poses in 1..=3 {
        for seed in 0..6 {
            let mut rng = SampleRng::new(500 + seed);
            let motion = if seed % 3 == 2 { Motion::Straight } else { Motion::Random };
            let (pose_times, poses) = random_poses(&mut rng, n_poses, motion);
            let mut variables: Vec<Variable> =
                poses.into_iter().map(|x| Variable::new(Domain::SE3, x, false)).collect();
            variables.push(Variable::new(Domain::Euclidean(3), rng.normal_vector(3, 0.5), false));
            variables.push(Variable::new(Domain::SO3, rng.unit_quaternion().to_vec(), seed == 1));
            let factor = AutoDiffFactor::new(
                SensorStateResidual { pose_times },
                (0..variables.len()).collect(),
                Whitener::identity(19),
            );
            let refs: Vec<&Variable> = variables.iter().collect();
            check_factor_jacobians(&factor, &refs, TOLERANCE).unwrap();
        }
    }
}

// --- SE(3) residuals written outside the core ----------------------------------------------

#[test]
fn se3_prior_and_between_residuals_have_correct_jacobians() {
    let mut rng = SampleRng::new(42);
    for _ in 0..10 {
        let a = Variable::new(Domain::SE3, random_point(Domain::SE3, &mut rng), false);
        let b = Variable::new(Domain::SE3, random_point(Domain::SE3, &mut rng), false);
        let z = random_point(Domain::SE3, &mut rng);
        let cov = rng.spd_matrix(6, 0.2);
        let prior =
            AutoDiffFactor::new(PosePrior { z: z.clone() }, vec![0], Whitener::from_covariance(&cov, 6).unwrap());
        check_factor_jacobians(&prior, &[&a], TOLERANCE).unwrap();
        let between = AutoDiffFactor::new(PoseBetween { z }, vec![0, 1], Whitener::from_covariance(&cov, 6).unwrap());
        check_factor_jacobians(&between, &[&a, &b], TOLERANCE).unwrap();
    }
}

// --- the checker itself must be able to fail ------------------------------------------------

/// A factor whose Jacobian is deliberately wrong (left instead of right perturbation of the
/// rotation): the checker must reject it, naming the factor and the entry.
struct LeftPerturbedPrior(AutoDiffFactor<PosePrior>, Vec<usize>);

impl Factor for LeftPerturbedPrior {
    fn residual_dim(&self) -> usize {
        6
    }
    fn variables(&self) -> &[usize] {
        &self.1
    }
    fn residual(&self, variables: &[&Variable]) -> DVector<f64> {
        self.0.residual(variables)
    }
    fn linearize(&self, variables: &[&Variable]) -> roamfree_core::solve::Linearization {
        // J computed at the left-perturbed value q ⊗ exp(δ) → exp(δ) ⊗ q: rotate the block
        let mut lin = self.0.linearize(variables);
        let q = roamfree_core::manifold::so3::from_slice(&variables[0].value[3..7]);
        let r = nalgebra::UnitQuaternion::from_quaternion(q).to_rotation_matrix();
        if let Some(j) = lin.jacobians[0].as_mut() {
            let rot = DMatrix::from_fn(3, 3, |i, k| r[(i, k)]);
            let block = j.view((0, 3), (6, 3)) * rot.transpose();
            j.view_mut((0, 3), (6, 3)).copy_from(&block);
        }
        lin
    }
    fn kind(&self) -> &str {
        "WRONG_PRIOR"
    }
}

#[test]
fn checker_rejects_a_wrong_jacobian_and_a_block_for_a_fixed_variable() {
    let mut rng = SampleRng::new(9);
    let x = Variable::new(Domain::SE3, random_point(Domain::SE3, &mut rng), false);
    let z = random_point(Domain::SE3, &mut rng);
    let wrong = LeftPerturbedPrior(AutoDiffFactor::new(PosePrior { z }, vec![0], Whitener::identity(6)), vec![0]);
    let message = check_factor_jacobians(&wrong, &[&x], TOLERANCE).unwrap_err().0;
    assert!(message.contains("WRONG_PRIOR") && message.contains("variable 0"), "{message}");

    struct BlockForFixed;
    impl Factor for BlockForFixed {
        fn residual_dim(&self) -> usize {
            1
        }
        fn variables(&self) -> &[usize] {
            &[0]
        }
        fn residual(&self, v: &[&Variable]) -> DVector<f64> {
            DVector::from_element(1, v[0].value[0])
        }
        fn linearize(&self, v: &[&Variable]) -> roamfree_core::solve::Linearization {
            roamfree_core::solve::Linearization {
                residual: self.residual(v),
                jacobians: vec![Some(DMatrix::from_element(1, 1, 1.0))],
            }
        }
        fn kind(&self) -> &str {
            "BLOCK_FOR_FIXED"
        }
    }
    let fixed = Variable::new(Domain::Euclidean(1), vec![2.0], true);
    let message = check_factor_jacobians(&BlockForFixed, &[&fixed], TOLERANCE).unwrap_err().0;
    assert!(message.contains("fixed"), "{message}");
    // the same factor over a free variable is right
    let free = Variable::new(Domain::Euclidean(1), vec![2.0], false);
    check_factor_jacobians(&BlockForFixed, &[&free], TOLERANCE).unwrap();
}
