//! Marginalization (`solve::marginalize`): on a linear-Gaussian problem the estimate of the
//! variables that remain after marginalizing others equals the full batch estimate (to numerical
//! precision) — the defining property of the Schur-complement prior — whether the variables are
//! removed at once or in several steps, and with a shared constant parameter in the blanket.
//! Also: the prior is positive semi-definite, has the right rank, and its Jacobians pass the
//! generic check on a manifold blanket.

mod common;

use std::collections::BTreeSet;

use common::PoseBetween;

use nalgebra::{DMatrix, DVector};
use roamfree_core::manifold::{Domain, Scalar};
use roamfree_core::solve::{
    marginalize, optimize, AutoDiffFactor, FactorGraph, Residual, SolverMethod, SolverOptions, VarId, Variable,
    Whitener,
};
use roamfree_core::testing::{check_factor_jacobians, random_point, SampleRng};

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
