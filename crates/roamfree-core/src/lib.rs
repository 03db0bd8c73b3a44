//! roamfree-core: a generic multi-sensor fusion framework for robot pose tracking and sensor
//! self-calibration (after Cucci & Matteucci, JOSER 2014).
//!
//! Layers, bottom up: [`manifold`] (state-variable domains), [`solve`] (variables, factors,
//! sparse non-linear least squares), [`sensors`] (the abstract sensor and the logical sensor
//! error models), [`graph`] (pose nodes by time and attachment of readings) and [`problem`]
//! (the façade). Nothing below `sensors` knows about robots.

pub mod consensus;
pub mod graph;
pub mod manifold;
pub mod problem;
pub mod sensors;
pub mod solve;
pub mod testing;

pub use nalgebra;
pub use problem::{Error, FusionProblem, ProblemConfig};
pub mod params;
pub mod posegraph;
