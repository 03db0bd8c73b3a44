//! The structure of the normal equations, built once per graph structure and reused.
//!
//! For the enabled factors (in graph order) and the free-variable [`Layout`] it records
//! everything that does not depend on the variables' values:
//!
//! * the variables the solve reads, as a dense list (`variable_ids`), and for each factor the
//!   dense index of each of its variables and the column of its block in the factor's *stacked*
//!   Jacobian `J_f` (n_f × m_f over the factor's free tangent coordinates; a variable named twice
//!   gets one block);
//! * the elimination order `P` (approximate minimum degree on the block graph, [`super::cholesky`])
//!   and the CSC pattern of one triangle of `P H Pᵀ`, `H = Σ_f J_fᵀ J_f`, laid out in that
//!   order (a diagonal entry in every column, so that damping always has a place), built at
//!   block level from the variable adjacency and expanded to scalars — rows sorted within each
//!   column; the triangle is the one the factorization's variant reads, the lower for the
//!   supernodal, the upper for the simplicial. Assembled in the order it is eliminated, `H`
//!   goes to the factorization as it is (faer would otherwise copy every entry into its
//!   ordering at every factorization: a quarter of the factorization time of an online update
//!   of the simulation, a fifth of the LURCH calibration's); δ, the gradient and every
//!   right-hand side stay in the layout's order, and [`Structure::eliminated`] maps between
//!   the two. A factor may declare coordinates its residual never reads
//!   ([`Factor::unread_coordinates`](super::Factor)): their columns of `J_f` are zero, so are
//!   their products, and a variable's block is split where the factors reading its coordinates
//!   differ, so that the pattern leaves them out (a planar scanner's landmarks: their heights,
//!   held by a prior only, no longer couple every pose that sees them to the others, which
//!   halves the fill on a planar SLAM log);
//! * for every entry of each factor's local lower triangle, in the order
//!   `for q in 0..m_f { for p in q..m_f }`, the index of the CSC value it adds to
//!   (`hessian_destination`, laid out by `hessian_destinations.rs`; one past the pattern for a
//!   product with an unread coordinate, which is zero and dropped), and for each local column
//!   the row of δ it belongs to (`gradient_destination`), so numeric assembly is one pass of
//!   scatter-adds over flat buffers, without sorting or searching;
//! * the symbolic Cholesky of the pattern ([`super::cholesky`]: elimination tree, supernodes),
//!   analysed on one core while the destinations are laid out on the other;
//! * a split of the factors into contiguous chunks of similar work for parallel linearization.
//!
//! A change of structure is detected by [`Structure::describes`], which compares the layout and
//! each enabled factor's id, residual size and variables with the structure's.

use std::ops::Range;
use std::sync::Arc;

use faer::sparse::SymbolicSparseColMat;
use faer::Side;
// a map hashed per slot of the window at every update: SipHash's resistance to chosen keys
// buys nothing for ids the graph hands out, and costs as much as the look-up
use rustc_hash::FxHashMap as HashMap;

use super::block_pattern::{block_of, blocks_above, upper_pattern, EliminationOrder};
use super::cholesky::{CholeskyWorkspace, SymbolicFactorization};
use super::hessian_destinations::{StoredTriangle, Triangle};

use super::graph::{FactorEntry, FactorGraph, FactorId, VarId};
use super::normal_equations::Layout;

/// Below this many factors the linearization runs on the calling thread: rayon's hand-off costs
/// more than it saves on a small window.
pub const PARALLEL_MIN_FACTORS: usize = 256;
/// Chunks per rayon thread, so that uneven factor costs still balance.
const CHUNKS_PER_THREAD: usize = 8;

/// One enabled factor's place in the buffers.
#[derive(Clone, Debug)]
pub struct FactorPlan {
    pub id: FactorId,
    /// Its slots in [`Structure::slot_variables`] / [`Structure::slot_columns`].
    pub slots: Range<usize>,
    /// n_f, the residual length.
    pub residual_dim: usize,
    /// m_f, the number of stacked free tangent coordinates.
    pub local_dim: usize,
    /// Start of its m_f(m_f+1)/2 local lower-triangle entries in the flat Hessian buffer.
    pub hessian_at: usize,
    /// Start of its m_f local gradient entries in the flat gradient buffer.
    pub gradient_at: usize,
}

pub struct Structure {
    pub dim: usize,
    /// The variables the enabled factors read, sorted by id.
    pub variable_ids: Vec<VarId>,
    /// Column offset in δ of each dense variable (`None`: fixed).
    pub variable_offsets: Vec<Option<usize>>,
    pub factors: Vec<FactorPlan>,
    pub slot_variables: Vec<usize>,
    pub slot_columns: Vec<Option<usize>>,
    /// 32-bit: the largest buffer an update writes and reads (an entry per entry of every
    /// factor's local triangle), so half the memory to stream through after the caches went
    /// cold between two updates; `Triangle::stored` refuses a pattern it cannot index.
    pub hessian_destination: Vec<u32>,
    pub gradient_destination: Vec<usize>,
    /// Largest n_f · m_f and n_f, for the per-thread scratch.
    pub max_jacobian_len: usize,
    pub max_residual_dim: usize,
    /// One triangle of `P H Pᵀ`, `P` the elimination order: the one the factorization's variant
    /// reads ([`SymbolicFactorization::reads`]: lower for the supernodal, upper for the
    /// simplicial).
    pub symbolic: SymbolicSparseColMat<usize>,
    /// The row of δ of each row and column of `symbolic` (`P`'s permutation; the factorization
    /// shares it, to map right-hand sides).
    pub eliminated: Arc<[usize]>,
    /// CSC index of the diagonal entry of each row of δ (the first stored entry of its column in
    /// the lower triangle, the last in the upper).
    pub diagonal_at: Vec<usize>,
    pub cholesky: SymbolicFactorization,
    /// Contiguous factor ranges, linearized one per rayon task.
    pub chunks: Vec<Range<usize>>,
    /// Buffers only [`Structure::build`] uses, kept for the next structure.
    scratch: Scratch,
}

/// Buffers of the build that outlive it, so that the next structure reuses their memory: an
/// online window rebuilds its structure at every update, and fresh buffers of this size are
/// faulted in page by page each time.
#[derive(Default)]
struct Scratch {
    first_seen: FirstSeen,
    dense_of_slot: Vec<usize>,
    read: Vec<bool>,
}

/// The distinct variables of the slots in the order the slots first name them, and the index
/// of each in that list.
#[derive(Default)]
struct FirstSeen {
    ids: Vec<VarId>,
    index: HashMap<VarId, usize>,
}

/// What a new structure takes over from the one it replaces.
#[derive(Default)]
struct Buffers {
    factors: Vec<FactorPlan>,
    slot_variables: Vec<usize>,
    slot_columns: Vec<Option<usize>>,
    hessian_destination: Vec<u32>,
    gradient_destination: Vec<usize>,
    scratch: Scratch,
    /// The triangle the replaced structure stored.
    stored: Option<Side>,
}

impl From<Structure> for Buffers {
    fn from(s: Structure) -> Self {
        Self {
            stored: Some(s.cholesky.reads()),
            factors: s.factors,
            slot_variables: s.slot_variables,
            slot_columns: s.slot_columns,
            hessian_destination: s.hessian_destination,
            gradient_destination: s.gradient_destination,
            scratch: s.scratch,
        }
    }
}

/// The enabled factors, in the order of the structure.
pub fn enabled_factors(graph: &FactorGraph) -> Vec<(FactorId, &FactorEntry)> {
    graph.factors.iter().filter(|(_, e)| e.enabled).map(|(&id, e)| (id, e)).collect()
}

impl Structure {
    /// Whether this is the structure of `factors` on `layout`: the same factors in the same
    /// order, each with its residual size and its variables, and the same free variables at
    /// the same offsets (which fix every block's size: blocks are contiguous). A factor's
    /// columns and sizes follow from those (a variable keeps its domain for life and ids are
    /// never reused). Compared element by element, exactly: an online window differs at its
    /// first factor, and a solve that reuses the structure pays one pass over it.
    pub fn describes(&self, layout: &Layout, factors: &[(FactorId, &FactorEntry)]) -> bool {
        if self.dim != layout.dim || self.factors.len() != factors.len() {
            return false;
        }
        let same_factors = self.factors.iter().zip(factors).all(|(plan, (id, entry))| {
            let variables = entry.factor.variables();
            plan.id == *id
                && plan.residual_dim == entry.factor.residual_dim()
                && variables.len() == plan.slots.len()
                && variables
                    .iter()
                    .zip(&self.slot_variables[plan.slots.clone()])
                    .all(|(v, &d)| self.variable_ids[d] == *v)
        });
        // the free variables the factors read, in id order as the layout lists them
        let mut free =
            self.variable_ids.iter().zip(&self.variable_offsets).filter_map(|(id, offset)| offset.map(|o| (*id, o)));
        same_factors
            && layout.offsets.iter().all(|(&id, &offset)| free.next() == Some((id, offset)))
            && free.next().is_none()
    }

    /// The structure of `factors` on `layout`; its factorizations use `workspace`'s buffers, and it
    /// reuses the memory of `recycle`, the structure it replaces.
    pub fn build(
        graph: &FactorGraph,
        layout: &Layout,
        factors: &[(FactorId, &FactorEntry)],
        workspace: &CholeskyWorkspace,
        recycle: Option<Structure>,
    ) -> Self {
        let dim = layout.dim;
        let recycled = recycle.map(Buffers::from).unwrap_or_default();
        let Scratch { mut first_seen, mut dense_of_slot, mut read } = recycled.scratch;
        let variable_ids = dense_variables(factors, &mut first_seen, &mut dense_of_slot);
        // the layout's and the graph's maps are sorted by id too: one walk along each
        let mut offsets = layout.offsets.iter().peekable();
        let variable_offsets: Vec<Option<usize>> = variable_ids
            .iter()
            .map(|id| {
                while offsets.next_if(|(o, _)| *o < id).is_some() {}
                offsets.next_if(|(o, _)| *o == id).map(|(_, &offset)| offset)
            })
            .collect();
        let mut variables = graph.variables.range(variable_ids.first().copied().unwrap_or_default()..);
        let tangent_dims: Vec<usize> = variable_ids
            .iter()
            .map(|id| {
                let (_, variable) = variables.find(|(v, _)| *v == id).expect("a factor reads a variable of the graph");
                variable.domain.tangent_dim()
            })
            .collect();

        // per factor: slots, local columns, and the global row of each local column
        let mut plans = recycled.factors;
        plans.clear();
        let mut slot_variables = recycled.slot_variables;
        slot_variables.clear();
        let mut slot_columns = recycled.slot_columns;
        slot_columns.clear();
        let mut gradient_destination = recycled.gradient_destination;
        gradient_destination.clear();
        // beside each local column: whether the factor's residual reads it
        read.clear();
        let mut hessian_len = 0;
        let (mut max_jacobian_len, mut max_residual_dim) = (0, 0);
        let mut seen: Vec<(VarId, usize)> = Vec::new();
        for (id, entry) in factors {
            let start = slot_variables.len();
            let mut local_dim = 0;
            seen.clear();
            for &v in entry.factor.variables() {
                let d = dense_of_slot[slot_variables.len()];
                slot_variables.push(d);
                let column = variable_offsets[d].map(|offset| {
                    if let Some(&(_, c)) = seen.iter().find(|(w, _)| *w == v) {
                        return c;
                    }
                    let c = local_dim;
                    let k = tangent_dims[d];
                    seen.push((v, c));
                    gradient_destination.extend(offset..offset + k);
                    local_dim += k;
                    c
                });
                slot_columns.push(column);
            }
            let unread = entry.factor.unread_coordinates();
            let reads_from = read.len();
            read.resize(reads_from + local_dim, unread.is_empty());
            if !unread.is_empty() {
                // a variable named twice: a column is read if one of its occurrences reads it
                for (i, (&d, column)) in slot_variables[start..].iter().zip(&slot_columns[start..]).enumerate() {
                    let Some(first) = *column else { continue };
                    for c in 0..tangent_dims[d] {
                        if !unread.contains(&(i, c)) {
                            read[reads_from + first + c] = true;
                        }
                    }
                }
            }
            let residual_dim = entry.factor.residual_dim();
            max_jacobian_len = max_jacobian_len.max(residual_dim * local_dim);
            max_residual_dim = max_residual_dim.max(residual_dim);
            plans.push(FactorPlan {
                id: *id,
                slots: start..slot_variables.len(),
                residual_dim,
                local_dim,
                hessian_at: hessian_len,
                gradient_at: gradient_destination.len() - local_dim,
            });
            hessian_len += local_dim * (local_dim + 1) / 2;
        }

        let blocks = blocks_by_readers(&layout.blocks(), dim, &plans, &gradient_destination, &read);
        let below = block_adjacency(&blocks, &block_of(&blocks, dim), &plans, &gradient_destination, &read);
        // the pattern is laid out in elimination order, so that the factorization reads H as it
        // is assembled; `eliminated[k]` is the row of δ of its k-th row and column
        let mut order = EliminationOrder::new(&blocks, &below);
        let above = blocks_above(&order.below);
        let eliminated: Arc<[usize]> = std::mem::take(&mut order.eliminated).into();
        let upper_of = || {
            let (col_ptr, row_idx) = upper_pattern(&order.blocks, &above);
            SymbolicSparseColMat::new_checked(dim, dim, col_ptr, None, row_idx)
        };
        let analysis_of = |upper: &SymbolicSparseColMat<usize>| {
            SymbolicFactorization::in_elimination_order(upper.as_ref(), Arc::clone(&eliminated), workspace)
        };
        let layout_of = |side: Side, upper: Option<&SymbolicSparseColMat<usize>>, destinations: Vec<u32>| {
            let triangle = Triangle { side, dim, order: &order, above: &above, upper };
            triangle.stored(&plans, &gradient_destination, &read, hessian_len, destinations)
        };
        // the analysis (on the upper pattern) and the Hessian destinations of the triangle it will
        // read run side by side; that triangle is guessed as the previous structure's (an online
        // window keeps its character from one update to the next) and redone on a wrong guess.
        // The lower triangle is expanded from the blocks, so its side does not wait for the
        // upper pattern
        let guess = recycled.stored.unwrap_or(Side::Lower);
        let (upper, cholesky, guessed) = match guess {
            Side::Lower => {
                let ((upper, cholesky), guessed) = rayon::join(
                    || {
                        let upper = upper_of();
                        let cholesky = analysis_of(&upper);
                        (upper, cholesky)
                    },
                    || layout_of(Side::Lower, None, recycled.hessian_destination),
                );
                (upper, cholesky, guessed)
            }
            Side::Upper => {
                let upper = upper_of();
                let (cholesky, guessed) = rayon::join(
                    || analysis_of(&upper),
                    || layout_of(Side::Upper, Some(&upper), recycled.hessian_destination),
                );
                (upper, cholesky, guessed)
            }
        };
        // H is stored as the triangle the factorization's variant reads
        let stored = cholesky.reads();
        let StoredTriangle { pattern, hessian_destination, diagonal_at } =
            if stored == guess { guessed } else { layout_of(stored, Some(&upper), guessed.hessian_destination) };
        let symbolic = match pattern {
            Some(pattern) => pattern,
            None => upper,
        };
        let chunks = chunk_factors(&plans);
        Self {
            dim,
            variable_ids,
            variable_offsets,
            factors: plans,
            slot_variables,
            slot_columns,
            hessian_destination,
            gradient_destination,
            max_jacobian_len,
            max_residual_dim,
            symbolic,
            eliminated,
            diagonal_at,
            cholesky,
            chunks,
            scratch: Scratch { first_seen, dense_of_slot, read },
        }
    }

    /// Number of stored entries of the lower triangle.
    pub fn nnz(&self) -> usize {
        self.symbolic.row_idx().len()
    }

    /// Length of the flat per-factor Hessian buffer.
    pub fn hessian_len(&self) -> usize {
        self.hessian_destination.len()
    }
}

/// The variables the slots of `factors` name, sorted by id, and in `dense_of_slot` each slot's
/// index in that list. A hash map gives each distinct variable its first-seen index, and only
/// the distinct ones are sorted (a window names ~500 variables in ~5000 slots).
fn dense_variables(
    factors: &[(FactorId, &FactorEntry)],
    first_seen: &mut FirstSeen,
    dense_of_slot: &mut Vec<usize>,
) -> Vec<VarId> {
    let FirstSeen { ids, index } = first_seen;
    ids.clear();
    index.clear();
    dense_of_slot.clear();
    for (_, entry) in factors {
        for &v in entry.factor.variables() {
            let next = ids.len();
            let k = *index.entry(v).or_insert(next);
            if k == next {
                ids.push(v);
            }
            dense_of_slot.push(k);
        }
    }
    let mut by_id: Vec<usize> = (0..ids.len()).collect();
    by_id.sort_unstable_by_key(|&k| ids[k]);
    // the place in id order of each first-seen index
    let mut rank = vec![0; ids.len()];
    for (r, &k) in by_id.iter().enumerate() {
        rank[k] = r;
    }
    for d in dense_of_slot.iter_mut() {
        *d = rank[*d];
    }
    by_id.iter().map(|&k| ids[k]).collect()
}

/// The variables' blocks split where the factors reading their coordinates differ: two
/// coordinates of one variable stay in one block if the same factors read them. Each
/// coordinate gets the wrapping sum of a hash of every factor that reads it; a block is cut
/// between two neighbouring coordinates whose sums differ. (Equal sums of different reader
/// sets only keep a block whole, which is safe: the pattern is then a superset.) Without
/// unread coordinates, every block stays whole.
fn blocks_by_readers(
    blocks: &[(usize, usize)],
    dim: usize,
    plans: &[FactorPlan],
    rows_of: &[usize],
    read: &[bool],
) -> Vec<(usize, usize)> {
    if read.iter().all(|&r| r) {
        return blocks.to_vec();
    }
    let mut readers = vec![0u64; dim];
    for (f, plan) in plans.iter().enumerate() {
        let mark = splitmix64(f as u64);
        let local = plan.gradient_at..plan.gradient_at + plan.local_dim;
        for (&row, _) in rows_of[local.clone()].iter().zip(&read[local]).filter(|(_, &r)| r) {
            readers[row] = readers[row].wrapping_add(mark);
        }
    }
    let mut split = Vec::with_capacity(blocks.len());
    for &(offset, size) in blocks {
        let mut start = offset;
        for c in offset + 1..offset + size {
            if readers[c] != readers[c - 1] {
                split.push((start, c - start));
                start = c;
            }
        }
        split.push((start, offset + size - start));
    }
    split
}

/// A 64-bit mix of `x` (Steele, Lea and Flood's SplitMix64 finalizer).
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// For each block of δ, the blocks at or below it (itself included) that share a factor with
/// it (one that reads a coordinate of each), sorted.
fn block_adjacency(
    blocks: &[(usize, usize)],
    block_of: &[usize],
    plans: &[FactorPlan],
    rows_of: &[usize],
    read: &[bool],
) -> Vec<Vec<usize>> {
    let mut below: Vec<Vec<usize>> = (0..blocks.len()).map(|b| vec![b]).collect();
    let mut touched = Vec::new();
    for plan in plans {
        touched.clear();
        let local = plan.gradient_at..plan.gradient_at + plan.local_dim;
        touched.extend(rows_of[local.clone()].iter().zip(&read[local]).filter(|(_, &r)| r).map(|(&r, _)| block_of[r]));
        touched.dedup();
        for &a in &touched {
            for &b in &touched {
                if a > b {
                    below[b].push(a);
                }
            }
        }
    }
    for adjacent in &mut below {
        adjacent.sort_unstable();
        adjacent.dedup();
    }
    below
}

/// Contiguous ranges of factors of about equal work (∝ n_f m_f²), a few per thread; one range
/// when the graph is too small to pay for parallelism.
fn chunk_factors(plans: &[FactorPlan]) -> Vec<Range<usize>> {
    if plans.len() < PARALLEL_MIN_FACTORS {
        return std::iter::once(0..plans.len()).collect();
    }
    let work = |p: &FactorPlan| (p.residual_dim.max(1) * (p.local_dim + 1) * (p.local_dim + 1)) as f64;
    let total: f64 = plans.iter().map(work).sum();
    let count = (rayon::current_num_threads() * CHUNKS_PER_THREAD).max(1);
    let target = total / count as f64;
    let mut chunks = Vec::with_capacity(count);
    let (mut start, mut acc) = (0, 0.0);
    for (i, p) in plans.iter().enumerate() {
        acc += work(p);
        if acc >= target {
            chunks.push(start..i + 1);
            start = i + 1;
            acc = 0.0;
        }
    }
    if start < plans.len() {
        chunks.push(start..plans.len());
    }
    chunks
}
