//! Structural sparsity recorded once, values refilled in place.
//!
//! Assembly code writes its entries through a [`Sink`]. Run once in [`Sink::Record`] mode it
//! records every (row, column) it would ever touch — the same calls are made whatever the state,
//! so a slack segment or a zero block still contributes its entries — and [`Pattern::build`]
//! turns that list into compressed sparse columns plus a map from the k-th write to its slot.
//! Every later evaluation runs the same code in [`Sink::Fill`] mode, which adds each value into
//! its precomputed slot: no search, no allocation.

use nalgebra::{Matrix3, Matrix3x4};

/// Compressed-sparse-column structure of a matrix and the slot of each recorded write.
#[derive(Debug, Clone)]
pub struct Pattern {
    /// Number of rows.
    pub nrows: usize,
    /// Number of columns.
    pub ncols: usize,
    /// Column pointers (length ncols + 1).
    pub col_ptr: Vec<usize>,
    /// Row index of each stored entry, sorted within each column.
    pub row_idx: Vec<usize>,
    /// `slots[k]` is the position in the value array of the k-th write of the assembly.
    pub slots: Vec<usize>,
}

impl Pattern {
    /// Builds the pattern from the writes recorded in [`Sink::Record`] mode.
    pub fn build(nrows: usize, ncols: usize, writes: &[(usize, usize)]) -> Pattern {
        let mut entries: Vec<(usize, usize)> = writes.iter().map(|&(r, c)| (c, r)).collect();
        entries.sort_unstable();
        entries.dedup();
        let mut col_ptr = vec![0usize; ncols + 1];
        for &(c, r) in &entries {
            assert!(
                r < nrows && c < ncols,
                "entry ({r}, {c}) outside {nrows}×{ncols}"
            );
            col_ptr[c + 1] += 1;
        }
        for c in 0..ncols {
            col_ptr[c + 1] += col_ptr[c];
        }
        let row_idx: Vec<usize> = entries.iter().map(|&(_, r)| r).collect();
        let slots = writes
            .iter()
            .map(|&(r, c)| {
                let rows = &row_idx[col_ptr[c]..col_ptr[c + 1]];
                col_ptr[c]
                    + rows
                        .binary_search(&r)
                        .expect("recorded entry is in the pattern")
            })
            .collect();
        Pattern {
            nrows,
            ncols,
            col_ptr,
            row_idx,
            slots,
        }
    }

    /// Whether the k-th recorded write's slot holds entry (row, col).
    pub fn slot_is_at(&self, k: usize, row: usize, col: usize) -> bool {
        let Some(&slot) = self.slots.get(k) else {
            return false;
        };
        col < self.ncols
            && (self.col_ptr[col]..self.col_ptr[col + 1]).contains(&slot)
            && self.row_idx[slot] == row
    }

    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// The stored entries as (row, column) pairs in storage order.
    pub fn entries(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        (0..self.ncols).flat_map(move |c| {
            self.row_idx[self.col_ptr[c]..self.col_ptr[c + 1]]
                .iter()
                .map(move |&r| (r, c))
        })
    }
}

/// Where assembly writes go.
pub enum Sink<'a> {
    /// Record the (row, column) of every write.
    Record(&'a mut Vec<(usize, usize)>),
    /// Add each value into `values[slots[k]]` for the k-th write.
    Fill {
        /// Values in the pattern's storage order (zeroed by the caller).
        values: &'a mut [f64],
        /// The pattern's slot map.
        slots: &'a [usize],
        /// Writes so far.
        k: usize,
    },
    /// Check each write against the pattern instead of storing it: the k-th write must be at
    /// the (row, column) of `slots[k]`. Used by tests ([`crate::dae::TetherDae::check_jacobian_writes`]),
    /// never on the hot path.
    Check {
        /// The pattern the writes are checked against.
        pattern: &'a Pattern,
        /// Writes so far.
        k: usize,
        /// Writes beyond the pattern's slots or not at their slot's (row, column).
        misplaced: usize,
        /// The first misplaced write: (k, row, column).
        first: Option<(usize, usize, usize)>,
    },
}

impl<'a> Sink<'a> {
    /// A filling sink over zeroed `values`.
    pub fn fill(values: &'a mut [f64], pattern: &'a Pattern) -> Sink<'a> {
        values.iter_mut().for_each(|v| *v = 0.0);
        Sink::Fill {
            values,
            slots: &pattern.slots,
            k: 0,
        }
    }

    /// Adds `value` at (row, col).
    #[inline]
    pub fn add(&mut self, row: usize, col: usize, value: f64) {
        match self {
            Sink::Record(w) => w.push((row, col)),
            Sink::Fill { values, slots, k } => {
                values[slots[*k]] += value;
                *k += 1;
            }
            Sink::Check {
                pattern,
                k,
                misplaced,
                first,
            } => {
                if !pattern.slot_is_at(*k, row, col) {
                    *misplaced += 1;
                    first.get_or_insert((*k, row, col));
                }
                *k += 1;
            }
        }
    }

    /// Adds the 3×3 block `m` with its top-left corner at (row, col).
    #[inline]
    pub fn add3(&mut self, row: usize, col: usize, m: &Matrix3<f64>) {
        for j in 0..3 {
            for i in 0..3 {
                self.add(row + i, col + j, m[(i, j)]);
            }
        }
    }

    /// Adds the first `width` columns of the 3×4 block `m` at (row, col).
    #[inline]
    pub fn add3xw(&mut self, row: usize, col: usize, m: &Matrix3x4<f64>, width: usize) {
        for j in 0..width {
            for i in 0..3 {
                self.add(row + i, col + j, m[(i, j)]);
            }
        }
    }

    /// Number of writes made so far in fill mode (for consistency checks).
    pub fn writes(&self) -> usize {
        match self {
            Sink::Record(w) => w.len(),
            Sink::Fill { k, .. } | Sink::Check { k, .. } => *k,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pattern_maps_repeated_writes_to_one_slot() {
        let writes = vec![(2, 1), (0, 0), (2, 1), (1, 1)];
        let p = Pattern::build(3, 2, &writes);
        assert_eq!(p.col_ptr, vec![0, 1, 3]);
        assert_eq!(p.row_idx, vec![0, 1, 2]);
        assert_eq!(p.slots, vec![2, 0, 2, 1]);
        let mut values = vec![9.0; 3];
        let mut sink = Sink::fill(&mut values, &p);
        for (k, &(r, c)) in writes.iter().enumerate() {
            sink.add(r, c, k as f64 + 1.0);
        }
        assert_eq!(values, vec![2.0, 4.0, 4.0]);
    }

    #[test]
    fn check_sink_reports_writes_out_of_order_and_beyond_the_pattern() {
        // The recorded order (2,1), (0,0), (2,1), (1,1) replayed: no misplaced write. Swapping
        // the first two writes misplaces both; a fifth write has no slot.
        let writes = vec![(2, 1), (0, 0), (2, 1), (1, 1)];
        let p = Pattern::build(3, 2, &writes);
        let replay = |w: &[(usize, usize)]| {
            let mut sink = Sink::Check {
                pattern: &p,
                k: 0,
                misplaced: 0,
                first: None,
            };
            for &(r, c) in w {
                sink.add(r, c, 1.0);
            }
            match sink {
                Sink::Check {
                    k,
                    misplaced,
                    first,
                    ..
                } => (k, misplaced, first),
                _ => unreachable!(),
            }
        };
        assert_eq!(replay(&writes), (4, 0, None));
        let swapped = [(0, 0), (2, 1), (2, 1), (1, 1)];
        assert_eq!(replay(&swapped), (4, 2, Some((0, 0, 0))));
        let longer = [(2, 1), (0, 0), (2, 1), (1, 1), (1, 1)];
        assert_eq!(replay(&longer), (5, 1, Some((4, 1, 1))));
    }
}
