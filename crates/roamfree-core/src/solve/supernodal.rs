//! Left-looking supernodal Cholesky `H = L Lᵀ` on faer's symbolic analysis, on two threads
//! where the elimination tree splits.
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
//! the same to every printed digit with either).
//!
//! # Two threads, by subtrees
//!
//! A supernode reads only its descendants, so two disjoint subtrees of the elimination tree
//! can be factorized at the same time, and then their common ancestors
//! ([`super::subtree_schedule`] chooses the split). Each supernode is computed by the same
//! operations in the same order as on one thread: the factor is the same to the bit. Splitting
//! single dense operations instead (the large products at the top of the tree on the second
//! core) gained nothing measurable; by subtrees, the factorization alone takes 0.55-0.88 of its
//! one-thread time on M3500, city10000 and sphere2500, and 0.61-1.09 on parking-garage, over
//! five runs of `examples/factorize_profile.rs` (on a shared machine the second core is not
//! always free); intel, below [`PARALLEL_MIN_WORK`], and torus3D, whose work is at the top,
//! are not split.

use std::marker::PhantomData;
use std::ops::Range;

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch, LltError};
use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{self, BlockStructure};
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::prelude::{Reborrow, ReborrowMut};
use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;
use faer::sparse::SparseColMatRef;
use faer::{Accum, MatMut, MatRef, Par};

use super::subtree_schedule::{schedule, Schedule};

/// Below this many multiply-adds an update's product is computed as one product (the upper
/// triangle of its top block too, unread), above it as two (that triangle left out): on small
/// products the second call's set-up costs more than the triangle's flops
/// (`examples/factorize_profile.rs`, pose graphs).
const SMALL_PRODUCT_FLOPS: f64 = 1.0e5;

/// Below this many multiply-adds (summed over the supernodes) a factorization runs on one
/// thread. Split, the factorization alone of intel.g2o (between 2e5 and 2e6) takes 0.71 of its
/// one-thread time, but the online simulation's update, whose window factorization (1.2e6) runs beside
/// another fork (`H Δ₀`, [`super::relinearization`]), took 1.03 of its time (interleaved
/// runs, estimate by estimate): a window's factorization stays on the calling thread.
const PARALLEL_MIN_WORK: f64 = 2.0e6;

/// A split of the tree between two threads ([`super::subtree_schedule`]) is taken when it is
/// expected to save at least this fraction of the one-thread time.
const PARALLEL_MIN_GAIN: f64 = 0.1;

/// One descendant's update of a supernode: the descendant, the first row of its pattern that is
/// a column of the supernode, and how many consecutive rows are.
#[derive(Clone, Copy, Debug)]
struct Update {
    descendant: u32,
    first_row: u32,
    rows_in_target: u32,
}

/// What the numeric factorization needs beyond faer's symbolic analysis: the updates each
/// supernode receives, the sizes of the scratch, and the split of the tree between threads.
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
    /// Two groups of subtrees factorized at the same time, then their ancestors (`None`: every
    /// supernode in order on the calling thread).
    schedule: Option<Schedule>,
}

impl SupernodalPlan {
    pub fn new(symbolic: &SymbolicSupernodalCholesky<usize>) -> Self {
        Self::with_split(symbolic, PARALLEL_MIN_WORK, PARALLEL_MIN_GAIN)
    }

    /// The plan, its tree split between two threads when the supernodes' work is at least
    /// `min_work` multiply-adds and the split saves at least `min_gain` of it.
    fn with_split(symbolic: &SymbolicSupernodalCholesky<usize>, min_work: f64, min_gain: f64) -> Self {
        // supernodes, rows and positions are stored as 32-bit indices
        assert!(symbolic.nrows() < u32::MAX as usize, "a factorization of {} unknowns", symbolic.nrows());
        let count = symbolic.n_supernodes();
        let mut supernode_of = vec![0u32; symbolic.nrows()];
        for s in 0..count {
            supernode_of[symbolic.supernode_begin()[s]..symbolic.supernode_end()[s]].fill(s as u32);
        }
        let mut by_descendant = Vec::new();
        let (mut max_product, mut max_width) = (0, 0);
        // each supernode's multiply-adds: its updates' products, its dense Cholesky and solve
        let mut work = vec![0.0; count];
        let mut parent = vec![None; count];
        for d in 0..count {
            let pattern = symbolic.supernode(d).pattern();
            let width = symbolic.supernode_end()[d] - symbolic.supernode_begin()[d];
            max_width = max_width.max(width);
            let w = width as f64;
            work[d] += w * w * w / 3.0 + pattern.len() as f64 * w * w / 2.0;
            parent[d] = pattern.first().map(|&row| supernode_of[row]);
            let mut row = 0;
            while row < pattern.len() {
                let target = supernode_of[pattern[row]];
                let mut end = row + 1;
                while end < pattern.len() && supernode_of[pattern[end]] == target {
                    end += 1;
                }
                max_product = max_product.max((pattern.len() - row) * (end - row));
                work[target as usize] += ((pattern.len() - row) * (end - row)) as f64 * w;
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
        let schedule = schedule(&parent, &work, min_work, min_gain);
        Self { update_start, updates, max_product, max_width, small_product_flops: SMALL_PRODUCT_FLOPS, schedule }
    }

    /// Whether the tree is split between two threads.
    pub fn is_split(&self) -> bool {
        self.schedule.is_some()
    }

    /// The same plan on the calling thread only (for comparisons).
    pub fn on_one_thread(&self) -> Self {
        Self { update_start: self.update_start.clone(), updates: self.updates.clone(), schedule: None, ..*self }
    }

    /// The dense Cholesky's scratch, per thread.
    fn stack_req(&self) -> StackReq {
        cholesky_in_place_scratch::<f64>(self.max_width, Par::Seq, Default::default())
    }
}

/// One thread's scratch, kept between factorizations (fresh memory costs a page fault per
/// 4 KiB): the updates' products, the position of each row of `L` in the block of the supernode
/// being factorized, the runs of an update's rows, and the dense Cholesky's memory.
#[derive(Default)]
pub struct Scratch {
    product: Vec<f64>,
    local: Vec<u32>,
    runs: Vec<(usize, usize, usize)>,
    stack: Option<(StackReq, MemBuffer)>,
}

impl std::fmt::Debug for Scratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scratch").field("product", &self.product.len()).field("local", &self.local.len()).finish()
    }
}

impl Scratch {
    /// Grown, where needed, for `plan` on `rows` rows.
    fn prepare(&mut self, plan: &SupernodalPlan, rows: usize) {
        if self.product.len() < plan.max_product {
            self.product.resize(plan.max_product, 0.0);
        }
        if self.local.len() < rows {
            self.local.resize(rows, u32::MAX);
        }
        memory_for(&mut self.stack, plan.stack_req());
    }
}

/// The memory kept in `slot`, replaced by a larger buffer where it does not fit `needed` (one
/// kept from a larger need serves a smaller one).
pub(super) fn memory_for(slot: &mut Option<(StackReq, MemBuffer)>, needed: StackReq) -> &mut MemBuffer {
    let fits = |size: &StackReq| size.size_bytes() >= needed.size_bytes() && size.align_bytes() >= needed.align_bytes();
    if !slot.as_ref().is_some_and(|(size, _)| fits(size)) {
        let size = slot.as_ref().map_or(needed, |(old, _)| needed.or(*old));
        *slot = Some((size, MemBuffer::new(size)));
    }
    &mut slot.as_mut().expect("allocated above").1
}

/// `L`'s values, shared by the threads of one factorization. A supernode's block is written by
/// the one thread that factorizes it, and read, as a descendant's, only by the thread of its
/// ancestors' (its own group's), or after both groups are joined (the top).
#[derive(Clone, Copy)]
struct Blocks<'a> {
    values: *mut f64,
    len: usize,
    _borrow: PhantomData<&'a mut [f64]>,
}

// SAFETY: the threads touch disjoint blocks (see the type's docs)
unsafe impl Send for Blocks<'_> {}
unsafe impl Sync for Blocks<'_> {}

impl<'a> Blocks<'a> {
    fn new(values: &'a mut [f64]) -> Self {
        Self { values: values.as_mut_ptr(), len: values.len(), _borrow: PhantomData }
    }

    /// # Safety
    /// No other reference to these values may live while the block does.
    #[allow(clippy::mut_from_ref)]
    unsafe fn block_mut(&self, range: Range<usize>) -> &mut [f64] {
        assert!(range.start <= range.end && range.end <= self.len);
        unsafe { std::slice::from_raw_parts_mut(self.values.add(range.start), range.len()) }
    }

    /// # Safety
    /// No thread may write these values while the block lives.
    unsafe fn block(&self, range: Range<usize>) -> &[f64] {
        assert!(range.start <= range.end && range.end <= self.len);
        unsafe { std::slice::from_raw_parts(self.values.add(range.start), range.len()) }
    }
}

/// Factorize the lower triangle `h` (in elimination order: the analysis has no permutation)
/// into `values` (faer's supernodal layout, `symbolic.len_val()` entries), on two threads where
/// the plan split the tree (the same operations on each supernode either way); `scratch`, one
/// per thread, is grown as needed. The error names the column whose pivot was not positive:
/// the first in elimination order, as on one thread.
pub fn factorize(
    values: &mut [f64],
    h: SparseColMatRef<'_, usize, f64>,
    symbolic: &SymbolicSupernodalCholesky<usize>,
    plan: &SupernodalPlan,
    scratch: &mut [Scratch; 2],
) -> Result<(), LltError> {
    assert_eq!(values.len(), symbolic.len_val());
    assert_eq!(h.ncols(), symbolic.nrows());
    assert_eq!(plan.update_start.len(), symbolic.n_supernodes() + 1, "the plan of this analysis");
    let [first, second] = scratch;
    first.prepare(plan, symbolic.nrows());
    let blocks = Blocks::new(values);
    // SAFETY (each call below): every supernode is factorized once, after its descendants
    // (lists in increasing order, descendants before ancestors), by one thread; a group's
    // descendants are in its own group (whole subtrees), the top's are done before it runs
    let run = |supernodes: &mut dyn Iterator<Item = usize>, scratch: &mut Scratch| {
        for s in supernodes {
            unsafe { factorize_supernode(s, blocks, h, symbolic, plan, scratch) }?;
        }
        Ok(())
    };
    let Some(schedule) = &plan.schedule else {
        return run(&mut (0..symbolic.n_supernodes()), first);
    };
    second.prepare(plan, symbolic.nrows());
    fn each(list: &[u32]) -> impl Iterator<Item = usize> + '_ {
        list.iter().map(|&s| s as usize)
    }
    let (a, b) =
        rayon::join(|| run(&mut each(&schedule.groups[0]), first), || run(&mut each(&schedule.groups[1]), second));
    let column = |error: &LltError| match error {
        LltError::NonPositivePivot { index } => *index,
    };
    match [a.err(), b.err()].into_iter().flatten().min_by_key(column) {
        None => run(&mut each(&schedule.top), first),
        // on one thread, the breakdown would be the first in order: a top supernode before the
        // groups' first breakdown may come first
        Some(error) => {
            let before = |&s: &usize| symbolic.supernode_begin()[s] < column(&error);
            run(&mut each(&schedule.top).filter(before), first)?;
            Err(error)
        }
    }
}

/// Factorize supernode `s` into its block of `blocks`.
///
/// # Safety
/// Its descendants' blocks are finished and written by no thread while this runs, and no other
/// thread touches its own block.
unsafe fn factorize_supernode(
    s: usize,
    blocks: Blocks<'_>,
    h: SparseColMatRef<'_, usize, f64>,
    symbolic: &SymbolicSupernodalCholesky<usize>,
    plan: &SupernodalPlan,
    scratch: &mut Scratch,
) -> Result<(), LltError> {
    let Scratch { product, local, runs, stack } = scratch;
    let stack = MemStack::new(&mut stack.as_mut().expect("prepared").1);
    let value_start = symbolic.col_ptr_for_val();
    let (begin, end) = (symbolic.supernode_begin()[s], symbolic.supernode_end()[s]);
    let width = end - begin;
    let pattern = symbolic.supernode(s).pattern();
    for (k, row) in (begin..end).chain(pattern.iter().copied()).enumerate() {
        local[row] = k as u32;
    }
    let block_rows = width + pattern.len();
    // SAFETY: the caller's
    let block = unsafe { blocks.block_mut(value_start[s]..value_start[s + 1]) };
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
        // SAFETY: the caller's (a descendant, finished)
        let l_d = MatRef::from_column_major_slice(
            unsafe { blocks.block(value_start[d]..value_start[d + 1]) },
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
    Ok(())
}

#[cfg(test)]
mod tests {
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

    /// The factor's values, on one thread or (`split`) on two wherever the tree allows it.
    fn factor_values(
        lower: &SparseColMat<usize, f64>,
        symbolic: &SymbolicSupernodalCholesky<usize>,
        small_product_flops: f64,
        split: bool,
    ) -> Result<Vec<f64>, LltError> {
        let plan = SupernodalPlan::with_split(symbolic, 0.0, 0.0);
        let schedule = if split { plan.schedule } else { None };
        let plan = SupernodalPlan { small_product_flops, schedule, ..plan };
        let mut values = vec![f64::NAN; symbolic.len_val()];
        factorize(&mut values, lower.as_ref(), symbolic, &plan, &mut Default::default())?;
        Ok(values)
    }

    fn factorize_dense(
        lower: &SparseColMat<usize, f64>,
        symbolic: &SymbolicSupernodalCholesky<usize>,
        small_product_flops: f64,
    ) -> Result<DMatrix<f64>, LltError> {
        Ok(dense_factor(&factor_values(lower, symbolic, small_product_flops, false)?, symbolic))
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

    /// On two threads, every value of the factor is the one-thread value to the bit (the same
    /// operations on each supernode), on matrices whose tree the plan does split.
    #[test]
    fn two_threads_give_the_one_thread_factor_to_the_bit() {
        let mut split = 0;
        for seed in 0..20 {
            let mut rng = SampleRng::new(seed);
            let (h, layout) = factor_graph_matrix(&mut rng, 80, (seed % 4) as usize, [0, 6][(seed % 2) as usize]);
            let (_, lower, upper) = in_block_order(&h, &layout);
            let analysis = supernodal_analysis(&upper);
            let SymbolicCholeskyRaw::Supernodal(symbolic) = analysis.raw() else { unreachable!() };
            if SupernodalPlan::with_split(symbolic, 0.0, 0.0).schedule.is_none() {
                continue;
            }
            split += 1;
            for small in [0.0, f64::INFINITY] {
                let one = factor_values(&lower, symbolic, small, false).expect("an SPD matrix");
                let two = factor_values(&lower, symbolic, small, true).expect("an SPD matrix");
                assert!(one.iter().zip(&two).all(|(a, b)| a.to_bits() == b.to_bits()), "seed {seed}");
            }
        }
        // a chain ordered by minimum degree is eliminated from both ends: most trees split
        assert!(split >= 10, "{split} of 20 matrices split");
    }

    /// On two threads, a breakdown is reported where the one-thread factorization reports it:
    /// the first in elimination order, in whichever group or the top it lies — also a top
    /// supernode that comes before a group's breakdown.
    #[test]
    fn two_threads_report_the_first_breakdown() {
        // a split whose top has a supernode before the last of a group's (the groups' breakdown
        // then comes after a top supernode's)
        let (lower, analysis, schedule) = (0..200)
            .find_map(|seed| {
                let mut rng = SampleRng::new(seed);
                let (h, layout) = factor_graph_matrix(&mut rng, 80, (seed % 8) as usize, [0, 6][(seed % 2) as usize]);
                let (_, lower, upper) = in_block_order(&h, &layout);
                let analysis = supernodal_analysis(&upper);
                let SymbolicCholeskyRaw::Supernodal(symbolic) = analysis.raw() else { unreachable!() };
                let schedule = SupernodalPlan::with_split(symbolic, 0.0, 0.0).schedule?;
                let last = schedule.groups.iter().flatten().max()?;
                (schedule.top[0] < *last).then_some((lower, analysis, schedule))
            })
            .expect("a split with a top supernode among the groups'");
        let SymbolicCholeskyRaw::Supernodal(symbolic) = analysis.raw() else { unreachable!() };
        let first_column = |s: u32| symbolic.supernode_begin()[s as usize];
        let later = |g: usize| *schedule.groups[g].iter().filter(|&&s| s > schedule.top[0]).max().unwrap_or(&0);
        let picks = [
            first_column(schedule.groups[0][schedule.groups[0].len() / 2]),
            first_column(schedule.groups[1][schedule.groups[1].len() / 2]),
            first_column(schedule.top[0]),
            first_column(later(0).max(later(1))),
        ];
        // zero one or two coordinates (rows and columns, the pattern kept) at a time
        for (i, &a) in picks.iter().enumerate() {
            for &b in &picks[i..] {
                let mut zeroed = lower.clone();
                for j in 0..zeroed.ncols() {
                    let rows: Vec<usize> = zeroed.symbolic().row_idx_of_col(j).collect();
                    for (value, &r) in zeroed.val_of_col_mut(j).iter_mut().zip(&rows) {
                        if [a, b].contains(&r) || [a, b].contains(&j) {
                            *value = 0.0;
                        }
                    }
                }
                let one = factor_values(&zeroed, symbolic, 0.0, false).expect_err("a zero column");
                let two = factor_values(&zeroed, symbolic, 0.0, true).expect_err("a zero column");
                let expected = a.min(b);
                assert!(matches!(one, LltError::NonPositivePivot { index } if index == expected), "{one:?}");
                assert!(matches!(two, LltError::NonPositivePivot { index } if index == expected), "{a} {b}: {two:?}");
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
