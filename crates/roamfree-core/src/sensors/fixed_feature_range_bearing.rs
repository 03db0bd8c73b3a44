//! `FIXED_FEATURE_RANGE_BEARING`: range and direction of a world-fixed feature from the sensor
//! (a laser scanner's pole or reflector detections, a radar, a UWB/visual bearing), order 0.
//! With `F_S = [x, y, z] = R_WSᵀ (F − p_S)` the feature in the sensor frame:
//!
//! ```text
//!   planar (2):   z = [ρ, β]     ρ = √(x² + y²)        β = atan2(y, x)
//!   spatial (3):  z = [ρ, β, ε]  ρ = √(x² + y² + z²)   β = atan2(y, x)   ε = atan2(z, √(x² + y²))
//!   e = [ρ̂ − ρ, wrap(β̂ − β) (, wrap(ε̂ − ε))]            (metres, radians; wrap to (−π, π])
//! ```
//!
//! The planar form is a scanner's: the range in its x-y plane, to a vertical landmark (a pole,
//! a tree trunk) whose height it does not see — with a level sensor the feature's z is then not
//! observed (hold it by a fixed parameter or use the spatial form). Both lengths of `z` are
//! accepted; the covariance is 2×2 or 3×3 accordingly. Parameter `<sensor>_Fposition` (3, the
//! feature's position F in the world frame, m; no nominal).

use nalgebra::DVector;

use super::residual_parts::{vector3, wrap_angle};
use super::{ParameterScope, ParameterSpec, SensorState};
use crate::manifold::{so3, Domain, Scalar};

pub const PLANAR_DIM: usize = 2;
pub const SPATIAL_DIM: usize = 3;

pub const PARAMETERS: &[ParameterSpec] = &[ParameterSpec {
    suffix: "Fposition",
    domain: Domain::Euclidean(3),
    nominal: None,
    scope: ParameterScope::Sensor,
    doc: "position of the feature in the world frame (m)",
}];

pub fn error<T: Scalar>(state: &SensorState<T>, params: &[&[T]], z: &[f64]) -> DVector<T> {
    let f = so3::rotate_inverse(&state.orientation, &(vector3(params[0]) - state.position));
    let planar_range = (f.x * f.x + f.y * f.y).sqrt();
    let bearing = wrap_angle(f.y.atan2(f.x) - T::cst(z[1]));
    if z.len() == PLANAR_DIM {
        return DVector::from_vec(vec![planar_range - T::cst(z[0]), bearing]);
    }
    let elevation = wrap_angle(f.z.atan2(planar_range) - T::cst(z[2]));
    DVector::from_vec(vec![f.norm() - T::cst(z[0]), bearing, elevation])
}
