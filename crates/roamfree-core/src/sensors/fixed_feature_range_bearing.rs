//! `FIXED_FEATURE_RANGE_BEARING`: range and direction of a world-fixed feature from the sensor
//! (a laser scanner's pole or reflector detections, a radar, a UWB/visual bearing), order 0.
//!
//! Spatial form (3 values), with `F_S = [x, y, z] = R_WSᵀ (F − p_S)` the feature in the sensor
//! frame — spherical coordinates:
//!
//! ```text
//!   z = [ρ, β, ε]     ρ = |F_S|     β = atan2(y, x)     ε = atan2(z, √(x² + y²))
//! ```
//!
//! Planar form (2 values) — a scanner that sweeps its own x-y plane and sees a *vertical*
//! landmark (a pole, a tree trunk, a reflector post) where its plane cuts it. The point seen is
//! `X = [F_x, F_y, h]` on the landmark's vertical axis, with the height `h` that puts it in the
//! scan plane, `n · (X − p_S) = 0`, `n = R_WS e_z` the plane's normal; then `X_S = R_WSᵀ (X − p_S)`
//! has no z and
//!
//! ```text
//!   z = [ρ, β]        ρ = |X_S|       β = atan2(X_S,y, X_S,x)
//! ```
//!
//! For a level scanner this is the range in its plane and the azimuth of F itself; when the
//! robot tilts, the hit point slides along the pole, as it does on a real one. The feature's
//! height F_z does not enter (a planar scanner cannot see it: it stays at its initial value,
//! held by a prior when a planar first reading placed the feature, under Levenberg-Marquardt's
//! damping otherwise); the scan plane must not be vertical (`n_z ≠ 0`). (Taking F
//! itself instead would make F_z weakly observable through the robot's tilt, and a solver
//! then trades a few mrad of tilt against kilometres of height.)
//!
//! ```text
//!   e = [ρ̂ − ρ, wrap(β̂ − β) (, wrap(ε̂ − ε))]            (metres, radians; wrap to (−π, π])
//! ```
//!
//! Both lengths of `z` are accepted; the covariance is 2×2 or 3×3 accordingly. Parameter
//! `<sensor>_Fposition` (3, the feature's position F in the world frame, m; no nominal).

use nalgebra::{DMatrix, DVector, Matrix3, UnitQuaternion, Vector3};

use super::frame::SensorState;
use super::jacobian::ErrorJacobian;
use super::model::{Evaluation, Order, ParameterSpec, SensorModel, SensorSpec};
use super::residual_parts::wrap_angle;
use crate::manifold::{so3, Domain, Scalar};

pub const PLANAR_DIM: usize = 2;
/// σ (m) of the prior holding the height of a feature placed by a planar reading: small, so
/// that the covariance of the feature says it is not estimated and a determinacy test along
/// every direction (the deferred marginalization's) is not held up by it.
pub const UNSEEN_HEIGHT_STD: f64 = 1e-3;
/// σ (m) of that prior along the directions the readings do see: 10 km, no information.
pub const NO_INFORMATION_STD: f64 = 1e4;
pub const SPATIAL_DIM: usize = 3;

#[derive(Clone, Copy, Debug, Default)]
pub struct FixedFeatureRangeBearing;

const PARAMETERS: &[ParameterSpec] = &[ParameterSpec::required(
    "Fposition",
    Domain::Euclidean(3),
    &[2.0, 1.0, 0.0],
    "position of the feature in the world frame (m)",
)
.initialized_from_first_reading()];

static SPEC: SensorSpec = SensorSpec::new(
    "FIXED_FEATURE_RANGE_BEARING",
    "range and direction of a world-fixed feature (laser pole detections, radar, UWB with bearing)",
    "[range, bearing] (planar scanner, vertical landmark: m, rad) or [range, bearing, elevation] (m, rad, rad)",
    &[PLANAR_DIM, SPATIAL_DIM],
    Order::Pose,
)
.with_equation("e = [ρ̂ − ρ, wrap(β̂ − β) (, wrap(ε̂ − ε))], F seen in the sensor frame (planar: where the scan plane cuts the landmark's vertical)")
.with_parameters(PARAMETERS);

impl SensorModel for FixedFeatureRangeBearing {
    fn spec(&self) -> &SensorSpec {
        &SPEC
    }

    fn error<T: Scalar>(&self, r: &Evaluation<'_, T>) -> DVector<T> {
        let state = &r.state;
        let to_feature = r.parameters.vector3("Fposition") - state.position;
        if r.z.len() == PLANAR_DIM {
            let normal = so3::rotate(&state.orientation, &Vector3::z());
            let height = -(normal.x * to_feature.x + normal.y * to_feature.y) / normal.z;
            let hit = so3::rotate_inverse(&state.orientation, &Vector3::new(to_feature.x, to_feature.y, height));
            let range = (hit.x * hit.x + hit.y * hit.y).sqrt();
            let bearing = wrap_angle(hit.y.atan2(hit.x) - r.z(1));
            return DVector::from_vec(vec![range - r.z(0), bearing]);
        }
        let f = so3::rotate_inverse(&state.orientation, &to_feature);
        let across = (f.x * f.x + f.y * f.y).sqrt();
        let bearing = wrap_angle(f.y.atan2(f.x) - r.z(1));
        let elevation = wrap_angle(f.z.atan2(across) - r.z(2));
        DVector::from_vec(vec![f.norm() - r.z(0), bearing, elevation])
    }

    /// A planar reading does not see the feature's height (the module docs).
    fn unread_parameter_coordinates(&self, reading_len: usize) -> &'static [(usize, usize)] {
        if reading_len == PLANAR_DIM {
            &[(0, 2)]
        } else {
            &[]
        }
    }

    /// With `R = R_WS`, `d = F − p_S`:
    ///
    /// * spatial form: `f = Rᵀ d = [x, y, z]`, `ρ = |f|`, `s = √(x² + y²)`,
    ///   `∂(ρ, β, ε)/∂f = [fᵀ/ρ; [−y, x, 0]/s²; [−x z, −y z, s²]/(ρ² s)]` chained with
    ///   `∂f/∂p_S = −Rᵀ`, `∂f/∂θ_S = [f]×`, `∂f/∂F = Rᵀ`;
    /// * planar form: `X = [d_x, d_y, h]` with `h = −(n_x d_x + n_y d_y)/n_z`, `n = R e_z`, and
    ///   `f = Rᵀ X` (whose z is 0). Then `∂X/∂d = A = [e_x, e_y, 0 | row 3: −n_x/n_z, −n_y/n_z, 0]`,
    ///   `∂h/∂n = −Xᵀ/n_z` and `∂n/∂θ_S = −R [e_z]×`, so `∂f/∂d = Rᵀ A` and
    ///   `∂f/∂θ_S = [f]× + Rᵀ e_z fᵀ [e_z]× / n_z`; `∂(ρ, β)/∂f = [[x, y, 0]/ρ; [−y, x, 0]/ρ²]`.
    fn error_jacobian(&self, r: &Evaluation<'_, f64>) -> Option<ErrorJacobian> {
        let rotation = UnitQuaternion::new_unchecked(r.state.orientation).to_rotation_matrix().into_inner();
        let to_sensor = rotation.transpose();
        let d = r.parameters.vector3("Fposition") - r.state.position;
        if r.z.len() == PLANAR_DIM {
            let to_dynamic = |m: &nalgebra::Matrix2x3<f64>| DMatrix::from_column_slice(2, 3, m.as_slice());
            let n = rotation.column(2).into_owned();
            let height = -(n.x * d.x + n.y * d.y) / n.z;
            let f = to_sensor * Vector3::new(d.x, d.y, height);
            let s2 = f.x * f.x + f.y * f.y;
            let range = s2.sqrt();
            let d_polar = nalgebra::Matrix2x3::new(f.x / range, f.y / range, 0.0, -f.y / s2, f.x / s2, 0.0);
            let a = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, -n.x / n.z, -n.y / n.z, 0.0);
            let df_dd = to_sensor * a;
            let ez_hat = so3::hat(&Vector3::z());
            let df_dtheta = so3::hat(&f) + (to_sensor * Vector3::z()) * (f.transpose() * ez_hat) / n.z;
            let mut de = ErrorJacobian::new(self.error(r), 1);
            de.position = Some(to_dynamic(&(-d_polar * df_dd)));
            de.orientation = Some(to_dynamic(&(d_polar * df_dtheta)));
            de.parameters = vec![Some(to_dynamic(&(d_polar * df_dd)))];
            return Some(de);
        }
        if r.z.len() != SPATIAL_DIM {
            return None;
        }
        let f = to_sensor * d;
        let (s2, range) = (f.x * f.x + f.y * f.y, f.norm());
        let s = s2.sqrt();
        let d_spherical = Matrix3::new(
            f.x / range,
            f.y / range,
            f.z / range,
            -f.y / s2,
            f.x / s2,
            0.0,
            -f.x * f.z / (range * range * s),
            -f.y * f.z / (range * range * s),
            s2 / (range * range * s),
        );
        let to_dynamic = |m: Matrix3<f64>| DMatrix::from_fn(3, 3, |i, j| m[(i, j)]);
        let mut de = ErrorJacobian::new(self.error(r), 1);
        de.position = Some(to_dynamic(-d_spherical * to_sensor));
        de.orientation = Some(to_dynamic(d_spherical * so3::hat(&f)));
        de.parameters = vec![Some(to_dynamic(d_spherical * to_sensor))];
        Some(de)
    }

    /// The feature at the reading's range and direction from the sensor: `F = p_S + R_WS f_S`
    /// with `f_S` from spherical coordinates; a planar reading puts it in the scan plane (the
    /// height a planar scanner cannot see stays at the sensor's).
    fn initial_value(&self, suffix: &str, state: &SensorState<f64>, z: &[f64]) -> Option<Vec<f64>> {
        if suffix != "Fposition" {
            return None;
        }
        let elevation = if z.len() == SPATIAL_DIM { z[2] } else { 0.0 };
        let (range, bearing) = (z[0], z[1]);
        let f_s = Vector3::new(
            range * elevation.cos() * bearing.cos(),
            range * elevation.cos() * bearing.sin(),
            range * elevation.sin(),
        );
        Some((state.position + so3::rotate(&state.orientation, &f_s)).as_slice().to_vec())
    }

    /// A planar reading never sees the feature's height: placed from one, the feature gets a
    /// prior holding F_z at its initial value (the scan plane's height at first sight), σ
    /// [`UNSEEN_HEIGHT_STD`], and none on F_x, F_y (σ [`NO_INFORMATION_STD`]).
    fn unseen_prior_std(&self, suffix: &str, z: &[f64]) -> Option<Vec<f64>> {
        (suffix == "Fposition" && z.len() == PLANAR_DIM)
            .then(|| vec![NO_INFORMATION_STD, NO_INFORMATION_STD, UNSEEN_HEIGHT_STD])
    }
}
