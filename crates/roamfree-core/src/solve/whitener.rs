//! Whitening of residuals by the Cholesky factor of their covariance.
//!
//! For a reading with covariance `Σ = L Lᵀ` the error `e` is replaced by `r = L⁻¹ e`, so that
//! `‖r‖² = eᵀ Σ⁻¹ e` (the squared Mahalanobis distance) and the solver sees unit-covariance
//! residuals. `L⁻¹` is stored (lower triangular) and applied to residuals and Jacobians alike.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum CovarianceError {
    #[error("covariance must be {expected}×{expected}, got {rows}×{cols}")]
    WrongShape { expected: usize, rows: usize, cols: usize },
    #[error("covariance entry ({row}, {col}) is not finite")]
    NotFinite { row: usize, col: usize },
    #[error("covariance is not symmetric: entry ({row}, {col}) = {a} but ({col}, {row}) = {b}")]
    NotSymmetric { row: usize, col: usize, a: f64, b: f64 },
    #[error("covariance is not positive definite")]
    NotPositiveDefinite,
}

#[derive(Clone, Debug)]
pub struct Whitener {
    /// `L⁻¹`, lower triangular.
    inverse_factor: DMatrix<f64>,
    /// Whether `L⁻¹` is diagonal (independent components: whitening is a scaling).
    diagonal: bool,
}

impl Whitener {
    /// Check that `cov` is an `n×n` finite, symmetric, positive-definite matrix and factor it.
    pub fn from_covariance(cov: &DMatrix<f64>, n: usize) -> Result<Self, CovarianceError> {
        if cov.nrows() != n || cov.ncols() != n {
            return Err(CovarianceError::WrongShape { expected: n, rows: cov.nrows(), cols: cov.ncols() });
        }
        for c in 0..n {
            for r in 0..n {
                if !cov[(r, c)].is_finite() {
                    return Err(CovarianceError::NotFinite { row: r, col: c });
                }
            }
        }
        let scale = cov.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for c in 0..n {
            for r in (c + 1)..n {
                let (a, b) = (cov[(r, c)], cov[(c, r)]);
                // relative tolerance: covariances typed or computed in single precision pass
                if (a - b).abs() > 1e-9 * scale.max(f64::MIN_POSITIVE) {
                    return Err(CovarianceError::NotSymmetric { row: r, col: c, a, b });
                }
            }
        }
        let chol = nalgebra::Cholesky::new(cov.clone()).ok_or(CovarianceError::NotPositiveDefinite)?;
        let l = chol.l();
        if (0..n).any(|i| l[(i, i)].partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) || !l[(i, i)].is_finite()) {
            return Err(CovarianceError::NotPositiveDefinite);
        }
        let inverse_factor =
            l.solve_lower_triangular(&DMatrix::identity(n, n)).ok_or(CovarianceError::NotPositiveDefinite)?;
        Ok(Self::from_inverse_factor(inverse_factor))
    }

    fn from_inverse_factor(inverse_factor: DMatrix<f64>) -> Self {
        let n = inverse_factor.nrows();
        let diagonal = (0..n).all(|c| (c + 1..n).all(|r| inverse_factor[(r, c)] == 0.0));
        Self { inverse_factor, diagonal }
    }

    /// Unit covariance.
    pub fn identity(n: usize) -> Self {
        Self::from_inverse_factor(DMatrix::identity(n, n))
    }

    pub fn dim(&self) -> usize {
        self.inverse_factor.nrows()
    }

    pub fn whiten_vector(&self, e: &DVector<f64>) -> DVector<f64> {
        &self.inverse_factor * e
    }

    pub fn whiten_matrix(&self, j: &DMatrix<f64>) -> DMatrix<f64> {
        &self.inverse_factor * j
    }

    /// `v ← L⁻¹ v` for one vector (a residual or a Jacobian column), without allocating.
    pub fn whiten_in_place(&self, v: &mut [f64]) {
        let l = &self.inverse_factor;
        if self.diagonal {
            for (i, x) in v.iter_mut().enumerate() {
                *x *= l[(i, i)];
            }
            return;
        }
        // row r of L⁻¹ v reads v[..=r] only: going up, nothing is read after it is overwritten
        for r in (0..v.len()).rev() {
            let mut sum = 0.0;
            for (c, x) in v.iter().enumerate().take(r + 1) {
                sum += l[(r, c)] * x;
            }
            v[r] = sum;
        }
    }
}
