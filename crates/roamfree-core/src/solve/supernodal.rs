//! Left-looking supernodal Cholesky `H = L Lᵀ` on faer's symbolic analysis.
//!
//! # The factorization
//!
//! A supernode `s` is a run of columns `c₀ … c₁−1` of `L` with one row pattern `P_s` below its
//! diagonal block; its values are a dense column-major block of `(c₁ − c₀ + |P_s|)` rows (the
//! diagonal block's, then those of `P_s`) by `c₁ − c₀` columns, faer's layout, so that faer's
//! triangular solves read the factor this module writes. Left-looking, supernode by supernode
//! in elimination order:
//!
//! ```text
//!   B_s  ←  H[c₀.., c₀..c₁]  −  Σ_{d updates s}  L_d[R_d, :] · L_d[S_d, :]ᵀ     (scattered into B_s)
//!   B_s[top] = L_ss L_ssᵀ                          (dense Cholesky of the diagonal block)
//!   L_s[below] = B_s[below] · L_ss⁻ᵀ               (a triangular solve)
//! ```
//!
//! where a descendant `d` updates `s` when some rows of `P_d` are columns of `s`: `S_d` are
//! those rows, `R_d` those rows and every row of `P_d` after them (all of which are in `P_s` by
//! the structure of the elimination tree). Each update is one dense product `C = L_d[R_d] ·
//! L_d[S_d]ᵀ` into a scratch block (Ng & Peyton, "Block sparse Cholesky algorithms on advanced
//! uniprocessor computers", SIAM J. Sci. Comput. 14, 1993), subtracted from `B_s` a run of rows
//! at a time: the rows of `R_d` that are consecutive rows of `B_s` too (a pose's coordinates, the
//! poses of a chain) are one vector loop, with no position look-up per entry.
//!
//! # Why not faer's own
//!
//! faer's supernodal factorization (on the same analysis, with the same layout) subtracts each
//! update inside its product kernel, looking up every entry's row. On the standard pose graphs
//! that look-up and the products' set-up on the leaves' small supernodes cost more than the
//! scratch block saves: this one takes 0.55-0.95 of faer's time on intel, M3500, city10000,
//! sphere2500, parking-garage and torus3D (`examples/factorize_profile.rs`). Both sum each
//! entry's products in the same order, and their factors of those six matrices are equal to the
//! bit (the solver's estimates on the pose graphs, the LURCH calibration and the Woods batch are
//! the same to every printed digit with either). It runs on one thread, as faer's did here (see
//! [`super::cholesky`]): the second core gained nothing even on the few large products at the
//! top of the elimination tree.

use faer::dyn_stack::{MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch, LltError};
use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::prelude::{Reborrow, ReborrowMut};
use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;
use faer::sparse::SparseColMatRef;
use faer::{Accum, MatMut, MatRef, Par};

/// Below this many multiply-adds an update's product is computed as one product (the upper
/// triangle of its top block too, unread), above it as two (that triangle left out): on small
/// products the second call's set-up costs more than the triangle's flops
/// (`examples/factorize_profile.rs`, pose graphs).
const SMALL_PRODUCT_FLOPS: f64 = 1.0e5;

/// One descendant's update of a supernode: the descendant, the first row of its pattern that is
/// a column of the supernode, and how many consecutive rows are.
#[derive(Clone, Copy, Debug)]
struct Update {
    descendant: u32,
    first_row: u32,
    rows_in_target: u32,
}

/// What the numeric factorization needs beyond faer's symbolic analysis: the updates each
/// supernode receives, and the sizes of the scratch.
#[derive(Debug)]
pub struct SupernodalPlan {
    /// `updates[update_start[s]..update_start[s + 1]]`: the updates of supernode `s`, by
    /// descendant in elimination order.
    update_start: Vec<usize>,
    updates: Vec<Update>,
    /// The largest update product's entries, and the widest supernode.
    max_product: usize,
    max_width: usize,
    /// [`SMALL_PRODUCT_FLOPS`] (the tests run both ways on every matrix).
    small_product_flops: f64,
}

impl SupernodalPlan {
    pub fn new(symbolic: &SymbolicSupernodalCholesky<usize>) -> Self {
        // supernodes, rows and positions are stored as 32-bit indices
        assert!(symbolic.nrows() < u32::MAX as usize, "a factorization of {} unknowns", symbolic.nrows());
        let count = symbolic.n_supernodes();
        let mut supernode_of = vec![0u32; symbolic.nrows()];
        for s in 0..count {
            supernode_of[symbolic.supernode_begin()[s]..symbolic.supernode_end()[s]].fill(s as u32);
        }
        let mut by_descendant = Vec::new();
        let (mut max_product, mut max_width) = (0, 0);
        for d in 0..count {
            let pattern = symbolic.supernode(d).pattern();
            let width = symbolic.supernode_end()[d] - symbolic.supernode_begin()[d];
            max_width = max_width.max(width);
            let mut row = 0;
            while row < pattern.len() {
                let target = supernode_of[pattern[row]];
                let mut end = row + 1;
                while end < pattern.len() && supernode_of[pattern[end]] == target {
                    end += 1;
                }
                max_product = max_product.max((pattern.len() - row) * (end - row));
                by_descendant.push((
                    target,
                    Update { descendant: d as u32, first_row: row as u32, rows_in_target: (end - row) as u32 },
                ));
                row = end;
            }
        }
        // a counting sort by target keeps each target's updates in descendant order
        let mut update_start = vec![0usize; count + 1];
        for &(target, _) in &by_descendant {
            update_start[target as usize + 1] += 1;
        }
        for s in 0..count {
            update_start[s + 1] += update_start[s];
        }
        let mut next = update_start.clone();
        let mut updates = vec![Update { descendant: 0, first_row: 0, rows_in_target: 0 }; by_descendant.len()];
        for (target, update) in by_descendant {
            updates[next[target as usize]] = update;
            next[target as usize] += 1;
        }
        Self { update_start, updates, max_product, max_width, small_product_flops: SMALL_PRODUCT_FLOPS }
    }

    /// The scratch [`factorize`] needs besides the values: the dense Cholesky's.
    pub fn scratch(&self) -> StackReq {
        cholesky_in_place_scratch::<f64>(self.max_width, Par::Seq, Default::default())
    }
}

/// Factorize the lower triangle `h` (in elimination order: the analysis has no permutation)
/// into `values` (faer's supernodal layout, `symbolic.len_val()` entries). `product` is scratch
/// of any length (grown as needed); the error names the column whose pivot was not positive.
pub fn factorize(
    values: &mut [f64],
    h: SparseColMatRef<'_, usize, f64>,
    symbolic: &SymbolicSupernodalCholesky<usize>,
    plan: &SupernodalPlan,
    product: &mut Vec<f64>,
    stack: &mut MemStack,
) -> Result<(), LltError> {
    assert_eq!(values.len(), symbolic.len_val());
    assert_eq!(h.ncols(), symbolic.nrows());
    if product.len() < plan.max_product {
        product.resize(plan.max_product, 0.0);
    }
    // the position of a row of L in the supernode being factorized (its block's row)
    let mut local = vec![u32::MAX; symbolic.nrows()];
    let mut runs: Vec<(usize, usize, usize)> = Vec::new();
    let value_start = symbolic.col_ptr_for_val();
    for s in 0..symbolic.n_supernodes() {
        let (begin, end) = (symbolic.supernode_begin()[s], symbolic.supernode_end()[s]);
        let width = end - begin;
        let pattern = symbolic.supernode(s).pattern();
        for (k, row) in (begin..end).chain(pattern.iter().copied()).enumerate() {
            local[row] = k as u32;
        }
        let (done, rest) = values.split_at_mut(value_start[s]);
        let block_rows = width + pattern.len();
        let block = &mut rest[..value_start[s + 1] - value_start[s]];
        block.fill(0.0);
        for j in begin..end {
            let column = &mut block[(j - begin) * block_rows..][..block_rows];
            for (i, &value) in h.row_idx_of_col(j).zip(h.val_of_col(j)) {
                if i >= j {
                    column[local[i] as usize] += value;
                }
            }
        }
        for update in &plan.updates[plan.update_start[s]..plan.update_start[s + 1]] {
            let d = update.descendant as usize;
            let d_width = symbolic.supernode_end()[d] - symbolic.supernode_begin()[d];
            let d_pattern = symbolic.supernode(d).pattern();
            let l_d = MatRef::from_column_major_slice(
                &done[value_start[d]..value_start[d + 1]],
                d_width + d_pattern.len(),
                d_width,
            );
            let (first, inside) = (update.first_row as usize, update.rows_in_target as usize);
            let rows = &d_pattern[first..];
            let lhs = l_d.subrows(d_width + first, rows.len());
            let (top, bottom) = lhs.split_at_row(inside);
            let product = &mut product[..rows.len() * inside];
            let c = MatMut::from_column_major_slice_mut(product, rows.len(), inside);
            let (m, n, k) = (inside as f64, rows.len() as f64, d_width as f64);
            if n * m * k < plan.small_product_flops {
                matmul(c, Accum::Replace, lhs, top.transpose(), 1.0, Par::Seq);
            } else {
                let (mut c_top, c_bottom) = c.split_at_row_mut(inside);
                // C_top = top·topᵀ, its lower triangle (it lands on the lower triangle of s's
                // diagonal block); C_bottom = bottom·topᵀ
                triangular::matmul(
                    c_top.rb_mut(),
                    BlockStructure::TriangularLower,
                    Accum::Replace,
                    top,
                    BlockStructure::Rectangular,
                    top.transpose(),
                    BlockStructure::Rectangular,
                    1.0,
                    Par::Seq,
                );
                matmul(c_bottom, Accum::Replace, bottom, top.transpose(), 1.0, Par::Seq);
            }
            // C's rows as runs that are consecutive rows of s's block too (a pose's coordinates,
            // chains of poses): each column is subtracted a run at a time, a vector loop
            runs.clear();
            let mut r = 0;
            while r < rows.len() {
                let target = local[rows[r]] as usize;
                let mut end = r + 1;
                while end < rows.len() && local[rows[end]] as usize == target + (end - r) {
                    end += 1;
                }
                runs.push((r, target, end - r));
                r = end;
            }
            for (col, &target_col) in rows[..inside].iter().enumerate() {
                let destination = &mut block[(target_col - begin) * block_rows..][..block_rows];
                let source = &product[col * rows.len()..][..rows.len()];
                // the rows from `col` on: C_top's lower triangle and all of C_bottom
                for &(start, target, len) in runs.iter().filter(|&&(start, _, len)| start + len > col) {
                    let skip = col.saturating_sub(start);
                    let destination = &mut destination[target + skip..target + len];
                    for (entry, &update) in destination.iter_mut().zip(&source[start + skip..start + len]) {
                        *entry -= update;
                    }
                }
            }
        }
        let block = MatMut::from_column_major_slice_mut(block, block_rows, width);
        let (mut diagonal, below) = block.split_at_row_mut(width);
        cholesky_in_place(diagonal.rb_mut(), Default::default(), Par::Seq, stack, Default::default())
            .map_err(|LltError::NonPositivePivot { index }| LltError::NonPositivePivot { index: index + begin })?;
        solve_lower_triangular_in_place(diagonal.rb(), below.transpose_mut(), Par::Seq);
        // a row left mapped would let a later supernode read a stale position unnoticed
        for &row in pattern {
            local[row] = u32::MAX;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use faer::dyn_stack::MemBuffer;
    use faer::sparse::linalg::cholesky::{
        factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
    };
    use faer::sparse::linalg::SupernodalThreshold;
    use faer::sparse::{SparseColMat, Triplet};
    use faer::Side;
    use nalgebra::DMatrix;
    use proptest::prelude::*;

    use super::*;
    use crate::solve::cholesky::block_amd;
    use crate::testing::SampleRng;

    /// A random sparse SPD matrix with the structure of a factor graph: `blocks` variables of 1-6
    /// coordinates in a chain (odometry), `loops` factors between random pairs (loop closures,
    /// landmarks) and `tail` coordinates coupled to every variable (calibration parameters).
    /// `H = Σ Aᵀ A + I` over the factors, each `A` a random dense row block on its variables.
    /// Returned with its variables' `(offset, size)`.
    fn factor_graph_matrix(
        rng: &mut SampleRng,
        blocks: usize,
        loops: usize,
        tail: usize,
    ) -> (DMatrix<f64>, Vec<(usize, usize)>) {
        let mut layout = Vec::new();
        let mut offset = 0;
        for _ in 0..blocks {
            let size = 1 + (rng.next_u64() % 6) as usize;
            layout.push((offset, size));
            offset += size;
        }
        if tail > 0 {
            layout.push((offset, tail));
            offset += tail;
        }
        let n = offset;
        let mut h = DMatrix::<f64>::identity(n, n);
        let mut add_factor = |variables: &[usize], rng: &mut SampleRng| {
            let columns: Vec<usize> = variables.iter().flat_map(|&v| layout[v].0..layout[v].0 + layout[v].1).collect();
            let a = DMatrix::from_vec(3, columns.len(), rng.normal_vector(3 * columns.len(), 1.0));
            let ata = a.transpose() * a;
            for (i, &r) in columns.iter().enumerate() {
                for (j, &c) in columns.iter().enumerate() {
                    h[(r, c)] += ata[(i, j)];
                }
            }
        };
        for b in 0..blocks {
            let mut variables = vec![b];
            if b + 1 < blocks {
                variables.push(b + 1);
            }
            if tail > 0 {
                variables.push(blocks);
            }
            add_factor(&variables, rng);
        }
        for _ in 0..loops {
            let (a, b) = ((rng.next_u64() as usize) % blocks, (rng.next_u64() as usize) % blocks);
            if a != b {
                add_factor(&[a, b], rng);
            }
        }
        (h, layout)
    }

    /// `h` in the library's block ordering, as the lower and upper triangles of `P h Pᵀ` (every
    /// entry of the variables' blocks stored, zeros too, as the structure assembles them).
    fn in_block_order(
        h: &DMatrix<f64>,
        layout: &[(usize, usize)],
    ) -> (DMatrix<f64>, SparseColMat<usize, f64>, SparseColMat<usize, f64>) {
        let n = h.nrows();
        let block_of: Vec<usize> =
            layout.iter().enumerate().flat_map(|(b, &(_, size))| std::iter::repeat_n(b, size)).collect();
        let coupled = |a: usize, b: usize| h[(layout[a].0, layout[b].0)] != 0.0;
        let below: Vec<Vec<usize>> =
            (0..layout.len()).map(|b| (b..layout.len()).filter(|&a| coupled(a, b)).collect()).collect();
        let order = block_amd(layout, &below);
        let permuted = DMatrix::from_fn(n, n, |i, j| h[(order[i], order[j])]);
        let (mut lower, mut upper) = (Vec::new(), Vec::new());
        for j in 0..n {
            for i in j..n {
                if coupled(block_of[order[i]], block_of[order[j]]) {
                    lower.push(Triplet::new(i, j, permuted[(i, j)]));
                    upper.push(Triplet::new(j, i, permuted[(i, j)]));
                }
            }
        }
        (
            permuted,
            SparseColMat::try_new_from_triplets(n, n, &lower).unwrap(),
            SparseColMat::try_new_from_triplets(n, n, &upper).unwrap(),
        )
    }

    fn supernodal_analysis(upper: &SparseColMat<usize, f64>) -> SymbolicCholesky<usize> {
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
            ..Default::default()
        };
        factorize_symbolic_cholesky(upper.symbolic(), Side::Upper, SymmetricOrdering::Identity, params).unwrap()
    }

    /// The dense `L` of faer's supernodal layout.
    fn dense_factor(values: &[f64], symbolic: &SymbolicSupernodalCholesky<usize>) -> DMatrix<f64> {
        let n = symbolic.nrows();
        let mut l = DMatrix::zeros(n, n);
        for s in 0..symbolic.n_supernodes() {
            let (begin, end) = (symbolic.supernode_begin()[s], symbolic.supernode_end()[s]);
            let pattern = symbolic.supernode(s).pattern();
            let rows: Vec<usize> = (begin..end).chain(pattern.iter().copied()).collect();
            let block = &values[symbolic.col_ptr_for_val()[s]..];
            for (j, column) in (begin..end).enumerate() {
                for (k, &row) in rows.iter().enumerate().skip(j) {
                    l[(row, column)] = block[j * rows.len() + k];
                }
            }
        }
        l
    }

    fn factorize_dense(
        lower: &SparseColMat<usize, f64>,
        symbolic: &SymbolicSupernodalCholesky<usize>,
        small_product_flops: f64,
    ) -> Result<DMatrix<f64>, LltError> {
        let plan = SupernodalPlan { small_product_flops, ..SupernodalPlan::new(symbolic) };
        let mut values = vec![f64::NAN; symbolic.len_val()];
        let mut memory = MemBuffer::new(plan.scratch());
        let mut product = Vec::new();
        factorize(&mut values, lower.as_ref(), symbolic, &plan, &mut product, MemStack::new(&mut memory))?;
        Ok(dense_factor(&values, symbolic))
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(40))]

        /// The factor is the dense Cholesky factor of the same matrix (nalgebra's, unique for an
        /// SPD matrix), with every update's product as one call and as two.
        #[test]
        fn the_factor_is_the_dense_cholesky_factor(
            seed in any::<u64>(),
            blocks in 12usize..60,
            loops in 0usize..30,
            tail in prop_oneof![Just(0usize), 1usize..40],
        ) {
            let mut rng = SampleRng::new(seed);
            let (h, layout) = factor_graph_matrix(&mut rng, blocks, loops, tail);
            let (permuted, lower, upper) = in_block_order(&h, &layout);
            let analysis = supernodal_analysis(&upper);
            let SymbolicCholeskyRaw::Supernodal(symbolic) = analysis.raw() else { unreachable!() };
            prop_assume!(symbolic.n_supernodes() > 2);
            let want = permuted.clone().cholesky().expect("an SPD matrix").l();
            for small in [0.0, f64::INFINITY] {
                let got = factorize_dense(&lower, symbolic, small).expect("an SPD matrix");
                let error = (&got - &want).amax();
                // Cholesky is backward stable: entries of L agree to a few ulps of ‖L‖ times the
                // dimension on a matrix this well conditioned (eigenvalues ≥ 1)
                prop_assert!(error <= 1e-13 * want.amax() * h.nrows() as f64,
                    "one product below {small}: |ΔL| = {error:e} of {:e}", want.amax());
            }
        }
    }

    /// A coordinate no factor reads (a zero row and column) is the breakdown's column.
    #[test]
    fn a_zero_column_is_named() {
        let mut rng = SampleRng::new(11);
        let (mut h, layout) = factor_graph_matrix(&mut rng, 40, 10, 12);
        let (permuted, lower, upper) = in_block_order(&h, &layout);
        let analysis = supernodal_analysis(&upper);
        let SymbolicCholeskyRaw::Supernodal(symbolic) = analysis.raw() else { unreachable!() };
        // zero one coordinate of the permuted matrix, keeping the pattern
        let k = permuted.nrows() / 2;
        let mut zeroed = lower.clone();
        for j in 0..zeroed.ncols() {
            let rows: Vec<usize> = zeroed.symbolic().row_idx_of_col(j).collect();
            for (value, &i) in zeroed.val_of_col_mut(j).iter_mut().zip(&rows) {
                if i == k || j == k {
                    *value = 0.0;
                }
            }
        }
        h.fill(0.0);
        for small in [0.0, f64::INFINITY] {
            let error = factorize_dense(&zeroed, symbolic, small).expect_err("a zero column");
            assert!(matches!(error, LltError::NonPositivePivot { index } if index == k), "{error:?}");
        }
    }
}
