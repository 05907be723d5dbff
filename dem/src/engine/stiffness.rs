//! The tangent stiffness matrix of the aggregate at one state, factored with faer's sparse
//! Cholesky, for the implicit equilibrium solve (`aggregate::implicit`).
//!
//! Unknowns: per particle the displacement u (m) and the rotation theta scaled by the mean
//! radius, r_mean theta (m), so that every entry has units of N/m and one regularisation fits
//! all of them. The residual of a particle is its force and its torque / r_mean.
//!
//! Every intact bond, and every contact without bond that the caller's [`ContactSet`] treats
//! as closed, contributes the Hessian of 1/2 k_n (n . delta)^2 + 1/2 k_s |P delta|^2, delta
//! being the relative displacement of the two contact points (the kinematics of the shear
//! increment of the explicit loop, so the matrix is symmetric positive semi-definite); a
//! contact sliding at its friction limit contributes no shear stiffness. A bond carrying a
//! normal force F_n adds the geometric stiffness |F_n| / d (I - n n^T) on the relative
//! translation: bonds carry no moment, so a sphere held by one or two bonds, and a loosely
//! bonded cluster, can roll about its neighbours, and that is its only stiffness (a pendulum
//! under tension; under compression the true term is negative, an unstable mechanism, and its
//! absolute value makes the step go downhill instead of to the saddle, as saddle-free Newton
//! methods do). The matrix is then symmetric positive semi-definite. A closed wall
//! contact adds the wall stiffness 2 E R on the wall's axis. Every unknown gets a small
//! diagonal regularisation so that the zero-stiffness modes (spins, unloaded mechanisms) are
//! solvable (a zero force there gives a zero step), and the caller may add a damping term on
//! the diagonal (Levenberg-Marquardt) that shortens the steps of the soft modes.
//!
//! Held particles keep their rows with a unit-stiffness diagonal and a zero residual (their
//! unknowns stay in the matrix, whichever particles are held).
//!
//! Free of I/O and logging.

use super::simulation::Simulation;
use crate::contact::wall_stiffness;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::perm::PermRef;
use faer::sparse::linalg::amd;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use nalgebra::{Matrix3, SMatrix, Vector3};

/// Unknowns per particle: displacement and scaled rotation.
pub const DOF: usize = 6;

type Mat6 = SMatrix<f64, 6, 6>;
type Mat3x6 = SMatrix<f64, 3, 6>;

/// Why the stiffness matrix could not be factored.
#[derive(Debug, thiserror::Error)]
pub enum StiffnessError {
    /// faer refused the symbolic analysis or the numeric factorisation.
    #[error("sparse Cholesky of the stiffness matrix failed: {0}")]
    Factorization(String),
    /// A saved [`StiffnessState`] does not describe a matrix (a file made by hand).
    #[error("saved stiffness state is inconsistent: {0}")]
    State(String),
}

/// Counters of the work done by a [`Stiffness`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct StiffnessStats {
    /// Symbolic analyses (ordering and structure): when the set of interacting pairs changed.
    pub analyses: u64,
    /// Numeric factorisations.
    pub factorizations: u64,
    /// Solves with the factor (a solve for several right-hand sides at once counts once).
    pub solves: u64,
    /// Right-hand sides solved for low-rank terms ([`Stiffness::correct`]).
    pub term_solves: u64,
}

/// Stored values (6 N per term) of the spare low-rank terms kept for reuse.
const SPARE_VALUES: usize = 4_000_000;

/// A contact whose shear force is within rounding of F_n tan(phi) slides: the pair law scales
/// the shear force onto the limit, which leaves it there up to the last bits.
const AT_FRICTION_LIMIT: f64 = 1.0 - 1e-9;

/// What one interaction contributes, decided at assembly.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Coupling {
    /// Carries no force: no contribution.
    None,
    /// Both particles move: diagonal blocks and the off-diagonal block `block` of the column.
    Both { block: usize },
    /// One particle is held: only the other's diagonal block.
    One,
}

/// The factored tangent stiffness of one state.
pub struct Stiffness {
    /// r_mean (m): rotations are unknowns as r_mean theta.
    scale: f64,
    /// Diagonal regularisation as a fraction of the mean pair stiffness (-).
    regularisation: f64,
    /// Off-diagonal blocks (row particle, column particle), row > column, of the pattern that
    /// was analysed, sorted by column then row.
    blocks: Vec<(u32, u32)>,
    /// Per particle (column), the index of its first block in `blocks` and one past its last.
    block_start: Vec<usize>,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    values: Vec<f64>,
    symbolic: Option<SymbolicCholesky<usize>>,
    factor: Vec<f64>,
    /// `factor` holds the factor of `values` (false after an analysis, until factored).
    factored: bool,
    /// The analysed pattern (particles, blocks) of a restored state without matrix, not
    /// analysed yet.
    restored_pattern: Option<(usize, Vec<(u32, u32)>)>,
    factor_stack: MemBuffer,
    solve_stack: MemBuffer,
    /// Right-hand sides `solve_stack` is sized for.
    solve_columns: usize,
    couplings: Vec<Coupling>,
    /// Springs added to or removed from the factored matrix since its factorisation, as
    /// low-rank terms (Woodbury), and the LU factor of their capacitance matrix.
    terms: Vec<Term>,
    /// Terms made with the current factor that the last correction did not need (reused
    /// when their change comes back).
    spare: Vec<Term>,
    capacitance: Option<nalgebra::linalg::LU<f64, nalgebra::Dyn, nalgebra::Dyn>>,
    /// Work counters.
    pub stats: StiffnessStats,
}

impl std::fmt::Debug for Stiffness {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Stiffness")
            .field("unknowns", &self.col_ptr.len().saturating_sub(1))
            .field("factor_entries", &self.factor.len())
            .field("stats", &self.stats)
            .finish()
    }
}

impl Clone for Stiffness {
    /// An exact copy: the factor is made again from the saved matrix ([`Stiffness::state`]),
    /// which gives the same bits. Should that fail (it cannot for a matrix this factored), a
    /// copy without the factor, whose owner must then [`Stiffness::assemble`] anew.
    fn clone(&self) -> Self {
        Self::from_state(self.state(true)).unwrap_or_else(|_| {
            let mut s = Self::new(self.scale, self.regularisation);
            s.stats = self.stats;
            s
        })
    }
}

/// What a [`Stiffness`] must keep to continue bit for bit (checkpoints, docs/restart.md): the
/// assembled matrix rather than its factor. The symbolic analysis (AMD on the particle graph)
/// and faer's sequential numeric factorisation are deterministic functions of the pattern and
/// the values, so [`Stiffness::from_state`] recomputes the factor to the bit, and the saved
/// matrix (21 values per particle and 36 per spring: ~a tenth of the factor's entries on Mono
/// 1000) is smaller than the factor. The low-rank terms are kept whole: each was made at the
/// state of its contact change, which the aggregate no longer has.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct StiffnessState {
    scale: f64,
    regularisation: f64,
    stats: StiffnessStats,
    /// The analysed pattern, once there is one.
    pattern: Option<PatternState>,
}

/// The analysed pattern of a [`StiffnessState`] (so that the continued run re-analyses when
/// the original does, not earlier) and, when the owner still uses it, the factored matrix.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct PatternState {
    particles: usize,
    blocks: Vec<(u32, u32)>,
    matrix: Option<MatrixState>,
}

/// The factored matrix of a [`PatternState`]: its values and low-rank corrections.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct MatrixState {
    values: Vec<f64>,
    terms: Vec<Term>,
    spare: Vec<Term>,
}

/// The contacts without a bond that a matrix treats as closed (springs), chosen by the
/// caller: per pair of the pair list, and per wall, per candidate of
/// [`Simulation::wall_candidates`]. Intact bonds are always in the matrix.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ContactSet {
    /// Neighbour-list build the indices refer to ([`Simulation::neighbour_rebuilds`]).
    pub rebuild: u64,
    /// Per pair: an unbonded contact treated as closed.
    pub pairs: Vec<bool>,
    /// Per wall, per candidate: a wall contact treated as closed.
    pub walls: Vec<Vec<bool>>,
}

impl ContactSet {
    /// The closed wall contacts, as (wall, particle index), wall by wall in the order of
    /// [`Walls::list`](crate::engine::Walls) and within a wall in candidate order (the order
    /// every sum over them is taken in).
    pub fn closed_walls<'a>(
        &'a self,
        sim: &'a Simulation,
    ) -> impl Iterator<Item = (&'a crate::engine::Wall, usize)> + 'a {
        sim.walls
            .list
            .iter()
            .zip(sim.wall_candidates())
            .zip(&self.walls)
            .flat_map(|((w, candidates), closed)| {
                candidates
                    .iter()
                    .zip(closed)
                    .filter(|(_, &c)| c)
                    .map(move |(&i, _)| (w, i as usize))
            })
    }
}

/// A contact without bond, named as in a [`ContactSet`]: pair index, or (wall, candidate).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
pub enum ContactKey {
    /// Pair `k` of the pair list.
    Pair(usize),
    /// Candidate `c` of wall `w` ([`Simulation::wall_candidates`]).
    Wall(usize, usize),
}

/// Non-zero entries (unknown, value) of a vector of 6 N.
type SparseVector = Vec<(usize, f64)>;

/// One term s u u^T of the low-rank correction of the factored matrix, with K_f^-1 u.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct Term {
    /// The contact and whether it is added (true) or removed.
    change: (ContactKey, bool),
    /// Non-zero entries of u (unknown, value).
    u: Vec<(usize, f64)>,
    /// s (N/m), negative for a removed spring.
    s: f64,
    /// K_f^-1 u.
    w: Vec<f64>,
}

/// Block of the 3 x 6 map from (u, r_mean theta) of one particle to the relative displacement
/// of the contact points: `sign` u + (r / r_mean) n x (r_mean theta).
fn contact_map(sign: f64, n: &Vector3<f64>, arm: f64) -> Mat3x6 {
    let skew = n.cross_matrix() * arm;
    let mut g = Mat3x6::zeros();
    for k in 0..3 {
        g[(k, k)] = sign;
    }
    g.fixed_view_mut::<3, 3>(0, 3).copy_from(&skew);
    g
}

impl Stiffness {
    /// An empty matrix for rotations scaled by `scale` (m, the mean radius) and diagonal
    /// regularisation `regularisation` times the mean pair stiffness.
    pub fn new(scale: f64, regularisation: f64) -> Self {
        Self {
            scale,
            regularisation,
            blocks: Vec::new(),
            block_start: Vec::new(),
            col_ptr: Vec::new(),
            row_idx: Vec::new(),
            values: Vec::new(),
            symbolic: None,
            factor: Vec::new(),
            factored: false,
            restored_pattern: None,
            factor_stack: MemBuffer::new(faer::dyn_stack::StackReq::EMPTY),
            solve_stack: MemBuffer::new(faer::dyn_stack::StackReq::EMPTY),
            solve_columns: 0,
            couplings: Vec::new(),
            terms: Vec::new(),
            spare: Vec::new(),
            capacitance: None,
            stats: StiffnessStats::default(),
        }
    }

    /// The rotation scale r_mean (m).
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Entries of the last factor (0 before the first).
    pub fn factor_entries(&self) -> usize {
        self.factor.len()
    }

    /// Unknowns of the analysed pattern (6 N; 0 before the first analysis).
    pub fn unknowns(&self) -> usize {
        self.col_ptr.len().saturating_sub(1)
    }

    /// Whether there is a factor to solve with (the last factorisation succeeded).
    pub fn factored(&self) -> bool {
        self.factored
    }

    /// The state to continue from ([`StiffnessState`]); with the factored matrix only when
    /// `with_matrix` (an owner that will assemble anew before its next solve need not keep
    /// it) and a factor exists.
    pub fn state(&self, with_matrix: bool) -> StiffnessState {
        let factored = self.factored;
        StiffnessState {
            scale: self.scale,
            regularisation: self.regularisation,
            stats: self.stats,
            pattern: if self.symbolic.is_some() {
                Some(PatternState {
                    particles: self.block_start.len().saturating_sub(1),
                    blocks: self.blocks.clone(),
                    matrix: (with_matrix && factored).then(|| MatrixState {
                        values: self.values.clone(),
                        terms: self.terms.clone(),
                        spare: self.spare.clone(),
                    }),
                })
            } else {
                self.restored_pattern
                    .as_ref()
                    .map(|(particles, blocks)| PatternState {
                        particles: *particles,
                        blocks: blocks.clone(),
                        matrix: None,
                    })
            },
        }
    }

    /// The stiffness of [`Stiffness::state`]: the same pattern analysed again, the saved
    /// matrix factored again (the same bits as the factor it was saved with), the same
    /// low-rank terms and capacitance. The work counters are the saved ones (the refactoring
    /// is not counted: the run it continues did not do it). Refused, without panicking, when
    /// the pattern, values or terms do not fit together.
    pub fn from_state(state: StiffnessState) -> Result<Self, StiffnessError> {
        let mut s = Self::new(state.scale, state.regularisation);
        let bad = |what: String| Err(StiffnessError::State(what));
        if let Some(p) = state.pattern {
            let n = p.particles;
            for (k, &(r, c)) in p.blocks.iter().enumerate() {
                if (r as usize) >= n || c >= r {
                    return bad(format!("block {k} ({r}, {c}) of {n} particles"));
                }
                if k > 0 && (c, r) <= (p.blocks[k - 1].1, p.blocks[k - 1].0) {
                    return bad(format!("block {k} out of column order"));
                }
            }
            let Some(m) = p.matrix else {
                // Analysed when the next assembly needs it (its size is then the aggregate's),
                // without counting it if it is this pattern.
                s.restored_pattern = Some((n, p.blocks));
                s.stats = state.stats;
                return Ok(s);
            };
            // 21 values per particle (lower diagonal block) and 36 per block: checked before
            // anything of size n is allocated (the values bound n by the file's size).
            let expected = n
                .checked_mul(21)
                .and_then(|v| v.checked_add(p.blocks.len().checked_mul(36)?));
            if expected != Some(m.values.len()) {
                return bad(format!(
                    "{} matrix values for {n} particles and {} blocks",
                    m.values.len(),
                    p.blocks.len()
                ));
            }
            s.analyse(n, p.blocks)?;
            let dofs = DOF * n;
            for (k, t) in m.terms.iter().chain(&m.spare).enumerate() {
                if t.w.len() != dofs || t.u.iter().any(|&(i, _)| i >= dofs) || t.s == 0.0 {
                    return bad(format!("low-rank term {k} does not fit {dofs} unknowns"));
                }
            }
            s.values = m.values;
            s.factorize()?;
            s.terms = m.terms;
            s.spare = m.spare;
            if !s.terms.is_empty() && !s.factor_capacitance() {
                return bad("singular capacitance matrix".into());
            }
        }
        s.stats = state.stats;
        Ok(s)
    }

    /// Assembles the tangent stiffness of `sim`'s current state, with the intact bonds and the
    /// contacts of `closed` as springs, plus `damping` (N/m) on every diagonal entry
    /// (Levenberg-Marquardt), and factors it.
    pub fn assemble(
        &mut self,
        sim: &Simulation,
        closed: &ContactSet,
        damping: f64,
    ) -> Result<(), StiffnessError> {
        let p = &sim.particles;
        let n = p.len();
        let pos = &p.pos;
        let rad = &p.radius;
        let held = &p.held;
        // Which pairs contribute. The pattern has a block for every spring (intact bond or
        // contact closed in `closed`) whose particles both move, and no other: the pairs of
        // the neighbour list within the skin but apart carry no stiffness, and their zero
        // blocks only add fill (Mono 1000: 1.8 M factor entries with them). The pattern then
        // changes with the contact set of a factorisation, and the analysis (AMD and
        // symbolic, ~ a solve's cost) is repeated; factorisations are rare (the contacts
        // that open or close in between enter as low-rank terms, which do not depend on it).
        self.couplings.clear();
        let mut blocks = Vec::with_capacity(sim.pairs.len());
        let mut kn_sum = 0.0;
        let mut kn_count = 0usize;
        for (k, pair) in sim.pairs.iter().enumerate() {
            let (i, j) = (pair.i as usize, pair.j as usize);
            let spring = pair.state.bond.is_some() || closed.pairs.get(k) == Some(&true);
            let both = !held[i] && !held[j];
            let block = (both && spring).then(|| {
                blocks.push((pair.j, pair.i));
                blocks.len() - 1
            });
            let c = match (spring, block) {
                (false, _) => Coupling::None,
                (true, Some(block)) => Coupling::Both { block },
                (true, None) if held[i] && held[j] => Coupling::None,
                (true, None) => Coupling::One,
            };
            if c != Coupling::None {
                kn_sum += pair.kn;
                kn_count += 1;
            }
            self.couplings.push(c);
        }
        // Pairs come sorted by (i, j) = (column, row): the blocks are in column order already.
        if blocks != self.blocks || self.symbolic.is_none() || self.block_start.len() != n + 1 {
            // The pattern of a restored state (`from_state`) was analysed by the run it
            // continues: analysing it again here is not counted.
            let restored = self
                .restored_pattern
                .take()
                .is_some_and(|(rn, rb)| rn == n && rb == blocks);
            self.analyse(n, blocks)?;
            if restored {
                self.stats.analyses -= 1;
            }
        }
        let k_ref = if kn_count > 0 {
            kn_sum / kn_count as f64
        } else {
            wall_stiffness(sim.material.young_modulus, self.scale)
        };
        self.terms.clear();
        self.spare.clear();
        self.capacitance = None;
        let mut diag = vec![Mat6::zeros(); n];
        let ratio = sim.material.stiffness_ratio;
        let friction_tan = sim.material.friction_tan;
        let mut off = vec![Mat6::zeros(); self.blocks.len()];
        for (k, pair) in sim.pairs.iter().enumerate() {
            let c = self.couplings[k];
            if c == Coupling::None {
                continue;
            }
            let (i, j) = (pair.i as usize, pair.j as usize);
            let dvec = pos[j] - pos[i];
            let d = dvec.norm();
            let nrm = dvec / d;
            let overlap = rad[i] + rad[j] - d;
            let normal_force = pair.kn * (overlap - pair.state.reference_overlap);
            let shear = pair.state.shear.norm();
            let sliding = pair.state.bond.is_none()
                && shear > 0.0
                && shear >= AT_FRICTION_LIMIT * normal_force * friction_tan;
            let ks = if sliding { 0.0 } else { ratio * pair.kn };
            let nn = nrm * nrm.transpose();
            let tangential = Matrix3::identity() - nn;
            let material = nn * pair.kn + tangential * ks;
            let gi = contact_map(-1.0, &nrm, rad[i] / self.scale);
            let gj = contact_map(1.0, &nrm, rad[j] / self.scale);
            let mut kii = gi.transpose() * material * gi;
            let mut kjj = gj.transpose() * material * gj;
            let mut kji = gj.transpose() * material * gi;
            if pair.state.bond.is_some() {
                let geometric = tangential * (normal_force.abs() / d);
                let add = |m: &mut Mat6, s: f64| {
                    let mut v = m.fixed_view_mut::<3, 3>(0, 0);
                    v += geometric * s;
                };
                add(&mut kii, 1.0);
                add(&mut kjj, 1.0);
                add(&mut kji, -1.0);
            }
            diag[i] += kii;
            diag[j] += kjj;
            if let Coupling::Both { block } = c {
                off[block] = kji;
            }
        }
        let young = sim.material.young_modulus;
        for (w, i) in closed.closed_walls(sim) {
            diag[i][(w.axis, w.axis)] += wall_stiffness(young, rad[i]);
        }
        let eps = self.regularisation * k_ref + damping;
        for (i, d) in diag.iter_mut().enumerate() {
            if held[i] {
                *d = Mat6::identity() * k_ref;
            } else {
                for a in 0..DOF {
                    d[(a, a)] += eps;
                }
            }
        }
        // Scatter into the lower-triangle CSC values.
        for c in 0..n {
            for a in 0..DOF {
                let col = DOF * c + a;
                let start = self.col_ptr[col];
                for b in a..DOF {
                    self.values[start + (b - a)] = diag[c][(b, a)];
                }
                for (k, blk) in off[self.block_start[c]..self.block_start[c + 1]]
                    .iter()
                    .enumerate()
                {
                    let base = start + (DOF - a) + DOF * k;
                    for b in 0..DOF {
                        self.values[base + b] = blk[(b, a)];
                    }
                }
            }
        }
        self.factorize()
    }

    /// Symbolic analysis of the pattern: AMD on the particle graph, each particle's six
    /// unknowns kept together.
    fn analyse(&mut self, n: usize, blocks: Vec<(u32, u32)>) -> Result<(), StiffnessError> {
        let fail = |e: &dyn std::fmt::Debug| StiffnessError::Factorization(format!("{e:?}"));
        self.blocks = blocks;
        self.block_start = vec![0; n + 1];
        for &(_, c) in &self.blocks {
            self.block_start[c as usize + 1] += 1;
        }
        for c in 0..n {
            self.block_start[c + 1] += self.block_start[c];
        }
        // Particle graph (lower triangle, with the diagonal) for the ordering.
        let mut node_ptr = vec![0usize; n + 1];
        let mut node_idx = Vec::with_capacity(n + self.blocks.len());
        for c in 0..n {
            node_idx.push(c);
            for &(r, _) in &self.blocks[self.block_start[c]..self.block_start[c + 1]] {
                node_idx.push(r as usize);
            }
            node_ptr[c + 1] = node_idx.len();
        }
        let graph = SymbolicSparseColMatRef::new_checked(n, n, &node_ptr, None, &node_idx);
        let mut node_perm = vec![0usize; n];
        let mut node_inv = vec![0usize; n];
        let mut stack = MemBuffer::new(amd::order_scratch::<usize>(n, node_idx.len()));
        amd::order(
            &mut node_perm,
            &mut node_inv,
            graph,
            amd::Control::default(),
            MemStack::new(&mut stack),
        )
        .map_err(|e| fail(&e))?;
        let dofs = DOF * n;
        let perm: Vec<usize> = node_perm
            .iter()
            .flat_map(|&v| (0..DOF).map(move |a| DOF * v + a))
            .collect();
        let mut inv = vec![0usize; dofs];
        for (k, &v) in perm.iter().enumerate() {
            inv[v] = k;
        }
        // The unknown-level pattern: per column, the lower part of its diagonal block, then
        // the full blocks below it.
        self.col_ptr = Vec::with_capacity(dofs + 1);
        self.col_ptr.push(0);
        self.row_idx.clear();
        for c in 0..n {
            let below = &self.blocks[self.block_start[c]..self.block_start[c + 1]];
            for a in 0..DOF {
                for b in a..DOF {
                    self.row_idx.push(DOF * c + b);
                }
                for &(r, _) in below {
                    for b in 0..DOF {
                        self.row_idx.push(DOF * r as usize + b);
                    }
                }
                self.col_ptr.push(self.row_idx.len());
            }
        }
        self.values = vec![0.0; self.row_idx.len()];
        let pattern =
            SymbolicSparseColMatRef::new_checked(dofs, dofs, &self.col_ptr, None, &self.row_idx);
        let symbolic = factorize_symbolic_cholesky(
            pattern,
            Side::Lower,
            SymmetricOrdering::Custom(PermRef::new_checked(&perm, &inv, dofs)),
            CholeskySymbolicParams::default(),
        )
        .map_err(|e| fail(&e))?;
        self.factor = vec![0.0; symbolic.len_val()];
        self.factored = false;
        self.factor_stack = MemBuffer::new(
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
        );
        self.solve_stack = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        self.solve_columns = 1;
        self.symbolic = Some(symbolic);
        self.stats.analyses += 1;
        Ok(())
    }

    fn factorize(&mut self) -> Result<(), StiffnessError> {
        let Some(symbolic) = self.symbolic.as_ref() else {
            return Err(StiffnessError::Factorization("no symbolic analysis".into()));
        };
        let dofs = self.col_ptr.len() - 1;
        let pattern =
            SymbolicSparseColMatRef::new_checked(dofs, dofs, &self.col_ptr, None, &self.row_idx);
        let mat = SparseColMatRef::new(pattern, &self.values);
        self.factored = false;
        symbolic
            .factorize_numeric_llt(
                &mut self.factor,
                mat,
                Side::Lower,
                LltRegularization::default(),
                Par::Seq,
                MemStack::new(&mut self.factor_stack),
                Default::default(),
            )
            .map_err(|e| StiffnessError::Factorization(format!("{e:?}")))?;
        self.factored = true;
        self.stats.factorizations += 1;
        Ok(())
    }

    /// Solves K x = v in place (`v` of length 6 N: per particle force, torque / r_mean), K
    /// being the factored matrix with the corrections of [`Stiffness::correct`].
    pub fn solve(&mut self, v: &mut [f64]) {
        self.solve_factor(v);
        if let Some(lu) = &self.capacitance {
            // Woodbury: x = y - W C^-1 U^T y with y = K_f^-1 v.
            let z = nalgebra::DVector::from_iterator(
                self.terms.len(),
                self.terms
                    .iter()
                    .map(|t| t.u.iter().map(|&(k, a)| a * v[k]).sum::<f64>()),
            );
            if let Some(c) = lu.solve(&z) {
                for (t, &ct) in self.terms.iter().zip(c.iter()) {
                    for (x, &w) in v.iter_mut().zip(&t.w) {
                        *x -= w * ct;
                    }
                }
            }
        }
    }

    fn solve_factor(&mut self, v: &mut [f64]) {
        self.solve_factor_columns(v, 1);
    }

    /// Solves with the factor in place for `columns` right-hand sides stored one after the
    /// other in `v` (column-major, 6 N rows).
    fn solve_factor_columns(&mut self, v: &mut [f64], columns: usize) {
        let Some(symbolic) = self.symbolic.as_ref() else {
            return;
        };
        let n = v.len() / columns.max(1);
        if columns > self.solve_columns {
            self.solve_stack =
                MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(columns, Par::Seq));
            self.solve_columns = columns;
        }
        LltRef::new(symbolic, &self.factor).solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(v, n, columns),
            Par::Seq,
            MemStack::new(&mut self.solve_stack),
        );
        self.stats.solves += 1;
    }

    /// Number of low-rank terms that `changes` needs (3 per pair, 1 per wall contact).
    pub fn terms_needed(changes: &[(ContactKey, bool)]) -> usize {
        changes
            .iter()
            .map(|(k, _)| match k {
                ContactKey::Pair(_) => 3,
                ContactKey::Wall(..) => 1,
            })
            .sum()
    }

    /// Makes the matrix the factored one with the springs of `changes` added (true) or
    /// removed, at `sim`'s current state, as low-rank terms. A term already made with this
    /// factor (by an earlier call, also one whose change was dropped since: contacts that open
    /// and close again) is reused; the missing ones are solved for together, one solve with a
    /// column per term (one pass over the factor instead of one per term). Returns false (and
    /// drops the terms) when the capacitance matrix is singular; the caller then refactors.
    pub fn correct(&mut self, sim: &Simulation, changes: &[(ContactKey, bool)]) -> bool {
        let mut old = std::mem::take(&mut self.terms);
        let mut kept: Vec<Term> = Vec::with_capacity(old.len());
        let mut missing = Vec::new();
        for &change in changes {
            let before = kept.len();
            for pool in [&mut old, &mut self.spare] {
                let mut k = 0;
                while k < pool.len() {
                    if pool[k].change == change {
                        kept.push(pool.remove(k));
                    } else {
                        k += 1;
                    }
                }
            }
            if kept.len() == before {
                missing.push(change);
            }
        }
        // Terms of this factor not needed now stay at hand, up to a bound on their memory.
        self.spare.append(&mut old);
        let dofs = self.col_ptr.len() - 1;
        let spare_limit = SPARE_VALUES / dofs.max(1);
        if self.spare.len() > spare_limit {
            let excess = self.spare.len() - spare_limit;
            self.spare.drain(..excess);
        }
        let fresh: Vec<((ContactKey, bool), SparseVector, f64)> = missing
            .into_iter()
            .flat_map(|change| {
                self.spring_terms(sim, change)
                    .into_iter()
                    .map(move |(u, s)| (change, u, s))
            })
            .collect();
        if !fresh.is_empty() {
            let m = fresh.len();
            let mut rhs = vec![0.0; dofs * m];
            for (c, (_, u, _)) in fresh.iter().enumerate() {
                for &(k, a) in u {
                    rhs[dofs * c + k] = a;
                }
            }
            self.solve_factor_columns(&mut rhs, m);
            self.stats.term_solves += m as u64;
            for ((change, u, s), w) in fresh.into_iter().zip(rhs.chunks_exact(dofs)) {
                kept.push(Term {
                    change,
                    u,
                    s,
                    w: w.to_vec(),
                });
            }
        }
        kept.sort_by_key(|t| t.change);
        self.terms = kept;
        if self.terms.is_empty() {
            self.capacitance = None;
            return true;
        }
        if self.factor_capacitance() {
            true
        } else {
            self.terms.clear();
            false
        }
    }

    /// Factors the capacitance matrix C = diag(1 / s) + U^T K_f^-1 U of `self.terms`; false
    /// (and no capacitance) when it is singular.
    fn factor_capacitance(&mut self) -> bool {
        let m = self.terms.len();
        let mut c = nalgebra::DMatrix::zeros(m, m);
        for (a, ta) in self.terms.iter().enumerate() {
            for (b, tb) in self.terms.iter().enumerate() {
                c[(a, b)] = ta.u.iter().map(|&(k, x)| x * tb.w[k]).sum::<f64>();
            }
            c[(a, a)] += 1.0 / ta.s;
        }
        let lu = c.lu();
        if lu.is_invertible() {
            self.capacitance = Some(lu);
            true
        } else {
            self.capacitance = None;
            false
        }
    }

    /// The rank-one terms (u, s) of the spring of one contact at the current state: for a
    /// pair, k_n along the normal and k_s along two tangents of the contact-point
    /// displacement (k_s left out while it slides); for a wall, 2 E R on its axis. Negative s
    /// for a removal.
    fn spring_terms(
        &self,
        sim: &Simulation,
        (key, add): (ContactKey, bool),
    ) -> Vec<(Vec<(usize, f64)>, f64)> {
        let p = &sim.particles;
        let sign = if add { 1.0 } else { -1.0 };
        match key {
            ContactKey::Wall(w, c) => {
                let wall = &sim.walls.list[w];
                let i = sim.wall_candidates()[w][c] as usize;
                if p.held[i] {
                    return Vec::new();
                }
                let k = wall_stiffness(sim.material.young_modulus, p.radius[i]);
                vec![(vec![(DOF * i + wall.axis, 1.0)], sign * k)]
            }
            ContactKey::Pair(k) => {
                let pair = &sim.pairs[k];
                let (i, j) = (pair.i as usize, pair.j as usize);
                let dvec = p.pos[j] - p.pos[i];
                let d = dvec.norm();
                let nrm = dvec / d;
                let normal_force =
                    pair.kn * (p.radius[i] + p.radius[j] - d - pair.state.reference_overlap);
                let shear = pair.state.shear.norm();
                let sliding = shear > 0.0
                    && shear >= AT_FRICTION_LIMIT * normal_force * sim.material.friction_tan;
                let ks = if sliding {
                    0.0
                } else {
                    sim.material.stiffness_ratio * pair.kn
                };
                let t1 = nrm
                    .cross(&if nrm.x.abs() < 0.9 {
                        Vector3::x()
                    } else {
                        Vector3::y()
                    })
                    .normalize();
                let t2 = nrm.cross(&t1);
                let gi = contact_map(-1.0, &nrm, p.radius[i] / self.scale);
                let gj = contact_map(1.0, &nrm, p.radius[j] / self.scale);
                let mut out = Vec::with_capacity(3);
                for (e, k) in [(nrm, pair.kn), (t1, ks), (t2, ks)] {
                    if k == 0.0 {
                        continue;
                    }
                    let mut u = Vec::with_capacity(2 * DOF);
                    for (particle, g) in [(i, &gi), (j, &gj)] {
                        if p.held[particle] {
                            continue;
                        }
                        let col = g.transpose() * e;
                        u.extend((0..DOF).map(|a| (DOF * particle + a, col[a])));
                    }
                    if !u.is_empty() {
                        out.push((u, sign * k));
                    }
                }
                out
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(
        particles: usize,
        blocks: Vec<(u32, u32)>,
        values: Option<Vec<f64>>,
    ) -> StiffnessState {
        StiffnessState {
            scale: 1e-4,
            regularisation: 1e-10,
            stats: StiffnessStats::default(),
            pattern: Some(PatternState {
                particles,
                blocks,
                matrix: values.map(|values| MatrixState {
                    values,
                    terms: Vec::new(),
                    spare: Vec::new(),
                }),
            }),
        }
    }

    fn refused(s: StiffnessState, needle: &str) {
        match Stiffness::from_state(s) {
            Err(StiffnessError::State(what)) => assert!(what.contains(needle), "{what}"),
            other => panic!("expected a refusal naming {needle:?}, got {other:?}"),
        }
    }

    #[test]
    fn a_saved_state_that_does_not_describe_a_matrix_is_refused_before_allocating() {
        // A particle count of 2^40 with a handful of values: refused by the count of values,
        // before the analysis would allocate 6 x 2^40 unknowns.
        refused(state(1 << 40, vec![], Some(vec![0.0; 21])), "matrix values");
        refused(
            state(2, vec![(2, 0)], None),
            "block 0 (2, 0) of 2 particles",
        );
        refused(state(3, vec![(1, 1)], None), "block 0 (1, 1)");
        refused(state(3, vec![(2, 0), (1, 0)], None), "out of column order");
        // Without a matrix the pattern waits for the next assembly: nothing of size n yet.
        let s = Stiffness::from_state(state(1 << 40, vec![], None)).expect("pattern only");
        assert_eq!(s.unknowns(), 0);
        assert!(!s.factored());
    }

    #[test]
    fn a_saved_matrix_is_factored_again_to_the_same_bits() {
        // Two particles joined by one block: an SPD matrix (diagonally dominant), saved and
        // restored; the restored factor solves to the same bits.
        let n = 2;
        let mut values = Vec::new();
        for c in 0..n {
            for a in 0..DOF {
                for b in a..DOF {
                    values.push(if a == b {
                        10.0 + (c * DOF + a) as f64
                    } else {
                        0.1
                    });
                }
                if c == 0 {
                    for b in 0..DOF {
                        values.push(-0.5 + 0.01 * (a * DOF + b) as f64);
                    }
                }
            }
        }
        let original = Stiffness::from_state(state(n, vec![(1, 0)], Some(values))).expect("ok");
        assert!(original.factored());
        let mut copy = Stiffness::from_state(original.state(true)).expect("copy");
        let mut original = original;
        let rhs: Vec<f64> = (0..DOF * n).map(|k| (k as f64).sin()).collect();
        let (mut x, mut y) = (rhs.clone(), rhs);
        original.solve(&mut x);
        copy.solve(&mut y);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&x), bits(&y));
        assert_eq!(original.stats, copy.stats);
    }
}
