//! The preconditioner of the refresh: one V-cycle of aggregation multigrid on the gas rows.
//!
//! Each level groups its rows into aggregates (a row and its strongly coupled neighbours), the
//! next level's matrix is the Galerkin product P^T A P with P the piecewise-constant
//! prolongation (a coarse entry sums the fine entries between two aggregates), down to a level
//! small enough for a dense Cholesky factor. A cycle smooths with forward Gauss-Seidel on the way
//! down and backward Gauss-Seidel on the way up, so it is a symmetric positive definite
//! operator, as conjugate gradients need. Its cost is a few matrix-vector products whatever the
//! size, and the smooth part of the error, which diagonal scaling leaves to hundreds of
//! iterations, is corrected on the coarse levels.

/// A row couples strongly to a neighbour whose conductance is at least this fraction of its
/// largest one (aggregates follow the strong couplings).
const STRONG_COUPLING: f64 = 0.25;

/// A level with at most this many rows is solved by a dense Cholesky factor.
const COARSEST_ROWS: usize = 64;

/// Coarsening stops when a level keeps more than this fraction of its rows (the rest of the
/// cycle then smooths only).
const MIN_REDUCTION: f64 = 0.8;

/// Gauss-Seidel sweeps before and after the coarse correction.
const SWEEPS: usize = 1;

/// A symmetric matrix with positive diagonal `d` and off-diagonal entries -`value` (row i:
/// `start[i]..start[i + 1]`, columns `column`).
pub(super) struct Matrix {
    pub(super) start: Vec<usize>,
    pub(super) column: Vec<u32>,
    pub(super) value: Vec<f64>,
    pub(super) d: Vec<f64>,
}

impl Matrix {
    fn rows(&self) -> usize {
        self.d.len()
    }

    /// y = A x.
    pub(super) fn apply(&self, x: &[f64], y: &mut [f64]) {
        for i in 0..self.rows() {
            let mut s = self.d[i] * x[i];
            for k in self.start[i]..self.start[i + 1] {
                s -= self.value[k] * x[self.column[k] as usize];
            }
            y[i] = s;
        }
    }

    /// One forward (or backward) Gauss-Seidel sweep on A x = b.
    fn sweep(&self, b: &[f64], x: &mut [f64], backward: bool) {
        let n = self.rows();
        for s in 0..n {
            let i = if backward { n - 1 - s } else { s };
            let mut v = b[i];
            for k in self.start[i]..self.start[i + 1] {
                v += self.value[k] * x[self.column[k] as usize];
            }
            x[i] = v / self.d[i];
        }
    }

    /// Aggregate of every row and the number of aggregates (module docs).
    fn aggregate(&self) -> (Vec<u32>, usize) {
        let n = self.rows();
        let mut agg: Vec<Option<u32>> = vec![None; n];
        let strong = |i: usize| {
            let largest = self.value[self.start[i]..self.start[i + 1]]
                .iter()
                .fold(0.0f64, |m, &v| m.max(v));
            (self.start[i]..self.start[i + 1])
                .filter(move |&k| self.value[k] >= STRONG_COUPLING * largest && largest > 0.0)
        };
        let mut count = 0u32;
        // A row whose strong neighbours are all free starts an aggregate with them.
        for i in 0..n {
            if agg[i].is_some() || strong(i).any(|k| agg[self.column[k] as usize].is_some()) {
                continue;
            }
            agg[i] = Some(count);
            for k in strong(i) {
                agg[self.column[k] as usize] = Some(count);
            }
            count += 1;
        }
        // The others join the aggregate they couple to most strongly, or stand alone.
        let first = agg.clone();
        for (i, slot) in agg.iter_mut().enumerate() {
            if slot.is_some() {
                continue;
            }
            let mut best: Option<(f64, u32)> = None;
            for k in self.start[i]..self.start[i + 1] {
                if let Some(a) = first[self.column[k] as usize] {
                    if best.is_none_or(|(v, _)| self.value[k] > v) {
                        best = Some((self.value[k], a));
                    }
                }
            }
            *slot = Some(match best {
                Some((_, a)) => a,
                None => {
                    count += 1;
                    count - 1
                }
            });
        }
        let agg = agg.into_iter().map(|a| a.unwrap_or(0)).collect();
        (agg, count as usize)
    }

    /// P^T A P for the piecewise-constant P of `agg` (`coarse` aggregates).
    fn galerkin(&self, agg: &[u32], coarse: usize) -> Matrix {
        // Fine rows grouped by aggregate (counting sort keeps them in row order).
        let mut first = vec![0usize; coarse + 1];
        for &a in agg {
            first[a as usize + 1] += 1;
        }
        for a in 0..coarse {
            first[a + 1] += first[a];
        }
        let mut fill = first.clone();
        let mut members = vec![0u32; agg.len()];
        for (i, &a) in agg.iter().enumerate() {
            members[fill[a as usize]] = i as u32;
            fill[a as usize] += 1;
        }
        let mut slot: Vec<Option<usize>> = vec![None; coarse];
        let mut out = Matrix {
            start: Vec::with_capacity(coarse + 1),
            column: Vec::new(),
            value: Vec::new(),
            d: vec![0.0; coarse],
        };
        out.start.push(0);
        for a in 0..coarse {
            let row_start = out.column.len();
            for &i in &members[first[a]..first[a + 1]] {
                let i = i as usize;
                out.d[a] += self.d[i];
                for k in self.start[i]..self.start[i + 1] {
                    let b = agg[self.column[k] as usize] as usize;
                    if b == a {
                        out.d[a] -= self.value[k];
                    } else if let Some(s) = slot[b] {
                        out.value[s] += self.value[k];
                    } else {
                        slot[b] = Some(out.column.len());
                        out.column.push(b as u32);
                        out.value.push(self.value[k]);
                    }
                }
            }
            for &b in &out.column[row_start..] {
                slot[b as usize] = None;
            }
            out.start.push(out.column.len());
        }
        out
    }
}

/// One level of the hierarchy: its matrix, the aggregates into the next level, buffers.
struct Level {
    matrix: Matrix,
    agg: Vec<u32>,
    x: Vec<f64>,
    b: Vec<f64>,
    r: Vec<f64>,
}

/// The multigrid hierarchy of one refresh's gas rows (module docs).
pub(super) struct Hierarchy {
    levels: Vec<Level>,
    /// Dense lower Cholesky factor of the coarsest level (row-major), if it is small enough.
    coarsest: Option<(usize, Vec<f64>)>,
}

impl Hierarchy {
    /// The hierarchy of `matrix` (symmetric positive definite).
    pub(super) fn new(matrix: Matrix) -> Self {
        let mut levels = Vec::new();
        let mut m = matrix;
        loop {
            let n = m.rows();
            if n <= COARSEST_ROWS {
                break;
            }
            let (agg, coarse) = m.aggregate();
            if coarse as f64 > MIN_REDUCTION * n as f64 {
                break;
            }
            let next = m.galerkin(&agg, coarse);
            levels.push(Level {
                matrix: m,
                agg,
                x: vec![0.0; n],
                b: vec![0.0; n],
                r: vec![0.0; n],
            });
            m = next;
        }
        let n = m.rows();
        let coarsest = (n <= COARSEST_ROWS).then(|| dense_cholesky(&m)).flatten();
        levels.push(Level {
            matrix: m,
            agg: Vec::new(),
            x: vec![0.0; n],
            b: vec![0.0; n],
            r: vec![0.0; n],
        });
        Self { levels, coarsest }
    }

    /// The finest level's matrix (the one the hierarchy was built from).
    pub(super) fn matrix(&self) -> &Matrix {
        &self.levels[0].matrix
    }

    /// z = M^-1 r, M^-1 one V-cycle from zero.
    pub(super) fn apply(&mut self, r: &[f64], z: &mut [f64]) {
        self.levels[0].b.copy_from_slice(r);
        self.cycle(0);
        z.copy_from_slice(&self.levels[0].x);
    }

    fn cycle(&mut self, l: usize) {
        let last = l + 1 == self.levels.len();
        if last {
            let level = &mut self.levels[l];
            match &self.coarsest {
                Some((n, factor)) => {
                    level.x.copy_from_slice(&level.b);
                    dense_solve(*n, factor, &mut level.x);
                }
                None => {
                    // No dense factor (coarsening stalled): symmetric sweeps only.
                    level.x.fill(0.0);
                    for _ in 0..SWEEPS {
                        level.matrix.sweep(&level.b, &mut level.x, false);
                    }
                    for _ in 0..SWEEPS {
                        level.matrix.sweep(&level.b, &mut level.x, true);
                    }
                }
            }
            return;
        }
        {
            let level = &mut self.levels[l];
            level.x.fill(0.0);
            for _ in 0..SWEEPS {
                level.matrix.sweep(&level.b, &mut level.x, false);
            }
            level.matrix.apply(&level.x, &mut level.r);
            for (r, b) in level.r.iter_mut().zip(&level.b) {
                *r = b - *r;
            }
        }
        {
            let (fine, coarse) = self.levels.split_at_mut(l + 1);
            let (fine, coarse) = (&fine[l], &mut coarse[0]);
            coarse.b.fill(0.0);
            for (i, &a) in fine.agg.iter().enumerate() {
                coarse.b[a as usize] += fine.r[i];
            }
        }
        self.cycle(l + 1);
        let (fine, coarse) = self.levels.split_at_mut(l + 1);
        let (fine, coarse) = (&mut fine[l], &coarse[0]);
        for (i, &a) in fine.agg.iter().enumerate() {
            fine.x[i] += coarse.x[a as usize];
        }
        for _ in 0..SWEEPS {
            fine.matrix.sweep(&fine.b, &mut fine.x, true);
        }
    }
}

/// Dense lower Cholesky factor (row-major) of a small matrix; `None` if a pivot is not
/// positive.
fn dense_cholesky(m: &Matrix) -> Option<(usize, Vec<f64>)> {
    let n = m.rows();
    let mut a = vec![0.0; n * n];
    for i in 0..n {
        a[i * n + i] = m.d[i];
        for k in m.start[i]..m.start[i + 1] {
            a[i * n + m.column[k] as usize] -= m.value[k];
        }
    }
    for j in 0..n {
        let mut pivot = a[j * n + j];
        for k in 0..j {
            pivot -= a[j * n + k] * a[j * n + k];
        }
        if pivot <= 0.0 || !pivot.is_finite() {
            return None;
        }
        let pivot = pivot.sqrt();
        a[j * n + j] = pivot;
        for i in j + 1..n {
            let mut v = a[i * n + j];
            for k in 0..j {
                v -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = v / pivot;
        }
    }
    Some((n, a))
}

/// x = (L L^T)^-1 x with the factor of [`dense_cholesky`].
fn dense_solve(n: usize, l: &[f64], x: &mut [f64]) {
    for i in 0..n {
        let mut v = x[i];
        for k in 0..i {
            v -= l[i * n + k] * x[k];
        }
        x[i] = v / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut v = x[i];
        for k in i + 1..n {
            v -= l[k * n + i] * x[k];
        }
        x[i] = v / l[i * n + i];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 3D grid Laplacian (n^3 rows) with seeded conductances in [0.1, 1] and a Dirichlet
    /// coupling of 1 on the top face: symmetric positive definite, several levels deep.
    fn grid(n: usize) -> Matrix {
        let id = |x: usize, y: usize, z: usize| (x * n + y) * n + z;
        let mut seed = 12345u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            0.1 + 0.9 * ((seed >> 11) as f64 / (1u64 << 53) as f64)
        };
        let rows = n * n * n;
        let mut neighbours: Vec<Vec<(u32, f64)>> = vec![Vec::new(); rows];
        let mut d = vec![0.0; rows];
        for x in 0..n {
            for y in 0..n {
                for z in 0..n {
                    let i = id(x, y, z);
                    for j in [
                        (x + 1 < n).then(|| id(x + 1, y, z)),
                        (y + 1 < n).then(|| id(x, y + 1, z)),
                        (z + 1 < n).then(|| id(x, y, z + 1)),
                    ]
                    .into_iter()
                    .flatten()
                    {
                        let g = next();
                        neighbours[i].push((j as u32, g));
                        neighbours[j].push((i as u32, g));
                        d[i] += g;
                        d[j] += g;
                    }
                    if z + 1 == n {
                        d[i] += 1.0;
                    }
                }
            }
        }
        let mut m = Matrix {
            start: vec![0],
            column: Vec::new(),
            value: Vec::new(),
            d,
        };
        for row in neighbours {
            for (j, g) in row {
                m.column.push(j);
                m.value.push(g);
            }
            m.start.push(m.column.len());
        }
        m
    }

    fn dot(a: &[f64], b: &[f64]) -> f64 {
        a.iter().zip(b).map(|(x, y)| x * y).sum()
    }

    #[test]
    fn v_cycle_is_symmetric_and_positive() {
        let mut h = Hierarchy::new(grid(14));
        assert!(h.levels.len() >= 3, "levels {}", h.levels.len());
        let n = h.matrix().rows();
        let u: Vec<f64> = (0..n).map(|i| ((i * 7919) % 101) as f64 - 50.0).collect();
        let v: Vec<f64> = (0..n).map(|i| ((i * 104729) % 97) as f64 - 48.0).collect();
        let (mut mu, mut mv) = (vec![0.0; n], vec![0.0; n]);
        h.apply(&u, &mut mu);
        h.apply(&v, &mut mv);
        let (a, b) = (dot(&v, &mu), dot(&u, &mv));
        assert!((a - b).abs() <= 1e-12 * a.abs().max(b.abs()), "{a} vs {b}");
        assert!(dot(&u, &mu) > 0.0 && dot(&v, &mv) > 0.0);
    }

    #[test]
    fn preconditioned_cg_solves_the_grid() {
        let mut h = Hierarchy::new(grid(14));
        let n = h.matrix().rows();
        let b: Vec<f64> = (0..n).map(|i| ((i * 31) % 17) as f64 - 8.0).collect();
        let (mut x, mut r, mut z, mut ad) = (vec![0.0; n], b.clone(), vec![0.0; n], vec![0.0; n]);
        h.apply(&r, &mut z);
        let mut dir = z.clone();
        let mut rz = dot(&r, &z);
        let mut iterations = 0;
        while dot(&r, &r).sqrt() > 1e-12 * dot(&b, &b).sqrt() && iterations < n {
            h.matrix().apply(&dir, &mut ad);
            let alpha = rz / dot(&dir, &ad);
            for i in 0..n {
                x[i] += alpha * dir[i];
                r[i] -= alpha * ad[i];
            }
            h.apply(&r, &mut z);
            let next = dot(&r, &z);
            for i in 0..n {
                dir[i] = z[i] + next / rz * dir[i];
            }
            rz = next;
            iterations += 1;
        }
        // The true residual of x, not the recursive one.
        h.matrix().apply(&x, &mut ad);
        let residual: f64 = ad.iter().zip(&b).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
        assert!(
            residual.sqrt() <= 1e-10 * dot(&b, &b).sqrt(),
            "{}",
            residual.sqrt()
        );
        // Converged in a few tens of iterations (2 744 rows), as a multigrid preconditioner
        // should.
        assert!(iterations <= 40, "{iterations} iterations");
    }
}
