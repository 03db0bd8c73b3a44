//! Factors (the hyperedges of the graph) and their linearization by automatic differentiation.
//!
//! A [`Factor`] is all the solver sees of a measurement: its residual dimension, the variables
//! it touches and `linearize`, which returns the whitened residual `r = L⁻¹ e(x)` and, for each
//! variable that is not fixed, the Jacobian block `∂r/∂δ` at `δ = 0` of `r(x ⊞ δ)` — the
//! derivative in the tangent space of the variable, which is what the update `x ← x ⊞ δ` needs.
//!
//! [`Residual`] is the one thing a model author writes: the error function, generic over the
//! scalar. [`AutoDiffFactor`] turns it into a [`Factor`] by forward-mode AD with `num-dual`:
//! one evaluation with `Dual64` scalars per tangent coordinate of each free variable, seeding
//! the derivative of `δ_c` with 1, so that Jacobians are exact to machine precision.
//! [`Factor::linearize`] returns the blocks as matrices; [`Factor::linearize_into`], what the
//! solver calls, writes them into its stacked buffer and whitens in place (no matrix per block,
//! no matrix product), with the same numbers to rounding.
//!
//! A [`Residual`] may also give its Jacobian by hand ([`Residual::jacobian_into`]); then
//! [`AutoDiffFactor`] uses it and keeps the dual-number passes as the fallback for the cases it
//! declines ([`AutoDiffFactor::linearize_autodiff`] is the reference the tests compare it with).
//!
//! *Why not one pass of vector duals.* `num-dual`'s `DualSVec64<N>` carries N tangent
//! directions at once, but measured on the diff-drive edge (14 free coordinates) one pass with
//! N = 16 costs 1.6× the 14 `Dual64` passes, and N = 4, 8, 12 cost as much per column as
//! `Dual64`: its derivative part is an `Option` of an N-vector moved by value through every
//! operation, so the work per column does not shrink with N (bench/RESULTS.md).

use nalgebra::{DMatrix, DVector};
use num_dual::Dual64;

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
    /// The tangent coordinates the residual never depends on, whatever the values, as pairs
    /// (index in [`Factor::variables`], coordinate): their Jacobian columns are identically
    /// zero, and the solver leaves them out of the pattern of the normal equations (a planar
    /// scanner and a landmark's height). The default: none.
    fn unread_coordinates(&self) -> Vec<(usize, usize)> {
        Vec::new()
    }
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
    /// An optional hand-written Jacobian, which must equal the automatic one. At the ambient
    /// values `x`, write `e(x)` into `error` and add `∂e/∂δ_i` (the tangent-space Jacobian of
    /// variable i, as [`Factor::linearize_into`] lays it out: n × m column-major, `+=`) at
    /// column `columns[i]` for every variable with `Some`. Return `false`, having written
    /// nothing, where there is none for this instance: the factor then differentiates
    /// [`Residual::evaluate`] automatically.
    fn jacobian_into(
        &self,
        _x: &[&[f64]],
        _columns: &[Option<usize>],
        _error: &mut [f64],
        _jacobian: &mut [f64],
    ) -> bool {
        false
    }
    /// [`Factor::unread_coordinates`] of the factor built on this error function.
    fn unread_coordinates(&self) -> Vec<(usize, usize)> {
        Vec::new()
    }
}

/// Variables per factor whose lists [`with_values`] keeps on the stack (a cost evaluation and a
/// linearization make them once per factor).
const ON_STACK: usize = 8;

/// `f` of the variables' values, listed on the stack for up to [`ON_STACK`] variables.
fn with_values<T>(variables: &[&Variable], f: impl FnOnce(&[&[f64]]) -> T) -> T {
    if variables.len() > ON_STACK {
        let values: Vec<&[f64]> = variables.iter().map(|v| v.value.as_slice()).collect();
        return f(&values);
    }
    let mut values: [&[f64]; ON_STACK] = [&[]; ON_STACK];
    for (slot, v) in values.iter_mut().zip(variables) {
        *slot = &v.value;
    }
    f(&values[..variables.len()])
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
        // the hand-written path with no free column is the error alone, and cheaper to evaluate
        // than the generic error function where it exists
        let mut residual = DVector::zeros(self.residual.dim());
        let written = with_values(variables, |values| {
            let none = [None; ON_STACK];
            let heap;
            let columns: &[Option<usize>] = match none.get(..values.len()) {
                Some(columns) => columns,
                None => {
                    heap = vec![None; values.len()];
                    &heap
                }
            };
            self.residual.jacobian_into(values, columns, residual.as_mut_slice(), &mut [])
        });
        if written {
            self.whitener.whiten_in_place(residual.as_mut_slice());
            return residual;
        }
        self.whitener.whiten_vector(&self.error(variables))
    }

    fn linearize(&self, variables: &[&Variable]) -> Linearization {
        // one layout per free variable (no shared columns), then split into blocks
        let n = self.residual.dim();
        let mut columns = Vec::with_capacity(variables.len());
        let mut m = 0;
        for var in variables {
            columns.push((!var.fixed).then_some(m));
            m += if var.fixed { 0 } else { var.domain.tangent_dim() };
        }
        let mut residual = DVector::zeros(n);
        let mut jacobian = vec![0.0; n * m];
        self.linearize_into(variables, &columns, residual.as_mut_slice(), &mut jacobian);
        let jacobians = variables
            .iter()
            .zip(&columns)
            .map(|(var, column)| {
                column.map(|first| {
                    let k = var.domain.tangent_dim();
                    DMatrix::from_column_slice(n, k, &jacobian[first * n..(first + k) * n])
                })
            })
            .collect();
        Linearization { residual, jacobians }
    }

    fn linearize_into(
        &self,
        variables: &[&Variable],
        columns: &[Option<usize>],
        residual: &mut [f64],
        jacobian: &mut [f64],
    ) {
        if with_values(variables, |values| self.residual.jacobian_into(values, columns, residual, jacobian)) {
            self.whiten_into(residual, jacobian);
        } else {
            self.autodiff_into(variables, columns, residual, jacobian);
        }
    }

    fn kind(&self) -> &str {
        self.residual.name()
    }

    fn unread_coordinates(&self) -> Vec<(usize, usize)> {
        self.residual.unread_coordinates()
    }
}

impl<R: Residual> AutoDiffFactor<R> {
    /// [`Factor::linearize_into`] by automatic differentiation only (one `Dual64` pass per free
    /// tangent coordinate), whatever [`Residual::jacobian_into`] offers.
    pub fn autodiff_into(
        &self,
        variables: &[&Variable],
        columns: &[Option<usize>],
        residual: &mut [f64],
        jacobian: &mut [f64],
    ) {
        let n = residual.len();
        let mut x: Vec<Vec<Dual64>> = variables.iter().map(|v| lift(&v.value)).collect();
        let mut error: Option<DVector<f64>> = None;
        let mut delta: Vec<Dual64> = Vec::with_capacity(6);
        for (i, (var, column)) in variables.iter().zip(columns).enumerate() {
            let Some(first) = *column else { continue };
            let k = var.domain.tangent_dim();
            let at_x = std::mem::take(&mut x[i]);
            for c in 0..k {
                delta.clear();
                delta.resize(k, Dual64::from_re(0.0));
                delta[c].eps = 1.0;
                x[i] = var.domain.plus(&at_x, &delta);
                let e = self.residual.evaluate(&x);
                // `+=`: a variable named twice shares its columns, and its blocks add up
                for (out, v) in jacobian[(first + c) * n..(first + c + 1) * n].iter_mut().zip(e.iter()) {
                    *out += v.eps;
                }
                error.get_or_insert_with(|| e.map(|v| v.re));
            }
            x[i] = at_x;
        }
        let error = error.unwrap_or_else(|| self.error(variables));
        residual.copy_from_slice(error.as_slice());
        self.whiten_into(residual, jacobian);
    }

    /// [`Factor::linearize`] by automatic differentiation only: the reference a hand-written
    /// [`Residual::jacobian_into`] is tested against.
    pub fn linearize_autodiff(&self, variables: &[&Variable]) -> Linearization {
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

    fn whiten_into(&self, residual: &mut [f64], jacobian: &mut [f64]) {
        self.whitener.whiten_in_place(residual);
        for column in jacobian.chunks_exact_mut(residual.len().max(1)) {
            self.whitener.whiten_in_place(column);
        }
    }
}
