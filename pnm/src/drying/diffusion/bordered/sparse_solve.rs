//! Solves with a supernodal Cholesky factor for a right-hand side with a few non-zeros.
//!
//! The bordered diffusion solver needs W_i = F^-1 c_i for every pore that empties, where c_i has
//! one entry per gas neighbour of that pore (a handful). With F = P^T L L^T P, the forward solve
//! L y = P c only touches the supernodes on the elimination-tree paths from c's rows to the root
//! (its *reach*, measured at 20-40 % of the factor on the Mono 1600 and a 60 k-pore network). The
//! backward solve L^T x = y is dense, but the caller only reads x on a fixed set of rows (the gas
//! pores next to liquid at the factorisation), and x on a row needs x on its ancestors only: the
//! backward sweep covers the union of those rows' paths to the root (about 50-65 % of the factor
//! on the same networks). Both sweeps are plain loops over faer's column-major supernode blocks:
//! most blocks are ~3 columns wide, where the general solve's per-block dispatch costs more than
//! the arithmetic; the off-diagonal part of a block is applied as dense dot products and axpys on
//! a gathered copy of its rows, which keeps the wide blocks at the top of the tree vectorised.
//!
//! Free of I/O and logging.

use crate::drying::ids::dense_id;
use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;
use faer::sparse::linalg::cholesky::{SymbolicCholesky, SymbolicCholeskyRaw};

dense_id!(
    /// A supernode of the factor, as a parent link (`None`: a root of the elimination forest).
    Supernode
);

/// Most right-hand sides [`SparseRhsSolver::solve_batch`] takes in one sweep: enough to read
/// each factor entry once for several columns, few enough that a column of a supernode block
/// stays in the first-level cache while it is applied to all of them.
pub(crate) const MAX_BATCH: usize = 16;

/// Elimination forest of a supernodal factor plus the workspace of one solve.
pub(crate) struct SparseRhsSolver {
    /// Permuted position of each original row (P).
    position: Vec<usize>,
    /// Supernode holding each permuted row.
    supernode_of: Vec<u32>,
    /// Parent supernode (the one holding the first off-diagonal row); `None` for a root.
    parent: Vec<Option<Supernode>>,
    /// Dense work vector in permuted order; all zero between solves.
    work: Vec<f64>,
    /// Values on one supernode's off-diagonal rows, gathered or to be scattered.
    rows_buf: Vec<f64>,
    /// Visit stamps per supernode for the reach walk.
    stamp: Vec<u32>,
    current: u32,
    reach: Vec<u32>,
    /// Rows the solution is wanted on (original order) and the supernodes of their paths to the
    /// root, parents first: the backward sweep.
    wanted: Vec<usize>,
    backward: Vec<u32>,
}

impl SparseRhsSolver {
    /// Reads the elimination forest of `symbolic`; `None` unless it is supernodal (the bordered
    /// solver forces that). [`SparseRhsSolver::solve`] will give the solution on the rows
    /// `wanted` (original order) only.
    pub(crate) fn new(symbolic: &SymbolicCholesky<usize>, wanted: Vec<usize>) -> Option<Self> {
        let SymbolicCholeskyRaw::Supernodal(s) = symbolic.raw() else {
            return None;
        };
        let n = s.nrows();
        let position = match symbolic.perm() {
            Some(p) => p.arrays().1.to_vec(),
            None => (0..n).collect(),
        };
        let ns = s.n_supernodes();
        let mut supernode_of = vec![0u32; n];
        for k in 0..ns {
            supernode_of[s.supernode_begin()[k]..s.supernode_end()[k]].fill(k as u32);
        }
        let parent: Vec<Option<Supernode>> = (0..ns)
            .map(|k| {
                pattern(s, k)
                    .first()
                    .map(|&r| Supernode::new(supernode_of[r] as usize))
            })
            .collect();
        let mut on_path = vec![false; ns];
        for &row in &wanted {
            let mut next = Some(supernode_of[position[row]] as usize);
            while let Some(k) = next {
                if on_path[k] {
                    break;
                }
                on_path[k] = true;
                next = parent[k].map(Supernode::index);
            }
        }
        let backward = (0..ns as u32)
            .rev()
            .filter(|&k| on_path[k as usize])
            .collect();
        Some(Self {
            position,
            supernode_of,
            parent,
            work: vec![0.0; n],
            rows_buf: Vec::new(),
            stamp: vec![0; ns],
            current: 0,
            reach: Vec::new(),
            wanted,
            backward,
        })
    }

    /// Stored factor entries the backward sweep reads: the cost of one sweep, and a bound on
    /// the forward reach of a right-hand side whose rows are wanted rows (as the border
    /// columns' are), so the bordered solver picks its ordering by it.
    pub(crate) fn backward_entries(&self, symbolic: &SymbolicCholesky<usize>) -> usize {
        let SymbolicCholeskyRaw::Supernodal(s) = symbolic.raw() else {
            return 0;
        };
        let val = s.col_ptr_for_val();
        self.backward
            .iter()
            .map(|&k| val[k as usize + 1] - val[k as usize])
            .sum()
    }

    /// Share of the factor's supernodes the backward sweep covers (for reports).
    #[cfg(test)]
    pub(crate) fn backward_share(&self) -> f64 {
        self.backward.len() as f64 / self.stamp.len().max(1) as f64
    }

    /// out = F^-1 c on the wanted rows for the sparse `rhs` = [(row, value)] (original row
    /// order), with `values` the numeric factor of `symbolic` (the one given to
    /// [`SparseRhsSolver::new`]). `out[k]` receives the solution on the k-th wanted row.
    pub(crate) fn solve(
        &mut self,
        symbolic: &SymbolicCholesky<usize>,
        values: &[f64],
        rhs: &[(usize, f64)],
        out: &mut [f64],
    ) {
        self.solve_batch(symbolic, values, &[rhs], &mut [out]);
    }

    /// [`SparseRhsSolver::solve`] for up to [`MAX_BATCH`] right-hand sides in one sweep over
    /// the factor: the sweeps are bound by reading the factor from memory, which a batch does
    /// once. Each column gets exactly the arithmetic of its own solve (a column is zero outside
    /// its reach, and zeros are skipped as there), so the results are bit-identical to one
    /// [`SparseRhsSolver::solve`] per column whatever the batch.
    pub(crate) fn solve_batch(
        &mut self,
        symbolic: &SymbolicCholesky<usize>,
        values: &[f64],
        rhs: &[&[(usize, f64)]],
        out: &mut [&mut [f64]],
    ) {
        let SymbolicCholeskyRaw::Supernodal(s) = symbolic.raw() else {
            return;
        };
        let nb = rhs.len().min(out.len()).min(MAX_BATCH);
        let n = self.position.len();
        if self.work.len() < nb * n {
            self.work.resize(nb * n, 0.0);
        }
        // Reach: the supernodes on the paths from the right-hand sides' rows to their roots.
        self.current = self.current.wrapping_add(1);
        if self.current == 0 {
            self.stamp.fill(0);
            self.current = 1;
        }
        self.reach.clear();
        for (b, column) in rhs.iter().take(nb).enumerate() {
            for &(row, v) in column.iter() {
                let p = self.position[row];
                self.work[b * n + p] += v;
                let mut next = Some(self.supernode_of[p] as usize);
                while let Some(k) = next {
                    if self.stamp[k] == self.current {
                        break;
                    }
                    self.stamp[k] = self.current;
                    self.reach.push(k as u32);
                    next = self.parent[k].map(Supernode::index);
                }
            }
        }
        // Children come before parents in supernode order, so ascending order is a valid
        // elimination order for the forward sweep. Column b lives in work[b n..(b + 1) n],
        // its gathered supernode rows in buf[b h..(b + 1) h].
        self.reach.sort_unstable();
        let sweep = Sweep {
            s,
            values,
            reach: &self.reach,
            backward: &self.backward,
            n,
            nb,
        };
        sweep.run(&mut self.work, &mut self.rows_buf);
        let x = &mut self.work;
        for (b, column) in out.iter_mut().take(nb).enumerate() {
            for (o, &row) in column.iter_mut().zip(&self.wanted) {
                *o = x[b * n + self.position[row]];
            }
        }
        x[..nb * n].fill(0.0);
    }
}

/// The forward and backward sweeps of one batch (see [`SparseRhsSolver::solve_batch`]).
struct Sweep<'a> {
    s: &'a SymbolicSupernodalCholesky<usize>,
    values: &'a [f64],
    reach: &'a [u32],
    backward: &'a [u32],
    n: usize,
    nb: usize,
}

impl Sweep<'_> {
    fn run(&self, x: &mut [f64], buf: &mut Vec<f64>) {
        let Self {
            s,
            values,
            reach,
            backward,
            n,
            nb,
        } = *self;
        for &k in reach {
            let (start, width, rows, block) = supernode(s, values, k as usize);
            let (height, h) = (width + rows.len(), rows.len());
            // Diagonal block: x_s = L_ss^-1 x_s, column by column.
            for j in 0..width {
                let col = &block[j * height..j * height + width];
                for b in 0..nb {
                    let xs = &mut x[b * n + start..b * n + start + width];
                    let xj = xs[j] / col[j];
                    xs[j] = xj;
                    if xj != 0.0 {
                        for (xi, l) in xs[j + 1..].iter_mut().zip(&col[j + 1..]) {
                            *xi -= l * xj;
                        }
                    }
                }
            }
            // Off-diagonal block: x[rows] -= L_ps x_s, accumulated densely then scattered.
            buf.clear();
            buf.resize(nb * h, 0.0);
            for j in 0..width {
                let col = &block[j * height + width..(j + 1) * height];
                for b in 0..nb {
                    let xj = x[b * n + start + j];
                    if xj != 0.0 {
                        for (acc, l) in buf[b * h..(b + 1) * h].iter_mut().zip(col) {
                            *acc += l * xj;
                        }
                    }
                }
            }
            for b in 0..nb {
                let xb = &mut x[b * n..(b + 1) * n];
                for (&r, acc) in rows.iter().zip(&buf[b * h..(b + 1) * h]) {
                    xb[r] -= acc;
                }
            }
        }
        // Backward sweep over the wanted rows' paths, parents first.
        for &k in backward {
            let (start, width, rows, block) = supernode(s, values, k as usize);
            let (height, h) = (width + rows.len(), rows.len());
            buf.clear();
            for b in 0..nb {
                buf.extend(rows.iter().map(|&r| x[b * n + r]));
            }
            // x_s -= L_ps^T x[rows]: independent dot products, one per column.
            for j in 0..width {
                let col = &block[j * height + width..(j + 1) * height];
                for b in 0..nb {
                    x[b * n + start + j] -= dot(col, &buf[b * h..(b + 1) * h]);
                }
            }
            // Diagonal block: x_s = L_ss^-T x_s, last column first.
            for j in (0..width).rev() {
                let col = &block[j * height..j * height + width];
                for b in 0..nb {
                    let xs = &mut x[b * n + start..b * n + start + width];
                    let acc = xs[j] - dot(&col[j + 1..], &xs[j + 1..]);
                    xs[j] = acc / col[j];
                }
            }
        }
    }
}

/// a . b with four partial sums (a single running sum makes every product wait for the
/// previous addition; the wide supernodes at the top of the tree are long dot products).
#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let split = n - n % 4;
    let mut acc = [0.0f64; 4];
    for (x, y) in a[..split].chunks_exact(4).zip(b[..split].chunks_exact(4)) {
        acc[0] += x[0] * y[0];
        acc[1] += x[1] * y[1];
        acc[2] += x[2] * y[2];
        acc[3] += x[3] * y[3];
    }
    let tail: f64 = a[split..n]
        .iter()
        .zip(&b[split..n])
        .map(|(x, y)| x * y)
        .sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// Off-diagonal row pattern (permuted rows) of supernode `k`.
fn pattern(s: &SymbolicSupernodalCholesky<usize>, k: usize) -> &[usize] {
    let ptr = s.col_ptr_for_row_idx();
    &s.row_idx()[ptr[k]..ptr[k + 1]]
}

/// Supernode `k`: first column, width, off-diagonal rows, column-major block
/// (width + rows) x width.
fn supernode<'a>(
    s: &'a SymbolicSupernodalCholesky<usize>,
    values: &'a [f64],
    k: usize,
) -> (usize, usize, &'a [usize], &'a [f64]) {
    let start = s.supernode_begin()[k];
    let width = s.supernode_end()[k] - start;
    let val = s.col_ptr_for_val();
    (start, width, pattern(s, k), &values[val[k]..val[k + 1]])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::drying::diffusion::symbolic_cholesky_with;
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::cholesky::llt::factor::LltRegularization;
    use faer::sparse::linalg::cholesky::LltRef;
    use faer::sparse::linalg::SupernodalThreshold;
    use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
    use faer::{Conj, MatMut, Par, Side};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The +x, +y, +z neighbour pairs of an nx x ny x nz lattice (row x + nx (y + ny z)),
    /// shifted by `offset`: the throats of the synthetic lattice network.
    fn lattice_edges(nx: usize, ny: usize, nz: usize, offset: usize) -> Vec<(usize, usize)> {
        let spec = crate::drying::synthetic::LatticeSpec {
            nx,
            ny,
            nz_main: nz - 1,
            nz_bl: 1,
            spacing: 1.0,
            seed: 0,
        };
        crate::drying::synthetic::lattice(&spec)
            .throats
            .iter()
            .map(|t| (offset + t.pores[0] as usize, offset + t.pores[1] as usize))
            .collect()
    }

    /// An SPD matrix (full symmetric storage, sorted columns) on `n` rows joined by `edges`
    /// (distinct pairs) with random conductances, `extra(row)` added to each diagonal.
    fn spd_matrix(
        n: usize,
        edges: &[(usize, usize)],
        extra: impl Fn(usize) -> f64,
        seed: u64,
    ) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
        let mut diag = vec![0.0; n];
        for &(a, b) in edges {
            let g = rng.random_range(0.1..2.0);
            cols[a].push((b, -g));
            cols[b].push((a, -g));
            diag[a] += g;
            diag[b] += g;
        }
        let (mut col_ptr, mut row_idx, mut values) = (vec![0], Vec::new(), Vec::new());
        for (c, col) in cols.iter_mut().enumerate() {
            col.push((c, diag[c] + extra(c)));
            col.sort_by_key(|e| e.0);
            for &(r, v) in col.iter() {
                row_idx.push(r);
                values.push(v);
            }
            col_ptr.push(row_idx.len());
        }
        (col_ptr, row_idx, values)
    }

    /// A diffusion-like SPD matrix on an nx x ny x nz lattice with random conductances whose
    /// top layer is absorbing (a Dirichlet neighbour).
    fn lattice(nx: usize, ny: usize, nz: usize, seed: u64) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
        let top = |c: usize| c / (nx * ny) == nz - 1;
        let extra = |c: usize| if top(c) { 1.0 + 1e-3 } else { 1e-3 };
        spd_matrix(nx * ny * nz, &lattice_edges(nx, ny, nz, 0), extra, seed)
    }

    fn check(nx: usize, ny: usize, nz: usize, seed: u64) {
        let n = nx * ny * nz;
        let (col_ptr, row_idx, values) = lattice(nx, ny, nz, seed);
        // Both orderings the bordered solver chooses from: AMD and nested dissection.
        let positions: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                [
                    (i % nx) as f64,
                    ((i / nx) % ny) as f64,
                    (i / (nx * ny)) as f64,
                ]
            })
            .collect();
        let order = super::super::ordering::nested_dissection(&positions, &col_ptr, &row_idx);
        for order in [None, Some(order.as_slice())] {
            let label = format!("{nx}x{ny}x{nz}");
            check_ordering(n, (&col_ptr, &row_idx, &values), order, seed, &label);
        }
    }

    /// The numeric supernodal factor of the pattern for the given order (AMD for `None`), by
    /// the analysis the bordered solver runs at a restart.
    fn factorize(
        n: usize,
        (col_ptr, row_idx, values): (&[usize], &[usize], &[f64]),
        order: Option<&[usize]>,
    ) -> (SymbolicCholesky<usize>, Vec<f64>) {
        let symbolic = symbolic_cholesky_with(
            n,
            col_ptr,
            row_idx,
            order,
            SupernodalThreshold::FORCE_SUPERNODAL,
        )
        .unwrap();
        let pattern = SymbolicSparseColMatRef::new_checked(n, n, col_ptr, None, row_idx);
        let mut factor = vec![0.0; symbolic.len_val()];
        let mut stack = MemBuffer::new(
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
        );
        symbolic
            .factorize_numeric_llt(
                &mut factor,
                SparseColMatRef::new(pattern, values),
                Side::Lower,
                LltRegularization::default(),
                Par::Seq,
                MemStack::new(&mut stack),
                Default::default(),
            )
            .unwrap();
        (symbolic, factor)
    }

    fn check_ordering(
        n: usize,
        matrix: (&[usize], &[usize], &[f64]),
        order: Option<&[usize]>,
        seed: u64,
        label: &str,
    ) {
        let (symbolic, factor) = factorize(n, matrix, order);
        let mut rng = ChaCha8Rng::seed_from_u64(seed + 1);
        // All rows, then a random fifth of them (a backward sweep over part of the factor).
        let some: Vec<usize> = (0..n).filter(|_| rng.random_bool(0.2)).collect();
        for wanted in [(0..n).collect::<Vec<_>>(), some] {
            check_rows(&symbolic, &factor, wanted, &mut rng, label);
        }
    }

    fn check_rows(
        symbolic: &SymbolicCholesky<usize>,
        factor: &[f64],
        wanted: Vec<usize>,
        rng: &mut ChaCha8Rng,
        label: &str,
    ) {
        let n = symbolic.nrows();
        let Some(mut solver) = SparseRhsSolver::new(symbolic, wanted.clone()) else {
            panic!("{label}: not supernodal");
        };
        if wanted.len() == n {
            // Every row wanted: the backward sweep is the whole factor.
            assert_eq!(solver.backward_share(), 1.0);
            assert_eq!(solver.backward_entries(symbolic), symbolic.len_val());
        }
        let mut solve_stack = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        for trial in 0..20 {
            // 1-8 non-zeros, repeated rows allowed (they add up, as in the dense reference).
            let nnz = 1 + trial % 8;
            let rhs: Vec<(usize, f64)> = (0..nnz)
                .map(|_| (rng.random_range(0..n), rng.random_range(-1.0..1.0)))
                .collect();
            let mut dense = vec![0.0; n];
            for &(r, v) in &rhs {
                dense[r] += v;
            }
            LltRef::new(symbolic, factor).solve_in_place_with_conj(
                Conj::No,
                MatMut::from_column_major_slice_mut(&mut dense, n, 1),
                Par::Seq,
                MemStack::new(&mut solve_stack),
            );
            let mut out = vec![f64::NAN; wanted.len()];
            solver.solve(symbolic, factor, &rhs, &mut out);
            let scale = dense.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for (&a, &i) in out.iter().zip(&wanted) {
                let b = dense[i];
                assert!(
                    (a - b).abs() <= 1e-12 * scale,
                    "{label} trial {trial} row {i}: sparse {a} vs faer {b}"
                );
            }
            // A batch with other columns gives this column bit for bit.
            let others: Vec<Vec<(usize, f64)>> = (0..MAX_BATCH - 1)
                .map(|b| vec![(rng.random_range(0..n), 1.0 + b as f64)])
                .collect();
            let mut columns: Vec<&[(usize, f64)]> = others.iter().map(|c| c.as_slice()).collect();
            columns.insert(trial % MAX_BATCH, &rhs);
            let mut outs = vec![vec![0.0; wanted.len()]; MAX_BATCH];
            let mut views: Vec<&mut [f64]> = outs.iter_mut().map(|o| o.as_mut_slice()).collect();
            solver.solve_batch(symbolic, factor, &columns, &mut views);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&outs[trial % MAX_BATCH]),
                bits(&out),
                "{label}: batched column {trial}"
            );
            for (o, c) in outs.iter().zip(&columns) {
                let mut single = vec![0.0; wanted.len()];
                solver.solve(symbolic, factor, c, &mut single);
                assert_eq!(bits(o), bits(&single));
            }
            // The work vector is clean again: a second solve of the same rhs is identical.
            let mut again = vec![f64::NAN; wanted.len()];
            solver.solve(symbolic, factor, &rhs, &mut again);
            assert_eq!(bits(&out), bits(&again));
        }
    }

    #[test]
    fn sparse_rhs_solve_matches_faer_full_solve() {
        check(5, 1, 1, 2);
        check(2, 1, 1, 1);
        check(6, 5, 4, 3);
        check(14, 13, 12, 4);
    }

    /// A test factor: name, rows, edges.
    type Shape = (&'static str, usize, Vec<(usize, usize)>);

    /// Factor shapes with different supernode structures: one row, no off-diagonal entries
    /// (a forest of single rows), one edge, a path (a chain of thin supernodes), a dense block (one wide
    /// supernode), a star (every row updates the hub), a forest of two lattices and isolated
    /// rows (several roots), and a random sparse graph.
    fn factor_shapes() -> Vec<Shape> {
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let dense: Vec<(usize, usize)> = (0..40)
            .flat_map(|a| (a + 1..40).map(move |b| (a, b)))
            .collect();
        let mut forest = lattice_edges(4, 4, 3, 0);
        forest.extend(lattice_edges(5, 3, 2, 48));
        let mut random: Vec<(usize, usize)> = (0..900)
            .map(|_| (rng.random_range(0..300), rng.random_range(0..300)))
            .filter(|(a, b)| a != b)
            .map(|(a, b): (usize, usize)| (a.min(b), a.max(b)))
            .collect();
        random.sort_unstable();
        random.dedup();
        vec![
            ("one row", 1, vec![]),
            ("diagonal", 20, vec![]),
            ("one edge", 2, vec![(0, 1)]),
            ("path", 60, (1..60).map(|i| (i - 1, i)).collect()),
            ("dense", 40, dense),
            ("star", 50, (1..50).map(|i| (0, i)).collect()),
            ("forest", 48 + 30 + 7, forest),
            ("random", 300, random),
            ("lattice", 9 * 8 * 7, lattice_edges(9, 8, 7, 0)),
        ]
    }

    /// Guard of the faer version pin (pnm/Cargo.toml): on factors of several shapes, under
    /// AMD and under the nested-dissection order, the layout the sparse solve reads
    /// ([`supernode`], the parent of a supernode from its first off-diagonal row, the inverse
    /// permutation from `arrays().1`) is the one faer's public per-supernode view reports, the
    /// supernodes form an elimination forest in ascending order (each off-diagonal row lies in
    /// an ancestor), and the solve agrees with faer's own solve. Fails if a faer release moves
    /// any of these.
    #[test]
    fn faer_supernodal_layout_is_what_the_sparse_solve_reads() {
        use faer::sparse::linalg::cholesky::supernodal::SupernodalLltRef;
        for (seed, (name, n, edges)) in factor_shapes().into_iter().enumerate() {
            let (col_ptr, row_idx, values) = spd_matrix(n, &edges, |_| 0.05, seed as u64);
            let mut rng = ChaCha8Rng::seed_from_u64(seed as u64 + 100);
            let positions: Vec<[f64; 3]> = (0..n)
                .map(|_| [rng.random(), rng.random(), rng.random()])
                .collect();
            let nd = super::super::ordering::nested_dissection(&positions, &col_ptr, &row_idx);
            for (order_name, order) in [("AMD", None), ("dissection", Some(nd.as_slice()))] {
                let label = format!("{name}, {order_name}");
                let (symbolic, factor) = factorize(n, (&col_ptr, &row_idx, &values), order);
                let SymbolicCholeskyRaw::Supernodal(s) = symbolic.raw() else {
                    // faer keeps a factor without off-diagonal entries simplicial even when
                    // asked for supernodal storage; the bordered solver then takes the
                    // general solve (SparseRhsSolver::new gives None).
                    assert!(
                        edges.is_empty(),
                        "{label}: simplicial despite FORCE_SUPERNODAL"
                    );
                    assert!(SparseRhsSolver::new(&symbolic, (0..n).collect()).is_none());
                    continue;
                };
                let solver = SparseRhsSolver::new(&symbolic, (0..n).collect()).unwrap();
                // The permutation: `position` inverts the forward array.
                if let Some(p) = symbolic.perm() {
                    let (forward, inverse) = p.arrays();
                    for r in 0..n {
                        assert_eq!(forward[inverse[r]], r, "{label}: permutation arrays");
                        assert_eq!(solver.position[r], inverse[r], "{label}");
                    }
                }
                let public = SupernodalLltRef::new(s, &factor);
                let ns = s.n_supernodes();
                assert_eq!(s.supernode_begin()[0], 0, "{label}");
                assert_eq!(s.supernode_end()[ns - 1], n, "{label}");
                for k in 0..ns {
                    let (start, width, rows, block) = supernode(s, &factor, k);
                    let view = public.supernode(k);
                    assert_eq!(start, view.start(), "{label}: supernode {k} start");
                    assert_eq!(rows, view.pattern(), "{label}: supernode {k} rows");
                    let m = view.val();
                    let height = width + rows.len();
                    assert_eq!((m.nrows(), m.ncols()), (height, width), "{label}: {k}");
                    assert_eq!(block.len(), height * width, "{label}: supernode {k} block");
                    for j in 0..width {
                        for i in j..height {
                            assert_eq!(
                                block[j * height + i].to_bits(),
                                m[(i, j)].to_bits(),
                                "{label}: supernode {k} entry ({i}, {j})"
                            );
                        }
                    }
                    // Ascending off-diagonal rows below the supernode, each in an ancestor.
                    assert!(rows.windows(2).all(|w| w[0] < w[1]), "{label}: {k}");
                    assert!(rows.iter().all(|&r| r >= start + width), "{label}: {k}");
                    for &r in rows {
                        let target = solver.supernode_of[r] as usize;
                        let mut a = solver.parent[k].map(Supernode::index);
                        while let Some(x) = a {
                            assert!(x > k, "{label}: parent before child");
                            if x == target {
                                break;
                            }
                            a = solver.parent[x].map(Supernode::index);
                        }
                        assert_eq!(
                            a,
                            Some(target),
                            "{label}: row {r} of {k} not in an ancestor"
                        );
                    }
                }
                let some: Vec<usize> = (0..n).filter(|_| rng.random_bool(0.3)).collect();
                for wanted in [(0..n).collect::<Vec<_>>(), some] {
                    check_rows(&symbolic, &factor, wanted, &mut rng, &label);
                }
            }
        }
    }
}
