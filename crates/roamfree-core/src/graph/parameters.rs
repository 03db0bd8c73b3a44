//! Calibration parameters by name: constant ones (one variable each), time-varying ones (samples
//! created as readings need them; see [`crate::params`]), the nominal placeholders a sensor
//! starts with, and shared names (several names for one parameter).
//!
//! A name denotes either a constant (its variable) or a time-varying parameter (its samples);
//! what a factor takes for a name at time t is a [`Slot`]: the variables and weights of the
//! samples around t (one variable of weight 1 for a constant).

use std::collections::{BTreeMap, BTreeSet};

use crate::manifold::Domain;
use crate::params::{self, PriorResidual, ProcessModel, ProcessResidual, TimeVaryingParameter};
use crate::sensors::Slot;
use crate::solve::{AutoDiffFactor, FactorGraph, VarId, Variable, Whitener};

#[derive(Default)]
pub struct ParameterTable {
    constants: BTreeMap<String, VarId>,
    /// Parameters standing at their sensor's nominal value, not added by the user.
    placeholders: BTreeSet<String>,
    varying: Vec<TimeVaryingParameter>,
    varying_names: BTreeMap<String, usize>,
}

impl ParameterTable {
    /// Whether a parameter of this name exists (constant or time-varying).
    pub fn contains(&self, name: &str) -> bool {
        self.constants.contains_key(name) || self.varying_names.contains_key(name)
    }

    /// The variable of a constant parameter.
    pub fn constant(&self, name: &str) -> Option<VarId> {
        self.constants.get(name).copied()
    }

    pub fn time_varying(&self, name: &str) -> Option<&TimeVaryingParameter> {
        self.varying_names.get(name).map(|&k| &self.varying[k])
    }

    pub(super) fn time_varying_mut(&mut self, name: &str) -> Option<&mut TimeVaryingParameter> {
        self.varying_names.get(name).map(|&k| &mut self.varying[k])
    }

    pub fn is_placeholder(&self, name: &str) -> bool {
        self.placeholders.contains(name)
    }

    /// All names, sorted.
    pub fn names(&self) -> Vec<String> {
        let mut names: Vec<String> = self.constants.keys().chain(self.varying_names.keys()).cloned().collect();
        names.sort();
        names
    }

    /// The variables behind a name: its variable, or the samples that exist.
    pub fn variables(&self, name: &str) -> Vec<VarId> {
        match (self.constants.get(name), self.time_varying(name)) {
            (Some(&id), _) => vec![id],
            (None, Some(p)) => p.samples.values().copied().collect(),
            (None, None) => Vec::new(),
        }
    }

    /// The parameter a variable belongs to (the first of its names, when shared), with the
    /// time of the sample for a time-varying one.
    pub fn owner_of(&self, id: VarId) -> Option<(String, Option<f64>)> {
        if let Some((name, _)) = self.constants.iter().find(|&(_, &v)| v == id) {
            return Some((name.clone(), None));
        }
        self.varying_names.iter().find_map(|(name, &k)| {
            let p = &self.varying[k];
            p.samples.iter().find(|&(_, &v)| v == id).map(|(&j, _)| (name.clone(), Some(p.sample_time(j))))
        })
    }

    /// The domain of a parameter, if it exists.
    pub fn domain(&self, name: &str, factors: &FactorGraph) -> Option<Domain> {
        match (self.constants.get(name), self.time_varying(name)) {
            (Some(&id), _) => Some(factors.variable(id).domain),
            (None, Some(p)) => Some(p.domain),
            (None, None) => None,
        }
    }

    pub(super) fn add_constant(&mut self, name: &str, id: VarId) {
        self.constants.insert(name.to_string(), id);
    }

    pub(super) fn add_placeholder(&mut self, name: &str, id: VarId) {
        self.add_constant(name, id);
        self.placeholders.insert(name.to_string());
    }

    /// The user has added a parameter that stood at its nominal value.
    pub(super) fn clear_placeholder(&mut self, name: &str) {
        self.placeholders.remove(name);
    }

    /// Let `alias` denote what `target` denotes, constant or time-varying.
    pub(super) fn alias(&mut self, alias: &str, target: &str) {
        if let Some(&id) = self.constants.get(target) {
            self.varying_names.remove(alias);
            self.constants.insert(alias.to_string(), id);
        } else if let Some(&k) = self.varying_names.get(target) {
            self.constants.remove(alias);
            self.varying_names.insert(alias.to_string(), k);
        }
        self.placeholders.remove(alias);
    }

    /// Make `name` time-varying (replacing a constant of that name, which must not be in use).
    pub(super) fn add_time_varying(&mut self, name: &str, parameter: TimeVaryingParameter) {
        self.constants.remove(name);
        self.placeholders.remove(name);
        self.varying.push(parameter);
        self.varying_names.insert(name.to_string(), self.varying.len() - 1);
    }

    /// Value of `name` at time `t`, from the samples that exist (a time-varying parameter with no
    /// sample near t gives its initial value there).
    pub fn value_at(&self, name: &str, t: f64, factors: &FactorGraph) -> Option<Vec<f64>> {
        if let Some(&id) = self.constants.get(name) {
            return Some(factors.variable(id).value.clone());
        }
        let p = self.time_varying(name)?;
        let present: Vec<(i64, f64)> = p.weights(t).into_iter().filter(|(k, _)| p.samples.contains_key(k)).collect();
        if present.is_empty() {
            return Some(p.initial.clone());
        }
        let total: f64 = present.iter().map(|(_, w)| w).sum();
        let values: Vec<&[f64]> =
            present.iter().map(|(k, _)| factors.variable(p.samples[k]).value.as_slice()).collect();
        let weights: Vec<f64> = present.iter().map(|(_, w)| w / total).collect();
        Some(params::combine(p.domain, &values, &weights))
    }

    /// What a factor takes for `name` at time `t`: the slot and its variables, creating the
    /// samples it lacks (each starting from its nearest existing sample) and their process
    /// factors. `None` if the name does not exist.
    pub(super) fn slot(&mut self, name: &str, t: f64, factors: &mut FactorGraph) -> Option<(Slot, Vec<VarId>)> {
        if let Some(&id) = self.constants.get(name) {
            return Some((Slot { domain: factors.variable(id).domain, weights: vec![1.0] }, vec![id]));
        }
        let k_param = *self.varying_names.get(name)?;
        let weights = self.varying[k_param].weights(t);
        let ids = weights.iter().map(|&(k, _)| self.sample(k_param, k, factors)).collect();
        let slot = Slot { domain: self.varying[k_param].domain, weights: weights.iter().map(|w| w.1).collect() };
        Some((slot, ids))
    }

    /// Sample `k` of time-varying parameter `k_param`, created if missing.
    fn sample(&mut self, k_param: usize, k: i64, factors: &mut FactorGraph) -> VarId {
        if let Some(&id) = self.varying[k_param].samples.get(&k) {
            return id;
        }
        let p = &self.varying[k_param];
        let before = p.samples.range(..k).next_back();
        let after = p.samples.range(k..).next();
        let nearest = match (before, after) {
            (Some(b), Some(a)) => Some(if k - b.0 <= a.0 - k { *b.1 } else { *a.1 }),
            (Some(b), None) => Some(*b.1),
            (None, Some(a)) => Some(*a.1),
            (None, None) => None,
        };
        let value = nearest.map_or_else(|| p.initial.clone(), |id| factors.variable(id).value.clone());
        let first = p.samples.is_empty();
        let id = factors.add_variable(Variable::new(p.domain, value, p.fixed));
        self.varying[k_param].samples.insert(k, id);
        if let (true, ProcessModel::GaussMarkov { sigma, .. }) = (first, &self.varying[k_param].process) {
            // the process starts in its stationary distribution N(μ, Σ)
            let p = &self.varying[k_param];
            let whitener = Whitener::from_covariance(sigma, p.domain.tangent_dim()).expect("checked on creation");
            let prior = PriorResidual { domain: p.domain, prior: p.initial.clone(), weights: vec![1.0] };
            factors.add_factor(Box::new(AutoDiffFactor::new(prior, vec![id], whitener)));
        }
        for pair in [k - 1, k] {
            self.link_samples(k_param, pair, factors);
        }
        id
    }

    /// The process factor between samples `k` and `k + 1`, once both exist.
    fn link_samples(&mut self, k_param: usize, k: i64, factors: &mut FactorGraph) {
        let p = &self.varying[k_param];
        let (Some(&a), Some(&b)) = (p.samples.get(&k), p.samples.get(&(k + 1))) else { return };
        if p.linked.contains(&k) {
            return;
        }
        let dt = p.spacing();
        let (gauss_markov, cov) = match &p.process {
            ProcessModel::None => return,
            ProcessModel::RandomWalk { q } => (None, q * dt),
            ProcessModel::GaussMarkov { tau, sigma } => {
                let phi = (-dt / tau).exp();
                (Some((p.initial.clone(), phi)), sigma * (1.0 - phi * phi))
            }
        };
        let residual = ProcessResidual { domain: p.domain, gauss_markov };
        let whitener =
            Whitener::from_covariance(&cov, p.domain.tangent_dim()).expect("process covariance checked on creation");
        factors.add_factor(Box::new(AutoDiffFactor::new(residual, vec![a, b], whitener)));
        self.varying[k_param].linked.insert(k);
    }

    /// The samples no reading at or after `start` can reach any more (their support ends before
    /// it), taken out of their parameters.
    pub(super) fn split_off_samples_before(&mut self, start: f64) -> BTreeSet<VarId> {
        let mut old = BTreeSet::new();
        for p in &mut self.varying {
            let support = p.support();
            let gone: Vec<i64> = p.samples.keys().copied().filter(|&k| p.sample_time(k) + support < start).collect();
            for k in gone {
                old.insert(p.samples.remove(&k).expect("listed above"));
            }
        }
        old
    }

    /// The samples of every time-varying parameter, (times, values), for reports.
    pub fn samples(&self, name: &str, factors: &FactorGraph) -> Option<(Vec<f64>, Vec<Vec<f64>>)> {
        let p = self.time_varying(name)?;
        Some(p.samples.iter().map(|(&k, &id)| (p.sample_time(k), factors.variable(id).value.clone())).unzip())
    }
}
