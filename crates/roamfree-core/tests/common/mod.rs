//! Small residuals and helpers shared by the integration tests: a linear residual `A x − b`
//! over Euclidean variables (whose least-squares solution has a closed form), SE(3) prior and
//! between residuals (for pose graphs), and independent rotation helpers built on nalgebra's
//! `UnitQuaternion` (not on roamfree's own `so3`, which is what is under test).

#![allow(dead_code)]

use nalgebra::{DMatrix, DVector, Quaternion, UnitQuaternion, Vector3};
use roamfree_core::manifold::{Domain, Scalar};
use roamfree_core::solve::Residual;

/// `e = Σ_i A_i x_i − b` over Euclidean variables `x_i`.
#[derive(Clone, Debug)]
pub struct LinearResidual {
    pub blocks: Vec<DMatrix<f64>>,
    pub b: DVector<f64>,
}

impl Residual for LinearResidual {
    fn dim(&self) -> usize {
        self.b.len()
    }

    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        DVector::from_fn(self.b.len(), |r, _| {
            let mut e = T::cst(-self.b[r]);
            for (a, xi) in self.blocks.iter().zip(x) {
                for (c, &v) in xi.iter().enumerate() {
                    e += T::cst(a[(r, c)]) * v;
                }
            }
            e
        })
    }

    fn name(&self) -> &'static str {
        "LINEAR"
    }
}

/// `e = x ⊟ z` for a pose `x` (SE(3) as R³ × SO(3)).
#[derive(Clone, Debug)]
pub struct PosePrior {
    pub z: Vec<f64>,
}

impl Residual for PosePrior {
    fn dim(&self) -> usize {
        6
    }

    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        let z: Vec<T> = self.z.iter().map(|&v| T::cst(v)).collect();
        DVector::from_vec(Domain::SE3.minus(&x[0], &z))
    }

    fn name(&self) -> &'static str {
        "SE3_PRIOR"
    }
}

/// `e = (x_a⁻¹ ∘ x_b) ⊟ z`: the relative pose of b seen from a, against its measurement.
#[derive(Clone, Debug)]
pub struct PoseBetween {
    pub z: Vec<f64>,
}

impl Residual for PoseBetween {
    fn dim(&self) -> usize {
        6
    }

    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        let relative = Domain::SE3.compose(&Domain::SE3.inverse(&x[0]), &x[1]);
        let z: Vec<T> = self.z.iter().map(|&v| T::cst(v)).collect();
        DVector::from_vec(Domain::SE3.minus(&relative, &z))
    }

    fn name(&self) -> &'static str {
        "SE3_BETWEEN"
    }
}

/// nalgebra unit quaternion of a stored (w, x, y, z).
pub fn unit(q: &[f64]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

/// Stored (w, x, y, z) of a nalgebra unit quaternion.
pub fn wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

/// A pose `[p, q]` from a position and a nalgebra rotation.
pub fn pose(p: &Vector3<f64>, q: &UnitQuaternion<f64>) -> Vec<f64> {
    vec![p.x, p.y, p.z, q.w, q.i, q.j, q.k]
}

/// Position part of a stored pose.
pub fn position(x: &[f64]) -> Vector3<f64> {
    Vector3::new(x[0], x[1], x[2])
}

/// Planar pose at (x, y) with heading `yaw` (about z).
pub fn planar_pose(x: f64, y: f64, yaw: f64) -> Vec<f64> {
    pose(&Vector3::new(x, y, 0.0), &UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw))
}

/// Largest difference between two poses, the quaternions compared up to sign.
pub fn pose_difference(a: &[f64], b: &[f64]) -> f64 {
    roamfree_core::testing::point_distance(Domain::SE3, a, b)
}

/// Five poses around a 3-m loop in 3-D, climbing `climb` m per pose and turning in all axes,
/// as (graph, ids, truth): pose 0 fixed at its true value, the others started `start_noise`
/// (tangent σ) away from theirs. The callers add their own between factors.
pub fn pose_loop_variables(
    rng: &mut roamfree_core::testing::SampleRng,
    climb: f64,
    start_noise: f64,
) -> (roamfree_core::solve::FactorGraph, Vec<roamfree_core::solve::VarId>, Vec<Vec<f64>>) {
    use roamfree_core::solve::{FactorGraph, Variable};
    let truth: Vec<Vec<f64>> = (0..5)
        .map(|k| {
            let angle = k as f64 * 2.0 * std::f64::consts::PI / 5.0;
            let mut x = vec![3.0 * angle.cos(), 3.0 * angle.sin(), climb * k as f64];
            x.extend(roamfree_core::manifold::so3::from_roll_pitch_yaw(0.1 * k as f64, -0.05 * k as f64, angle + 1.5));
            x
        })
        .collect();
    let mut graph = FactorGraph::new();
    let ids = truth
        .iter()
        .enumerate()
        .map(|(k, x)| {
            let start = if k == 0 { x.clone() } else { Domain::SE3.plus(x, &rng.normal_vector(6, start_noise)) };
            graph.add_variable(Variable::new(Domain::SE3, start, k == 0))
        })
        .collect();
    (graph, ids, truth)
}
