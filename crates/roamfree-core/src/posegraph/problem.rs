//! A pose-graph problem: one variable per g2o vertex, one relative-pose factor per edge, solved
//! by the solver layer.
//!
//! ```text
//!   minimise  F(X) = ½ Σ_(i,j) e_ijᵀ Ω_ij e_ij,    e_ij = Log(Z_ij⁻¹ X_i⁻¹ X_j)   (see [`super::between`])
//! ```
//!
//! over the free poses. The cost is invariant to moving every pose by the same rigid motion;
//! that gauge freedom is removed by holding the **first vertex of the file** fixed at its
//! initial value (or, if the file has `FIX` lines, the vertices they list). `F` is GTSAM's
//! `graph.error()` for the same file (without the prior GTSAM users add for the gauge).
//!
//! The problem builds a [`FactorGraph`] and hands it to a [`Solver`] it keeps, so that the
//! symbolic analysis of the normal equations is reused between calls to [`PoseGraph::optimize`].

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Matrix3, Matrix6};

use crate::solve::optimizer::Solver;
use crate::solve::{Factor, FactorGraph, SolveError, SolveStats, SolverOptions, VarId, Variable};

use super::between::{Between2, Between3};
use super::g2o::{self, G2oError, G2oGraph, PoseKind};
use super::information::{square_root, IndefiniteInformation, InformationError};

#[derive(Debug, thiserror::Error)]
pub enum PoseGraphError {
    #[error(transparent)]
    File(#[from] G2oError),
    #[error(
        "line {line}: edge {from} -> {to}: {reason}; {count} of {edges} edges are affected (the \
         indefinite-information option NEAREST_PSD or BLOCK_DIAGONAL repairs them)"
    )]
    Information { line: usize, from: usize, to: usize, reason: InformationError, count: usize, edges: usize },
}

/// How to build the problem from a file.
#[derive(Clone, Copy, Debug, Default)]
pub struct PoseGraphOptions {
    pub indefinite_information: IndefiniteInformation,
}

pub struct PoseGraph {
    source: G2oGraph,
    /// Solver variable of each vertex, in file order.
    variables: Vec<VarId>,
    graph: FactorGraph,
    solver: Solver,
    /// Edges whose information matrix was not positive definite and was repaired.
    repaired_edges: usize,
}

impl PoseGraph {
    /// Read a g2o file and build the problem.
    pub fn load(path: impl AsRef<Path>, options: &PoseGraphOptions) -> Result<Self, PoseGraphError> {
        Self::from_g2o(g2o::read(path)?, options)
    }

    /// Build the problem from a parsed graph; its vertex values are the initial values.
    pub fn from_g2o(source: G2oGraph, options: &PoseGraphOptions) -> Result<Self, PoseGraphError> {
        let domain = source.kind.domain();
        let fixed: Vec<usize> =
            if source.fixed.is_empty() { vec![source.vertices[0].id] } else { source.fixed.clone() };
        let mut graph = FactorGraph::new();
        let mut by_id: HashMap<usize, VarId> = HashMap::with_capacity(source.vertices.len());
        let mut variables = Vec::with_capacity(source.vertices.len());
        for v in &source.vertices {
            let var = graph.add_variable(Variable::new(domain, v.value.clone(), fixed.contains(&v.id)));
            by_id.insert(v.id, var);
            variables.push(var);
        }
        let (mut repaired_edges, mut first_failure, mut failures) = (0, None, 0);
        let translation_dim = source.kind.translation_dim();
        for e in &source.edges {
            let (i, j) = (by_id[&e.from], by_id[&e.to]);
            let factor: Result<(Box<dyn Factor>, bool), InformationError> = match source.kind {
                PoseKind::Planar => {
                    let omega = Matrix3::from_iterator(e.information.iter().copied());
                    square_root(&omega, translation_dim, options.indefinite_information).map(|(w, repaired)| {
                        let z = [e.measurement[0], e.measurement[1], e.measurement[2]];
                        (Box::new(Between2::new(i, j, z, w)) as Box<dyn Factor>, repaired)
                    })
                }
                PoseKind::Spatial => {
                    let omega = Matrix6::from_iterator(e.information.iter().copied());
                    square_root(&omega, translation_dim, options.indefinite_information).map(|(w, repaired)| {
                        (Box::new(Between3::new(i, j, &e.measurement, w)) as Box<dyn Factor>, repaired)
                    })
                }
            };
            match factor {
                Ok((factor, repaired)) => {
                    graph.add_factor(factor);
                    repaired_edges += usize::from(repaired);
                }
                Err(reason) => {
                    failures += 1;
                    first_failure.get_or_insert((e.line, e.from, e.to, reason));
                }
            }
        }
        if let Some((line, from, to, reason)) = first_failure {
            return Err(PoseGraphError::Information {
                line,
                from,
                to,
                reason,
                count: failures,
                edges: source.edges.len(),
            });
        }
        Ok(Self { source, variables, graph, solver: Solver::new(), repaired_edges })
    }

    pub fn kind(&self) -> PoseKind {
        self.source.kind
    }

    /// The graph as read (vertex values are the initial ones).
    pub fn source(&self) -> &G2oGraph {
        &self.source
    }

    pub fn vertex_count(&self) -> usize {
        self.variables.len()
    }

    pub fn edge_count(&self) -> usize {
        self.source.edges.len()
    }

    /// Ids of the vertices held fixed.
    pub fn fixed_ids(&self) -> Vec<usize> {
        self.source
            .vertices
            .iter()
            .zip(&self.variables)
            .filter(|(_, var)| self.graph.variable(**var).fixed)
            .map(|(v, _)| v.id)
            .collect()
    }

    /// How many edges had an information matrix that was not positive definite (repaired
    /// under [`PoseGraphOptions::indefinite_information`]).
    pub fn repaired_edges(&self) -> usize {
        self.repaired_edges
    }

    /// The solver graph (one variable per vertex, in file order; one factor per edge).
    pub fn factor_graph(&self) -> &FactorGraph {
        &self.graph
    }

    /// `F(X) = ½ Σ eᵀ Ω e` at the current poses.
    pub fn cost(&self) -> f64 {
        self.graph.cost()
    }

    /// Minimise `F` from the current poses. On error the poses are left as they were.
    pub fn optimize(&mut self, options: &SolverOptions) -> Result<SolveStats, SolveError> {
        self.solver.solve(&mut self.graph, options)
    }

    /// `(id, pose)` of every vertex in file order: `[x y θ]` or `[x y z qw qx qy qz]`.
    pub fn poses(&self) -> Vec<(usize, &[f64])> {
        self.source
            .vertices
            .iter()
            .zip(&self.variables)
            .map(|(v, var)| (v.id, self.graph.variable(*var).value.as_slice()))
            .collect()
    }

    /// Set every pose (in file order) back to its value in the file.
    pub fn reset(&mut self) {
        for (v, var) in self.source.vertices.iter().zip(&self.variables) {
            self.graph.variable_mut(*var).value.clone_from(&v.value);
        }
    }

    /// The g2o text of the current poses and the edges as read.
    pub fn to_g2o_string(&self) -> String {
        g2o::to_string(&self.source, &self.current_values())
    }

    /// Write the current poses and the edges as read to a g2o file.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), G2oError> {
        g2o::write(path, &self.source, &self.current_values())
    }

    /// The current poses in file order.
    pub fn current_values(&self) -> Vec<Vec<f64>> {
        self.variables.iter().map(|var| self.graph.variable(*var).value.clone()).collect()
    }

    /// Set the poses (file order), e.g. to values saved by [`Self::current_values`].
    pub fn set_values(&mut self, values: &[Vec<f64>]) {
        assert_eq!(values.len(), self.variables.len(), "one value per vertex");
        for (var, value) in self.variables.iter().zip(values) {
            self.graph.variable_mut(*var).value.clone_from(value);
        }
    }
}
