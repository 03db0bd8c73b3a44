//! Square roots of information matrices, and what to do with the ones that are not positive
//! definite.
//!
//! A relative-pose factor's cost is `½ eᵀ Ω e`. The solver wants a whitened residual
//! `r = W e` with `½ ‖r‖² = ½ eᵀ Ω e`, i.e. any `W` with `Wᵀ W = Ω`. For a positive-definite Ω
//! we take `W = Lᵀ` from the Cholesky factorization `Ω = L Lᵀ` (upper triangular, cheap to
//! apply). For a positive *semi*-definite Ω, `W = Λ^{1/2} Vᵀ` from the eigen-decomposition
//! `Ω = V Λ Vᵀ` does the same.
//!
//! An indefinite Ω (a negative eigenvalue) has no such `W`: `eᵀ Ω e` is then unbounded below
//! and "minimising" it is meaningless. Some published files have them (`cubicle.g2o`: 5021 of
//! 16869 edges, with z–roll couplings of 6·10⁶ against diagonals of 10). The user chooses, per
//! problem, with [`IndefiniteInformation`]:
//!
//! * [`Reject`](IndefiniteInformation::Reject) (the default): loading fails with an error that
//!   names the first such edge (file line, vertex ids, smallest eigenvalue) and how many there
//!   are. Nothing is changed behind the user's back.
//! * [`NearestPsd`](IndefiniteInformation::NearestPsd): replace Ω by its nearest positive
//!   semi-definite matrix in the Frobenius norm (negative eigenvalues set to 0; Higham 1988).
//!   It keeps the large couplings (as a rank-deficient constraint along their eigenvector).
//! * [`BlockDiagonal`](IndefiniteInformation::BlockDiagonal): drop the translation–rotation
//!   coupling blocks and keep the two diagonal blocks, which is the information SE-Sync uses
//!   (Rosen et al., IJRR 2019, eq. 10); it fails if a diagonal block is itself not positive
//!   definite.
//!
//! Only matrices that are not positive definite are changed; the others keep their exact
//! Cholesky square root whichever the option.

use nalgebra::{DMatrix, SMatrix, SymmetricEigen};

/// What to do with an edge whose information matrix is not positive definite.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum IndefiniteInformation {
    /// Refuse the edge (the whole load fails, naming it).
    #[default]
    Reject,
    /// Clamp negative eigenvalues to zero.
    NearestPsd,
    /// Keep only the translation and rotation diagonal blocks.
    BlockDiagonal,
}

/// Why an information matrix has no square root under the chosen option.
#[derive(Clone, Debug, PartialEq)]
pub enum InformationError {
    /// Not positive definite, and the option is [`IndefiniteInformation::Reject`].
    NotPositiveDefinite { smallest_eigenvalue: f64 },
    /// Still not positive semi-definite (or all zero) after the chosen repair.
    Unrepairable { smallest_eigenvalue: f64 },
}

impl std::fmt::Display for InformationError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            InformationError::NotPositiveDefinite { smallest_eigenvalue } => {
                write!(f, "information matrix is not positive definite (smallest eigenvalue {smallest_eigenvalue:.4e})")
            }
            InformationError::Unrepairable { smallest_eigenvalue } => write!(
                f,
                "information matrix cannot be made positive semi-definite by this option (smallest eigenvalue \
                 {smallest_eigenvalue:.4e} after it)"
            ),
        }
    }
}

/// A square root `W` (`Wᵀ W = Ω`) of an `N×N` information matrix whose first `translation_dim`
/// coordinates are the translation; `repaired` tells whether Ω had to be changed.
pub fn square_root<const N: usize>(
    information: &SMatrix<f64, N, N>,
    translation_dim: usize,
    option: IndefiniteInformation,
) -> Result<(SMatrix<f64, N, N>, bool), InformationError> {
    if let Some(cholesky) = information.cholesky() {
        return Ok((cholesky.l().transpose(), false));
    }
    let smallest = smallest_eigenvalue(information);
    let repaired = match option {
        IndefiniteInformation::Reject => {
            return Err(InformationError::NotPositiveDefinite { smallest_eigenvalue: smallest })
        }
        IndefiniteInformation::NearestPsd => *information,
        IndefiniteInformation::BlockDiagonal => {
            let mut m = *information;
            for r in 0..N {
                for c in 0..N {
                    if (r < translation_dim) != (c < translation_dim) {
                        m[(r, c)] = 0.0;
                    }
                }
            }
            if let Some(cholesky) = m.cholesky() {
                return Ok((cholesky.l().transpose(), true));
            }
            return Err(InformationError::Unrepairable { smallest_eigenvalue: smallest_eigenvalue(&m) });
        }
    };
    // Ω ≈ V max(Λ, 0) Vᵀ, W = max(Λ, 0)^{1/2} Vᵀ (a rare path: dynamic sizes are fine)
    let eigen = SymmetricEigen::new(DMatrix::from_column_slice(N, N, repaired.as_slice()));
    let largest = eigen.eigenvalues.max();
    if largest <= 0.0 {
        return Err(InformationError::Unrepairable { smallest_eigenvalue: largest });
    }
    let mut w = eigen.eigenvectors.transpose();
    for (k, &lambda) in eigen.eigenvalues.iter().enumerate() {
        let scale = lambda.max(0.0).sqrt();
        w.row_mut(k).scale_mut(scale);
    }
    Ok((SMatrix::from_column_slice(w.as_slice()), true))
}

/// The smallest eigenvalue of a symmetric matrix.
pub fn smallest_eigenvalue<const N: usize>(m: &SMatrix<f64, N, N>) -> f64 {
    SymmetricEigen::new(DMatrix::from_column_slice(N, N, m.as_slice())).eigenvalues.min()
}
