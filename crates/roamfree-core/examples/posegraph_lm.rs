//! Levenberg-Marquardt on g2o pose graphs from the files' vertices: iterations, stop rule,
//! final cost (`½ Σ eᵀ Ω e`, GTSAM's `graph.error`) and time, with the solver's default options
//! or a chosen initial λ. For tuning the damping against the GTSAM column of
//! `bench/pose_graphs.py`.
//!
//! `cargo run --release -p roamfree-core --example posegraph_lm -- [--lambda L] [--max-iterations N] FILE.g2o…`

use std::time::Instant;

use roamfree_core::posegraph::{PoseGraph, PoseGraphOptions};
use roamfree_core::solve::{SolverMethod, SolverOptions};

fn main() {
    let mut options =
        SolverOptions { method: SolverMethod::LevenbergMarquardt, max_iterations: 100, ..Default::default() };
    let mut files = Vec::new();
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--lambda" => options.initial_lambda = args.next().and_then(|v| v.parse().ok()).expect("--lambda VALUE"),
            "--max-iterations" => {
                options.max_iterations = args.next().and_then(|v| v.parse().ok()).expect("--max-iterations N")
            }
            _ => files.push(arg),
        }
    }
    println!("| file | initial cost | final cost | iterations (stop) | rejected steps | s |");
    println!("|---|---|---|---|---|---|");
    for file in files {
        let mut graph = match PoseGraph::load(&file, &PoseGraphOptions::default()) {
            Ok(g) => g,
            Err(e) => {
                println!("| {file} | {e} |");
                continue;
            }
        };
        let initial = graph.cost();
        let start = Instant::now();
        let stats = graph.optimize(&options).expect("the solve");
        let seconds = start.elapsed().as_secs_f64();
        let name = std::path::Path::new(&file).file_name().unwrap().to_string_lossy();
        println!(
            "| {name} | {initial:.6e} | {:.6} | {} ({:?}) | {} | {seconds:.2} |",
            stats.final_cost, stats.iterations, stats.termination, stats.rejected_steps
        );
    }
}
