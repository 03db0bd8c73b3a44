//! Where each factor's share of `H` goes: the CSC index, in the stored triangle of `P H Pᵀ`
//! ([`super::structure`]), of every entry of each factor's local lower triangle.
//!
//! A factor's local columns fall into *runs*: consecutive rows of `P H Pᵀ` in one block, all
//! read by the factor or all unread. For a pair of runs (p-run, q-run) the stored entries lie
//! either in the columns of the q-run, each column holding the p-run's rows consecutively, or
//! in the rows of the q-run, across the p-run's consecutive columns. The entry in row r and
//! column c, c in a block whose first column is c₀, is at
//!
//! ```text
//!   lower triangle:  col_ptr[c] + s − (c − c₀) + (r − r₀)
//!   upper triangle:  col_ptr[c] + s + (r − r₀)
//! ```
//!
//! with r₀ the first row of r's block and s where that block's rows start in column c₀ (a
//! column of the lower triangle begins at its diagonal, one row further down than the column
//! before it). Along a pair of runs, everything but the column's own term — `col_ptr[c] − c`
//! or `col_ptr[c]` ([`BlockPositions::column_term`]) — and the row's offset is fixed: one
//! position look-up per pair, then arithmetic. The factors are split into spans written in
//! parallel; debug builds check every entry against the entry-by-entry definition
//! ([`BlockPositions::at`]).

use std::ops::Range;

use faer::sparse::SymbolicSparseColMat;
use faer::Side;
use rayon::prelude::*;

use super::block_pattern::{block_of, lower_pattern, BlockPositions, EliminationOrder, RunPair};
use super::structure::{FactorPlan, PARALLEL_MIN_FACTORS};

/// Spans of factors whose destinations are laid out in parallel.
const SPANS: usize = 4;

/// The elimination order and the patterns a stored triangle is laid out from: the upper
/// pattern is needed for the upper triangle only (the lower is expanded here from the blocks).
pub(super) struct Triangle<'a> {
    pub(super) side: Side,
    pub(super) dim: usize,
    pub(super) order: &'a EliminationOrder,
    pub(super) above: &'a [Vec<usize>],
    pub(super) upper: Option<&'a SymbolicSparseColMat<usize>>,
}

/// One triangle of `P H Pᵀ` as stored: its pattern (`None`: the upper pattern it was given), the
/// CSC index of every factor's local entries, and of each row of δ's diagonal entry.
pub(super) struct StoredTriangle {
    pub(super) pattern: Option<SymbolicSparseColMat<usize>>,
    pub(super) hessian_destination: Vec<u32>,
    pub(super) diagonal_at: Vec<usize>,
}

impl Triangle<'_> {
    /// The triangle laid out for `plans` (`rows_of`, `read`: each local column's row of δ and
    /// whether its factor reads it), reusing the buffer `destinations`.
    pub(super) fn stored(
        &self,
        plans: &[FactorPlan],
        rows_of: &[usize],
        read: &[bool],
        hessian_len: usize,
        mut destinations: Vec<u32>,
    ) -> StoredTriangle {
        let (order, dim) = (self.order, self.dim);
        let pattern = match self.side {
            Side::Upper => None,
            Side::Lower => {
                let (col_ptr, row_idx) = lower_pattern(&order.blocks, &order.below);
                Some(SymbolicSparseColMat::new_checked(dim, dim, col_ptr, None, row_idx))
            }
        };
        let triangle = pattern.as_ref().or(self.upper).expect("the upper triangle is laid out on the upper pattern");
        let (col_ptr, row_idx) = (triangle.col_ptr(), triangle.row_idx());
        let unread_entry = row_idx.len();
        assert!(
            u32::try_from(unread_entry).is_ok(),
            "normal equations with {unread_entry} stored entries: more than the 2³² − 1 a destination indexes"
        );
        let adjacent = if self.side == Side::Lower { &order.below[..] } else { self.above };
        let positions = BlockPositions::new(&order.blocks, adjacent, col_ptr, block_of(&order.blocks, dim), self.side);
        destinations.clear();
        destinations.resize(hessian_len, 0);
        // the factors in a few spans of about equal length, each writing its own part
        let mut spans = Vec::new();
        let mut rest = &mut destinations[..];
        let per_span = hessian_len.div_ceil(SPANS).max(1);
        let (mut start, mut taken) = (0, 0);
        for (f, plan) in plans.iter().enumerate() {
            let end = plan.hessian_at + plan.local_dim * (plan.local_dim + 1) / 2;
            if end - taken >= per_span || f + 1 == plans.len() {
                let (span, tail) = std::mem::take(&mut rest).split_at_mut(end - taken);
                spans.push((start..f + 1, span));
                rest = tail;
                (start, taken) = (f + 1, end);
            }
        }
        let fill = |(factors, span): (Range<usize>, &mut [u32])| {
            let (mut runs, mut pairs, mut last, mut at) = (Vec::new(), Vec::new(), (usize::MAX, usize::MAX, 0), 0);
            for plan in &plans[factors] {
                let local = plan.gradient_at..plan.gradient_at + plan.local_dim;
                let rows = rows_of[local.clone()].iter().map(|&r| order.position[r]);
                runs_of(rows, &read[local], &positions.block_of, &mut runs);
                let len = plan.local_dim * (plan.local_dim + 1) / 2;
                let out = &mut span[at..at + len];
                destinations_of(&runs, &positions, unread_entry, (&mut last, &mut pairs), out, row_idx);
                at += len;
            }
        };
        if plans.len() < PARALLEL_MIN_FACTORS {
            spans.into_iter().for_each(fill);
        } else {
            spans.into_par_iter().for_each(fill);
        }
        // the diagonal is the first stored entry of its column in the lower triangle, the last
        // in the upper
        let diagonal_at = order
            .position
            .iter()
            .map(|&k| if self.side == Side::Lower { col_ptr[k] } else { col_ptr[k + 1] - 1 })
            .collect();
        StoredTriangle { pattern, hessian_destination: destinations, diagonal_at }
    }
}

/// A run of one factor's local columns whose rows of `P H Pᵀ` are consecutive and in one block,
/// all read by the factor or all unread: their entries in a column (or a row) of the stored
/// triangle are consecutive, so a run needs one position look-up rather than one per entry.
#[derive(Clone, Copy, Debug)]
struct ColumnRun {
    /// First row of `P H Pᵀ`, and how many.
    row: usize,
    len: usize,
    read: bool,
}

/// The runs of a factor's local columns, `rows` their rows of `P H Pᵀ` in local order.
fn runs_of(rows: impl Iterator<Item = usize>, read: &[bool], block_of: &[usize], runs: &mut Vec<ColumnRun>) {
    runs.clear();
    for (row, &read) in rows.zip(read) {
        if let Some(last) = runs.last_mut() {
            if last.read == read && row == last.row + last.len && block_of[row] == block_of[last.row] {
                last.len += 1;
                continue;
            }
        }
        runs.push(ColumnRun { row, len: 1, read });
    }
}

/// The CSC index of every entry of a factor's local lower triangle, in the order
/// `for q in 0..m { for p in q..m }`, its local columns given as `runs`; `unread` for a product
/// with an unread coordinate.
fn destinations_of(
    runs: &[ColumnRun],
    positions: &BlockPositions<'_>,
    unread: usize,
    (last, pairs): (&mut (usize, usize, usize), &mut Vec<Option<RunPair>>),
    out: &mut [u32],
    row_idx: &[usize],
) {
    let mut k = 0;
    for (r, run) in runs.iter().enumerate() {
        // for each later run, the entry at the first row of each and how it moves from there
        // (`None`: a product with an unread coordinate). Two runs never interleave: a run lies
        // in one block, distinct variables have distinct blocks, and a variable's columns are
        // consecutive in its factor (named twice, it has one set of them)
        pairs.clear();
        pairs.extend(runs[r + 1..].iter().map(|p| {
            debug_assert!(p.row > run.row + run.len - 1 || p.row + p.len - 1 < run.row, "interleaved runs");
            (run.read && p.read).then(|| positions.pair(p.row, run.row, last))
        }));
        let own = if run.read { positions.pair(run.row, run.row, last).at } else { unread };
        for i in 0..run.len {
            let q = run.row + i;
            // p from q on: the rest of q's run (the diagonal block), then every later run
            if !run.read {
                put(out, &mut k, std::iter::repeat_n(unread, run.len - i));
            } else {
                match positions.side() {
                    // column q, from its diagonal down
                    Side::Lower => {
                        let start = positions.column_start(q);
                        put(out, &mut k, start..start + run.len - i)
                    }
                    // row q, from its diagonal right
                    Side::Upper => {
                        let offset = own - positions.column_start(run.row) + i;
                        put(out, &mut k, (q..run.row + run.len).map(|c| positions.column_start(c) + offset))
                    }
                }
            }
            for (p, pair) in runs[r + 1..].iter().zip(pairs.iter()) {
                match pair {
                    Some(RunPair { at, in_column: true }) => {
                        let start = at + positions.column_term(q) - positions.column_term(run.row);
                        put(out, &mut k, start..start + p.len);
                    }
                    Some(RunPair { at, in_column: false }) => {
                        let offset = at - positions.column_term(p.row) + i;
                        put(out, &mut k, (p.row..p.row + p.len).map(|c| positions.column_term(c) + offset));
                    }
                    // identically zero, and not in the pattern
                    None => put(out, &mut k, std::iter::repeat_n(unread, p.len)),
                }
            }
        }
    }
    if cfg!(debug_assertions) {
        // entry by entry, as the triangle is defined
        let rows: Vec<(usize, bool)> =
            runs.iter().flat_map(|r| (r.row..r.row + r.len).map(|row| (row, r.read))).collect();
        let mut at = 0;
        for (q, &(row_q, read_q)) in rows.iter().enumerate() {
            for &(row_p, read_p) in &rows[q..] {
                let (row, col) = positions.stored(row_p, row_q);
                let expected =
                    if read_p && read_q { positions.at(row, col, &mut (usize::MAX, usize::MAX, 0)) } else { unread };
                debug_assert_eq!(out[at] as usize, expected, "the destination of ({row_p}, {row_q})");
                debug_assert!(expected == unread || row_idx[expected] == row);
                at += 1;
            }
        }
        debug_assert_eq!(at, out.len());
        debug_assert_eq!(k, out.len());
    }
}

/// Write `values` into `out` from `k` on, and move `k` past them.
fn put(out: &mut [u32], k: &mut usize, values: impl ExactSizeIterator<Item = usize>) {
    let len = values.len();
    // every position is at most the pattern's length, which `Triangle::stored` checked fits
    for (slot, v) in out[*k..*k + len].iter_mut().zip(values) {
        *slot = v as u32;
    }
    *k += len;
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use crate::solve::block_pattern::{blocks_above, upper_pattern};

    /// Factors, each as the blocks it touches and, per local column, whether it reads it.
    type Factors = Vec<(Vec<usize>, Vec<bool>)>;

    /// Block sizes, and factors: each the blocks it touches (distinct, in its own order) and, per
    /// local column, whether it reads it. Up to 300 factors, past the parallel threshold.
    fn factors_on_blocks() -> impl Strategy<Value = (Vec<usize>, Factors)> {
        prop::collection::vec(1usize..5, 1..10).prop_flat_map(|sizes| {
            let n = sizes.len();
            let factor = prop::collection::btree_set(0..n, 1..=n.min(3))
                .prop_flat_map(|set| Just(set.into_iter().collect::<Vec<_>>()).prop_shuffle())
                .prop_flat_map({
                    let sizes = sizes.clone();
                    move |blocks| {
                        let m: usize = blocks.iter().map(|&b| sizes[b]).sum();
                        (Just(blocks), prop::collection::vec(prop::bool::weighted(0.85), m))
                    }
                });
            (Just(sizes), prop::collection::vec(factor, 1..300))
        })
    }

    proptest! {
        #[test]
        fn every_read_entry_lands_in_its_row_and_column_of_the_stored_triangle(
            (sizes, factors) in factors_on_blocks()
        ) {
            let mut blocks = Vec::new();
            let mut offset = 0;
            for &k in &sizes {
                blocks.push((offset, k));
                offset += k;
            }
            let dim = offset;
            // the coupling of two blocks by a factor that reads a coordinate of each
            let mut below: Vec<Vec<usize>> = (0..blocks.len()).map(|b| vec![b]).collect();
            let (mut plans, mut rows_of, mut read) = (Vec::new(), Vec::new(), Vec::new());
            let mut hessian_len = 0;
            for (f, (touched, reads)) in factors.iter().enumerate() {
                let mut column = 0;
                let mut reading = Vec::new();
                for &b in touched {
                    let (o, k) = blocks[b];
                    rows_of.extend(o..o + k);
                    if reads[column..column + k].iter().any(|&r| r) {
                        reading.push(b);
                    }
                    column += k;
                }
                read.extend_from_slice(reads);
                for &a in &reading {
                    for &b in &reading {
                        if a > b {
                            below[b].push(a);
                        }
                    }
                }
                let m = column;
                plans.push(FactorPlan {
                    id: f,
                    slots: 0..0,
                    residual_dim: 1,
                    local_dim: m,
                    hessian_at: hessian_len,
                    gradient_at: rows_of.len() - m,
                });
                hessian_len += m * (m + 1) / 2;
            }
            for adjacent in &mut below {
                adjacent.sort_unstable();
                adjacent.dedup();
            }
            let order = EliminationOrder::new(&blocks, &below);
            let above = blocks_above(&order.below);
            let (col_ptr, row_idx) = upper_pattern(&order.blocks, &above);
            let upper = SymbolicSparseColMat::new_checked(dim, dim, col_ptr, None, row_idx);
            for side in [Side::Lower, Side::Upper] {
                // the lower triangle without the upper pattern, as the structure lays it out
                let given = (side == Side::Upper).then_some(&upper);
                let triangle = Triangle { side, dim, order: &order, above: &above, upper: given };
                let stored = triangle.stored(&plans, &rows_of, &read, hessian_len, Vec::new());
                let pattern = stored.pattern.as_ref().unwrap_or(&upper);
                let (col_ptr, row_idx) = (pattern.col_ptr(), pattern.row_idx());
                let unread = row_idx.len();
                prop_assert_eq!(stored.hessian_destination.len(), hessian_len);
                // where (row, col) of the stored triangle is, by the pattern's definition
                let lies_at = |at: usize, row: usize, col: usize| {
                    (col_ptr[col]..col_ptr[col + 1]).contains(&at) && row_idx[at] == row
                };
                for plan in &plans {
                    let local = plan.gradient_at..plan.gradient_at + plan.local_dim;
                    let rows: Vec<usize> = rows_of[local.clone()].iter().map(|&r| order.position[r]).collect();
                    let reads = &read[local];
                    let mut at = plan.hessian_at;
                    for q in 0..plan.local_dim {
                        for p in q..plan.local_dim {
                            let destination = stored.hessian_destination[at] as usize;
                            if reads[p] && reads[q] {
                                let (row, col) = match side {
                                    Side::Lower => (rows[p].max(rows[q]), rows[p].min(rows[q])),
                                    Side::Upper => (rows[p].min(rows[q]), rows[p].max(rows[q])),
                                };
                                prop_assert!(
                                    lies_at(destination, row, col),
                                    "({}, {}) of factor {} at {}",
                                    p,
                                    q,
                                    plan.id,
                                    destination
                                );
                            } else {
                                prop_assert_eq!(destination, unread);
                            }
                            at += 1;
                        }
                    }
                }
                for (r, &d) in stored.diagonal_at.iter().enumerate() {
                    let k = order.position[r];
                    prop_assert!(lies_at(d, k, k));
                }
            }
        }
    }
}
