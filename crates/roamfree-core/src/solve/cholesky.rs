//! Sparse Cholesky factorization `P H Pᵀ = L Lᵀ` of the normal equations, on the symbolic
//! analysis cached with the structure ([`super::structure`]).
//!
//! The ordering P is approximate minimum degree, and the structure lays `H` out in it: the
//! normal equations are assembled as `P H Pᵀ` ([`SymbolicFactorization::in_elimination_order`]),
//! as the triangle the variant below reads (faer's supernodal factorization reads the lower
//! triangle, its simplicial one the upper), so that neither the analysis (elimination tree,
//! supernodes) nor a numeric factorization permutes or transposes the matrix; the solves map
//! the right-hand sides between δ's order and P's.
//! The ordering is computed on the **block graph** — one node per variable, an edge where a
//! factor couples two — and each variable's coordinates are kept together in it
//! ([`block_amd`]): the coordinates of a pose are indistinguishable to minimum degree anyway
//! (they share every neighbour), so the fill is that of the scalar ordering (less on the LURCH
//! calibration, whose dense calibration columns the scalar ordering handles worse), and the
//! graph has 9-36 times fewer entries, which makes the analysis 1.5-5 times faster
//! (`examples/factorize_profile.rs`: the standard pose graphs, the LURCH and Woods windows).
//! On that one ordering there are two numeric variants, which compute the same `L` in
//! different orders of floating-point operations:
//!
//! * **supernodal**: columns of `L` with the same structure below the diagonal (the 3 or 6
//!   columns of a pose, and the chains of poses that fill in together) are grouped into dense
//!   blocks, factorized and updated with dense matrix products; on a matrix in elimination
//!   order (the solver's) by the library's own left-looking factorization
//!   ([`super::supernodal`]; it takes 0.55-0.95 of faer's time on the standard pose graphs),
//!   otherwise by faer's;
//! * **simplicial**: one column at a time, with scalar sparse updates.
//!
//! Which is faster follows the work per stored entry of `L`, `(Σ_j c_j(c_j + 3)/2) / Σ_j c_j`
//! for column counts `c_j` (about half the typical column count): the flops each entry costs.
//! Where the columns are long (landmarks and calibration parameters coupled to every pose, the
//! fill of a pose graph's loops), the dense kernels win: on the LURCH calibration 137-162 ms of
//! factorization over a solve against 173-185 ms simplicial, on the online simulation's windows
//! 0.87 against 1.15 ms, on city10000 188 against 344 ms a solve. On a block-banded chain
//! (odometry and GPS: column counts ~14), the supernodes relaxed to dense blocks store 74 % more
//! entries than `L` has (360k against 207k on the 60 s demo chain), and the simplicial variant
//! solves 10-15 % faster (bench/RESULTS.md "Allocator, readings and the factorization's
//! variant"). So the supernodal variant is taken when the work per entry exceeds
//! [`SUPERNODAL_FLOPS_PER_ENTRY`], which those measurements put between the chain's and the
//! online window's, and always on matrices of at most [`SUPERNODAL_MIN_DIM`] columns the
//! simplicial one, whose bookkeeping is lighter for the few-pose systems of small windows.
//!
//! **Threads.** The library's supernodal factorization gives two disjoint subtrees of the
//! elimination tree to two threads, then factorizes their ancestors ([`super::supernodal`]; the
//! same factor to the bit); faer's factorizations and the solves run on the calling thread. On
//! the two cores this library is measured on, faer's parallel supernodal factorization, which
//! splits dense operations, was up to twice as slow as the sequential one (Woods 222 vs 107 ms,
//! sphere2500 39 vs 29 ms, torus3D 112 vs 77 ms) and never more than 5 % faster on the block
//! ordering (`examples/factorize_profile.rs`; the supernodes are too small to split).
//!
//! **A matrix singular to rounding.** When the smallest eigenvalue of `H` is at the rounding
//! level of its largest (a direction the readings determine only through rounding errors, such
//! as the roll about a straight line of GPS fixes), whether some pivot comes out as a tiny
//! positive number or as zero or negative depends on the order of the operations: the two
//! variants can disagree. The factorization is declared not positive definite only when both
//! break down: a matrix of more than [`SUPERNODAL_MIN_DIM`] columns is retried once with the
//! other variant on the same ordering (built on first need and kept). A variable no reading
//! determines at all (a zero column of `J`, an exactly rank-deficient factor) gives a zero
//! pivot in both and is reported, with the column where the simplicial variant broke down.

use std::sync::{Arc, Mutex, OnceLock};

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::LltError as NumericLltError;
use faer::perm::PermRef;
use faer::sparse::linalg::amd;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky, SymbolicCholeskyRaw,
    SymmetricOrdering,
};
use faer::sparse::linalg::{LltError, SupernodalThreshold};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat, SymbolicSparseColMatRef};
use faer::{Conj, Mat, MatMut, Par, Side};

use super::supernodal::{self, SupernodalPlan};

/// Smallest system factorized by the supernodal variant (see the module docs).
pub const SUPERNODAL_MIN_DIM: usize = 64;

/// Flops per stored entry of `L` above which the supernodal variant is used (see the module
/// docs): the demo chain has fewer, the windows with landmarks and the pose graphs more.
pub const SUPERNODAL_FLOPS_PER_ENTRY: f64 = 8.0;

/// faer's threshold is a multiple of its own constant of 40 flops per entry.
const FAER_FLOPS_PER_ENTRY: f64 = 40.0;

/// The normal equations are not positive definite. `column`: the column of δ (in the layout's
/// order) where the Cholesky factorization met a non-positive pivot, when one did; the variable
/// it belongs to is the first, in the elimination order, that the readings leave undetermined.
#[derive(Debug)]
pub struct NotPositiveDefinite {
    pub column: Option<usize>,
}

impl NotPositiveDefinite {
    pub const SOMEWHERE: Self = Self { column: None };
}

/// The symbolic analysis of one pattern: the variant used first, and the other one on the same
/// ordering for the retry.
#[derive(Debug)]
pub struct SymbolicFactorization {
    preferred: Arc<SymbolicCholesky<usize>>,
    /// The updates of the preferred analysis' supernodes, for the library's own supernodal
    /// factorization ([`super::supernodal`]) of a pattern in elimination order; built at the
    /// first factorization.
    plan: OnceLock<Option<SupernodalPlan>>,
    /// The other variant on the same ordering, analysed when the preferred one first breaks down.
    alternative: OnceLock<Arc<SymbolicCholesky<usize>>>,
    workspace: Arc<Workspace>,
    /// For a pattern already in elimination order ([`Self::in_elimination_order`]): the column
    /// of the caller's unknowns that each of its columns is.
    columns: Option<Arc<[usize]>>,
    /// The triangle [`Self::factorize`] is given.
    reads: Side,
}

/// A numeric factor `L` of `P H Pᵀ`; its values go back to the analysis' workspace when it is
/// dropped.
pub struct CholeskyFactor {
    symbolic: Arc<SymbolicCholesky<usize>>,
    values: Vec<f64>,
    workspace: Arc<Workspace>,
    columns: Option<Arc<[usize]>>,
}

/// Buffers kept between factorizations: `L`'s values (several megabytes on a calibration
/// window) and faer's scratch. Fresh ones cost a page fault per 4 KiB on first touch, which on
/// the LURCH calibration was a third of the factorization's time. Shared by the analyses of
/// successive patterns ([`SymbolicFactorization::in_elimination_order`]): a sliding window changes its pattern
/// at every update, and its buffers then keep their capacity from one to the next.
#[derive(Clone, Debug, Default)]
pub struct CholeskyWorkspace(Arc<Workspace>);

#[derive(Default)]
struct Workspace {
    values: Mutex<Vec<Vec<f64>>>,
    scratch: Mutex<Option<(StackReq, MemBuffer)>>,
    /// The library's supernodal factorization's scratch, one per thread
    /// ([`super::supernodal::factorize`]).
    supernodal: Mutex<[supernodal::Scratch; 2]>,
}

impl std::fmt::Debug for Workspace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Workspace").finish_non_exhaustive()
    }
}

impl Drop for CholeskyFactor {
    fn drop(&mut self) {
        let values = std::mem::take(&mut self.values);
        self.workspace.values.lock().unwrap_or_else(|poisoned| poisoned.into_inner()).push(values);
    }
}

impl SymbolicFactorization {
    /// Analyse the lower triangle `pattern` on the elimination order `ordering` (the columns of
    /// `pattern` in the order they are eliminated, as [`block_amd`] gives it), for the variant
    /// its size calls for (see the module docs).
    pub fn new(pattern: SymbolicSparseColMatRef<'_, usize>, ordering: &[usize]) -> Self {
        let mut inverse = vec![0; ordering.len()];
        for (position, &column) in ordering.iter().enumerate() {
            inverse[column] = position;
        }
        let perm = PermRef::new_checked(ordering, &inverse, ordering.len());
        Self::analyse(pattern, SymmetricOrdering::Custom(perm), variant_for(pattern.ncols()))
    }

    /// Analyse a matrix whose columns are already in elimination order, from the pattern of its
    /// **upper** triangle; `columns[k]` is the unknown (the row of the right-hand sides
    /// [`CholeskyFactor::solve_in_place`] is given, and the column [`NotPositiveDefinite`]
    /// names) that its column k is. The factorization then reads the matrix as it is, given as
    /// the triangle its variant reads ([`Self::reads`]: the supernodal variant the lower one,
    /// the simplicial one the upper): faer would otherwise permute the matrix to its ordering
    /// (a copy of every entry) at every numeric factorization, and its pattern at every
    /// analysis.
    pub fn in_elimination_order(
        upper: SymbolicSparseColMatRef<'_, usize>,
        columns: Arc<[usize]>,
        workspace: &CholeskyWorkspace,
    ) -> Self {
        debug_assert_eq!(columns.len(), upper.ncols());
        // without a permutation faer reads the pattern as the upper triangle
        let preferred = symbolic_cholesky(upper, Side::Upper, SymmetricOrdering::Identity, variant_for(upper.ncols()));
        let reads = match preferred.raw() {
            SymbolicCholeskyRaw::Supernodal(_) => Side::Lower,
            SymbolicCholeskyRaw::Simplicial(_) => Side::Upper,
        };
        Self {
            preferred: Arc::new(preferred),
            plan: OnceLock::new(),
            alternative: OnceLock::new(),
            workspace: Arc::clone(&workspace.0),
            columns: Some(columns),
            reads,
        }
    }

    /// The same on faer's scalar AMD ordering, with the first variant chosen by the caller.
    pub fn with_variant(pattern: SymbolicSparseColMatRef<'_, usize>, supernodal: bool) -> Self {
        Self::analyse(pattern, SymmetricOrdering::Amd, forced(supernodal))
    }

    fn analyse(
        pattern: SymbolicSparseColMatRef<'_, usize>,
        ordering: SymmetricOrdering<'_, usize>,
        threshold: SupernodalThreshold,
    ) -> Self {
        let preferred = Arc::new(symbolic_cholesky(pattern, Side::Lower, ordering, threshold));
        Self {
            preferred,
            plan: OnceLock::new(),
            alternative: OnceLock::new(),
            workspace: Arc::default(),
            columns: None,
            reads: Side::Lower,
        }
    }

    /// The triangle of the matrix [`Self::factorize`] is to be given: the lower one, except for
    /// a pattern in elimination order whose preferred variant is the simplicial one.
    pub fn reads(&self) -> Side {
        self.reads
    }

    /// Whether the first variant is the supernodal one.
    pub fn is_supernodal(&self) -> bool {
        matches!(self.preferred.raw(), SymbolicCholeskyRaw::Supernodal(_))
    }

    /// The other variant's analysis on the preferred one's ordering.
    fn alternative(&self, pattern: SymbolicSparseColMatRef<'_, usize>) -> &Arc<SymbolicCholesky<usize>> {
        self.alternative.get_or_init(|| {
            let variant = forced(!self.is_supernodal());
            Arc::new(match self.preferred.perm() {
                Some(perm) => symbolic_cholesky(pattern, Side::Lower, SymmetricOrdering::Custom(perm), variant),
                // without a permutation faer reads the pattern as the upper triangle
                None if self.reads == Side::Upper => {
                    symbolic_cholesky(pattern, Side::Upper, SymmetricOrdering::Identity, variant)
                }
                None => {
                    let upper = pattern.transpose().to_col_major().expect("the transpose of a valid pattern");
                    symbolic_cholesky(upper.as_ref(), Side::Upper, SymmetricOrdering::Identity, variant)
                }
            })
        })
    }

    /// Factorize `h` (the triangle of [`Self::reads`], on the analysed pattern), retrying with
    /// the other variant if the preferred one meets a non-positive pivot on a matrix large
    /// enough to have two (see the module docs). The column reported is where the simplicial
    /// variant broke down.
    pub fn factorize(&self, h: SparseColMatRef<'_, usize, f64>) -> Result<CholeskyFactor, NotPositiveDefinite> {
        let attach = |mut factor: CholeskyFactor| {
            factor.columns = self.columns.clone();
            factor
        };
        let error = match numeric(&self.preferred, self.plan(), h, self.reads, &self.workspace) {
            Ok(factor) => return Ok(attach(factor)),
            Err(error) => error,
        };
        if h.ncols() <= SUPERNODAL_MIN_DIM {
            return Err(self.named(not_positive_definite(&self.preferred, &error)));
        }
        let alternative = self.alternative(h.symbolic());
        match numeric(alternative, None, h, self.reads, &self.workspace) {
            Ok(factor) => Ok(attach(factor)),
            Err(_) if !self.is_supernodal() => Err(self.named(not_positive_definite(&self.preferred, &error))),
            Err(other) => Err(self.named(not_positive_definite(alternative, &other))),
        }
    }

    /// The plan of the library's supernodal factorization, for a supernodal analysis of a
    /// lower triangle in elimination order (faer's own factorization serves the others).
    fn plan(&self) -> Option<&SupernodalPlan> {
        self.plan
            .get_or_init(|| match self.preferred.raw() {
                SymbolicCholeskyRaw::Supernodal(symbolic)
                    if self.preferred.perm().is_none() && self.reads == Side::Lower =>
                {
                    Some(SupernodalPlan::new(symbolic))
                }
                _ => None,
            })
            .as_ref()
    }

    /// The error with its column as the caller numbers its unknowns.
    fn named(&self, error: NotPositiveDefinite) -> NotPositiveDefinite {
        match &self.columns {
            Some(columns) => NotPositiveDefinite { column: error.column.map(|c| columns[c]) },
            None => error,
        }
    }
}

impl CholeskyFactor {
    /// Overwrite `rhs` with `H⁻¹ rhs` (its rows the caller's unknowns).
    pub fn solve_in_place(&self, mut rhs: MatMut<'_, f64>) {
        let Some(columns) = &self.columns else {
            self.solve_factorized_order(rhs);
            return;
        };
        let mut ordered = Mat::<f64>::from_fn(rhs.nrows(), rhs.ncols(), |k, j| rhs[(columns[k], j)]);
        self.solve_factorized_order(ordered.as_mut());
        for (k, &row) in columns.iter().enumerate() {
            for j in 0..rhs.ncols() {
                rhs[(row, j)] = ordered[(k, j)];
            }
        }
    }

    /// [`Self::solve_in_place`] for `rhs` in the order of the factorized matrix's columns.
    fn solve_factorized_order(&self, rhs: MatMut<'_, f64>) {
        let par = Par::Seq;
        let mut memory = MemBuffer::new(self.symbolic.solve_in_place_scratch::<f64>(rhs.ncols(), par));
        LltRef::new(&self.symbolic, &self.values).solve_in_place_with_conj(
            Conj::No,
            rhs,
            par,
            MemStack::new(&mut memory),
        );
    }
}

/// The variant's threshold for a matrix of `dim` columns (see the module docs).
fn variant_for(dim: usize) -> SupernodalThreshold {
    if dim > SUPERNODAL_MIN_DIM {
        SupernodalThreshold(SUPERNODAL_FLOPS_PER_ENTRY / FAER_FLOPS_PER_ENTRY)
    } else {
        SupernodalThreshold::FORCE_SIMPLICIAL
    }
}

/// The threshold that forces one variant.
fn forced(supernodal: bool) -> SupernodalThreshold {
    if supernodal {
        SupernodalThreshold::FORCE_SUPERNODAL
    } else {
        SupernodalThreshold::FORCE_SIMPLICIAL
    }
}

/// faer's symbolic Cholesky of the triangle `side` of a matrix, its pattern `pattern`, on
/// `ordering`, the variant chosen by `threshold` (with [`SymmetricOrdering::Identity`] faer reads
/// the pattern as the upper triangle, whatever `side` says).
fn symbolic_cholesky(
    pattern: SymbolicSparseColMatRef<'_, usize>,
    side: Side,
    ordering: SymmetricOrdering<'_, usize>,
    threshold: SupernodalThreshold,
) -> SymbolicCholesky<usize> {
    let params = CholeskySymbolicParams { supernodal_flop_ratio_threshold: threshold, ..Default::default() };
    factorize_symbolic_cholesky(pattern, side, ordering, params).expect("symbolic Cholesky of a valid pattern")
}

fn numeric(
    symbolic: &Arc<SymbolicCholesky<usize>>,
    plan: Option<&SupernodalPlan>,
    h: SparseColMatRef<'_, usize, f64>,
    side: Side,
    workspace: &Arc<Workspace>,
) -> Result<CholeskyFactor, LltError> {
    let par = Par::Seq;
    let mut values = workspace.values.lock().unwrap_or_else(|poisoned| poisoned.into_inner()).pop().unwrap_or_default();
    // the old contents may stay: faer's supernodal variant zeroes the values before it
    // factorizes, and the simplicial one writes each entry before it reads it
    values.resize(symbolic.len_val(), 0.0);
    let result = if let (Some(plan), SymbolicCholeskyRaw::Supernodal(analysis)) = (plan, symbolic.raw()) {
        let mut scratch = workspace.supernodal.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        supernodal::factorize(&mut values, h, analysis, plan, &mut scratch).map_err(LltError::Numeric)
    } else {
        let mut scratch = workspace.scratch.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let needed = symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default());
        // a buffer kept from a larger pattern serves a smaller one
        let memory = supernodal::memory_for(&mut scratch, needed);
        symbolic
            .factorize_numeric_llt(
                &mut values,
                h,
                side,
                Default::default(),
                par,
                MemStack::new(memory),
                Default::default(),
            )
            .map(|_| ())
            .map_err(LltError::from)
    };
    let factor =
        CholeskyFactor { symbolic: Arc::clone(symbolic), values, workspace: Arc::clone(workspace), columns: None };
    result?;
    Ok(factor)
}

/// Approximate minimum degree on the block graph, expanded to coordinates: the columns of `H`
/// in elimination order, each block's `(offset, size)` in `blocks` contiguous and in its own
/// order. `below[b]`: the blocks at or below block `b` (index ≥ b) that share a factor with it
/// (any order, `b` itself allowed).
pub fn block_amd(blocks: &[(usize, usize)], below: &[Vec<usize>]) -> Vec<usize> {
    block_amd_order(blocks, below).iter().flat_map(|&b| blocks[b].0..blocks[b].0 + blocks[b].1).collect()
}

/// [`block_amd`]'s order of the blocks themselves: the indices of `blocks` in elimination order.
pub fn block_amd_order(blocks: &[(usize, usize)], below: &[Vec<usize>]) -> Vec<usize> {
    let count = blocks.len();
    // AMD reads the whole symmetric pattern, diagonal excluded: column b holds the blocks above
    // it (those whose `below` names b, in increasing order as they are visited) and then its own
    // `below` ones, so every column comes out sorted without a sort
    let mut below_sorted: Vec<Vec<usize>> = Vec::new();
    let below: &[Vec<usize>] = if below.iter().all(|column| column.windows(2).all(|w| w[0] < w[1])) {
        below
    } else {
        below_sorted.extend(below.iter().map(|column| {
            let mut column = column.clone();
            column.sort_unstable();
            column.dedup();
            column
        }));
        &below_sorted
    };
    debug_assert!(below.iter().enumerate().all(|(b, column)| column.iter().all(|&a| a >= b)));
    let mut degree = vec![0usize; count];
    for (b, adjacent) in below.iter().enumerate() {
        for &a in adjacent.iter().filter(|&&a| a != b) {
            degree[a] += 1;
            degree[b] += 1;
        }
    }
    let mut col_ptr = Vec::with_capacity(count + 1);
    col_ptr.push(0);
    for d in &degree {
        col_ptr.push(col_ptr.last().copied().unwrap_or(0) + d);
    }
    let mut next = col_ptr[..count].to_vec();
    let mut row_idx = vec![0usize; col_ptr[count]];
    for (b, adjacent) in below.iter().enumerate() {
        for &a in adjacent.iter().filter(|&&a| a > b) {
            row_idx[next[a]] = b;
            next[a] += 1;
        }
    }
    for (b, adjacent) in below.iter().enumerate() {
        for &a in adjacent.iter().filter(|&&a| a > b) {
            row_idx[next[b]] = a;
            next[b] += 1;
        }
    }
    let graph = SymbolicSparseColMat::new_checked(count, count, col_ptr, None, row_idx);
    let (mut order, mut inverse) = (vec![0; count], vec![0; count]);
    let mut memory = MemBuffer::new(amd::order_scratch::<usize>(count, graph.compute_nnz()));
    amd::order(&mut order, &mut inverse, graph.as_ref(), amd::Control::default(), MemStack::new(&mut memory))
        .expect("AMD of a valid pattern");
    order
}

/// The error naming the column of `h` at which `symbolic`'s factorization failed. The numeric
/// factorization runs on `P h Pᵀ` and reports the pivot in that order: as the count of columns
/// done when it failed (1-based) in the simplicial variant, as the column itself (0-based) in
/// the supernodal one. Row i of `P h Pᵀ` is row `perm_fwd[i]` of `h`.
fn not_positive_definite(symbolic: &SymbolicCholesky<usize>, error: &LltError) -> NotPositiveDefinite {
    let LltError::Numeric(NumericLltError::NonPositivePivot { index }) = error else {
        return NotPositiveDefinite::SOMEWHERE;
    };
    let pivot = match symbolic.raw() {
        SymbolicCholeskyRaw::Simplicial(_) => index.checked_sub(1),
        SymbolicCholeskyRaw::Supernodal(_) => Some(*index),
    };
    let column = pivot.and_then(|pivot| match symbolic.perm() {
        Some(perm) => perm.arrays().0.get(pivot).copied(),
        None => (pivot < symbolic.ncols()).then_some(pivot),
    });
    NotPositiveDefinite { column }
}

#[cfg(test)]
mod tests {
    use faer::sparse::{SparseColMat, Triplet};
    use faer::Mat;
    use nalgebra::{DMatrix, DVector};

    use super::*;
    use crate::testing::SampleRng;

    /// The lower triangle of the dense symmetric `h`, every entry of it stored (zeros too).
    fn lower(h: &DMatrix<f64>) -> SparseColMat<usize, f64> {
        let n = h.nrows();
        let triplets: Vec<Triplet<usize, usize, f64>> =
            (0..n).flat_map(|c| (c..n).map(move |r| (r, c))).map(|(r, c)| Triplet::new(r, c, h[(r, c)])).collect();
        SparseColMat::try_new_from_triplets(n, n, &triplets).unwrap()
    }

    /// `BᵀB + I` over n coordinates, B random: well conditioned, dense.
    fn spd(n: usize, rng: &mut SampleRng) -> DMatrix<f64> {
        let b = DMatrix::from_vec(n, n, rng.normal_vector(n * n, 1.0));
        b.transpose() * &b + DMatrix::identity(n, n)
    }

    #[test]
    fn both_variants_solve_as_the_dense_cholesky_does() {
        let mut rng = SampleRng::new(3);
        for (n, supernodal) in [(20, false), (20, true), (90, false), (90, true)] {
            let h = spd(n, &mut rng);
            let rhs = DVector::from_vec(rng.normal_vector(n, 1.0));
            let want = h.clone().cholesky().unwrap().solve(&rhs);
            let sparse = lower(&h);
            let analysis = SymbolicFactorization::with_variant(sparse.symbolic(), supernodal);
            assert_eq!(analysis.is_supernodal(), supernodal);
            let factor = analysis.factorize(sparse.as_ref()).unwrap();
            let mut x = Mat::<f64>::from_fn(n, 1, |i, _| rhs[i]);
            factor.solve_in_place(x.as_mut());
            let got = DVector::from_fn(n, |i, _| x[(i, 0)]);
            assert!((&got - &want).amax() < 1e-10 * want.amax(), "n = {n}, supernodal = {supernodal}");
        }
    }

    /// The triangle `side` of `P h Pᵀ`, `columns[k]` the row of `h` of row k: a matrix laid out
    /// in its elimination order, as the structure assembles it.
    fn permuted(h: &DMatrix<f64>, columns: &[usize], side: Side) -> SparseColMat<usize, f64> {
        let m = DMatrix::from_fn(h.nrows(), h.ncols(), |i, j| h[(columns[i], columns[j])]);
        match side {
            Side::Lower => lower(&m),
            Side::Upper => lower(&m).as_ref().transpose().to_col_major().unwrap(),
        }
    }

    #[test]
    fn a_matrix_in_elimination_order_solves_and_names_columns_in_the_callers_order() {
        let mut rng = SampleRng::new(6);
        for n in [20, 90] {
            // a reversal with its halves swapped: no column keeps its place
            let columns: Vec<usize> = (0..n).map(|k| (n - 1 - k + n / 2) % n).collect();
            let h = spd(n, &mut rng);
            let rhs = DMatrix::from_vec(n, 2, rng.normal_vector(2 * n, 1.0));
            let want = h.clone().cholesky().unwrap().solve(&rhs);
            let upper = permuted(&h, &columns, Side::Upper);
            let analysis = SymbolicFactorization::in_elimination_order(
                upper.symbolic(),
                columns.clone().into(),
                &CholeskyWorkspace::default(),
            );
            // the small matrix gets the simplicial variant, which reads the upper triangle
            assert_eq!(analysis.reads(), if n > SUPERNODAL_MIN_DIM { Side::Lower } else { Side::Upper });
            let sparse = permuted(&h, &columns, analysis.reads());
            let factor = analysis.factorize(sparse.as_ref()).unwrap();
            // the right-hand sides and the solution are in h's order, not the factor's
            let mut x = Mat::<f64>::from_fn(n, 2, |i, j| rhs[(i, j)]);
            factor.solve_in_place(x.as_mut());
            let got = DMatrix::from_fn(n, 2, |i, j| x[(i, j)]);
            assert!((&got - &want).amax() < 1e-10 * want.amax(), "n = {n}");

            let mut singular = h.clone();
            let k = n / 3;
            singular.row_mut(k).fill(0.0);
            singular.column_mut(k).fill(0.0);
            let upper = permuted(&singular, &columns, Side::Upper);
            let analysis = SymbolicFactorization::in_elimination_order(
                upper.symbolic(),
                columns.clone().into(),
                &CholeskyWorkspace::default(),
            );
            let sparse = permuted(&singular, &columns, analysis.reads());
            let error = analysis.factorize(sparse.as_ref()).err().expect("a zero column is singular");
            assert_eq!(error.column, Some(k), "n = {n}: the column of h, not of the factor");
        }
    }

    #[test]
    fn block_amd_keeps_blocks_together_and_eliminates_a_hub_last() {
        // an arrow: blocks 1..=5 each coupled to block 0 only (a calibration parameter that
        // every reading sees). Eliminating the hub first would fill the whole matrix; minimum
        // degree leaves it for last, and no block is split
        let blocks = [(0, 2), (2, 3), (5, 3), (8, 3), (11, 3), (14, 3)];
        let below: Vec<Vec<usize>> =
            (0..blocks.len()).map(|b| if b == 0 { (0..6).collect() } else { vec![b] }).collect();
        let order = block_amd(&blocks, &below);
        let mut sorted = order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..17).collect::<Vec<_>>(), "a permutation of the columns");
        assert_eq!(&order[15..], &[0, 1], "the hub is eliminated last");
        for chunk in order[..15].chunks(3) {
            assert!(chunk[0] % 3 == 2 && chunk[1] == chunk[0] + 1 && chunk[2] == chunk[0] + 2, "{order:?}");
        }
    }

    #[test]
    fn a_reused_workspace_gives_each_factor_its_own_values() {
        // two matrices factorized on one analysis, the first factor alive while the second is
        // computed and after the second is dropped: each solves its own system
        let mut rng = SampleRng::new(5);
        let n = 90;
        let (a, b) = (spd(n, &mut rng), spd(n, &mut rng));
        let analysis = SymbolicFactorization::with_variant(lower(&a).symbolic(), true);
        let rhs = DVector::from_vec(rng.normal_vector(n, 1.0));
        let solve = |factor: &CholeskyFactor| {
            let mut x = Mat::<f64>::from_fn(n, 1, |i, _| rhs[i]);
            factor.solve_in_place(x.as_mut());
            DVector::from_fn(n, |i, _| x[(i, 0)])
        };
        let first = analysis.factorize(lower(&a).as_ref()).unwrap();
        for _ in 0..2 {
            let second = analysis.factorize(lower(&b).as_ref()).unwrap();
            let want = b.clone().cholesky().unwrap().solve(&rhs);
            assert!((solve(&second) - &want).amax() < 1e-10 * want.amax());
        }
        let want = a.clone().cholesky().unwrap().solve(&rhs);
        assert!((solve(&first) - &want).amax() < 1e-10 * want.amax());
    }

    #[test]
    fn an_undetermined_coordinate_is_named_by_both_variants() {
        // a zero row and column (a coordinate no reading sees), and separately two coordinates
        // seen only through their difference (an exactly rank-deficient pair): zero pivots in
        // exact arithmetic and in floating point, whatever the order of the operations
        let mut rng = SampleRng::new(4);
        for n in [30, 90] {
            let mut zero_column = spd(n, &mut rng);
            let k = n / 3;
            zero_column.row_mut(k).fill(0.0);
            zero_column.column_mut(k).fill(0.0);
            let mut difference = DMatrix::identity(n, n);
            let (a, b) = (n / 4, n / 2);
            difference[(a, a)] = 1.0;
            difference[(b, b)] = 1.0;
            difference[(a, b)] = -1.0;
            difference[(b, a)] = -1.0;
            for supernodal in [false, true] {
                let sparse = lower(&zero_column);
                let analysis = SymbolicFactorization::with_variant(sparse.symbolic(), supernodal);
                let error = analysis.factorize(sparse.as_ref()).err().expect("a zero column is singular");
                assert_eq!(error.column, Some(k), "n = {n}, supernodal = {supernodal}");

                let sparse = lower(&difference);
                let analysis = SymbolicFactorization::with_variant(sparse.symbolic(), supernodal);
                let error = analysis.factorize(sparse.as_ref()).err().expect("a rank-deficient pair is singular");
                // the breakdown is at whichever of the two is eliminated second
                assert!(matches!(error.column, Some(c) if c == a || c == b), "n = {n}: {error:?}");
            }
        }
    }

    /// A block-banded chain (poses and odometry: few flops per entry of `L`) gets the simplicial
    /// variant; the same chain with dense trailing columns coupled to every pose (calibration
    /// parameters, landmarks) the supernodal one; both solve the system.
    #[test]
    fn the_variant_follows_the_work_per_entry() {
        let (poses, pose_dim, tail) = (150, 6, 40);
        let chain = poses * pose_dim;
        let mut rng = SampleRng::new(9);
        for (with_tail, supernodal) in [(false, false), (true, true)] {
            let n = chain + if with_tail { tail } else { 0 };
            let mut h = DMatrix::<f64>::zeros(n, n);
            for k in 0..poses {
                // each pose coupled to the next (a 12 × 12 dense block per odometry edge)
                let end = ((k + 2) * pose_dim).min(chain);
                for i in k * pose_dim..end {
                    for j in k * pose_dim..end {
                        h[(i, j)] += rng.range(-0.1, 0.1);
                    }
                }
                if with_tail {
                    for i in k * pose_dim..(k + 1) * pose_dim {
                        for j in chain..n {
                            let v = rng.range(-0.1, 0.1);
                            h[(i, j)] += v;
                            h[(j, i)] += v;
                        }
                    }
                }
            }
            // symmetric and diagonally dominant: positive definite, with the pattern above
            let h = (&h + h.transpose()) * 0.5 + DMatrix::identity(n, n) * 10.0;
            let order: Vec<usize> = (0..n).collect();
            let triplets: Vec<Triplet<usize, usize, f64>> = (0..n)
                .flat_map(|c| (c..n).map(move |r| (r, c)))
                .filter(|&(r, c)| h[(r, c)] != 0.0)
                .map(|(r, c)| Triplet::new(r, c, h[(r, c)]))
                .collect();
            let sparse = SparseColMat::try_new_from_triplets(n, n, &triplets).unwrap();
            let analysis = SymbolicFactorization::new(sparse.symbolic(), &order);
            assert_eq!(analysis.is_supernodal(), supernodal, "with the dense tail: {with_tail}");
            let b = DVector::from_fn(n, |i, _| (i as f64).sin());
            let mut x = Mat::<f64>::from_fn(n, 1, |i, _| b[i]);
            analysis.factorize(sparse.as_ref()).expect("positive definite").solve_in_place(x.as_mut());
            let x = DVector::from_fn(n, |i, _| x[(i, 0)]);
            assert!((&h * x - &b).norm() <= 1e-9 * b.norm(), "with the dense tail: {with_tail}");
        }
    }
}
