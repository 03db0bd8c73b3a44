//! Whitening of residuals by the Cholesky factor of their covariance.
//!
//! For a reading with covariance `Σ = L Lᵀ` the error `e` is replaced by `r = L⁻¹ e`, so that
//! `‖r‖² = eᵀ Σ⁻¹ e` (the squared Mahalanobis distance) and the solver sees unit-covariance
//! residuals. `L⁻¹` is stored (lower triangular) and applied to residuals and Jacobians alike.
//!
//! A kinematic sensor's error appends constraints of standard deviations `σᵢ` to its reading:
//! its covariance is `diag(Σ_z, σ₁², …)`, whose Cholesky factor is `diag(L_z, σ₁, …)` and whose
//! inverse factor is `diag(L_z⁻¹, 1/σ₁, …)` ([`Whitener::with_constraints`]): the reading's
//! factorization serves both. Whiteners are shared, not copied: every factor of a sensor whose
//! readings come with the same covariance holds the same `L⁻¹` ([`WhitenerCache`]).

use std::sync::Arc;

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

/// `L⁻¹` of one covariance, shared by the factors whitened by it (a clone is a reference).
#[derive(Clone, Debug)]
pub struct Whitener(Arc<InverseFactor>);

#[derive(Debug)]
struct InverseFactor {
    /// `L⁻¹`, lower triangular.
    inverse_factor: DMatrix<f64>,
    /// The same, row-major: row r is `rows[r n..r n + r + 1]` (contiguous dot products in
    /// [`Whitener::whiten_in_place`], the hot loop of every linearization).
    rows: Vec<f64>,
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
        let rows = inverse_factor.transpose().as_slice().to_vec();
        Self(Arc::new(InverseFactor { inverse_factor, rows, diagonal }))
    }

    /// The whitener of `diag(Σ, σ₁², …)` where `self` whitens `Σ`: `diag(L⁻¹, 1/σ₁, …)`, the
    /// same numbers the factorization of the whole matrix gives (its extra rows and columns
    /// are zero off the diagonal, so `L`'s are `√(σᵢ²)` there and zero elsewhere). `std` are
    /// positive and finite (the problem checks them when they are set).
    pub fn with_constraints(&self, std: &[f64]) -> Self {
        if std.is_empty() {
            return self.clone();
        }
        let n = self.dim();
        let mut inverse_factor = DMatrix::zeros(n + std.len(), n + std.len());
        inverse_factor.view_mut((0, 0), (n, n)).copy_from(&self.0.inverse_factor);
        for (i, s) in std.iter().enumerate() {
            inverse_factor[(n + i, n + i)] = 1.0 / (s * s).sqrt();
        }
        Self::from_inverse_factor(inverse_factor)
    }

    /// Independent components of standard deviations `std` (positive and finite): `diag(1/σᵢ)`.
    pub fn from_std(std: &[f64]) -> Self {
        Self::from_inverse_factor(DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
            std.len(),
            std.iter().map(|s| 1.0 / s),
        )))
    }

    /// Unit covariance.
    pub fn identity(n: usize) -> Self {
        Self::from_inverse_factor(DMatrix::identity(n, n))
    }

    pub fn dim(&self) -> usize {
        self.0.inverse_factor.nrows()
    }

    /// Whether `self` and `other` are the same shared `L⁻¹` (not merely equal numbers).
    pub fn is_shared_with(&self, other: &Whitener) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }

    /// `L⁻¹`, lower triangular.
    pub fn inverse_factor(&self) -> &DMatrix<f64> {
        &self.0.inverse_factor
    }

    pub fn whiten_vector(&self, e: &DVector<f64>) -> DVector<f64> {
        &self.0.inverse_factor * e
    }

    pub fn whiten_matrix(&self, j: &DMatrix<f64>) -> DMatrix<f64> {
        &self.0.inverse_factor * j
    }

    /// `v ← L⁻¹ v` for one vector (a residual or a Jacobian column), without allocating.
    pub fn whiten_in_place(&self, v: &mut [f64]) {
        let n = v.len();
        debug_assert_eq!(n, self.dim());
        let InverseFactor { rows, diagonal, .. } = &*self.0;
        if *diagonal {
            for (i, x) in v.iter_mut().enumerate() {
                *x *= rows[i * n + i];
            }
            return;
        }
        // row r of L⁻¹ v reads v[..=r] only: going up, nothing is read after it is overwritten
        for r in (0..n).rev() {
            let row = &rows[r * n..r * n + r + 1];
            v[r] = row.iter().zip(&v[..=r]).map(|(l, x)| l * x).sum();
        }
    }
}

/// The last covariance a sensor's readings came with, and the whitener of its error: readings
/// that repeat it (a driver's constant covariance, the usual case) are served without a
/// factorization. A hit needs the same shape, the same entries bit for bit and the same
/// constraint standard deviations, so a hit returns exactly what a fresh factorization would;
/// a covariance that failed its checks is never stored.
#[derive(Clone, Debug, Default)]
pub struct WhitenerCache {
    entry: Option<CacheEntry>,
}

#[derive(Clone, Debug)]
struct CacheEntry {
    n: usize,
    /// The covariance's entries (column-major), as bits.
    covariance: Vec<u64>,
    constraint_std: Vec<u64>,
    /// Whitener of `diag(covariance, constraint_std²)`.
    error: Whitener,
}

fn same_bits(bits: &[u64], values: &[f64]) -> bool {
    bits.len() == values.len() && bits.iter().zip(values).all(|(b, v)| *b == v.to_bits())
}

impl WhitenerCache {
    /// The whitener of `diag(cov, constraint_std²)` after checking that `cov` is `n×n`,
    /// finite, symmetric and positive definite ([`Whitener::from_covariance`]); from the cache
    /// if `cov` and `constraint_std` are those of the last call.
    pub fn error_whitener(
        &mut self,
        cov: &DMatrix<f64>,
        n: usize,
        constraint_std: &[f64],
    ) -> Result<Whitener, CovarianceError> {
        if let Some(e) = &self.entry {
            if e.n == n
                && cov.nrows() == n
                && cov.ncols() == n
                && same_bits(&e.covariance, cov.as_slice())
                && same_bits(&e.constraint_std, constraint_std)
            {
                return Ok(e.error.clone());
            }
        }
        let error = Whitener::from_covariance(cov, n)?.with_constraints(constraint_std);
        self.entry = Some(CacheEntry {
            n,
            covariance: cov.iter().map(|v| v.to_bits()).collect(),
            constraint_std: constraint_std.iter().map(|v| v.to_bits()).collect(),
            error: error.clone(),
        });
        Ok(error)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A full (correlated) symmetric positive-definite n×n matrix: `A Aᵀ + n I`.
    fn spd(n: usize, seed: f64) -> DMatrix<f64> {
        let a = DMatrix::from_fn(n, n, |r, c| ((r * n + c) as f64 * 0.37 + seed).sin());
        &a * a.transpose() + DMatrix::identity(n, n) * n as f64
    }

    fn error_covariance(cov: &DMatrix<f64>, std: &[f64]) -> DMatrix<f64> {
        let n = cov.nrows();
        let mut e = DMatrix::zeros(n + std.len(), n + std.len());
        e.view_mut((0, 0), (n, n)).copy_from(cov);
        for (i, s) in std.iter().enumerate() {
            e[(n + i, n + i)] = s * s;
        }
        e
    }

    #[test]
    fn extending_by_constraints_gives_the_factorization_of_the_whole_error_covariance() {
        for (n, std) in [(2, vec![0.01, 0.02, 1e-12, 1e12]), (6, vec![]), (3, vec![0.3])] {
            let cov = spd(n, 0.5);
            let extended = Whitener::from_covariance(&cov, n).unwrap().with_constraints(&std);
            let whole = Whitener::from_covariance(&error_covariance(&cov, &std), n + std.len()).unwrap();
            // the same operations on the same numbers: equal, not merely close
            assert_eq!(extended.inverse_factor(), whole.inverse_factor(), "n = {n}, std = {std:?}");
            let mut a: Vec<f64> = (0..n + std.len()).map(|i| i as f64 - 1.5).collect();
            let mut b = a.clone();
            extended.whiten_in_place(&mut a);
            whole.whiten_in_place(&mut b);
            assert_eq!(a, b);
        }
    }

    #[test]
    fn the_cache_serves_a_repeated_covariance_and_factors_a_changed_one() {
        let std = [0.01, 0.02];
        let mut cache = WhitenerCache::default();
        let c1 = spd(3, 0.1);
        let first = cache.error_whitener(&c1, 3, &std).unwrap();
        let fresh = Whitener::from_covariance(&error_covariance(&c1, &std), 5).unwrap();
        assert_eq!(first.inverse_factor(), fresh.inverse_factor());
        // the same values in another matrix: served, the very same L⁻¹
        let again = cache.error_whitener(&c1.clone(), 3, &std).unwrap();
        assert!(again.is_shared_with(&first));
        // one entry one ulp off (kept symmetric): factored anew
        let mut c2 = c1.clone();
        let bumped = f64::from_bits(c2[(0, 1)].to_bits() + 1);
        c2[(0, 1)] = bumped;
        c2[(1, 0)] = bumped;
        let changed = cache.error_whitener(&c2, 3, &std).unwrap();
        assert!(!changed.is_shared_with(&first));
        let fresh2 = Whitener::from_covariance(&error_covariance(&c2, &std), 5).unwrap();
        assert_eq!(changed.inverse_factor(), fresh2.inverse_factor());
        assert_ne!(changed.inverse_factor(), first.inverse_factor());
        // other constraint standard deviations: factored anew
        let other_std = cache.error_whitener(&c2, 3, &[0.01, 0.03]).unwrap();
        assert!(!other_std.is_shared_with(&changed));
        assert_eq!(other_std.inverse_factor()[(4, 4)], 1.0 / 0.03);
        // the same values read as another dimension: checked again, and refused
        assert_eq!(
            cache.error_whitener(&c2, 2, &[0.01, 0.03]).unwrap_err(),
            CovarianceError::WrongShape { expected: 2, rows: 3, cols: 3 }
        );
    }

    #[test]
    fn the_cache_checks_every_covariance_it_has_not_seen_and_never_stores_a_bad_one() {
        let mut cache = WhitenerCache::default();
        let good = spd(2, 0.3);
        let kept = cache.error_whitener(&good, 2, &[]).unwrap();
        let mut asymmetric = good.clone();
        asymmetric[(0, 1)] += 1.0;
        let mut nan = good.clone();
        nan[(1, 1)] = f64::NAN;
        let indefinite = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        for bad in [asymmetric, nan, indefinite] {
            let expected = Whitener::from_covariance(&bad, 2).unwrap_err();
            // twice: a refused matrix is not remembered as good
            assert_eq!(cache.error_whitener(&bad, 2, &[]).unwrap_err(), expected);
            assert_eq!(cache.error_whitener(&bad, 2, &[]).unwrap_err(), expected);
        }
        // the good one is still served
        assert!(cache.error_whitener(&good, 2, &[]).unwrap().is_shared_with(&kept));
    }
}
