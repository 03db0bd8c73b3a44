//! Marginalization (`solve::marginalize`): on a linear-Gaussian problem the estimate of the
//! variables that remain after marginalizing others equals the full batch estimate (to numerical
//! precision) — the defining property of the Schur-complement prior — whether the variables are
//! removed at once or in several steps, and with a shared constant parameter in the blanket.
//! Also: the prior is positive semi-definite, has the right rank, and its Jacobians pass the
//! generic check on a manifold blanket; its hand-written Jacobian equals the automatic one and
//! central differences over random blankets of every domain.

mod common;

use std::collections::BTreeSet;

use common::PoseBetween;

use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use roamfree_core::manifold::{Domain, Scalar};
use roamfree_core::solve::{
    marginalize, marginalize_keeping_first_estimates, optimize, AutoDiffFactor, FactorGraph, LinearPrior, Residual,
    SolverMethod, SolverOptions, VarId, Variable, Whitener,
};
use roamfree_core::testing::{
    check_factor_jacobians, check_hand_written_jacobian, random_increment, random_point, SampleRng,
};

/// e = Σ_i A_i x_i − b over Euclidean variables.
#[derive(Clone)]
struct Linear {
    blocks: Vec<DMatrix<f64>>,
    b: DVector<f64>,
}

impl Residual for Linear {
    fn dim(&self) -> usize {
        self.b.len()
    }
    fn evaluate<T: Scalar>(&self, x: &[Vec<T>]) -> DVector<T> {
        DVector::from_fn(self.b.len(), |r, _| {
            let mut v = T::cst(-self.b[r]);
            for (a, xi) in self.blocks.iter().zip(x) {
                for (c, xc) in xi.iter().enumerate() {
                    v += *xc * T::cst(a[(r, c)]);
                }
            }
            v
        })
    }
    fn name(&self) -> &'static str {
        "LINEAR"
    }
}

struct Chain {
    graph: FactorGraph,
    states: Vec<VarId>,
    parameter: VarId,
}

/// x_0 … x_{n−1} in R², a prior on x_0, odometry x_{k+1} − x_k = u_k, absolute readings of
/// every third state, and readings of x_k[0] + c for a shared constant c (R¹).
fn chain(n: usize, seed: u64) -> Chain {
    let mut rng = SampleRng::new(seed);
    let mut graph = FactorGraph::new();
    let states: Vec<VarId> = (0..n)
        .map(|_| graph.add_variable(Variable::new(Domain::Euclidean(2), rng.normal_vector(2, 3.0), false)))
        .collect();
    let parameter = graph.add_variable(Variable::new(Domain::Euclidean(1), vec![0.0], false));
    let noise = |rng: &mut SampleRng, m: usize| Whitener::from_covariance(&rng.spd_matrix(m, 0.05), m).unwrap();
    let eye = DMatrix::<f64>::identity(2, 2);
    let prior = Linear { blocks: vec![eye.clone()], b: DVector::from_vec(rng.normal_vector(2, 1.0)) };
    let w = noise(&mut rng, 2);
    graph.add_factor(Box::new(AutoDiffFactor::new(prior, vec![states[0]], w)));
    for k in 0..n - 1 {
        let odo = Linear { blocks: vec![-eye.clone(), eye.clone()], b: DVector::from_vec(rng.normal_vector(2, 1.0)) };
        let w = noise(&mut rng, 2);
        graph.add_factor(Box::new(AutoDiffFactor::new(odo, vec![states[k], states[k + 1]], w)));
        if k % 3 == 0 {
            let abs = Linear { blocks: vec![eye.clone()], b: DVector::from_vec(rng.normal_vector(2, 4.0)) };
            let w = noise(&mut rng, 2);
            graph.add_factor(Box::new(AutoDiffFactor::new(abs, vec![states[k + 1]], w)));
        }
        if k % 2 == 0 {
            let with_c = Linear {
                blocks: vec![DMatrix::from_row_slice(1, 2, &[1.0, 0.0]), DMatrix::identity(1, 1)],
                b: DVector::from_vec(rng.normal_vector(1, 2.0)),
            };
            let w = noise(&mut rng, 1);
            graph.add_factor(Box::new(AutoDiffFactor::new(with_c, vec![states[k], parameter], w)));
        }
    }
    Chain { graph, states, parameter }
}

fn solve(graph: &mut FactorGraph) {
    let options = SolverOptions { method: SolverMethod::GaussNewton, max_iterations: 3, ..Default::default() };
    optimize(graph, &options).unwrap();
}

#[test]
fn fixed_lag_estimate_of_the_remaining_variables_equals_the_batch_estimate() {
    for seed in 0..5 {
        let mut batch = chain(30, seed);
        solve(&mut batch.graph);
        for steps in [vec![10], vec![4, 9, 15], vec![1, 2, 3, 20]] {
            let mut lagged = chain(30, seed);
            let mut removed = 0;
            for upto in steps {
                // the smoother solves between slides: linearization points differ from batch,
                // which a linear problem must not notice
                solve(&mut lagged.graph);
                let old: BTreeSet<VarId> = lagged.states[removed..upto].iter().copied().collect();
                let report = marginalize(&mut lagged.graph, &old);
                assert_eq!(report.removed_variables, upto - removed);
                assert!(report.prior.is_some() && report.rank > 0);
                removed = upto;
            }
            solve(&mut lagged.graph);
            for &v in lagged.states[removed..].iter().chain([&lagged.parameter]) {
                let (got, want) = (&lagged.graph.variable(v).value, &batch.graph.variable(v).value);
                for (a, b) in got.iter().zip(want) {
                    assert!((a - b).abs() < 1e-9, "seed {seed}: variable {v}: {got:?} vs batch {want:?}");
                }
            }
            // marginalized variables and their factors are gone
            assert!(lagged.states[..removed].iter().all(|v| !lagged.graph.variables.contains_key(v)));
        }
    }
}

#[test]
fn the_prior_is_psd_of_the_blanket_rank_and_passes_the_jacobian_check_on_manifolds() {
    // an SE3 chain of between factors (tests/common's PoseBetween)
    let mut rng = SampleRng::new(3);
    let mut graph = FactorGraph::new();
    let poses: Vec<VarId> = (0..5)
        .map(|_| graph.add_variable(Variable::new(Domain::SE3, random_point(Domain::SE3, &mut rng), false)))
        .collect();
    for k in 0..4 {
        let f = PoseBetween { z: random_point(Domain::SE3, &mut rng) };
        let w = Whitener::from_covariance(&rng.spd_matrix(6, 0.1), 6).unwrap();
        graph.add_factor(Box::new(AutoDiffFactor::new(f, vec![poses[k], poses[k + 1]], w)));
    }
    // a loop closure from pose 0 to pose 3 makes the blanket of {0, 1} = {2, 3}
    let f = PoseBetween { z: random_point(Domain::SE3, &mut rng) };
    graph.add_factor(Box::new(AutoDiffFactor::new(f, vec![poses[0], poses[3]], Whitener::identity(6))));
    let report = marginalize(&mut graph, &[poses[0], poses[1]].into());
    assert_eq!(report.blanket, vec![poses[2], poses[3]]);
    // 12 blanket dimensions, but the two removed poses absorb the 6 of the gauge: rank 6
    assert_eq!(report.rank, 6);
    let prior = &graph.factors[&report.prior.unwrap()].factor;
    let vars = graph.variables_of(prior.as_ref());
    // move off the linearization point so the ⊟ inside the prior is exercised
    let moved: Vec<Variable> = vars
        .iter()
        .map(|v| Variable::new(v.domain, v.domain.plus(&v.value, &rng.normal_vector(6, 0.2)), false))
        .collect();
    let refs: Vec<&Variable> = moved.iter().collect();
    check_factor_jacobians(prior.as_ref(), &refs, 1e-6).unwrap();
    // and it is a PSD quadratic at the linearization point: JᵀJ has no negative eigenvalue
    let lin = prior.linearize(&vars);
    let j = DMatrix::from_fn(lin.residual.len(), 12, |r, c| lin.jacobians[c / 6].as_ref().unwrap()[(r, c % 6)]);
    assert!((j.transpose() * j).symmetric_eigen().eigenvalues.iter().all(|l| *l > -1e-9));
}

/// An SE3 chain with a prior on pose 0: its first two poses marginalized with first estimates
/// kept, and the rest moved off their values.
fn chain_with_first_estimates(rng: &mut SampleRng) -> (FactorGraph, Vec<VarId>) {
    let mut graph = FactorGraph::new();
    let poses: Vec<VarId> =
        (0..5).map(|_| graph.add_variable(Variable::new(Domain::SE3, random_point(Domain::SE3, rng), false))).collect();
    let anchor = PoseBetween { z: graph.variable(poses[0]).value.clone() };
    let origin = graph.add_variable(Variable::new(Domain::SE3, vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], true));
    graph.add_factor(Box::new(AutoDiffFactor::new(anchor, vec![origin, poses[0]], Whitener::identity(6))));
    for k in 0..4 {
        // readings near the relative poses of the values: a problem near its minimum
        let (a, b) = (&graph.variable(poses[k]).value, &graph.variable(poses[k + 1]).value);
        let relative = Domain::SE3.compose(&Domain::SE3.inverse(a), b);
        let f = PoseBetween { z: Domain::SE3.plus(&relative, &rng.normal_vector(6, 0.05)) };
        let w = Whitener::from_covariance(&rng.spd_matrix(6, 0.1), 6).unwrap();
        graph.add_factor(Box::new(AutoDiffFactor::new(f, vec![poses[k], poses[k + 1]], w)));
    }
    let report = marginalize_keeping_first_estimates(&mut graph, &[poses[0], poses[1]].into());
    assert_eq!(report.blanket, vec![poses[2]]);
    (graph, poses)
}

#[test]
fn first_estimates_are_the_blanket_values_at_marginalization_and_the_jacobians_are_taken_there() {
    let mut rng = SampleRng::new(5);
    let (mut graph, poses) = chain_with_first_estimates(&mut rng);
    // the blanket {2} keeps its value then; the others have none
    let at_marginalization = graph.variable(poses[2]).value.clone();
    assert_eq!(graph.first_estimates.keys().copied().collect::<Vec<_>>(), vec![poses[2]]);
    assert_eq!(graph.first_estimates[&poses[2]], at_marginalization);
    for &p in &poses[2..] {
        let var = graph.variable_mut(p);
        var.value = var.domain.plus(&var.value, &rng.normal_vector(6, 0.1));
    }
    // the factor 2 → 3: Jacobian at (first estimate of 2, current 3), residual at (current 2, 3)
    let (&id, entry) = graph.factors.iter().find(|(_, e)| e.factor.variables() == [poses[2], poses[3]]).unwrap();
    let (lin, _) = graph.linearize_factor(entry);
    let at_first = [Variable::new(Domain::SE3, at_marginalization.clone(), false), graph.variable(poses[3]).clone()];
    let want = entry.factor.linearize(&[&at_first[0], &at_first[1]]);
    let current = entry.factor.residual(&graph.variables_of(entry.factor.as_ref()));
    assert!((&lin.residual - &current).norm() < 1e-12, "residual not at the current values");
    for (got, want) in lin.jacobians.iter().zip(&want.jacobians) {
        assert!((got.as_ref().unwrap() - want.as_ref().unwrap()).norm() < 1e-12, "Jacobian not at the first estimate");
    }
    // and they differ from the Jacobians at the current values (the test can tell them apart)
    let plain = entry.factor.linearize(&graph.variables_of(entry.factor.as_ref()));
    assert!((plain.jacobians[0].as_ref().unwrap() - want.jacobians[0].as_ref().unwrap()).norm() > 1e-3);
    // the factor 3 → 4 touches no first estimate: linearized at the current values
    let (_, other) = graph.factors.iter().find(|(_, e)| e.factor.variables() == [poses[3], poses[4]]).unwrap();
    let (lin, _) = graph.linearize_factor(other);
    let plain = other.factor.linearize(&graph.variables_of(other.factor.as_ref()));
    assert!((lin.jacobians[0].as_ref().unwrap() - plain.jacobians[0].as_ref().unwrap()).norm() < 1e-15);
    // a removed variable takes its first estimate with it
    graph.factors.remove(&id);
    graph.factors.retain(|_, e| !e.factor.variables().contains(&poses[2]));
    graph.remove_variable(poses[2]);
    assert!(graph.first_estimates.is_empty());
}

#[test]
fn a_gauss_newton_step_with_first_estimates_solves_the_first_estimate_normal_equations() {
    // δ = −(J̄ᵀJ̄)⁻¹ J̄ᵀ r(x), J̄ the stacked Jacobians at the first estimates, r at x: built
    // here factor by factor and compared with the solver's one step
    let mut rng = SampleRng::new(8);
    let (mut graph, poses) = chain_with_first_estimates(&mut rng);
    for &p in &poses[2..] {
        let var = graph.variable_mut(p);
        var.value = var.domain.plus(&var.value, &rng.normal_vector(6, 0.05));
    }
    let free = &poses[2..];
    let column = |v: VarId| free.iter().position(|p| *p == v).map(|i| 6 * i);
    let mut h = DMatrix::<f64>::zeros(18, 18);
    let mut g = DVector::<f64>::zeros(18);
    for entry in graph.factors.values() {
        let vars = entry.factor.variables();
        let point: Vec<Variable> = vars
            .iter()
            .map(|v| {
                let var = graph.variable(*v);
                let value = graph.first_estimates.get(v).unwrap_or(&var.value).clone();
                Variable::new(var.domain, value, var.fixed)
            })
            .collect();
        let refs: Vec<&Variable> = point.iter().collect();
        let jac = entry.factor.linearize(&refs).jacobians;
        let r = entry.factor.residual(&graph.variables_of(entry.factor.as_ref()));
        for (va, ja) in vars.iter().zip(&jac) {
            let (Some(a), Some(ja)) = (column(*va), ja) else { continue };
            let mut rows = g.rows_mut(a, 6);
            rows += ja.transpose() * &r;
            for (vb, jb) in vars.iter().zip(&jac) {
                let (Some(b), Some(jb)) = (column(*vb), jb) else { continue };
                let mut view = h.view_mut((a, b), (6, 6));
                view += ja.transpose() * jb;
            }
        }
    }
    let delta = -h.clone().cholesky().unwrap().solve(&g);
    let before: Vec<Vec<f64>> = free.iter().map(|p| graph.variable(*p).value.clone()).collect();
    let options = SolverOptions { method: SolverMethod::GaussNewton, max_iterations: 1, ..Default::default() };
    let stats = optimize(&mut graph, &options).unwrap();
    assert_eq!((stats.iterations, stats.damped_steps), (1, 0), "{stats:?}");
    for (i, p) in free.iter().enumerate() {
        let want = Domain::SE3.plus(&before[i], &delta.as_slice()[6 * i..6 * i + 6]);
        let got = &graph.variable(*p).value;
        for (a, b) in got.iter().zip(&want) {
            assert!((a - b).abs() < 1e-9, "pose {i}: {got:?} vs {want:?}");
        }
    }
}

#[test]
fn first_estimates_change_nothing_on_a_linear_problem() {
    // constant Jacobians: the fixed-lag estimate still equals the batch one
    for seed in 0..3 {
        let mut batch = chain(30, seed);
        solve(&mut batch.graph);
        let mut lagged = chain(30, seed);
        let mut removed = 0;
        for upto in [4, 9, 15] {
            solve(&mut lagged.graph);
            let old: BTreeSet<VarId> = lagged.states[removed..upto].iter().copied().collect();
            marginalize_keeping_first_estimates(&mut lagged.graph, &old);
            removed = upto;
        }
        assert!(!lagged.graph.first_estimates.is_empty());
        solve(&mut lagged.graph);
        for &v in lagged.states[removed..].iter().chain([&lagged.parameter]) {
            let (got, want) = (&lagged.graph.variable(v).value, &batch.graph.variable(v).value);
            for (a, b) in got.iter().zip(want) {
                assert!((a - b).abs() < 1e-9, "seed {seed}: variable {v}: {got:?} vs batch {want:?}");
            }
        }
    }
}

/// Agreement of the prior's hand-written Jacobian with the dual numbers: both exact, so only
/// rounding separates them.
const AGAINST_AUTODIFF: f64 = 1e-9;

/// A prior `A (x ⊟ x̄) + b` over a random blanket of every domain (seeded), its values moved
/// off the linearization point by up to `max_angle` radians on rotations (0: at it, where
/// `log` and `J_r⁻¹` take their series), the variable `fixed` (if any) held fixed.
fn random_prior(seed: u64, max_angle: f64, fixed: Option<usize>) -> (AutoDiffFactor<LinearPrior>, Vec<Variable>) {
    let mut rng = SampleRng::new(seed);
    let all = [Domain::SE3, Domain::SO3, Domain::SE2, Domain::Euclidean(1), Domain::Euclidean(3)];
    let count = 1 + (rng.next_u64() % 4) as usize;
    let domains: Vec<Domain> = (0..count).map(|_| all[(rng.next_u64() % all.len() as u64) as usize]).collect();
    let linearization_point: Vec<Vec<f64>> = domains.iter().map(|&d| random_point(d, &mut rng)).collect();
    let n: usize = domains.iter().map(|d| d.tangent_dim()).sum();
    let rows = 1 + (rng.next_u64() % n as u64) as usize;
    let a = DMatrix::from_fn(rows, n, |_, _| rng.range(-2.0, 2.0));
    let b = DVector::from_fn(rows, |_, _| rng.range(-1.0, 1.0));
    let variables: Vec<Variable> = domains
        .iter()
        .zip(&linearization_point)
        .enumerate()
        .map(|(i, (&d, x0))| {
            let step =
                if max_angle == 0.0 { vec![0.0; d.tangent_dim()] } else { random_increment(d, &mut rng, max_angle) };
            Variable::new(d, d.plus(x0, &step), fixed == Some(i))
        })
        .collect();
    let prior = LinearPrior { domains, linearization_point, a, b };
    (AutoDiffFactor::new(prior, (0..count).collect(), Whitener::identity(rows)), variables)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn the_priors_hand_written_jacobian_matches_autodiff_and_finite_differences(
        seed in any::<u64>(),
        max_angle in prop_oneof![Just(0.0), 1e-6..1e-3, 0.1..3.0f64],
        fixed in prop_oneof![Just(None), (0usize..4).prop_map(Some)],
    ) {
        let (factor, variables) = random_prior(seed, max_angle, fixed);
        let refs: Vec<&Variable> = variables.iter().collect();
        check_hand_written_jacobian(&factor, &refs, AGAINST_AUTODIFF).unwrap();
        check_factor_jacobians(&factor, &refs, 1e-6).unwrap();
    }
}
