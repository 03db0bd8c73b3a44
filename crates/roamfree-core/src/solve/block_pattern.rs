//! The block pattern of one triangle of the normal equations: the elimination order of the
//! blocks (approximate minimum degree on the block graph, [`super::cholesky`]), the CSC
//! pattern of the lower or the upper triangle expanded from the block adjacency, and where an
//! entry of either is stored. [`super::structure`] builds its pattern and its Hessian
//! destinations from these.

use faer::Side;

use super::cholesky::block_amd_order;

/// The stored position of the entry `(p, q)` and in which of the two its line lies: in `q`'s
/// column (`in_column`), or in `q`'s row across the columns of `p`'s block.
#[derive(Clone, Copy, Debug)]
pub(super) struct RunPair {
    pub(super) at: usize,
    pub(super) in_column: bool,
}

/// Where an entry of the stored triangle is stored, from its block pattern.
///
/// Lower ([`lower_pattern`]): column `c` of block B holds the rows `c..` of B, then every row of
/// each block of `adjacent[B]` (= `below[B]`) after B, in order, so the entry (r, c) of block
/// A ≠ B sits at `col_ptr[c] + starts[B][k] − (c − B's first column) + (r − A's first row)`, k
/// the place of A in `adjacent[B]` and `starts[B][k]` the rows of the blocks before it.
///
/// Upper ([`upper_pattern`]): column `c` of block B holds every row of each block of
/// `adjacent[B]` (the blocks above it, B last), B's own only up to `c`, so the entry (r, c) of
/// block A ≤ B sits at `col_ptr[c] + starts[B][k] + (r − A's first row)`.
pub(super) struct BlockPositions<'a> {
    blocks: &'a [(usize, usize)],
    adjacent: &'a [Vec<usize>],
    col_ptr: &'a [usize],
    pub(super) block_of: Vec<usize>,
    starts: Vec<Vec<usize>>,
    side: Side,
}

impl<'a> BlockPositions<'a> {
    /// `block_of`: the block of each row of δ ([`block_of`]).
    pub(super) fn new(
        blocks: &'a [(usize, usize)],
        adjacent: &'a [Vec<usize>],
        col_ptr: &'a [usize],
        block_of: Vec<usize>,
        side: Side,
    ) -> Self {
        let starts = adjacent
            .iter()
            .map(|adjacent| {
                let mut at = 0;
                adjacent
                    .iter()
                    .map(|&a| {
                        let start = at;
                        at += blocks[a].1;
                        start
                    })
                    .collect()
            })
            .collect();
        Self { blocks, adjacent, col_ptr, block_of, starts, side }
    }

    /// The (row, column) where the triangle stores the entry (`p`, `q`) of the symmetric matrix.
    pub(super) fn stored(&self, p: usize, q: usize) -> (usize, usize) {
        match self.side {
            Side::Lower => (p.max(q), p.min(q)),
            Side::Upper => (p.min(q), p.max(q)),
        }
    }

    /// Index in the CSC values of (row, col), an entry of the stored triangle's pattern.
    /// `last`: the block pair of the call before and the place it found (a factor's entries
    /// come block pair by block pair, so the search is rarely needed).
    pub(super) fn at(&self, row: usize, col: usize, last: &mut (usize, usize, usize)) -> usize {
        let (a, b) = (self.block_of[row], self.block_of[col]);
        if a == b && self.side == Side::Lower {
            return self.col_ptr[col] + row - col;
        }
        if (last.0, last.1) != (a, b) {
            let k = self.adjacent[b].binary_search(&a).expect("the pattern holds every factor's entries");
            *last = (a, b, k);
        }
        let within = row - self.blocks[a].0;
        match self.side {
            Side::Lower => self.col_ptr[col] + self.starts[b][last.2] - (col - self.blocks[b].0) + within,
            Side::Upper => self.col_ptr[col] + self.starts[b][last.2] + within,
        }
    }

    pub(super) fn side(&self) -> Side {
        self.side
    }

    /// Where column `c` starts.
    pub(super) fn column_start(&self, c: usize) -> usize {
        self.col_ptr[c]
    }

    /// The part of an entry's position that depends on its column `c` alone, the rest being
    /// fixed by the pair of blocks and the row within its block: `col_ptr[c]`, less `c` in the
    /// lower triangle, where each next column of a block starts one row further down.
    pub(super) fn column_term(&self, c: usize) -> usize {
        match self.side {
            Side::Lower => self.col_ptr[c] - c,
            Side::Upper => self.col_ptr[c],
        }
    }

    /// [`RunPair`] of the entry `(p, q)`.
    pub(super) fn pair(&self, p: usize, q: usize, last: &mut (usize, usize, usize)) -> RunPair {
        let (row, col) = self.stored(p, q);
        RunPair { at: self.at(row, col, last), in_column: col == q }
    }
}

pub(super) fn blocks_above(below: &[Vec<usize>]) -> Vec<Vec<usize>> {
    let mut above: Vec<Vec<usize>> = vec![Vec::new(); below.len()];
    for (a, adjacent) in below.iter().enumerate() {
        for &b in adjacent {
            above[b].push(a); // a visited in increasing order: each list comes out sorted
        }
    }
    above
}

/// The elimination order ([`block_amd_order`] on the block graph) and the blocks in it.
pub(super) struct EliminationOrder {
    /// `(offset, size)` of each block, renumbered in elimination order (offsets in `P δ`).
    pub(super) blocks: Vec<(usize, usize)>,
    /// The block adjacency ([`super::structure`]: the blocks at or below each) in the new
    /// numbering.
    pub(super) below: Vec<Vec<usize>>,
    /// Row of δ of each row of `P δ`, and the inverse: row of `P δ` of each row of δ.
    pub(super) eliminated: Vec<usize>,
    pub(super) position: Vec<usize>,
}

impl EliminationOrder {
    pub(super) fn new(blocks: &[(usize, usize)], below: &[Vec<usize>]) -> Self {
        let order = block_amd_order(blocks, below);
        let mut renumbered = vec![0; blocks.len()];
        for (k, &b) in order.iter().enumerate() {
            renumbered[b] = k;
        }
        let mut new_blocks = Vec::with_capacity(blocks.len());
        let mut eliminated = Vec::with_capacity(blocks.iter().map(|b| b.1).sum());
        for &b in &order {
            let (offset, size) = blocks[b];
            new_blocks.push((eliminated.len(), size));
            eliminated.extend(offset..offset + size);
        }
        let mut position = vec![0; eliminated.len()];
        for (k, &row) in eliminated.iter().enumerate() {
            position[row] = k;
        }
        let mut new_below: Vec<Vec<usize>> = vec![Vec::new(); blocks.len()];
        for (b, adjacent) in below.iter().enumerate() {
            for &a in adjacent {
                let (x, y) = (renumbered[a], renumbered[b]);
                new_below[x.min(y)].push(x.max(y));
            }
        }
        for adjacent in &mut new_below {
            adjacent.sort_unstable();
            adjacent.dedup();
        }
        Self { blocks: new_blocks, below: new_below, eliminated, position }
    }
}

/// The block of each of the `dim` rows of δ.
pub(super) fn block_of(blocks: &[(usize, usize)], dim: usize) -> Vec<usize> {
    let mut block_of = vec![0usize; dim];
    for (b, &(offset, size)) in blocks.iter().enumerate() {
        block_of[offset..offset + size].fill(b);
    }
    block_of
}

/// CSC pattern of the lower triangle: the block adjacency expanded to scalars.
pub(super) fn lower_pattern(blocks: &[(usize, usize)], below: &[Vec<usize>]) -> (Vec<usize>, Vec<usize>) {
    let mut col_ptr = Vec::with_capacity(blocks.iter().map(|b| b.1).sum::<usize>() + 1);
    let mut row_idx = Vec::new();
    col_ptr.push(0);
    for (b, &(offset, size)) in blocks.iter().enumerate() {
        for c in offset..offset + size {
            for &a in &below[b] {
                let (ro, rs) = blocks[a];
                let first = if a == b { c } else { ro };
                row_idx.extend(first..ro + rs);
            }
            col_ptr.push(row_idx.len());
        }
    }
    (col_ptr, row_idx)
}

/// CSC pattern of the upper triangle (the transpose of [`lower_pattern`]'s): column `c` of block
/// B holds every row of each block of `above[B]` ([`blocks_above`]: B last), B's own up to `c`.
pub(super) fn upper_pattern(blocks: &[(usize, usize)], above: &[Vec<usize>]) -> (Vec<usize>, Vec<usize>) {
    let mut col_ptr = Vec::with_capacity(blocks.iter().map(|b| b.1).sum::<usize>() + 1);
    let mut row_idx = Vec::new();
    col_ptr.push(0);
    for (b, &(offset, size)) in blocks.iter().enumerate() {
        for c in offset..offset + size {
            for &a in &above[b] {
                let (ro, rs) = blocks[a];
                let end = if a == b { c + 1 } else { ro + rs };
                row_idx.extend(ro..end);
            }
            col_ptr.push(row_idx.len());
        }
    }
    (col_ptr, row_idx)
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use proptest::prelude::*;

    use super::*;

    /// Block sizes and, per block, some blocks below it (indices ≥ it, itself always).
    fn block_graph() -> impl Strategy<Value = (Vec<(usize, usize)>, Vec<Vec<usize>>)> {
        prop::collection::vec(1usize..5, 1..12)
            .prop_flat_map(|sizes| {
                let n = sizes.len();
                let below = (0..n)
                    .map(|b| {
                        prop::collection::btree_set(b..n, 0..4)
                            .prop_map(move |set| set.into_iter().chain([b]).collect())
                    })
                    .collect::<Vec<_>>();
                (Just(sizes), below)
            })
            .prop_map(|(sizes, below): (Vec<usize>, Vec<Vec<usize>>)| {
                let mut offset = 0;
                let blocks = sizes
                    .iter()
                    .map(|&k| {
                        offset += k;
                        (offset - k, k)
                    })
                    .collect();
                let below = below
                    .into_iter()
                    .map(|mut adjacent| {
                        adjacent.sort_unstable();
                        adjacent.dedup();
                        adjacent
                    })
                    .collect();
                (blocks, below)
            })
    }

    fn entries(col_ptr: &[usize], row_idx: &[usize], transpose: bool) -> BTreeSet<(usize, usize)> {
        (0..col_ptr.len() - 1)
            .flat_map(|c| {
                row_idx[col_ptr[c]..col_ptr[c + 1]].iter().map(move |&r| if transpose { (c, r) } else { (r, c) })
            })
            .collect()
    }

    proptest! {
        #[test]
        fn the_upper_pattern_is_the_transpose_of_the_lower_one((blocks, below) in block_graph()) {
            let (lower_ptr, lower_rows) = lower_pattern(&blocks, &below);
            let (upper_ptr, upper_rows) = upper_pattern(&blocks, &blocks_above(&below));
            prop_assert_eq!(entries(&lower_ptr, &lower_rows, false), entries(&upper_ptr, &upper_rows, true));
            prop_assert_eq!(lower_rows.len(), upper_rows.len());
            // rows sorted within each column, as faer's checked constructor requires
            for c in 0..upper_ptr.len() - 1 {
                prop_assert!(upper_rows[upper_ptr[c]..upper_ptr[c + 1]].windows(2).all(|w| w[0] < w[1]));
                prop_assert!(upper_rows[upper_ptr[c]..upper_ptr[c + 1]].iter().all(|&r| r <= c));
            }
        }

        #[test]
        fn the_elimination_order_renumbers_blocks_and_keeps_each_contiguous((blocks, below) in block_graph()) {
            let dim: usize = blocks.iter().map(|b| b.1).sum();
            let order = EliminationOrder::new(&blocks, &below);
            let mut seen = order.eliminated.clone();
            seen.sort_unstable();
            prop_assert_eq!(seen, (0..dim).collect::<Vec<_>>());
            for (k, &row) in order.eliminated.iter().enumerate() {
                prop_assert_eq!(order.position[row], k);
            }
            // the same couplings, renumbered: (a, b) adjacent before iff adjacent after
            let old_block_of = block_of(&blocks, dim);
            let new_block_of = block_of(&order.blocks, dim);
            let pairs = |below: &[Vec<usize>]| -> BTreeSet<(usize, usize)> {
                below.iter().enumerate().flat_map(|(b, adj)| adj.iter().map(move |&a| (a.min(b), a.max(b)))).collect()
            };
            let mapped: BTreeSet<(usize, usize)> = pairs(&below)
                .into_iter()
                .map(|(a, b)| {
                    let (x, y) = (new_block_of[order.position[blocks[a].0]], new_block_of[order.position[blocks[b].0]]);
                    (x.min(y), x.max(y))
                })
                .collect();
            prop_assert_eq!(mapped, pairs(&order.below));
            // a block's rows stay contiguous and in their order
            for &(offset, size) in &blocks {
                let start = order.position[offset];
                for c in 0..size {
                    prop_assert_eq!(order.position[offset + c], start + c);
                    prop_assert_eq!(old_block_of[offset + c], old_block_of[offset]);
                }
            }
        }
    }
}
