//! Fill-reducing elimination order for the vapour system: nested dissection by coordinate
//! bisection of the pores' power centres.
//!
//! On the all-gas systems of the drying networks AMD (faer's default) leaves a fill that grows
//! like pores^1.66 (nnz(L) 1.5 M for 14 k rows, 32 M for 93 k); nested dissection orders each
//! half before the layer of pores that separates them, recursively, and grows like pores^1.4
//! (1.4 M and 19 M). It is not always better: AMD wins on regular lattices and by 10-15 % on the
//! irregular gas regions of mid-drying, so the bordered solver keeps, for gas regions of 20 000
//! rows and more, whichever factor has fewer entries on the front rows' paths (docs/drying.md).
//!
//! Free of I/O and logging.

/// Parts of at most this many rows are not split further (kept in their given order). Measured
/// on the all-gas systems of mono6400 and mono10000: 32 gives 1.59x and 1.70x less fill than
/// AMD, 128 gives 1.55x and 1.66x, 512 gives 1.28x and 1.48x.
pub(crate) const LEAF_SIZE: usize = 32;

/// Elimination order of a symmetric pattern (`col_ptr`, `row_idx`: full storage, column `i`
/// lists the neighbours of row `i`; the diagonal may be listed) whose row `i` sits at
/// `positions[i]`: `order[k]` is the row eliminated k-th.
///
/// Each part is split at the median of its longest extent; the rows of the smaller side that
/// touch the other side form the separator, ordered after both sides. Coordinate ties are broken
/// by row index, so the order depends on the input only.
///
/// A path of rows gets a fill-free order: each separator is one row that cuts it (tested on 50
/// rows).
pub(crate) fn nested_dissection(
    positions: &[[f64; 3]],
    col_ptr: &[usize],
    row_idx: &[usize],
) -> Vec<usize> {
    nested_dissection_with_leaf(positions, col_ptr, row_idx, LEAF_SIZE)
}

/// [`nested_dissection`] with a chosen leaf size (at least 1).
pub(crate) fn nested_dissection_with_leaf(
    positions: &[[f64; 3]],
    col_ptr: &[usize],
    row_idx: &[usize],
    leaf: usize,
) -> Vec<usize> {
    let n = positions.len();
    let mut dissection = Dissection {
        positions,
        col_ptr,
        row_idx,
        side: vec![Side::Outside; n],
        leaf: leaf.max(1),
        order: Vec::with_capacity(n),
    };
    let mut rows: Vec<usize> = (0..n).collect();
    dissection.split(&mut rows);
    dissection.order
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Side {
    Outside,
    Low,
    High,
}

struct Dissection<'a> {
    positions: &'a [[f64; 3]],
    col_ptr: &'a [usize],
    row_idx: &'a [usize],
    /// Side of each row of the part being split (`Outside` otherwise).
    side: Vec<Side>,
    leaf: usize,
    order: Vec<usize>,
}

impl Dissection<'_> {
    fn neighbours(&self, r: usize) -> &[usize] {
        &self.row_idx[self.col_ptr[r]..self.col_ptr[r + 1]]
    }

    /// Appends the elimination order of `rows` (one part) to `self.order`.
    fn split(&mut self, rows: &mut [usize]) {
        if rows.len() <= self.leaf {
            self.order.extend_from_slice(rows);
            return;
        }
        let Bisection {
            mut first,
            mut second,
            separator,
        } = self.bisect(rows);
        self.split(&mut first);
        self.split(&mut second);
        self.order.extend_from_slice(&separator);
    }

    /// Splits `rows` at the median of their longest extent. The separator is the smaller
    /// side's rows that touch the other side; no row of `first` touches a row of `second`.
    fn bisect(&mut self, rows: &mut [usize]) -> Bisection {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for &r in rows.iter() {
            for d in 0..3 {
                lo[d] = lo[d].min(self.positions[r][d]);
                hi[d] = hi[d].max(self.positions[r][d]);
            }
        }
        let axis = (0..3)
            .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])).then(b.cmp(&a)))
            .unwrap_or(0);
        let mid = rows.len() / 2;
        let positions = self.positions;
        rows.select_nth_unstable_by(mid, |&a, &b| {
            positions[a][axis]
                .total_cmp(&positions[b][axis])
                .then(a.cmp(&b))
        });
        let (low, high) = rows.split_at(mid);
        for &r in low {
            self.side[r] = Side::Low;
        }
        for &r in high {
            self.side[r] = Side::High;
        }
        let touches =
            |s: &Self, r: usize, other: Side| s.neighbours(r).iter().any(|&q| s.side[q] == other);
        let low_boundary = low
            .iter()
            .filter(|&&r| touches(self, r, Side::High))
            .count();
        let high_boundary = high
            .iter()
            .filter(|&&r| touches(self, r, Side::Low))
            .count();
        let (cut_side, other) = if low_boundary <= high_boundary {
            (Side::Low, Side::High)
        } else {
            (Side::High, Side::Low)
        };
        let mut bisection = Bisection {
            first: Vec::with_capacity(mid),
            second: Vec::with_capacity(rows.len() - mid),
            separator: Vec::new(),
        };
        for &r in rows.iter() {
            let s = self.side[r];
            if s == cut_side && touches(self, r, other) {
                bisection.separator.push(r);
            } else if s == Side::Low {
                bisection.first.push(r);
            } else {
                bisection.second.push(r);
            }
        }
        for &r in rows.iter() {
            self.side[r] = Side::Outside;
        }
        // `rows` was permuted by the median selection: sort the separator so the order does
        // not depend on how the selection left it.
        bisection.separator.sort_unstable();
        bisection
    }
}

/// One split of a part: the two sides and the rows between them.
struct Bisection {
    first: Vec<usize>,
    second: Vec<usize>,
    separator: Vec<usize>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Symmetric pattern (full storage, diagonal included, sorted) of n rows joined by `joins`
    /// (taken modulo n; self-joins dropped).
    fn pattern(n: usize, joins: &[(usize, usize)]) -> (Vec<usize>, Vec<usize>) {
        let mut cols: Vec<Vec<usize>> = (0..n).map(|i| vec![i]).collect();
        for &(a, b) in joins {
            let (a, b) = (a % n, b % n);
            if a != b {
                cols[a].push(b);
                cols[b].push(a);
            }
        }
        let mut col_ptr = vec![0];
        let mut row_idx = Vec::new();
        for mut c in cols {
            c.sort_unstable();
            c.dedup();
            row_idx.extend(c);
            col_ptr.push(row_idx.len());
        }
        (col_ptr, row_idx)
    }

    fn points() -> impl Strategy<Value = Vec<[f64; 3]>> {
        proptest::collection::vec((0.0f64..1.0, 0.0f64..1.0, 0.0f64..1.0), 2..200)
            .prop_map(|p| p.into_iter().map(|(x, y, z)| [x, y, z]).collect())
    }

    fn joins() -> impl Strategy<Value = Vec<(usize, usize)>> {
        proptest::collection::vec((0usize..200, 0usize..200), 0..600)
    }

    proptest! {
        /// Any points, pattern and leaf size: the order lists every row exactly once.
        #[test]
        fn order_is_a_permutation(positions in points(), joins in joins(), leaf in 1usize..40) {
            let n = positions.len();
            let (col_ptr, row_idx) = pattern(n, &joins);
            let order = nested_dissection_with_leaf(&positions, &col_ptr, &row_idx, leaf);
            let mut seen = vec![false; n];
            for &r in &order {
                prop_assert!(r < n && !seen[r]);
                seen[r] = true;
            }
            prop_assert_eq!(order.len(), n);
        }

        /// One bisection: the three parts tile the rows and no join crosses from the first side
        /// to the second.
        #[test]
        fn a_separator_separates(positions in points(), joins in joins()) {
            let n = positions.len();
            let (col_ptr, row_idx) = pattern(n, &joins);
            let mut dissection = Dissection {
                positions: &positions,
                col_ptr: &col_ptr,
                row_idx: &row_idx,
                side: vec![Side::Outside; n],
                leaf: 1,
                order: Vec::new(),
            };
            let mut rows: Vec<usize> = (0..n).collect();
            let Bisection { first, second, separator } = dissection.bisect(&mut rows);
            let mut part = vec![0u8; n];
            for (k, list) in [&first, &second, &separator].into_iter().enumerate() {
                for &r in list {
                    prop_assert_eq!(part[r], 0, "row {} in two parts", r);
                    part[r] = k as u8 + 1;
                }
            }
            prop_assert!(part.iter().all(|&p| p != 0));
            for &r in &first {
                for &q in &row_idx[col_ptr[r]..col_ptr[r + 1]] {
                    prop_assert!(part[q] != 2, "rows {} and {} join across the separator", r, q);
                }
            }
        }
    }
}
