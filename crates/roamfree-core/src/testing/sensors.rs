//! The generic suite every sensor model goes through (architecture invariant 3), and helpers to
//! evaluate a model's error outside a graph.
//!
//! [`check_sensor_model`] runs, for one model:
//!
//! * **spec consistency**: unique parameter suffixes; nominal and typical values valid in their
//!   domains; reading sizes non-empty; a quaternion fits in every reading size; a kinematic spec
//!   has the velocity order;
//! * **the error**: finite at typical values, of length `spec.error_dim(z.len())` for every
//!   reading size, and every parameter name the model reads is in its spec;
//! * **kinematics**: the model gives a sensor twist exactly when its spec says it is kinematic;
//! * **Jacobians** against central finite differences through ⊞
//!   ([`check_factor_jacobians`](super::check_factor_jacobians)), at random but realistic states
//!   (poses 0.02–0.1 s apart with nonzero motion, a non-identity misalignment, a nonzero lever
//!   arm, parameters near their typical values), with every variable free and with the
//!   placement fixed (a fixed variable gets no Jacobian block), and in the exact-timing layout
//!   (the reading interpolated between two poses, with an estimated latency).
//!
//! A model defined in a test file runs through the same function (`tests/custom_sensor.rs`).

use nalgebra::{DMatrix, DVector};

use super::{check_factor_jacobians, random_point, CheckError, CheckResult, SampleRng};
use crate::manifold::Domain;
use crate::sensors::{EdgeLayout, Order, PoseInputs, SensorKind, Slot, DISPLACEMENT_DOMAIN, MISALIGNMENT_DOMAIN};
use crate::solve::{Factor, Variable, Whitener};

/// The factor of one reading over the given poses (at `times`) and constant slot values
/// (`[displacement, misalignment, parameters…]`), with unit covariance, and its variables.
pub fn factor_for(
    kind: &dyn SensorKind,
    z: &[f64],
    times: &[f64],
    poses: &[Vec<f64>],
    values: &[Vec<f64>],
) -> (Box<dyn Factor>, Vec<Variable>) {
    let spec = kind.spec();
    let mut domains = vec![DISPLACEMENT_DOMAIN, MISALIGNMENT_DOMAIN];
    domains.extend(spec.parameters.iter().map(|p| p.domain));
    assert_eq!(values.len(), domains.len(), "{}: one value per slot", spec.name);
    let slots = domains.iter().map(|&domain| Slot { domain, weights: vec![1.0] }).collect();
    let layout = EdgeLayout { poses: PoseInputs::Nodes(times.to_vec()), slots };
    let mut variables: Vec<Variable> = poses.iter().map(|p| Variable::new(Domain::SE3, p.clone(), false)).collect();
    variables.extend(domains.iter().zip(values).map(|(&d, v)| Variable::new(d, v.clone(), false)));
    let ids = (0..variables.len()).collect();
    let n = spec.error_dim(z.len());
    (kind.factor(z.to_vec(), layout, ids, Whitener::identity(n)), variables)
}

/// The error `e = ẑ − z` of one reading (see [`factor_for`]).
pub fn error(kind: &dyn SensorKind, z: &[f64], times: &[f64], poses: &[Vec<f64>], values: &[Vec<f64>]) -> DVector<f64> {
    let (factor, variables) = factor_for(kind, z, times, poses, values);
    let refs: Vec<&Variable> = variables.iter().collect();
    factor.residual(&refs)
}

/// `n` poses 0.02–0.1 s apart, moving with a random body twist from a random pose.
pub fn random_poses(rng: &mut SampleRng, n: usize) -> (Vec<f64>, Vec<Vec<f64>>) {
    let mut t = rng.range(0.0, 100.0);
    let mut times = vec![t];
    let mut poses = vec![random_point(Domain::SE3, rng)];
    for _ in 1..n {
        let dt = rng.range(0.02, 0.1);
        t += dt;
        let last = poses.last().expect("one pose at least").clone();
        let q = crate::manifold::so3::from_slice(&last[3..7]);
        let body_velocity = nalgebra::Vector3::new(rng.range(0.3, 2.0), rng.normal() * 0.2, rng.normal() * 0.1);
        let world_step = crate::manifold::so3::rotate(&q, &(body_velocity * dt));
        let turn: Vec<f64> = rng.normal_vector(3, 1.0).iter().map(|w| w * dt).collect();
        let increment = [world_step.x, world_step.y, world_step.z, turn[0], turn[1], turn[2]];
        poses.push(Domain::SE3.plus(&last, &increment));
        times.push(t);
    }
    (times, poses)
}

/// A random reading of length `len`: Gaussian values, with a random unit quaternion where the
/// spec has one.
pub fn random_reading(kind: &dyn SensorKind, len: usize, rng: &mut SampleRng) -> Vec<f64> {
    let mut z = rng.normal_vector(len, 1.0);
    if let Some(at) = kind.spec().quaternion_at {
        z[at..at + 4].copy_from_slice(&rng.unit_quaternion());
    }
    z
}

/// A misalignment q_OS that makes the sensor frame tilt at most `max_tilt` from level at pose
/// `x`, its heading within 45° of the robot's: q_OS = q⁻¹ ⊗ yaw ⊗ tilt. Realistic (a planar
/// scanner's plane is never near vertical, where its model divides by the plane normal's height;
/// a wheel odometer does not look sideways at the motion, where its model divides by the forward
/// speed) while the robot's own orientation stays arbitrary.
pub fn level_mount(x: &[f64], max_tilt: f64, rng: &mut SampleRng) -> Vec<f64> {
    use crate::manifold::so3;
    let heading = crate::manifold::se3::orientation(x);
    let robot_yaw = (2.0 * (heading.w * heading.k + heading.i * heading.j))
        .atan2(1.0 - 2.0 * (heading.j * heading.j + heading.k * heading.k));
    let quarter = std::f64::consts::FRAC_PI_4;
    let yaw = so3::exp(&[0.0, 0.0, robot_yaw + rng.range(-quarter, quarter)]);
    let axis = rng.range(-std::f64::consts::PI, std::f64::consts::PI);
    let angle = rng.range(0.0, max_tilt);
    let tilt = so3::exp(&[angle * axis.cos(), angle * axis.sin(), 0.0]);
    so3::to_slice(&(so3::from_slice(&x[3..7]).conjugate() * yaw * tilt))
}

/// Slot values near realistic ones for a reading at pose `reference`: a lever arm, a mount
/// within 0.5 rad of level ([`level_mount`]), each parameter near its typical value (relative
/// perturbation of 10 %, quaternions turned by ~0.1 rad).
pub fn random_values(kind: &dyn SensorKind, reference: &[f64], rng: &mut SampleRng) -> Vec<Vec<f64>> {
    let mut values = vec![rng.normal_vector(3, 0.4), level_mount(reference, 0.5, rng)];
    for p in kind.spec().parameters.iter() {
        let typical = p.typical.to_vec();
        values.push(match p.domain {
            Domain::Euclidean(_) => typical.iter().map(|v| v + 0.1 * (v.abs() + 0.1) * rng.normal()).collect(),
            d => d.plus(&typical, &rng.normal_vector(d.tangent_dim(), 0.1)),
        });
    }
    values
}

fn fail<T>(message: String) -> Result<T, CheckError> {
    Err(CheckError(message))
}

/// The spec's own consistency.
fn check_spec(kind: &dyn SensorKind) -> CheckResult {
    let spec = kind.spec();
    let name = &spec.name;
    if spec.reading_dims.is_empty() {
        return fail(format!("{name}: no reading size"));
    }
    for (i, p) in spec.parameters.iter().enumerate() {
        if spec.parameters[..i].iter().any(|q| q.suffix == p.suffix) {
            return fail(format!("{name}: parameter '{}' listed twice", p.suffix));
        }
        for value in p.nominal.iter().map(|v| v.as_ref()).chain([p.typical.as_ref()]) {
            if let Err(e) = p.domain.validate(value) {
                return fail(format!("{name}: parameter '{}': nominal/typical value {value:?}: {e}", p.suffix));
            }
        }
    }
    if let Some(at) = spec.quaternion_at {
        if spec.reading_dims.iter().any(|&n| n < at + 4) {
            return fail(format!("{name}: a reading size cannot hold the quaternion at {at}"));
        }
    }
    if spec.kinematic && spec.order != Order::Velocity {
        return fail(format!("{name}: a kinematic sensor predicts from the velocity order, not {:?}", spec.order));
    }
    Ok(())
}

/// Every check of the module documentation, over `cases` random cases.
pub fn check_sensor_model(kind: &dyn SensorKind, seed: u64, cases: usize) -> CheckResult {
    check_spec(kind)?;
    let spec = kind.spec();
    let name = spec.name.to_string();
    let mut rng = SampleRng::new(seed);
    let typical: Vec<Vec<f64>> = [DISPLACEMENT_DOMAIN.identity(), MISALIGNMENT_DOMAIN.identity()]
        .into_iter()
        .chain(spec.parameters.iter().map(|p| p.typical.to_vec()))
        .collect();
    let twist_parameters: Vec<&[f64]> = typical[2..].iter().map(|v| v.as_slice()).collect();
    let z = random_reading(kind, spec.reading_dims[0], &mut rng);
    let twist = kind.sensor_twist(&twist_parameters, &z);
    if twist.is_some() != spec.kinematic {
        return fail(format!(
            "{name}: the spec says kinematic = {} but the model's twist is {twist:?}",
            spec.kinematic
        ));
    }
    let pose_count = spec.order.pose_count();
    for case in 0..cases {
        for &len in spec.reading_dims.iter() {
            let (times, poses) = random_poses(&mut rng, pose_count);
            let z = random_reading(kind, len, &mut rng);
            let reference = &poses[if pose_count == 3 { 1 } else { pose_count - 1 }];
            let values = if case == 0 {
                let mut v = typical.clone();
                v[1] = level_mount(reference, 0.0, &mut rng);
                v
            } else {
                random_values(kind, reference, &mut rng)
            };
            let (factor, mut variables) = factor_for(kind, &z, &times, &poses, &values);
            let refs: Vec<&Variable> = variables.iter().collect();
            let e = factor.residual(&refs);
            if e.len() != spec.error_dim(len) {
                return fail(format!(
                    "{name}: error of length {} for a reading of {len}, spec says {}",
                    e.len(),
                    spec.error_dim(len)
                ));
            }
            if e.iter().any(|v| !v.is_finite()) {
                return fail(format!("{name}: non-finite error {e} at case {case}"));
            }
            check_factor_jacobians(factor.as_ref(), &refs, 1e-6).map_err(|e| CheckError(format!("{name}: {}", e.0)))?;
            // the placement fixed: no Jacobian blocks for it
            for v in &mut variables[pose_count..pose_count + 2] {
                v.fixed = true;
            }
            let refs: Vec<&Variable> = variables.iter().collect();
            check_factor_jacobians(factor.as_ref(), &refs, 1e-6)
                .map_err(|e| CheckError(format!("{name} (placement fixed): {}", e.0)))?;
        }
    }
    if spec.order == Order::Pose {
        check_exact_timing(kind, &mut rng)?;
    }
    check_initial_values(kind, &mut rng, cases)
}

/// The reading the model predicts at these values: `ẑ = e + z` from the error at a reference
/// reading `z` (zeros, with the identity where the reading has a quaternion, whose error part
/// is then `log(ẑ_q)`, so `ẑ_q = exp(e)`).
pub fn consistent_reading(
    kind: &dyn SensorKind,
    len: usize,
    times: &[f64],
    poses: &[Vec<f64>],
    values: &[Vec<f64>],
) -> Vec<f64> {
    let spec = kind.spec();
    let mut z = vec![0.0; len];
    let at = spec.quaternion_at;
    if let Some(at) = at {
        z[at] = 1.0;
    }
    let e = error(kind, &z, times, poses, values);
    let mut predicted = Vec::with_capacity(len);
    let mut k = 0;
    while predicted.len() < len {
        if Some(predicted.len()) == at {
            predicted.extend(Domain::SO3.plus(&[1.0, 0.0, 0.0, 0.0], &e.as_slice()[k..k + 3]));
            k += 3;
        } else {
            predicted.push(e[k] + z[predicted.len()]);
            k += 1;
        }
    }
    predicted
}

/// Parameters initialized from a first reading make that reading exact: the error vanishes
/// at the initial value (an independent check of the inversion against the model itself).
fn check_initial_values(kind: &dyn SensorKind, rng: &mut SampleRng, cases: usize) -> CheckResult {
    let spec = kind.spec();
    if !spec.parameters.iter().any(|p| p.from_first_reading) {
        return Ok(());
    }
    let pose_count = spec.order.pose_count();
    for _ in 0..cases {
        for &len in spec.reading_dims.iter() {
            let (times, poses) = random_poses(rng, pose_count);
            let reference = pose_count - 1;
            let mut values = random_values(kind, &poses[reference], rng);
            let z = consistent_reading(kind, len, &times, &poses, &values);
            let state = crate::sensors::predict_sensor_state(
                &[poses[reference].as_slice()],
                &[times[reference]],
                &values[0],
                &values[1],
            );
            for (k, p) in spec.parameters.iter().enumerate().filter(|(_, p)| p.from_first_reading) {
                match kind.initial_value(&p.suffix, &state, &z) {
                    Some(v) => values[2 + k] = v,
                    None => return fail(format!("{}: no initial value for '{}'", spec.name, p.suffix)),
                }
            }
            let e = error(kind, &z, &times, &poses, &values);
            let worst = e.iter().take(spec.covariance_dim(len)).fold(0.0f64, |m, v| m.max(v.abs()));
            if worst > 1e-9 {
                return fail(format!("{}: the reading is not exact at its initial values: e = {e}", spec.name));
            }
        }
    }
    Ok(())
}

/// The exact-timing layout: the reading at its own time between two poses, less a latency.
fn check_exact_timing(kind: &dyn SensorKind, rng: &mut SampleRng) -> CheckResult {
    let spec = kind.spec();
    let (times, poses) = random_poses(rng, 2);
    let z = random_reading(kind, spec.reading_dims[0], rng);
    let mut values = random_values(kind, &poses[1], rng);
    values.push(vec![0.004]);
    let mut domains = vec![DISPLACEMENT_DOMAIN, MISALIGNMENT_DOMAIN];
    domains.extend(spec.parameters.iter().map(|p| p.domain));
    domains.push(Domain::Euclidean(1));
    let slots = domains.iter().map(|&domain| Slot { domain, weights: vec![1.0] }).collect();
    let t = times[0] + 0.37 * (times[1] - times[0]);
    let layout =
        EdgeLayout { poses: PoseInputs::Interpolated { t, t_a: times[0], t_b: times[1], with_delay: true }, slots };
    let mut variables: Vec<Variable> = poses.iter().map(|p| Variable::new(Domain::SE3, p.clone(), false)).collect();
    variables.extend(domains.iter().zip(&values).map(|(&d, v)| Variable::new(d, v.clone(), false)));
    let n = spec.error_dim(z.len());
    let factor = kind.factor(z, layout, (0..variables.len()).collect(), Whitener::identity(n));
    let refs: Vec<&Variable> = variables.iter().collect();
    check_factor_jacobians(factor.as_ref(), &refs, 1e-6)
        .map_err(|e| CheckError(format!("{} (exact timing): {}", spec.name, e.0)))
}

/// A symmetric positive-definite reading covariance of the spec's size, for tests.
pub fn reading_covariance(kind: &dyn SensorKind, len: usize, scale: f64) -> DMatrix<f64> {
    DMatrix::identity(kind.spec().covariance_dim(len), kind.spec().covariance_dim(len)) * scale
}
