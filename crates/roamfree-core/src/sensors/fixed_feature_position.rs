//! `FIXED_FEATURE_POSITION`: the position of a world-fixed feature (a fiducial marker, a
//! landmark) measured in the sensor frame, order 0.
//!
//! ```text
//!   z = F_S (3, metres, sensor frame)    e = R_WSᵀ (F − p_S) − z
//! ```
//!
//! Parameter `<sensor>_Fposition`: the feature's position F in the world frame (no default:
//! the user gives a guess, e.g. from the first sighting).

use nalgebra::{DVector, Vector3};

use super::frame::SensorState;
use super::model::{Evaluation, Order, ParameterSpec, SensorModel, SensorSpec};
use crate::manifold::{so3, Domain, Scalar};

#[derive(Clone, Copy, Debug, Default)]
pub struct FixedFeaturePosition;

const PARAMETERS: &[ParameterSpec] = &[ParameterSpec::required(
    "Fposition",
    Domain::Euclidean(3),
    &[2.0, 1.0, 0.0],
    "position of the feature in the world frame (m)",
)
.initialized_from_first_reading()];

static SPEC: SensorSpec = SensorSpec::new(
    "FIXED_FEATURE_POSITION",
    "position of a world-fixed feature in the sensor frame (fiducial marker, stereo landmark)",
    "[x, y, z] feature position in the sensor frame (m)",
    &[3],
    Order::Pose,
)
.with_equation("e = R_WSᵀ (F − p_S) − z")
.with_parameters(PARAMETERS);

impl SensorModel for FixedFeaturePosition {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        let f = r.parameters.vector3("Fposition");
        let predicted = so3::rotate_inverse(&r.state.orientation, &(f - r.state.position));
        DVector::from_fn(3, |i, _| predicted[i] - r.z(i))
    }

    /// `F = p_S + R_WS z`: the feature where the reading puts it.
    fn initial_value(&self, suffix: &str, state: &SensorState<f64>, z: &[f64]) -> Option<Vec<f64>> {
        (suffix == "Fposition").then(|| {
            let f = state.position + so3::rotate(&state.orientation, &Vector3::new(z[0], z[1], z[2]));
            f.as_slice().to_vec()
        })
    }
}
