//! Factors on parameters: priors and the process models between consecutive samples.

use nalgebra::DVector;

use super::combine;
use crate::manifold::{lift, Domain, Scalar};
use crate::solve::Residual;

/// `e = b ⊟ b_prior`, with `b` a combination of samples (one sample for a constant parameter
/// or a pose).
#[derive(Clone, Debug)]
pub struct PriorResidual {
    pub domain: Domain,
    pub prior: Vec<f64>,
    pub weights: Vec<f64>,
}

impl Residual for PriorResidual {
    fn dim(&self) -> usize {
        self.domain.tangent_dim()
    }

    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        let samples: Vec<&[T]> = x.iter().map(|v| v.as_slice()).collect();
        let value = combine(self.domain, &samples, &self.weights);
        DVector::from_vec(self.domain.minus(&value, &lift(&self.prior)))
    }

    fn name(&self) -> &'static str {
        "PRIOR"
    }
}

/// Random walk `e = b₁ ⊟ b₀`, or Gauss-Markov `e = (b₁ ⊟ μ) − φ (b₀ ⊟ μ)`.
#[derive(Clone, Debug)]
pub struct ProcessResidual {
    pub domain: Domain,
    /// `Some((μ, φ))` for Gauss-Markov, `None` for a random walk.
    pub gauss_markov: Option<(Vec<f64>, f64)>,
}

impl Residual for ProcessResidual {
    fn dim(&self) -> usize {
        self.domain.tangent_dim()
    }

    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        let e = match &self.gauss_markov {
            None => self.domain.minus(&x[1], &x[0]),
            Some((mean, phi)) => {
                let mean = lift(mean);
                let d1 = self.domain.minus(&x[1], &mean);
                let d0 = self.domain.minus(&x[0], &mean);
                d1.iter().zip(d0).map(|(a, b)| *a - b * T::cst(*phi)).collect()
            }
        };
        DVector::from_vec(e)
    }

    fn name(&self) -> &'static str {
        if self.gauss_markov.is_some() {
            "GAUSS_MARKOV"
        } else {
            "RANDOM_WALK"
        }
    }
}
