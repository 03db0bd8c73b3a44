//! The container the solver works on: variables and factors, each under a stable id.
//!
//! Ids are never reused, so that a factor's variable list stays meaningful while other
//! variables come and go (the sliding window removes old ones).

use std::collections::BTreeMap;
use std::sync::Arc;

use crate::manifold::Domain;

use super::factor::Factor;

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
}

#[derive(Default, Clone)]
pub struct FactorGraph {
    pub variables: BTreeMap<VarId, Variable>,
    pub factors: BTreeMap<FactorId, FactorEntry>,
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
        debug_assert!(factor.variables().iter().all(|v| self.variables.contains_key(v)));
        let id = self.next_factor;
        self.next_factor += 1;
        self.factors.insert(id, FactorEntry { factor: Arc::from(factor), enabled: true });
        id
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

    /// Copy the values of `other`'s variables into the ones of this graph that still exist and
    /// are still free (the user may have fixed or removed some meanwhile).
    pub fn update_values_from(&mut self, other: &FactorGraph) {
        for (id, var) in &other.variables {
            if let Some(mine) = self.variables.get_mut(id) {
                if !mine.fixed && !var.fixed {
                    mine.value.clone_from(&var.value);
                }
            }
        }
    }

    /// `F(x) = ½ Σ ‖r_k‖²` over the enabled factors.
    pub fn cost(&self) -> f64 {
        self.factors
            .values()
            .filter(|e| e.enabled)
            .map(|e| 0.5 * e.factor.residual(&self.variables_of(e.factor.as_ref())).norm_squared())
            .sum()
    }
}
