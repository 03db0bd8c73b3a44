//! The error covariance shared by the wheeled kinematic sensors, whose error is the reading's
//! own components followed by kinematic constraints (no side slip, planar motion):
//!
//! ```text
//!   Σ_e = [ Σ_z   0       ]      Σ_z: the reading's n×n covariance
//!         [ 0     diag(σ²)]      σ: the constraints' standard deviations (set_constraint_std)
//! ```

use nalgebra::DMatrix;

pub fn error_covariance(reading_cov: &DMatrix<f64>, constraint_std: &[f64]) -> DMatrix<f64> {
    let n = reading_cov.nrows();
    let mut cov = DMatrix::zeros(n + constraint_std.len(), n + constraint_std.len());
    cov.view_mut((0, 0), (n, n)).copy_from(reading_cov);
    for (i, s) in constraint_std.iter().enumerate() {
        cov[(n + i, n + i)] = s * s;
    }
    cov
}
