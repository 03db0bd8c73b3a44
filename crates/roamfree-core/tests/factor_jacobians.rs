//! Every sensor edge type's automatic Jacobians agree with central finite differences taken
//! through ⊞ (ARCHITECTURE.md invariant 3), by the one generic checker
//! `roamfree_core::testing::check_factor_jacobians`.
//!
//! The cases are random but realistic: rotated poses 0.02–0.1 s apart with nonzero motion,
//! a non-identity misalignment and a nonzero lever arm, positive wheel radius and baseline,
//! gains near 1, a distortion matrix near the identity, unit quaternions in readings and
//! parameters, range-bearing readings of both lengths, random readings and correlated
//! covariances; fixed variables must get no Jacobian block.
//! [`random_case`] matches on the sensor type without a wildcard arm, so adding a sensor type
//! does not compile until it has a case here. The kinematic predictor of orders 0–2 and two
//! SE(3) residuals written in the tests (prior, between) go through the same checker.

mod common;

use common::{PoseBetween, PosePrior};
use nalgebra::{DMatrix, DVector};
use roamfree_core::manifold::{Domain, Scalar};
use roamfree_core::sensors::{predict_sensor_state, SensorEdge, SensorType, DISPLACEMENT_DOMAIN, MISALIGNMENT_DOMAIN};
use roamfree_core::solve::{AutoDiffFactor, Factor, Residual, Variable, Whitener};
use roamfree_core::testing::{check_factor_jacobians, random_point, SampleRng};
use std::f64::consts::PI;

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

/// A random valid reading and the parameters (after displacement and misalignment) of one
/// sensor type. No wildcard: a new sensor type must be added here.
fn random_reading(sensor_type: SensorType, rng: &mut SampleRng) -> (Vec<f64>, Vec<Variable>) {
    let euclidean = |value: Vec<f64>| Variable::new(Domain::Euclidean(value.len()), value, false);
    match sensor_type {
        SensorType::AbsolutePosition => (rng.normal_vector(3, 5.0), vec![]),
        SensorType::DiffDriveKinematic => {
            let wheel_speeds = vec![rng.range(-10.0, 10.0), rng.range(-10.0, 10.0)];
            let radius = euclidean(vec![rng.range(0.1, 0.2)]);
            let baseline = euclidean(vec![rng.range(0.4, 0.6)]);
            (wheel_speeds, vec![radius, baseline])
        }
        SensorType::GenericOdometer => (rng.normal_vector(6, 1.0), vec![]),
        SensorType::FixedFeaturePosition => {
            let feature = euclidean(rng.normal_vector(3, 5.0));
            (rng.normal_vector(3, 3.0), vec![feature])
        }
        SensorType::Displacement => {
            let mut z = rng.normal_vector(3, 1.0);
            z.extend(rng.unit_quaternion());
            (z, vec![])
        }
        SensorType::AckermannKinematic => {
            // forwards, in reverse, and (a third of the cases) below the steering's minimum speed
            let speed = if rng.uniform() < 0.33 {
                rng.range(-0.09, 0.09)
            } else {
                rng.range(0.5, 5.0) * if rng.uniform() < 0.5 { -1.0 } else { 1.0 }
            };
            let reading = vec![speed, rng.range(-0.5, 0.5)];
            let gains = [euclidean(vec![rng.range(0.8, 1.2)]), euclidean(vec![rng.range(0.8, 1.2)])];
            let offset = euclidean(vec![rng.range(-0.05, 0.05)]);
            let wheelbase = euclidean(vec![rng.range(2.0, 3.0)]);
            let [kv, ks] = gains;
            (reading, vec![kv, ks, offset, wheelbase])
        }
        SensorType::SkidSteerKinematic => {
            let wheel_speeds = vec![rng.range(-10.0, 10.0), rng.range(-10.0, 10.0)];
            let radius = euclidean(vec![rng.range(0.1, 0.2)]);
            let baseline = euclidean(vec![rng.range(0.4, 0.9)]);
            let slip = euclidean(vec![rng.range(0.8, 1.0)]);
            (wheel_speeds, vec![radius, baseline, slip])
        }
        SensorType::OmnidirectionalKinematic => {
            // mecanum (4 wheels) or three-wheel omni, both reading lengths
            let wheels = if rng.uniform() < 0.5 { 4 } else { 3 };
            let wheel_speeds = (0..wheels).map(|_| rng.range(-10.0, 10.0)).collect();
            let radius = euclidean(vec![rng.range(0.03, 0.1)]);
            let geometry = euclidean(vec![rng.range(0.2, 0.6)]);
            (wheel_speeds, vec![radius, geometry])
        }
        SensorType::AbsolutePose => {
            let mut z = rng.normal_vector(3, 5.0);
            z.extend(rng.unit_quaternion());
            (z, vec![])
        }
        SensorType::AbsoluteOrientation => (rng.unit_quaternion().to_vec(), vec![]),
        SensorType::AbsoluteVelocity => (rng.normal_vector(3, 1.0), vec![]),
        SensorType::LinearVelocity | SensorType::AngularVelocity | SensorType::LinearAcceleration => {
            let gain = euclidean((0..3).map(|_| rng.range(0.8, 1.2)).collect());
            let bias = euclidean(rng.normal_vector(3, 0.1));
            let mut parameters = vec![gain, bias];
            if sensor_type == SensorType::LinearAcceleration {
                parameters.push(euclidean(vec![rng.range(9.7, 9.9)]));
            }
            (rng.normal_vector(3, 2.0), parameters)
        }
        SensorType::VectorField => {
            // a distortion matrix near the identity, a bias and an Earth-like field (µT)
            let distortion: Vec<f64> =
                (0..9).map(|k| if k % 4 == 0 { 1.0 } else { 0.0 } + rng.normal() * 0.1).collect();
            let field = euclidean(vec![rng.range(15.0, 25.0), rng.normal() * 3.0, rng.range(-45.0, -35.0)]);
            (rng.normal_vector(3, 40.0), vec![euclidean(distortion), euclidean(rng.normal_vector(3, 5.0)), field])
        }
        SensorType::FixedFeaturePose => {
            let feature = euclidean(rng.normal_vector(3, 5.0));
            let orientation = Variable::new(Domain::SO3, rng.unit_quaternion().to_vec(), false);
            let mut z = rng.normal_vector(3, 3.0);
            z.extend(rng.unit_quaternion());
            (z, vec![feature, orientation])
        }
        SensorType::FixedFeatureRangeBearing => {
            // both accepted lengths: planar on even draws, with elevation on odd ones
            let feature = euclidean(rng.normal_vector(3, 5.0));
            let mut z = vec![rng.range(0.5, 8.0), rng.range(-PI, PI)];
            if rng.uniform() < 0.5 {
                z.push(rng.range(-1.4, 1.4));
            }
            (z, vec![feature])
        }
    }
}

/// A misalignment q_OS that makes the sensor frame tilt at most `max_tilt` from level at pose
/// `x` (any heading): q_OS = q⁻¹ ⊗ yaw ⊗ tilt.
fn level_within(x: &[f64], max_tilt: f64, rng: &mut SampleRng) -> Vec<f64> {
    use roamfree_core::manifold::so3;
    let yaw = so3::exp(&[0.0, 0.0, rng.range(-PI, PI)]);
    let axis = rng.range(-PI, PI);
    let angle = rng.range(0.0, max_tilt);
    let tilt = so3::exp(&[angle * axis.cos(), angle * axis.sin(), 0.0]);
    so3::to_slice(&(so3::from_slice(&x[3..7]).conjugate() * yaw * tilt))
}

struct Case {
    factor: AutoDiffFactor<SensorEdge>,
    variables: Vec<Variable>,
}

/// A factor of `sensor_type` over random poses, placement and parameters; variable `i` is
/// fixed when `fixed(i)`.
fn random_case(sensor_type: SensorType, seed: u64, motion: Motion, fixed: impl Fn(usize) -> bool) -> Case {
    case_with_reading(sensor_type, seed, motion, None, fixed)
}

/// As [`random_case`], with the reading `reading` instead of a random one if given.
fn case_with_reading(
    sensor_type: SensorType,
    seed: u64,
    motion: Motion,
    reading: Option<Vec<f64>>,
    fixed: impl Fn(usize) -> bool,
) -> Case {
    let mut rng = SampleRng::new(seed);
    let (pose_times, poses) = random_poses(&mut rng, sensor_type.pose_count(), motion);
    let (random_z, parameters) = random_reading(sensor_type, &mut rng);
    let z = reading.unwrap_or(random_z);
    assert!(sensor_type.measurement_dims().contains(&z.len()), "{}: reading size", sensor_type.name());
    let specs = sensor_type.parameters();
    assert_eq!(parameters.len(), specs.len(), "{}: parameter list", sensor_type.name());
    for (p, spec) in parameters.iter().zip(specs) {
        assert_eq!(p.domain, spec.domain, "{}: domain of parameter {}", sensor_type.name(), spec.suffix);
    }
    let lever_arm = rng.normal_vector(3, 0.5);
    let mut misalignment = rng.unit_quaternion().to_vec();
    if sensor_type == SensorType::FixedFeatureRangeBearing && z.len() == 2 {
        // a planar scanner's plane must not be near vertical (its model divides by the normal's
        // world z): mount it so that it is within 0.5 rad of level at the last pose
        misalignment = level_within(&poses[poses.len() - 1], 0.5, &mut rng);
    }

    let mut variables: Vec<Variable> = poses.into_iter().map(|x| Variable::new(Domain::SE3, x, false)).collect();
    variables.push(Variable::new(DISPLACEMENT_DOMAIN, lever_arm, false));
    variables.push(Variable::new(MISALIGNMENT_DOMAIN, misalignment, false));
    variables.extend(parameters);
    for (i, v) in variables.iter_mut().enumerate() {
        v.fixed = fixed(i);
    }
    let n = sensor_type.error_dim_for(z.len());
    let covariance = rng.spd_matrix(n, 0.1);
    let whitener = Whitener::from_covariance(&covariance, n).expect("a random SPD covariance");
    let edge = SensorEdge { sensor_type, z, pose_times };
    let factor = AutoDiffFactor::new(edge, (0..variables.len()).collect(), whitener);
    Case { factor, variables }
}

fn check(case: &Case) {
    let refs: Vec<&Variable> = case.variables.iter().collect();
    check_factor_jacobians(&case.factor, &refs, TOLERANCE).unwrap();
}

#[test]
fn every_sensor_type_has_correct_jacobians_on_random_motion() {
    for sensor_type in SensorType::ALL {
        for seed in 0..12 {
            check(&random_case(sensor_type, seed, Motion::Random, |_| false));
        }
    }
}

#[test]
fn every_sensor_type_has_correct_jacobians_without_rotation_between_poses() {
    for sensor_type in SensorType::ALL {
        for seed in 100..104 {
            check(&random_case(sensor_type, seed, Motion::Straight, |_| false));
        }
    }
}

#[test]
fn fixed_variables_get_no_jacobian_block_and_free_ones_stay_correct() {
    for sensor_type in SensorType::ALL {
        let count = sensor_type.pose_count() + 2 + sensor_type.parameters().len();
        for fixed_one in 0..count {
            check(&random_case(sensor_type, 200 + fixed_one as u64, Motion::Random, |i| i == fixed_one));
            check(&random_case(sensor_type, 300 + fixed_one as u64, Motion::Random, |i| i != fixed_one));
        }
        // all fixed: no block at all, residual still there
        let case = random_case(sensor_type, 400, Motion::Random, |_| true);
        check(&case);
        let refs: Vec<&Variable> = case.variables.iter().collect();
        assert!(case.factor.linearize(&refs).jacobians.iter().all(|j| j.is_none()));
    }
}

#[test]
fn whitened_residual_is_the_inverse_cholesky_factor_times_the_error() {
    for sensor_type in SensorType::ALL {
        let case = random_case(sensor_type, 7, Motion::Random, |_| false);
        let refs: Vec<&Variable> = case.variables.iter().collect();
        let n = case.factor.residual.dim();
        let covariance = SampleRng::new(70).spd_matrix(n, 0.1);
        let factor = AutoDiffFactor::new(
            case.factor.residual.clone(),
            (0..refs.len()).collect(),
            Whitener::from_covariance(&covariance, n).unwrap(),
        );
        let error = factor.error(&refs);
        let r = factor.residual(&refs);
        // ‖r‖² must be the squared Mahalanobis distance eᵀ Σ⁻¹ e
        let information = covariance.clone().try_inverse().unwrap();
        let mahalanobis = (error.transpose() * &information * &error)[(0, 0)];
        assert!(
            (r.norm_squared() - mahalanobis).abs() <= 1e-9 * mahalanobis.max(1.0),
            "{}: ‖r‖² = {} but eᵀΣ⁻¹e = {mahalanobis}",
            sensor_type.name(),
            r.norm_squared()
        );
        // and the Jacobians are whitened alike: JᵀJ = J_eᵀ Σ⁻¹ J_e with J_e from the unit whitener
        let raw = AutoDiffFactor::new(case.factor.residual.clone(), (0..refs.len()).collect(), Whitener::identity(n));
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
    for (k, z) in readings.iter().enumerate() {
        for seed in 0..3 {
            let case = case_with_reading(
                SensorType::AckermannKinematic,
                600 + 10 * k as u64 + seed,
                Motion::Random,
                Some(z.to_vec()),
                |_| false,
            );
            check(&case);
        }
    }
}

#[test]
fn omnidirectional_jacobians_are_correct_for_both_wheel_layouts() {
    for wheels in [3usize, 4] {
        for seed in 0..6 {
            let z: Vec<f64> = (0..wheels).map(|i| 2.0 - i as f64 * 1.3).collect();
            check(&case_with_reading(
                SensorType::OmnidirectionalKinematic,
                700 + seed,
                Motion::Random,
                Some(z),
                |_| false,
            ));
        }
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
