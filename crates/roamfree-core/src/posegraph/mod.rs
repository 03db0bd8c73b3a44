//! Pose graphs: poses linked by relative-pose measurements (odometry, loop closures), the
//! problem of the standard SLAM back-end benchmarks (intel, M3500, sphere2500, garage, …).
//!
//! * [`between`]: the SE(2) and SE(3) relative-pose factors, `e = Log(Z⁻¹ X_i⁻¹ X_j)`, with
//!   hand-written Jacobians in the tangent spaces of the project's ⊞;
//! * [`information`]: square roots of the edges' information matrices, and the options for the
//!   ones that are not positive definite;
//! * [`g2o`]: the g2o text format (`VERTEX_SE2`, `EDGE_SE2`, `VERTEX_SE3:QUAT`, `EDGE_SE3:QUAT`);
//! * [`problem`]: [`PoseGraph`], built from a g2o file with its first vertex held fixed, solved
//!   by the solver layer;
//! * [`diagnostics`]: per-iteration trace and time split, for tuning the solver.
//!
//! The cost `½ Σ eᵀ Ω e` is GTSAM's `graph.error()` of the same file read by `gtsam.readG2o`
//! (not g2o's χ², which differs in the SE(3) rotation error and by the factor ½).
//!
//! ```no_run
//! use roamfree_core::posegraph::{PoseGraph, PoseGraphOptions};
//! use roamfree_core::solve::{SolverMethod, SolverOptions};
//!
//! let mut problem = PoseGraph::load("sphere2500.g2o", &PoseGraphOptions::default()).unwrap();
//! let options = SolverOptions { method: SolverMethod::LevenbergMarquardt, max_iterations: 100, ..Default::default() };
//! let stats = problem.optimize(&options).unwrap();
//! println!("{} -> {} in {} iterations", stats.initial_cost, stats.final_cost, stats.iterations);
//! problem.save("sphere2500_optimized.g2o").unwrap();
//! ```

pub mod between;
pub mod diagnostics;
pub mod g2o;
pub mod information;
pub mod problem;

pub use between::{between_error, Between2, Between3};
pub use g2o::{G2oError, G2oGraph, PoseKind};
pub use information::IndefiniteInformation;
pub use problem::{PoseGraph, PoseGraphError, PoseGraphOptions};
