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

use nalgebra::DVector;

use super::residual_parts::{orientation_error, quaternion, reading3, reading_quaternion, vector3};
use super::{ParameterScope, ParameterSpec, SensorState};
use crate::manifold::{so3, Domain, Scalar};

pub const ERROR_DIM: usize = 6;
/// Where the quaternion starts in `z`.
pub const QUATERNION_AT: usize = 3;

pub const PARAMETERS: &[ParameterSpec] = &[
    ParameterSpec {
        suffix: "Fposition",
        domain: Domain::Euclidean(3),
        nominal: None,
        scope: ParameterScope::Sensor,
        doc: "position of the feature in the world frame (m)",
    },
    ParameterSpec {
        suffix: "Forientation",
        domain: Domain::SO3,
        nominal: None,
        scope: ParameterScope::Sensor,
        doc: "orientation of the feature in the world frame (w, x, y, z)",
    },
];

pub fn error<T: Scalar>(state: &SensorState<T>, params: &[&[T]], z: &[f64]) -> DVector<T> {
    let (feature_position, feature_orientation) = (vector3(params[0]), quaternion(params[1]));
    let position = so3::rotate_inverse(&state.orientation, &(feature_position - state.position)) - reading3::<T>(z, 0);
    let predicted = state.orientation.conjugate() * feature_orientation;
    let rotation = orientation_error(&predicted, &reading_quaternion(z, QUATERNION_AT));
    DVector::from_iterator(ERROR_DIM, position.iter().chain(rotation.iter()).copied())
}
