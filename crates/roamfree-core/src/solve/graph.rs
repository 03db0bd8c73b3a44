//! The container the solver works on: variables and factors, each under a stable id.
//!
//! Ids are never reused, so that a factor's variable list stays meaningful while other
//! variables come and go (the sliding window removes old ones).
//!
//! A factor entry may carry a [`RobustKernel`]: then its cost term is `½ ρ(‖r‖²)` and the
//! solver sees its linearization reweighted by `√ρ'` ([`FactorEntry::linearize`]); the factor
//! itself stays a plain least-squares factor (see [`super::robust`]).
//!
//! A variable may carry a **first estimate** ([`FactorGraph::first_estimates`]): the value at
//! which a marginal prior was linearized for it. Every factor touching it is then linearized with
//! its Jacobian at that value and its residual at the current one (first-estimate Jacobians, see
//! [`super::marginalize`]).

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;

use crate::manifold::Domain;

use super::factor::{Factor, Linearization};
use super::robust::{self, RobustKernel};

pub type VarId = usize;
pub type FactorId = usize;

/// A state variable: a point of its domain, estimated unless `fixed`.
#[derive(Clone, Debug)]
pub struct Variable {
    pub domain: Domain,
    pub value: Vec<f64>,
    pub fixed: bool,
}

impl Variable {
    pub fn new(domain: Domain, value: Vec<f64>, fixed: bool) -> Self {
        debug_assert_eq!(value.len(), domain.ambient_dim());
        Self { domain, value, fixed }
    }
}

#[derive(Clone)]
pub struct FactorEntry {
    /// Shared, so that a snapshot of the graph for a solve in another thread costs one
    /// reference count per factor.
    pub factor: Arc<dyn Factor>,
    /// Disabled factors stay in the graph but do not enter the cost.
    pub enabled: bool,
    /// Robust kernel of this factor's cost term; `None` is least squares.
    pub robust: Option<RobustKernel>,
}

impl FactorEntry {
    /// The linearization the solver uses — the factor's, reweighted by its kernel if any — and
    /// the factor's cost term there (from the same residual evaluation).
    pub fn linearize(&self, variables: &[&Variable]) -> (Linearization, f64) {
        let mut linearization = self.factor.linearize(variables);
        let cost = robust::cost_term(self.robust.as_ref(), &linearization.residual);
        if let Some(kernel) = &self.robust {
            kernel.reweight(&mut linearization);
        }
        (linearization, cost)
    }

    /// [`Self::linearize`] with the Jacobian taken at `jacobian_point` (first estimates) and
    /// the residual, cost and robust weight at `variables`.
    pub fn linearize_at(&self, variables: &[&Variable], jacobian_point: Option<&[Variable]>) -> (Linearization, f64) {
        let Some(point) = jacobian_point else { return self.linearize(variables) };
        let refs: Vec<&Variable> = point.iter().collect();
        let mut linearization = self.factor.linearize(&refs);
        linearization.residual = self.factor.residual(variables);
        let cost = robust::cost_term(self.robust.as_ref(), &linearization.residual);
        if let Some(kernel) = &self.robust {
            kernel.reweight(&mut linearization);
        }
        (linearization, cost)
    }

    /// This factor's cost term, `½ ρ(‖r‖²)` (`½ ‖r‖²` without a kernel).
    pub fn cost(&self, variables: &[&Variable]) -> f64 {
        robust::cost_term(self.robust.as_ref(), &self.factor.residual(variables))
    }
}

#[derive(Default, Clone)]
pub struct FactorGraph {
    pub variables: BTreeMap<VarId, Variable>,
    pub factors: BTreeMap<FactorId, FactorEntry>,
    /// The value each variable in a marginal prior's blanket had when the first such prior was
    /// linearized, if first-estimate Jacobians are on (see [`super::marginalize`]).
    pub first_estimates: BTreeMap<VarId, Vec<f64>>,
    next_variable: VarId,
    next_factor: FactorId,
}

impl FactorGraph {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn add_variable(&mut self, variable: Variable) -> VarId {
        let id = self.next_variable;
        self.next_variable += 1;
        self.variables.insert(id, variable);
        id
    }

    /// Add a factor; every variable it names must exist.
    pub fn add_factor(&mut self, factor: Box<dyn Factor>) -> FactorId {
        self.add_factor_with(factor, None, true)
    }

    /// Add a factor with its robust kernel and whether it enters the cost (one insertion).
    pub fn add_factor_with(
        &mut self,
        factor: Box<dyn Factor>,
        robust: Option<RobustKernel>,
        enabled: bool,
    ) -> FactorId {
        debug_assert!(factor.variables().iter().all(|v| self.variables.contains_key(v)));
        let id = self.next_factor;
        self.next_factor += 1;
        self.factors.insert(id, FactorEntry { factor: Arc::from(factor), enabled, robust });
        id
    }

    /// Give a factor a robust kernel (or take it away with `None`).
    pub fn set_robust_kernel(&mut self, id: FactorId, kernel: Option<RobustKernel>) {
        self.factors.get_mut(&id).expect("unknown factor id").robust = kernel;
    }

    pub fn variable(&self, id: VarId) -> &Variable {
        &self.variables[&id]
    }

    pub fn variable_mut(&mut self, id: VarId) -> &mut Variable {
        self.variables.get_mut(&id).expect("unknown variable id")
    }

    /// The variables of a factor, in the factor's order.
    pub fn variables_of(&self, factor: &dyn Factor) -> Vec<&Variable> {
        factor.variables().iter().map(|id| &self.variables[id]).collect()
    }

    /// Copy the values of `other`'s variables into the ones of this graph that still exist, are
    /// still free (the user may have fixed or removed some meanwhile) and are not in `skip`.
    pub fn update_values_from(&mut self, other: &FactorGraph, skip: &BTreeSet<VarId>) {
        for (id, var) in &other.variables {
            if let Some(mine) = self.variables.get_mut(id) {
                if !mine.fixed && !var.fixed && !skip.contains(id) {
                    mine.value.clone_from(&var.value);
                }
            }
        }
    }

    /// Take a variable out; no factor may name it any more.
    pub fn remove_variable(&mut self, id: VarId) -> Option<Variable> {
        self.first_estimates.remove(&id);
        self.variables.remove(&id)
    }

    /// A factor's linearization as the solver sees it: Jacobians at the first estimates where
    /// its variables have them ([`Self::jacobian_point_of`]), the rest at the current values.
    pub fn linearize_factor(&self, entry: &FactorEntry) -> (Linearization, f64) {
        let point = self.jacobian_point_of(entry.factor.as_ref());
        entry.linearize_at(&self.variables_of(entry.factor.as_ref()), point.as_deref())
    }

    /// The variables of a factor at which its Jacobian is taken: the first estimate where a
    /// variable has one (`None` if none of them has: then the current values, as in
    /// [`Self::variables_of`]).
    pub fn jacobian_point_of(&self, factor: &dyn Factor) -> Option<Vec<Variable>> {
        if self.first_estimates.is_empty() || !factor.variables().iter().any(|v| self.first_estimates.contains_key(v)) {
            return None;
        }
        Some(
            factor
                .variables()
                .iter()
                .map(|id| {
                    let var = &self.variables[id];
                    match self.first_estimates.get(id) {
                        Some(first) => Variable { value: first.clone(), ..var.clone() },
                        None => var.clone(),
                    }
                })
                .collect(),
        )
    }

    /// Whether a factor enters the cost.
    pub fn set_enabled(&mut self, id: FactorId, enabled: bool) {
        if let Some(entry) = self.factors.get_mut(&id) {
            entry.enabled = enabled;
        }
    }

    /// `F(x) = ½ Σ ρ_k(‖r_k‖²)` over the enabled factors (ρ_k(s) = s without a kernel).
    pub fn cost(&self) -> f64 {
        self.factors.values().filter(|e| e.enabled).map(|e| e.cost(&self.variables_of(e.factor.as_ref()))).sum()
    }
}
