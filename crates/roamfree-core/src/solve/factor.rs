//! Factors (the hyperedges of the graph) and their linearization by automatic differentiation.
//!
//! A [`Factor`] is all the solver sees of a measurement: its residual dimension, the variables
//! it touches and `linearize`, which returns the whitened residual `r = L⁻¹ e(x)` and, for each
//! variable that is not fixed, the Jacobian block `∂r/∂δ` at `δ = 0` of `r(x ⊞ δ)` — the
//! derivative in the tangent space of the variable, which is what the update `x ← x ⊞ δ` needs.
//!
//! [`Residual`] is the one thing a model author writes: the error function, generic over the
//! scalar. [`AutoDiffFactor`] turns it into a [`Factor`] by forward-mode AD with `num-dual`, in
//! two ways that give the same numbers (the derivative parts go through the same operations):
//!
//! * [`Factor::linearize`], the reference: one evaluation with `Dual64` scalars per tangent
//!   coordinate of each free variable, seeding the derivative of `δ_c` with 1;
//! * [`Factor::linearize_into`], what the solver calls: **one** evaluation with vector duals
//!   `DualSVec64<N>` whose N derivative slots are the factor's free tangent coordinates, stacked
//!   (variable i's block of δ seeds slots `cᵢ … cᵢ + kᵢ − 1`). N is picked from
//!   [`DUAL_SIZES`] as the smallest that holds the factor's free dimension m; past the largest,
//!   the columns are covered in ⌈m / N⌉ passes. A variable named twice gets the same slots, so
//!   the chain rule sums its two derivatives, as the solver needs.
//!
//! Jacobians are exact to machine precision either way.

use nalgebra::{DMatrix, DVector};
use num_dual::{Dual64, DualSVec64};

use crate::manifold::{lift, Scalar};

use super::graph::{VarId, Variable};
use super::whitener::Whitener;

/// Whitened residual and Jacobian blocks (one per variable, `None` where the variable is fixed).
#[derive(Clone, Debug)]
pub struct Linearization {
    pub residual: DVector<f64>,
    pub jacobians: Vec<Option<DMatrix<f64>>>,
}

pub trait Factor: Send + Sync {
    /// Length of the residual.
    fn residual_dim(&self) -> usize;
    /// The variables touched, in the order the error function takes them.
    fn variables(&self) -> &[VarId];
    /// Whitened residual at the current values.
    fn residual(&self, variables: &[&Variable]) -> DVector<f64>;
    /// Whitened residual and its Jacobians in the tangent spaces of the free variables.
    fn linearize(&self, variables: &[&Variable]) -> Linearization;
    /// The same linearization written into the solver's buffers: `residual` (length n) and the
    /// stacked Jacobian `jacobian` (n × m, column-major, zero on entry) over the factor's free
    /// tangent coordinates, where variable i's block starts at column `columns[i]` (`None`:
    /// not estimated, no block). Two variables may share columns (one variable named twice):
    /// their blocks add up. The default goes through [`Factor::linearize`]; override it where
    /// writing in place is cheaper.
    fn linearize_into(
        &self,
        variables: &[&Variable],
        columns: &[Option<usize>],
        residual: &mut [f64],
        jacobian: &mut [f64],
    ) {
        let linearization = self.linearize(variables);
        residual.copy_from_slice(linearization.residual.as_slice());
        let n = residual.len();
        for (column, block) in columns.iter().zip(&linearization.jacobians) {
            let (Some(first), Some(block)) = (column, block) else { continue };
            for c in 0..block.ncols() {
                let out = &mut jacobian[(first + c) * n..(first + c + 1) * n];
                for (o, v) in out.iter_mut().zip(block.column(c).iter()) {
                    *o += v;
                }
            }
        }
    }
    /// A short name of the kind of factor, for reports.
    fn kind(&self) -> &str;
}

/// An error function `e(x₁, …, x_m)` over the ambient values of its variables, written once and
/// generic over the scalar.
pub trait Residual: Send + Sync + 'static {
    /// Length of `e`.
    fn dim(&self) -> usize;
    /// `e(x)`; `x[i]` holds the ambient values of the i-th variable.
    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T>;
    /// A short name, for reports.
    fn name(&self) -> &'static str;
}

/// A [`Residual`] with its variables and noise, linearized by automatic differentiation.
pub struct AutoDiffFactor<R: Residual> {
    pub residual: R,
    variables: Vec<VarId>,
    whitener: Whitener,
}

impl<R: Residual> AutoDiffFactor<R> {
    pub fn new(residual: R, variables: Vec<VarId>, whitener: Whitener) -> Self {
        assert_eq!(residual.dim(), whitener.dim(), "whitener size must match the residual");
        Self { residual, variables, whitener }
    }

    /// The unwhitened error at the given values.
    pub fn error(&self, variables: &[&Variable]) -> DVector<f64> {
        let x: Vec<Vec<f64>> = variables.iter().map(|v| v.value.clone()).collect();
        self.residual.evaluate(&x)
    }
}

impl<R: Residual> Factor for AutoDiffFactor<R> {
    fn residual_dim(&self) -> usize {
        self.residual.dim()
    }

    fn variables(&self) -> &[VarId] {
        &self.variables
    }

    fn residual(&self, variables: &[&Variable]) -> DVector<f64> {
        self.whitener.whiten_vector(&self.error(variables))
    }

    fn linearize(&self, variables: &[&Variable]) -> Linearization {
        let n = self.residual.dim();
        let mut x: Vec<Vec<Dual64>> = variables.iter().map(|v| lift(&v.value)).collect();
        let mut error: Option<DVector<f64>> = None;
        let mut jacobians = Vec::with_capacity(variables.len());
        for (i, var) in variables.iter().enumerate() {
            if var.fixed {
                jacobians.push(None);
                continue;
            }
            let k = var.domain.tangent_dim();
            let mut block = DMatrix::zeros(n, k);
            let at_x = x[i].clone();
            for c in 0..k {
                let mut delta = vec![Dual64::from_re(0.0); k];
                delta[c].eps = 1.0;
                x[i] = var.domain.plus(&at_x, &delta);
                let e = self.residual.evaluate(&x);
                for r in 0..n {
                    block[(r, c)] = e[r].eps;
                }
                error.get_or_insert_with(|| e.map(|v| v.re));
            }
            x[i] = at_x;
            jacobians.push(Some(self.whitener.whiten_matrix(&block)));
        }
        let error = error.unwrap_or_else(|| self.error(variables));
        Linearization { residual: self.whitener.whiten_vector(&error), jacobians }
    }

    fn linearize_into(
        &self,
        variables: &[&Variable],
        columns: &[Option<usize>],
        residual: &mut [f64],
        jacobian: &mut [f64],
    ) {
        let n = residual.len();
        let m = if n == 0 { 0 } else { jacobian.len() / n };
        let error = match m {
            0 => self.error(variables),
            1..=4 => dual_pass::<R, 4>(&self.residual, variables, columns, 0, jacobian),
            5..=8 => dual_pass::<R, 8>(&self.residual, variables, columns, 0, jacobian),
            9..=12 => dual_pass::<R, 12>(&self.residual, variables, columns, 0, jacobian),
            13..=16 => dual_pass::<R, 16>(&self.residual, variables, columns, 0, jacobian),
            17..=24 => dual_pass::<R, 24>(&self.residual, variables, columns, 0, jacobian),
            _ => {
                let mut error = None;
                for first in (0..m).step_by(24) {
                    let e = dual_pass::<R, 24>(&self.residual, variables, columns, first, jacobian);
                    error.get_or_insert(e);
                }
                error.expect("m > 0")
            }
        };
        residual.copy_from_slice(error.as_slice());
        self.whitener.whiten_in_place(residual);
        for column in jacobian.chunks_exact_mut(n.max(1)) {
            self.whitener.whiten_in_place(column);
        }
    }

    fn kind(&self) -> &str {
        self.residual.name()
    }
}

/// The sizes of vector dual the fast path is compiled for (see the module docs).
pub const DUAL_SIZES: [usize; 5] = [4, 8, 12, 16, 24];

/// One evaluation of `residual` with `DualSVec64<N>` scalars whose slot `j` is the stacked
/// tangent coordinate `first + j`; writes those columns of the (unwhitened) Jacobian and
/// returns the error.
fn dual_pass<R: Residual, const N: usize>(
    residual: &R,
    variables: &[&Variable],
    columns: &[Option<usize>],
    first: usize,
    jacobian: &mut [f64],
) -> DVector<f64> {
    let window = first..first + N;
    let x: Vec<Vec<DualSVec64<N>>> = variables
        .iter()
        .zip(columns)
        .map(|(var, column)| {
            let value = lift::<DualSVec64<N>>(&var.value);
            let k = var.domain.tangent_dim();
            match column {
                Some(start) if *start < window.end && start + k > window.start => {
                    let delta: Vec<DualSVec64<N>> = (*start..*start + k)
                        .map(|g| {
                            let zero = DualSVec64::from_re(0.0);
                            if window.contains(&g) {
                                zero.derivative(g - first)
                            } else {
                                zero
                            }
                        })
                        .collect();
                    var.domain.plus(&value, &delta)
                }
                _ => value,
            }
        })
        .collect();
    let e = residual.evaluate(&x);
    let n = e.len();
    let m = jacobian.len() / n.max(1);
    let width = N.min(m.saturating_sub(first));
    for (r, v) in e.iter().enumerate() {
        if let Some(d) = &v.eps.0 {
            for j in 0..width {
                jacobian[(first + j) * n + r] = d[j];
            }
        }
    }
    e.map(|v| v.re)
}
