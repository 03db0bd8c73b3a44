//! Sensors whose error function is a plain `f64` function defined at run time (from Python, or
//! any language the core is bound to), differentiated by central finite differences.
//!
//! The abstract sensor (poses and placement → the sensor frame's state) is the core's, as for
//! every other sensor; only the logical part `e(x_S, b, z)` is the user's. Its Jacobians are
//! central differences through ⊞ in each free variable's tangent space,
//!
//! ```text
//!   ∂r/∂δ_c ≈ (r(x ⊞ h e_c) − r(x ⊞ (−h e_c))) / 2h,      h = 1e-6 (1 + |x|)
//! ```
//!
//! which costs `1 + 2 Σ (free tangent dimensions)` evaluations of the function per
//! linearization, with a truncation error O(h²) and a rounding error O(ε/h) ≈ 1e-10 relative:
//! accurate enough for Gauss-Newton and Levenberg-Marquardt, whose steps only need the
//! Jacobian to a few digits.
//!
//! A function that fails (raises, returns the wrong length or non-finite values) makes the
//! residual non-finite: the reading is rejected at attachment (`NON_FINITE_RESIDUAL`), and a
//! solve that meets it fails with a non-finite cost, leaving the problem as it was.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};

use super::edge::{evaluate_reading, EdgeLayout, SensorKind};
use super::frame::SensorState;
use super::model::{Evaluation, SensorSpec, Twist};
use crate::manifold::Domain;
use crate::solve::{Factor, Linearization, VarId, Variable, Whitener};

/// `e(x_S, b, z)`, or `None` if it could not be evaluated.
pub type ErrorFunction = dyn Fn(&Evaluation<'_, f64>) -> Option<Vec<f64>> + Send + Sync;

/// A logical sensor with a run-time error function (see the module documentation).
pub struct NumericSensor {
    spec: SensorSpec,
    error: Arc<ErrorFunction>,
}

impl NumericSensor {
    /// A sensor of this spec and error function. Numeric sensors are logical sensors only: they
    /// do not predict motion (`spec.kinematic` must be false).
    pub fn new(spec: SensorSpec, error: Arc<ErrorFunction>) -> Self {
        assert!(!spec.kinematic, "a numeric sensor cannot be kinematic");
        Self { spec, error }
    }
}

impl SensorKind for NumericSensor {
    fn spec(&self) -> &SensorSpec {
        &self.spec
    }

    fn sensor_twist(&self, _parameters: &[&[f64]], _z: &[f64]) -> Option<Twist> {
        None
    }

    fn factor(&self, z: Vec<f64>, layout: EdgeLayout, variables: Vec<VarId>, whitener: Whitener) -> Box<dyn Factor> {
        Box::new(NumericFactor {
            spec: self.spec.clone(),
            error: Arc::clone(&self.error),
            z,
            layout,
            variables,
            whitener,
        })
    }

    fn initial_value(&self, _suffix: &str, _state: &SensorState<f64>, _z: &[f64]) -> Option<Vec<f64>> {
        None
    }
}

/// One reading of a [`NumericSensor`].
struct NumericFactor {
    spec: SensorSpec,
    error: Arc<ErrorFunction>,
    z: Vec<f64>,
    layout: EdgeLayout,
    variables: Vec<VarId>,
    whitener: Whitener,
}

impl NumericFactor {
    /// The unwhitened error at the ambient values `x`; NaN where the function failed.
    fn error_at(&self, x: &[Vec<f64>]) -> DVector<f64> {
        let n = self.spec.error_dim(self.z.len());
        let e = evaluate_reading(&self.spec, &self.layout, &self.z, x, |reading| (self.error)(reading));
        match e {
            Some(e) if e.len() == n => DVector::from_vec(e),
            _ => DVector::from_element(n, f64::NAN),
        }
    }
}

/// Central-difference step for a tangent coordinate of a variable with these values.
fn step(domain: Domain, value: &[f64]) -> f64 {
    let scale = match domain {
        Domain::Euclidean(_) => value.iter().fold(0.0f64, |m, v| m.max(v.abs())),
        // rotations: the tangent is an angle; poses: their position sets the scale
        _ => value.iter().take(3).fold(0.0f64, |m, v| m.max(v.abs())),
    };
    1e-6 * (1.0 + scale)
}

impl Factor for NumericFactor {
    fn residual_dim(&self) -> usize {
        self.whitener.dim()
    }

    fn variables(&self) -> &[VarId] {
        &self.variables
    }

    fn residual(&self, variables: &[&Variable]) -> DVector<f64> {
        let x: Vec<Vec<f64>> = variables.iter().map(|v| v.value.clone()).collect();
        self.whitener.whiten_vector(&self.error_at(&x))
    }

    fn linearize(&self, variables: &[&Variable]) -> Linearization {
        let mut x: Vec<Vec<f64>> = variables.iter().map(|v| v.value.clone()).collect();
        let residual = self.whitener.whiten_vector(&self.error_at(&x));
        let n = residual.len();
        let mut jacobians = Vec::with_capacity(variables.len());
        for (i, var) in variables.iter().enumerate() {
            if var.fixed {
                jacobians.push(None);
                continue;
            }
            let k = var.domain.tangent_dim();
            let h = step(var.domain, &var.value);
            let mut block = DMatrix::zeros(n, k);
            for c in 0..k {
                let mut delta = vec![0.0; k];
                delta[c] = h;
                x[i] = var.domain.plus(&var.value, &delta);
                let plus = self.error_at(&x);
                delta[c] = -h;
                x[i] = var.domain.plus(&var.value, &delta);
                let minus = self.error_at(&x);
                block.set_column(c, &((plus - minus) / (2.0 * h)));
            }
            x[i] = var.value.clone();
            jacobians.push(Some(self.whitener.whiten_matrix(&block)));
        }
        Linearization { residual, jacobians }
    }

    fn kind(&self) -> &str {
        &self.spec.name
    }
}
