//! `FIXED_FEATURE_POSE`: the pose of a world-fixed feature (a fiducial marker with its
//! orientation, an object a detector localizes) in the sensor frame, order 0.
//!
//! ```text
//!   z = [F_S, q_SF] (7: metres, sensor frame; unit quaternion w x y z rotating F into S)
//!   ẑ = [R_WSᵀ (F − p_S),  q_WS⁻¹ ⊗ q_F]
//!   e = [R_WSᵀ (F − p_S) − z_p,  log(z_q⁻¹ ⊗ q_WS⁻¹ ⊗ q_F)]          (6)
//! ```
//!
//! The covariance is 6×6 in the error's space, as for `ABSOLUTE_POSE`: position (m², sensor
//! axes), then the rotation vector (rad², feature axes) of a reading perturbed on the right.
//! Parameters (no nominal: the user gives a guess, e.g. from the first sighting):
//! `<sensor>_Fposition` (3, the feature's position F in the world frame, m) and
//! `<sensor>_Forientation` (QUATERNION, its orientation q_F in the world frame).

use nalgebra::{DVector, Vector3};

use super::frame::SensorState;
use super::model::{Evaluation, Order, ParameterSpec, SensorModel, SensorSpec};
use super::residual_parts::orientation_error;
use crate::manifold::{so3, Domain, Scalar};

#[derive(Clone, Copy, Debug, Default)]
pub struct FixedFeaturePose;

const PARAMETERS: &[ParameterSpec] = &[
    ParameterSpec::required(
        "Fposition",
        Domain::Euclidean(3),
        &[2.0, 1.0, 0.0],
        "position of the feature in the world frame (m)",
    )
    .initialized_from_first_reading(),
    ParameterSpec::required(
        "Forientation",
        Domain::SO3,
        &[1.0, 0.0, 0.0, 0.0],
        "orientation of the feature in the world frame (w, x, y, z)",
    )
    .initialized_from_first_reading(),
];

static SPEC: SensorSpec = SensorSpec::new(
    "FIXED_FEATURE_POSE",
    "pose of a world-fixed feature in the sensor frame (fiducial marker with orientation)",
    "[x, y, z, qw, qx, qy, qz] feature pose in the sensor frame; covariance 6×6 as ABSOLUTE_POSE",
    &[7],
    Order::Pose,
)
.with_equation("e = [R_WSᵀ (F − p_S) − z_p, log(z_q⁻¹ ⊗ q_WS⁻¹ ⊗ q_F)]")
.with_parameters(PARAMETERS)
.with_quaternion_at(3);

impl SensorModel for FixedFeaturePose {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        let (feature_position, feature_orientation) =
            (r.parameters.vector3("Fposition"), r.parameters.quaternion("Forientation"));
        let position = so3::rotate_inverse(&r.state.orientation, &(feature_position - r.state.position)) - r.z3(0);
        let predicted = r.state.orientation.conjugate() * feature_orientation;
        let rotation = orientation_error(&predicted, &r.z_quaternion(3));
        DVector::from_iterator(6, position.iter().chain(rotation.iter()).copied())
    }

    /// The feature's pose is the sensor's composed with the reading: `F = p_S + R_WS z_p`,
    /// `q_F = q_WS ⊗ z_q`.
    fn initial_value(&self, suffix: &str, state: &SensorState<f64>, z: &[f64]) -> Option<Vec<f64>> {
        match suffix {
            "Fposition" => {
                let f = state.position + so3::rotate(&state.orientation, &Vector3::new(z[0], z[1], z[2]));
                Some(f.as_slice().to_vec())
            }
            "Forientation" => {
                let q = state.orientation * so3::from_slice(&z[3..7]);
                Some(so3::to_slice(&(q / q.norm())))
            }
            _ => None,
        }
    }
}
