//! Every state-variable domain passes the same manifold, group and validation checks
//! (ARCHITECTURE.md invariant 3), written once in `roamfree_core::testing` and applied here to
//! each domain by one macro; proptest then hunts for counter-examples on SO(3) and SE(3) with
//! random quaternions and increments. The SO(3) maps are also checked against closed forms
//! written independently here (quaternions of rotations about coordinate axes, rotation
//! matrices built by hand, nalgebra's own `UnitQuaternion`), so that a convention error shared
//! by ⊞ and ⊟ — which the round-trip axioms cannot see — is caught too.

use std::f64::consts::PI;

use nalgebra::{Matrix3, Matrix4, Quaternion, UnitQuaternion, Vector3, Vector4};
use proptest::prelude::*;
use roamfree_core::manifold::{se2, se3, so3, Domain};
use roamfree_core::testing::{
    check_domain, check_group_axioms, check_manifold_axioms, check_validate, point_distance, random_point, SampleRng,
};

/// One test module per domain, all running the same checks.
macro_rules! domain_suite {
    ($($module:ident => $domain:expr),* $(,)?) => {$(
        mod $module {
            use super::*;

            #[test]
            fn passes_all_generic_checks_on_random_samples() {
                for seed in 0..4 {
                    check_domain($domain, seed, 12).unwrap();
                }
            }

            #[test]
            fn identity_is_neutral_for_plus_and_validates() {
                let e = $domain.identity();
                assert_eq!(e.len(), $domain.ambient_dim());
                assert_eq!($domain.minus(&e, &e), vec![0.0; $domain.tangent_dim()]);
                check_validate($domain, &e).unwrap();
            }

            #[test]
            fn renormalize_restores_unit_norm_after_drift() {
                let mut rng = SampleRng::new(7);
                let mut x = random_point($domain, &mut rng);
                let reference = x.clone();
                let quaternion_start = match $domain {
                    Domain::Euclidean(n) => n, // no quaternion: renormalize must not touch it
                    Domain::SO3 => 0,
                    Domain::SE3 => 3,
                    Domain::SE2 => 3, // no quaternion either
                };
                for v in &mut x[quaternion_start..] {
                    *v *= 1.0 + 1e-7;
                }
                $domain.renormalize(&mut x);
                assert!(point_distance($domain, &x, &reference) < 1e-14, "{x:?} vs {reference:?}");
            }
        }
    )*};
}

domain_suite! {
    euclidean_1 => Domain::Euclidean(1),
    euclidean_3 => Domain::Euclidean(3),
    euclidean_9 => Domain::Euclidean(9),
    so3_rotation => Domain::SO3,
    se3_pose => Domain::SE3,
    se2_pose => Domain::SE2,
}

#[test]
fn tangent_and_ambient_dimensions_are_the_documented_ones() {
    assert_eq!((Domain::Euclidean(5).ambient_dim(), Domain::Euclidean(5).tangent_dim()), (5, 5));
    assert_eq!((Domain::SO3.ambient_dim(), Domain::SO3.tangent_dim()), (4, 3));
    assert_eq!((Domain::SE3.ambient_dim(), Domain::SE3.tangent_dim()), (7, 6));
    assert_eq!(Domain::SO3.identity(), vec![1.0, 0.0, 0.0, 0.0]);
    assert_eq!(Domain::SE3.identity(), vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
    assert_eq!((Domain::SE2.ambient_dim(), Domain::SE2.tangent_dim()), (3, 3));
    assert_eq!(Domain::SE2.identity(), vec![0.0, 0.0, 0.0]);
}

// --- property tests ---------------------------------------------------------------------

fn unit_quaternion() -> impl Strategy<Value = Vec<f64>> {
    prop::array::uniform4(-1.0f64..1.0)
        .prop_filter("norm away from zero", |q| q.iter().map(|v| v * v).sum::<f64>() > 1e-2)
        .prop_map(|q| {
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            q.iter().map(|v| v / n).collect()
        })
}

/// Rotation vectors with angles up to just below π (the round trip is unique there).
fn rotation_vector() -> impl Strategy<Value = Vec<f64>> {
    (prop::array::uniform3(-1.0f64..1.0), 0.0f64..(PI - 1e-4))
        .prop_filter("axis away from zero", |(a, _)| a.iter().map(|v| v * v).sum::<f64>() > 1e-2)
        .prop_map(|(a, angle)| {
            let n = a.iter().map(|v| v * v).sum::<f64>().sqrt();
            a.iter().map(|v| v / n * angle).collect()
        })
}

fn pose() -> impl Strategy<Value = Vec<f64>> {
    (prop::array::uniform3(-10.0f64..10.0), unit_quaternion()).prop_map(|(p, q)| {
        let mut x = p.to_vec();
        x.extend(q);
        x
    })
}

fn pose_increment() -> impl Strategy<Value = Vec<f64>> {
    (prop::array::uniform3(-5.0f64..5.0), rotation_vector()).prop_map(|(p, r)| {
        let mut d = p.to_vec();
        d.extend(r);
        d
    })
}

fn planar_pose() -> impl Strategy<Value = Vec<f64>> {
    (-10.0f64..10.0, -10.0f64..10.0, -PI..PI).prop_map(|(x, y, t)| vec![x, y, t])
}

/// Headings of any size (several turns), translations of a few metres.
fn planar_increment() -> impl Strategy<Value = Vec<f64>> {
    (-5.0f64..5.0, -5.0f64..5.0, -(PI - 1e-4)..(PI - 1e-4)).prop_map(|(x, y, t)| vec![x, y, t])
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn se2_axioms_hold_for_random_poses(x in planar_pose(), y in planar_pose(), d in planar_increment()) {
        check_manifold_axioms(Domain::SE2, &[x.clone(), y.clone()], &[d], 1e-9).unwrap();
        check_group_axioms(Domain::SE2, &[x, y], &[vec![0.3, -2.0]], 1e-9).unwrap();
    }

    /// The heading stays in (−π, π] and equals the input modulo 2π, for angles of many turns.
    #[test]
    fn se2_wrap_angle_lands_in_the_half_open_interval(theta in -100.0f64..100.0) {
        let w = se2::wrap_angle(theta);
        prop_assert!(w > -PI && w <= PI, "wrap({}) = {}", theta, w);
        let turns = (theta - w) / (2.0 * PI);
        prop_assert!((turns - turns.round()).abs() < 1e-12, "wrap({}) = {} is not θ − 2πk", theta, w);
    }

    #[test]
    fn so3_axioms_hold_for_random_rotations(x in unit_quaternion(), y in unit_quaternion(), d in rotation_vector()) {
        check_manifold_axioms(Domain::SO3, &[x.clone(), y.clone()], &[d], 1e-9).unwrap();
        check_group_axioms(Domain::SO3, &[x, y], &[vec![0.3, -2.0, 1.1]], 1e-9).unwrap();
    }

    #[test]
    fn se3_axioms_hold_for_random_poses(x in pose(), y in pose(), d in pose_increment()) {
        check_manifold_axioms(Domain::SE3, &[x.clone(), y.clone()], &[d], 1e-9).unwrap();
        check_group_axioms(Domain::SE3, &[x, y], &[vec![0.3, -2.0, 1.1]], 1e-9).unwrap();
    }

    /// ⊞ agrees with nalgebra's independent exponential map: q ⊞ δ = q ⊗ exp(δ).
    #[test]
    fn so3_plus_matches_nalgebra_exponential(x in unit_quaternion(), d in rotation_vector()) {
        let q = UnitQuaternion::from_quaternion(Quaternion::new(x[0], x[1], x[2], x[3]));
        let expected = q * UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2]));
        let got = Domain::SO3.plus(&x, &d);
        let want = [expected.w, expected.i, expected.j, expected.k];
        prop_assert!(point_distance(Domain::SO3, &got, &want) < 1e-12, "{:?} vs {:?}", got, want);
    }

    /// SE(3) ⊞ moves the position in the world frame and the rotation in the body frame.
    #[test]
    fn se3_plus_is_world_translation_and_body_rotation(x in pose(), d in pose_increment()) {
        let got = Domain::SE3.plus(&x, &d);
        for i in 0..3 {
            prop_assert!((got[i] - (x[i] + d[i])).abs() < 1e-12);
        }
        let q = UnitQuaternion::from_quaternion(Quaternion::new(x[3], x[4], x[5], x[6]));
        let rotated = q * UnitQuaternion::from_scaled_axis(Vector3::new(d[3], d[4], d[5]));
        let want = [rotated.w, rotated.i, rotated.j, rotated.k];
        prop_assert!(point_distance(Domain::SO3, &got[3..], &want) < 1e-12);
    }
}

// --- closed forms -----------------------------------------------------------------------

/// Rotation matrix of a unit quaternion (w, x, y, z), the textbook formula, written out here.
fn matrix_of(q: &[f64]) -> Matrix3<f64> {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    Matrix3::new(
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
}

fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

fn rot_y(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

#[test]
fn exp_of_a_rotation_about_each_axis_is_the_half_angle_quaternion() {
    for theta in [0.0, 1e-12, 1e-7, 0.9e-5, 1.1e-5, 0.3, 1.0, -2.0, PI - 1e-6, PI] {
        let (s, c) = (theta / 2.0f64).sin_cos();
        for axis in 0..3 {
            let mut delta = [0.0; 3];
            delta[axis] = theta;
            let q = so3::exp(&delta);
            let mut want = [c, 0.0, 0.0, 0.0];
            want[axis + 1] = s;
            let got = [q.w, q.i, q.j, q.k];
            for k in 0..4 {
                assert!((got[k] - want[k]).abs() < 1e-15, "exp({delta:?}) = {got:?}, want {want:?}");
            }
        }
    }
}

#[test]
fn log_of_the_half_angle_quaternion_is_the_rotation_vector() {
    for theta in [1e-12, 1e-7, 0.9e-5, 1.1e-5, 0.3, 1.0, 2.5, PI - 1e-6] {
        let (s, c) = (theta / 2.0f64).sin_cos();
        let q = Quaternion::new(c, 0.0, 0.0, s);
        let v = so3::log(&q);
        assert!(v.x == 0.0 && v.y == 0.0, "log({q:?}) = {v:?}");
        assert!((v.z - theta).abs() <= 4.0 * f64::EPSILON * theta, "log gives {} for θ = {theta}", v.z);
        // −q is the same rotation: log picks the representative with |θ| ≤ π
        let w = so3::log(&-q);
        assert!((w.z - theta).abs() < 1e-14, "log(−q) gives {} for θ = {theta}", w.z);
    }
    // beyond π the shorter rotation the other way round is returned
    let theta = 1.5 * PI;
    let q = Quaternion::new((theta / 2.0).cos(), 0.0, 0.0, (theta / 2.0).sin());
    assert!((so3::log(&q).z - (theta - 2.0 * PI)).abs() < 1e-14);
    // the identity, either sign
    assert_eq!(so3::log(&Quaternion::new(1.0, 0.0, 0.0, 0.0)), Vector3::zeros());
    assert_eq!(so3::log(&Quaternion::new(-1.0, 0.0, 0.0, 0.0)), Vector3::zeros());
    // exactly π about x: angle π whatever the sign chosen
    let half_turn = so3::log(&Quaternion::new(0.0, 1.0, 0.0, 0.0));
    assert!((half_turn.norm() - PI).abs() < 1e-15 && half_turn.y == 0.0 && half_turn.z == 0.0);
}

#[test]
fn rotate_is_the_rotation_matrix_of_the_quaternion() {
    let mut rng = SampleRng::new(11);
    for _ in 0..20 {
        let q = rng.unit_quaternion();
        let v = Vector3::new(rng.normal(), rng.normal(), rng.normal());
        let by_matrix = matrix_of(&q) * v;
        let qq = so3::from_slice(&q);
        assert!((so3::rotate(&qq, &v) - by_matrix).norm() < 1e-14);
        assert!((so3::rotate_inverse(&qq, &v) - matrix_of(&q).transpose() * v).norm() < 1e-14);
        assert!((Vector3::from_column_slice(&Domain::SO3.act(&q, v.as_slice())) - by_matrix).norm() < 1e-14);
    }
    // Rz(90°) takes x to y
    let quarter = [(PI / 4.0).cos(), 0.0, 0.0, (PI / 4.0).sin()];
    let y = so3::rotate(&so3::from_slice(&quarter), &Vector3::x());
    assert!((y - Vector3::y()).norm() < 1e-15, "{y}");
}

#[test]
fn roll_pitch_yaw_is_rz_ry_rx() {
    let mut rng = SampleRng::new(3);
    let mut cases = vec![(0.0, 0.0, 0.0), (0.4, 0.0, 0.0), (0.0, -0.7, 0.0), (0.0, 0.0, 2.9), (PI, 0.0, 0.0)];
    cases.extend((0..20).map(|_| (rng.range(-PI, PI), rng.range(-1.5, 1.5), rng.range(-PI, PI))));
    for (roll, pitch, yaw) in cases {
        let q = so3::from_roll_pitch_yaw(roll, pitch, yaw);
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!((norm - 1.0).abs() < 1e-15);
        let want = rot_z(yaw) * rot_y(pitch) * rot_x(roll);
        let got = matrix_of(&q);
        assert!((got - want).amax() < 1e-14, "rpy ({roll}, {pitch}, {yaw}):\n{got}\nvs\n{want}");
    }
}

#[test]
fn plus_perturbs_rotations_on_the_right_in_the_body_frame() {
    // yaw 90°, then a body-frame roll: the result is Rz(90°) Rx(0.3), not Rx(0.3) Rz(90°)
    let yaw = so3::from_roll_pitch_yaw(0.0, 0.0, PI / 2.0).to_vec();
    let got = Domain::SO3.plus(&yaw, &[0.3, 0.0, 0.0]);
    let want = rot_z(PI / 2.0) * rot_x(0.3);
    assert!((matrix_of(&got) - want).amax() < 1e-15);
    assert!((matrix_of(&got) - rot_x(0.3) * rot_z(PI / 2.0)).amax() > 0.1);
    // and minus is its inverse: the body-frame rotation vector from `yaw` to `got`
    let d = Domain::SO3.minus(&got, &yaw);
    assert!((d[0] - 0.3).abs() < 1e-15 && d[1].abs() < 1e-15 && d[2].abs() < 1e-15, "{d:?}");
}

/// Homogeneous 4×4 matrix of a pose [x y z qw qx qy qz].
fn homogeneous(x: &[f64]) -> Matrix4<f64> {
    let mut t = Matrix4::identity();
    t.fixed_view_mut::<3, 3>(0, 0).copy_from(&matrix_of(&x[3..7]));
    t.fixed_view_mut::<3, 1>(0, 3).copy_from(&Vector3::new(x[0], x[1], x[2]));
    t
}

#[test]
fn se3_group_operations_are_products_of_homogeneous_matrices() {
    let mut rng = SampleRng::new(5);
    for _ in 0..20 {
        let a = random_point(Domain::SE3, &mut rng);
        let b = random_point(Domain::SE3, &mut rng);
        let v = Vector3::new(rng.normal(), rng.normal(), rng.normal());
        let ab = Domain::SE3.compose(&a, &b);
        assert!((homogeneous(&ab) - homogeneous(&a) * homogeneous(&b)).amax() < 1e-13);
        let ai = Domain::SE3.inverse(&a);
        let ta_inv = homogeneous(&a).try_inverse().unwrap();
        assert!((homogeneous(&ai) - ta_inv).amax() < 1e-12);
        let moved = homogeneous(&a) * Vector4::new(v.x, v.y, v.z, 1.0);
        assert!((se3::act(&a, &v) - moved.xyz()).norm() < 1e-13);
    }
}

#[test]
fn se3_minus_is_world_position_difference_and_body_rotation() {
    let y = [1.0, 2.0, 3.0, (0.2f64).cos(), 0.0, 0.0, (0.2f64).sin()]; // yaw 0.4
    let x = [0.5, -1.0, 3.5, 1.0, 0.0, 0.0, 0.0];
    let d = Domain::SE3.minus(&y, &x);
    let want = [0.5, 3.0, -0.5, 0.0, 0.0, 0.4];
    for k in 0..6 {
        assert!((d[k] - want[k]).abs() < 1e-15, "{d:?}");
    }
}

/// The SO(3) left Jacobian and its inverse: inverse of each other on both sides of the
/// small-angle switch, and J(θ) v equal to the quadrature ∫₀¹ exp(sθ) v ds it stands for.
#[test]
fn so3_left_jacobian_is_the_integral_of_the_exponential_and_has_the_stated_inverse() {
    use nalgebra::{Matrix3, UnitQuaternion, Vector3};
    use roamfree_core::manifold::so3::{left_jacobian, left_jacobian_inverse};
    let v = Vector3::new(0.3, -1.2, 0.7);
    for theta in [
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(3e-5, -2e-5, 1e-5),
        Vector3::new(1e-4, 0.0, 0.0),
        Vector3::new(0.0, 0.0099, 0.0),
        Vector3::new(0.0, 0.0101, 0.0),
        Vector3::new(0.4, -0.3, 1.1),
        Vector3::new(0.0, 0.0, 3.0),
    ] {
        let j = left_jacobian(&theta);
        assert!((j * left_jacobian_inverse(&theta) - Matrix3::identity()).amax() < 1e-12, "θ = {theta:?}");
        let panels = 2000;
        let f = |s: f64| UnitQuaternion::from_scaled_axis(theta * s) * v;
        let mut integral = f(0.0) + f(1.0);
        for k in 1..panels {
            integral += f(k as f64 / panels as f64) * if k % 2 == 1 { 4.0 } else { 2.0 };
        }
        integral /= 3.0 * panels as f64;
        assert!((j * v - integral).norm() < 1e-12, "θ = {theta:?}: {:?} vs {integral:?}", j * v);
    }
}

/// Homogeneous 3×3 matrix of a planar pose [x y θ].
fn homogeneous_2d(x: &[f64]) -> Matrix3<f64> {
    let (s, c) = x[2].sin_cos();
    Matrix3::new(c, -s, x[0], s, c, x[1], 0.0, 0.0, 1.0)
}

#[test]
fn se2_group_operations_are_products_of_homogeneous_matrices() {
    let mut rng = SampleRng::new(11);
    for _ in 0..20 {
        let a = random_point(Domain::SE2, &mut rng);
        let b = random_point(Domain::SE2, &mut rng);
        let v = [rng.normal(), rng.normal()];
        let ab = Domain::SE2.compose(&a, &b);
        assert!((homogeneous_2d(&ab) - homogeneous_2d(&a) * homogeneous_2d(&b)).amax() < 1e-13);
        assert!(ab[2] > -PI && ab[2] <= PI, "{ab:?}");
        let ai = Domain::SE2.inverse(&a);
        assert!((homogeneous_2d(&ai) - homogeneous_2d(&a).try_inverse().unwrap()).amax() < 1e-12);
        let moved = homogeneous_2d(&a) * Vector3::new(v[0], v[1], 1.0);
        let got = Domain::SE2.act(&a, &v);
        assert!((got[0] - moved.x).abs() < 1e-13 && (got[1] - moved.y).abs() < 1e-13);
    }
}

/// ⊞ adds the translation in the world frame and the heading modulo 2π; ⊟ takes the shorter way
/// round: from θ = 3 to θ = −3 is +0.283 rad, not −6.
#[test]
fn se2_plus_and_minus_wrap_the_heading() {
    let x = [1.0, 2.0, 3.0];
    let moved = Domain::SE2.plus(&x, &[0.5, -1.0, 0.5]);
    assert!((moved[0] - 1.5).abs() < 1e-15 && (moved[1] - 1.0).abs() < 1e-15);
    assert!((moved[2] - (3.5 - 2.0 * PI)).abs() < 1e-15, "{moved:?}");
    let d = Domain::SE2.minus(&[0.0, 0.0, -3.0], &[0.0, 0.0, 3.0]);
    assert!((d[2] - (2.0 * PI - 6.0)).abs() < 1e-15, "{d:?}");
    assert_eq!(se2::wrap_angle(-PI), PI, "−π is outside (−π, π]: it maps to π");
    assert_eq!(se2::wrap_angle(PI), PI);
    let v = Domain::SE2.validate(&[0.0, 0.0, 7.0]).unwrap();
    assert!((v[2] - (7.0 - 2.0 * PI)).abs() < 1e-15, "validate wraps the heading: {v:?}");
}
