//! Sparse Cholesky of a problem's normal equations under different orderings, supernode
//! relaxations and thread counts: nnz(L), flops, symbolic and numeric time (median of 7), and on
//! the block ordering the library's own supernodal factorization (`solve/supernodal.rs`) beside
//! faer's on the same analysis. For choosing the factorization's settings (`solve/cholesky.rs`).
//!
//! The flop count is that of the supernodal factorization: per supernode of w columns with b
//! rows below it, w³/3 for its diagonal block, b w² for the triangular solve and b² w for the
//! update of the columns to its right.
//!
//! `cargo run --release -p roamfree-core --example factorize_profile -- FILE…`, where a FILE is a
//! `.g2o` pose graph (the normal equations at its vertices) or a text dump of a lower triangle:
//! a line `n nnz`, a line of the variables' tangent sizes, then `row column value` per entry.

use std::time::Instant;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
};
use faer::sparse::linalg::{SupernodalThreshold, SymbolicSupernodalParams};
use faer::sparse::{SparseColMat, SparseColMatRef, SymbolicSparseColMatRef, Triplet};
use faer::{Par, Side};
use nalgebra::DVector;
use roamfree_core::posegraph::{PoseGraph, PoseGraphOptions};
use roamfree_core::solve::cholesky::block_amd;
use roamfree_core::solve::normal_equations::{Layout, NormalEquations};
use roamfree_core::solve::supernodal::{self, SupernodalPlan};

fn flops(symbolic: &SymbolicCholesky<usize>) -> f64 {
    let SymbolicCholeskyRaw::Supernodal(sn) = symbolic.raw() else { return f64::NAN };
    let rows = sn.col_ptr_for_row_idx();
    (0..sn.n_supernodes())
        .map(|s| {
            let w = (sn.supernode_end()[s] - sn.supernode_begin()[s]) as f64;
            let below = (rows[s + 1] - rows[s]) as f64;
            w * w * w / 3.0 + below * w * w + below * below * w
        })
        .sum()
}

/// The library's block ordering ([`block_amd`]) from the pattern: the blocks below each block
/// are read off its first column (the pattern is block-dense).
fn block_ordering(pattern: SymbolicSparseColMatRef<'_, usize>, blocks: &[(usize, usize)]) -> (Vec<usize>, Vec<usize>) {
    let mut block_of = vec![0; pattern.ncols()];
    for (b, &(offset, size)) in blocks.iter().enumerate() {
        block_of[offset..offset + size].fill(b);
    }
    let below: Vec<Vec<usize>> = blocks
        .iter()
        .map(|&(offset, _)| {
            let mut rows: Vec<usize> = pattern.row_idx_of_col(offset).map(|r| block_of[r]).collect();
            rows.dedup();
            rows
        })
        .collect();
    let order = block_amd(blocks, &below);
    let mut inverse = vec![0; order.len()];
    for (position, &column) in order.iter().enumerate() {
        inverse[column] = position;
    }
    (order, inverse)
}

fn numeric_seconds(symbolic: &SymbolicCholesky<usize>, h: SparseColMatRef<'_, usize, f64>, par: Par) -> f64 {
    let mut times = Vec::new();
    for _ in 0..7 {
        let start = Instant::now();
        let mut values = vec![0.0; symbolic.len_val()];
        let mut mem = MemBuffer::new(symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()));
        symbolic
            .factorize_numeric_llt(
                &mut values,
                h,
                Side::Lower,
                Default::default(),
                par,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .expect("positive definite");
        times.push(start.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

/// faer's sequential numeric factorization and the library's (`solve/supernodal.rs`), median ms
/// of 7 each, of `h` laid out in the elimination order `order` (as the solver assembles it), and
/// the largest difference between their factors.
fn own_and_faer_ms(h: SparseColMatRef<'_, usize, f64>, order: &[usize], inverse: &[usize]) -> OwnAndFaer {
    let n = h.ncols();
    let (mut lower, mut upper) = (Vec::new(), Vec::new());
    for j in 0..n {
        for (i, &value) in h.row_idx_of_col(j).zip(h.val_of_col(j)) {
            let (a, b) = (inverse[i].max(inverse[j]), inverse[i].min(inverse[j]));
            lower.push(Triplet::new(a, b, value));
            upper.push(Triplet::new(b, a, value));
        }
    }
    debug_assert_eq!(order.len(), n);
    let lower = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &lower).expect("a valid triangle");
    let upper = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &upper).expect("a valid triangle");
    let params = CholeskySymbolicParams {
        supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
        ..Default::default()
    };
    let symbolic = factorize_symbolic_cholesky(upper.symbolic(), Side::Upper, SymmetricOrdering::Identity, params)
        .expect("an analysis");
    let SymbolicCholeskyRaw::Supernodal(analysis) = symbolic.raw() else { unreachable!("forced supernodal") };
    let faer_ms = numeric_seconds(&symbolic, lower.as_ref(), Par::Seq) * 1e3;
    let mut faer_values = vec![0.0; symbolic.len_val()];
    let mut memory = MemBuffer::new(symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()));
    symbolic
        .factorize_numeric_llt(
            &mut faer_values,
            lower.as_ref(),
            Side::Lower,
            Default::default(),
            Par::Seq,
            MemStack::new(&mut memory),
            Default::default(),
        )
        .expect("positive definite");
    let plan = SupernodalPlan::new(analysis);
    let split = plan.is_split();
    let time = |plan: &SupernodalPlan| {
        let (mut values, mut scratch) = (vec![0.0; symbolic.len_val()], Default::default());
        let mut times = Vec::new();
        for _ in 0..7 {
            let start = Instant::now();
            supernodal::factorize(&mut values, lower.as_ref(), analysis, plan, &mut scratch)
                .expect("positive definite");
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
        times.sort_by(f64::total_cmp);
        (times[times.len() / 2], values)
    };
    let (two_ms, values) = time(&plan);
    let (one_ms, one_values) = time(&plan.on_one_thread());
    assert!(values.iter().zip(&one_values).all(|(a, b)| a.to_bits() == b.to_bits()), "two threads, one factor");
    // the diagonal blocks' strict upper triangles are scratch in both: compare L's entries only
    let mut difference = 0.0f64;
    for s in 0..analysis.n_supernodes() {
        let width = analysis.supernode_end()[s] - analysis.supernode_begin()[s];
        let rows = width + analysis.supernode(s).pattern().len();
        let start = analysis.col_ptr_for_val()[s];
        for column in 0..width {
            for row in column..rows {
                let k = start + column * rows + row;
                difference = difference.max((values[k] - faer_values[k]).abs());
            }
        }
    }
    OwnAndFaer { one_ms, two_ms, split, faer_ms, difference }
}

/// The library's numeric factorization on one thread and as planned (two threads where the tree
/// splits), faer's, and the largest difference between the factors.
struct OwnAndFaer {
    one_ms: f64,
    two_ms: f64,
    split: bool,
    faer_ms: f64,
    difference: f64,
}

fn main() {
    println!("| file | n | ordering | relax | symbolic ms | nnz(L) | Mflop | numeric ms seq | numeric ms 2 threads |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut own_rows = Vec::new();
    for file in std::env::args().skip(1) {
        let (h, blocks) = if file.ends_with(".g2o") {
            let graph = PoseGraph::load(&file, &PoseGraphOptions::default()).expect("a g2o file");
            let layout = Layout::new(graph.factor_graph());
            let mut equations = NormalEquations::new();
            let system = equations.assemble(graph.factor_graph(), &layout);
            let zero = DVector::zeros(layout.dim);
            (equations.lower_triangle(&system, &zero), layout.blocks())
        } else {
            read_dump(&file)
        };
        let name = std::path::Path::new(&file).file_name().unwrap().to_string_lossy().to_string();
        let layout_dim = h.ncols();
        let (fwd, inv) = block_ordering(h.symbolic(), &blocks);
        own_rows.push((file.clone(), own_and_faer_ms(h.as_ref(), &fwd, &inv)));
        let more_relax: &[(usize, f64)] = &[(4, 1.0), (16, 0.8), (48, 0.2), (usize::MAX, 0.1)];
        let much_more: &[(usize, f64)] = &[(8, 1.0), (32, 0.8), (96, 0.5), (256, 0.3), (usize::MAX, 0.1)];
        for (ordering, relax) in
            [("scalar AMD", None), ("block AMD", None), ("block AMD", Some(more_relax)), ("block AMD", Some(much_more))]
        {
            let start = Instant::now();
            let perm;
            let order = if ordering == "block AMD" {
                perm = faer::perm::PermRef::new_checked(&fwd, &inv, fwd.len());
                SymmetricOrdering::Custom(perm)
            } else {
                SymmetricOrdering::Amd
            };
            let mut params = CholeskySymbolicParams {
                supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
                ..Default::default()
            };
            if let Some(relax) = relax {
                params.supernodal_params = SymbolicSupernodalParams { relax: Some(relax) };
            }
            let symbolic = factorize_symbolic_cholesky(h.symbolic(), Side::Lower, order, params).unwrap();
            let symbolic_ms = start.elapsed().as_secs_f64() * 1e3;
            let seq = numeric_seconds(&symbolic, h.as_ref(), Par::Seq) * 1e3;
            let par = numeric_seconds(&symbolic, h.as_ref(), Par::rayon(2)) * 1e3;
            println!(
                "| {name} | {} | {ordering} | {} | {symbolic_ms:.1} | {} | {:.1} | {seq:.2} | {par:.2} |",
                layout_dim,
                match relax {
                    None => "default",
                    Some(r) if r.len() == 4 => "more",
                    _ => "much more",
                },
                symbolic.len_val(),
                flops(&symbolic) / 1e6
            );
        }
    }
    println!();
    println!(
        "| file | block AMD: library's numeric ms, one thread | as planned | split | planned / one thread | faer's numeric ms | library (one thread) / faer | max |ΔL| |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (file, r) in own_rows {
        let name = std::path::Path::new(&file).file_name().unwrap().to_string_lossy().to_string();
        println!(
            "| {name} | {:.2} | {:.2} | {} | {:.2} | {:.2} | {:.2} | {:.1e} |",
            r.one_ms,
            r.two_ms,
            if r.split { "two threads" } else { "no" },
            r.two_ms / r.one_ms,
            r.faer_ms,
            r.one_ms / r.faer_ms,
            r.difference
        );
    }
}

/// A lower triangle written as `n nnz`, the block sizes, then `row col value` per entry.
fn read_dump(path: &str) -> (faer::sparse::SparseColMat<usize, f64>, Vec<(usize, usize)>) {
    let text = std::fs::read_to_string(path).expect("a dump file");
    let mut lines = text.lines();
    let n: usize = lines.next().unwrap().split_whitespace().next().unwrap().parse().unwrap();
    let mut blocks = Vec::new();
    let mut offset = 0;
    for size in lines.next().unwrap().split_whitespace().map(|v| v.parse::<usize>().unwrap()) {
        blocks.push((offset, size));
        offset += size;
    }
    let triplets: Vec<faer::sparse::Triplet<usize, usize, f64>> = lines
        .map(|l| {
            let mut it = l.split_whitespace();
            let r = it.next().unwrap().parse().unwrap();
            let c = it.next().unwrap().parse().unwrap();
            let v = it.next().unwrap().parse().unwrap();
            faer::sparse::Triplet::new(r, c, v)
        })
        .collect();
    (faer::sparse::SparseColMat::try_new_from_triplets(n, n, &triplets).unwrap(), blocks)
}
