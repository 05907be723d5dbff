//! The approximate strategy (`[drying] mode = "approximate"`, key `tolerance` = tau): the cost
//! of a step follows the change, not the network. Not exact; what it approximates and the
//! measured error are in docs/drying.md, "Approximate mode".
//!
//! It keeps psi on every gas pore and the residual r = b - A psi of the vapour system (module
//! docs of `diffusion`), matrix-free, and three bounds on what it neglects:
//!
//! - **Local correction around the change.** When pore k empties its row enters the system
//!   with psi_k = 0; the only new residual is then at k, r_k = the flux its menisci carried
//!   (F_k). The solve removes the residual on the gas pores within `LOCAL_HOPS` (6) throats of
//!   k (`local`: conjugate gradients on that neighbourhood, the field outside held fixed); what
//!   crosses the neighbourhood's border is moved onto the pores beside it and kept in r, not
//!   dropped: it counts in the refresh criterion below. (Most of F_k does cross: in the first
//!   drying period the boundary layer limits the total rate, so an emptied pore's flux is
//!   taken over by the menisci of the whole front, a global and smooth change.)
//! - **Rates within the tolerance.** Every psi change is folded into the exact rate of the
//!   clusters beside it (E_c = sum over c's menisci of g psi_j); the dryer is only handed a rate
//!   that moved by more than tau of the rate it has, or of a cluster whose menisci changed
//!   (the emptied pore's cluster and the parts of a split). So each rate the dryer uses is
//!   within tau of the one the field gives.
//! - **Balls before a refresh.** When the residual left would trigger the refresh below and
//!   most of it lies near the pores emptied since the last refresh, it is first solved away on
//!   balls of gas pores grown from them, larger and larger (`Balls`: 8 000 pores, then 8x, up
//!   to a quarter of the gas region), by the refresh's solver on the ball's rows with the
//!   field outside held fixed; what crosses a ball's border stays in r like the
//!   neighbourhood's, so the refresh criterion is unchanged. Late in the drying one emptied
//!   pore is a large share of the total rate and its flux travels far, so without them nearly
//!   every step refreshed the whole field.
//! - **Exact refresh.** The residual flux left behind, sum |r_i|, bounds the error of the total
//!   rate (the field's error A^-1 r reaches the menisci with probabilities at most 1). When it
//!   exceeds tau times the total rate, conjugate gradients preconditioned by an aggregation
//!   multigrid V-cycle (`refresh`, `multigrid`: 5-15 iterations where diagonal scaling took
//!   150-200) solve A e = r on the whole gas region until sum |r| is 0.7 of that trigger
//!   (`REFRESH_TARGET`), psi += e, r is recomputed from scratch and every rate is recomputed
//!   by a pass over the throats. The multigrid hierarchy is kept between refreshes and rebuilt
//!   only once the gas region has grown by `refresh::REUSE_SHARE` (a preconditioner: it
//!   changes the iterations, not what the refresh must reach). With tau = 0 the field is
//!   refreshed after every emptied pore: the exact result, at the cost of a global solve per
//!   step.
//!
//! Free of I/O and logging; deterministic (breadth-first neighbourhoods, sequential sums).

mod local;
mod multigrid;
mod refresh;

use super::{rates_by_throat_pass, DiffusionError, SolverStats, VapourNetwork, VapourSolver};
use crate::drying::clusters::{ClusterId, Clusters};
use local::Neighbourhood;
use refresh::GasSystem;
pub(crate) use refresh::REUSE_SHARE;

/// Relative residual (2-norm) at which a refresh stops in any case, of the residual it starts
/// from (the exact limit, tolerance 0); what it leaves is kept in r either way.
const REFRESH_RELATIVE_RESIDUAL: f64 = 1e-13;

/// A refresh also stops once the residual flux it leaves, sum |r|, is this fraction of what
/// triggers the next one (tau times the total rate). The bound holds whatever the fraction
/// (every solve ends with sum |r| below the trigger); it only sets how far each refresh solves
/// against how soon the next one comes. The first conjugate-gradient iterations remove the
/// residual's spikes along the front and the later ones converge slowly (on the 1e6-pore
/// network 26-28 iterations per refresh to a tenth, 5-6 to 0.7), so stopping early and
/// refreshing more often costs less: against 0.1 (until session 9), whole dryings take 16-31 %
/// less CPU on Mono 1000 to mono10000 with `BALL_OUTSIDE_SHARE` raised to match
/// (docs/performance.md, "Approximate drying", session 9).
const REFRESH_TARGET: f64 = 0.7;

/// A ball solve stops once the residual flux it leaves is this fraction of the refresh
/// trigger (as the refresh did before session 9; not re-tuned).
const BALL_TARGET: f64 = 0.1;

/// Radius, in throats, of the neighbourhood solved around an emptied pore. Measured on Mono
/// 1000 (tolerance 1e-3): the share of the emptied pore's flux that crosses the border is 0.70
/// at 1 throat, 0.56 at 3, 0.40 at 6, 0.20 at 12, 0.07 at 24; 6 was the fastest on Mono 1000
/// and Mono 1600 (a wider one costs more per step than its fewer refreshes save). On the large
/// networks, where balls catch what crosses it, a neighbourhood growing with the network
/// (cube root of the rows: 11 throats on mono10000) was 9 % slower than this fixed one
/// (docs/performance.md, "Approximate drying", session 6).
const LOCAL_HOPS: usize = 6;

/// Pores of that neighbourhood at most: the local work per step stays bounded (a 6-throat
/// neighbourhood had 66-68 gas pores on average on Mono 1000 and 1600).
const LOCAL_PORES: usize = 1000;

/// Each ball holds this many times the pores of the one before (`Balls`).
const BALL_GROWTH: usize = 8;

/// A ball is solved only if the residual flux outside it is below this share of what triggers
/// a refresh: otherwise the refresh would follow anyway (the residual of earlier steps lies
/// elsewhere along the front) and the ball solve would be wasted. A ball leaves at most
/// `BALL_TARGET` inside, so below 1 - `BALL_TARGET` outside it can spare the refresh; it must
/// exceed `REFRESH_TARGET`, or balls rarely qualify after a refresh (at 0.5 with a refresh
/// target of 0.7, none of the 64 000-pore balls on the 1e6-pore network; 0.5 until session 9).
const BALL_OUTSIDE_SHARE: f64 = 1.0 - BALL_TARGET;
const _: () = assert!(REFRESH_TARGET < BALL_OUTSIDE_SHARE);

/// When the residual left by the neighbourhood solve would trigger a refresh, it is first
/// solved away on balls of gas pores grown breadth-first from the pores emptied since the last
/// refresh, if little of it lies outside (`BALL_OUTSIDE_SHARE`): the first of `first` pores,
/// each next one `BALL_GROWTH` times larger, as long as a ball holds at most `share` of the
/// gas pores; past that the whole field is refreshed. A ball solve is the
/// refresh's solve on the ball's rows, the field outside held fixed; what crosses its border
/// stays in r, so the refresh criterion (and the error bound) is the same with or without
/// balls; they only make the refreshes rarer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Balls {
    /// Pores of the first ball.
    pub(crate) first: usize,
    /// Largest share of the gas pores in a ball.
    pub(crate) share: f64,
}

impl Balls {
    /// Production: 8 000 pores first (8x the neighbourhood), at most a quarter of the gas
    /// pores (the balls tried before a refresh then cost at most ~0.29 of it; measured:
    /// refreshes -44 % on mono6400 and mono10000, docs/drying.md, session 6).
    pub(crate) const PRODUCTION: Self = Self {
        first: BALL_GROWTH * LOCAL_PORES,
        share: 0.25,
    };
}

/// The approximate strategy (module docs).
pub(super) struct Approximate {
    tolerance: f64,
    balls: Balls,
    /// A refresh reuses the last hierarchy while the rows added since are at most this share
    /// of its rows (`REUSE_SHARE` in production).
    hierarchy_reuse: f64,
    /// Non-ambient gas pore (an unknown of the system).
    gas: Vec<bool>,
    /// psi per pore: the field on gas pores, psi_inf on ambient ones, 0 on liquid ones (and on
    /// a pore that empties until its row enters).
    psi: Vec<f64>,
    /// r = b - A psi per gas pore.
    residual: Vec<f64>,
    /// sum |r| over the gas pores (kept up to date; recomputed at each refresh).
    residual_mass: f64,
    /// A_ii = sum of the conductances of pore i's throats.
    diagonal: Vec<f64>,
    /// The neighbourhood of the last emptied pore and its solve.
    local: Neighbourhood,
    /// Gas pores (rows of the field).
    gas_count: usize,
    /// Per pore, `u32::MAX`: scratch of the ball solves' systems.
    scratch: Vec<u32>,
    /// The pore emptied since the last solve, whose neighbourhood the next solve corrects.
    emptied: Option<usize>,
    /// The pores emptied since the last refresh: the residual lies around them, so the balls
    /// are grown from all of them.
    centres: Vec<u32>,
    /// The system of the last refresh, whose hierarchy the next one reuses (`refresh`).
    kept: Option<GasSystem>,
    /// Pores turned gas since the last refresh, in that order (the rows its system lacks).
    added: Vec<usize>,
    /// psi changes not yet folded into the cluster rates, per pore, and the pores that have one.
    psi_change: Vec<f64>,
    changed_pores: Vec<u32>,
    /// The field's rate E_c per cluster id, and the rate the dryer was last handed.
    field_rate: Vec<f64>,
    used_rate: Vec<f64>,
    /// Sum of the used rates of the live clusters (the refresh criterion's scale).
    used_total: f64,
    /// Clusters whose field rate moved this step (`touched_flag` marks them).
    touched: Vec<ClusterId>,
    touched_flag: Vec<bool>,
    /// Clusters whose menisci changed this step: always handed over.
    forced: Vec<ClusterId>,
    /// The next solve refreshes the whole field (first solve).
    refresh_next: bool,
    /// The last solve refreshed: every rate is recomputed and compared.
    refreshed: bool,
    stats: SolverStats,
}

impl Approximate {
    /// Every pore liquid; `tolerance` = tau in [0, 1).
    pub(super) fn new(
        net: &VapourNetwork,
        tolerance: f64,
        balls: Balls,
        hierarchy_reuse: f64,
    ) -> Self {
        let n = net.ambient.len();
        let mut diagonal = vec![0.0; n];
        for (t, &[a, b]) in net.throats.iter().enumerate() {
            diagonal[a as usize] += net.conductance[t];
            diagonal[b as usize] += net.conductance[t];
        }
        let rows = net.ambient.iter().filter(|&&a| !a).count();
        Self {
            tolerance,
            balls,
            hierarchy_reuse,
            gas: vec![false; n],
            psi: net
                .ambient
                .iter()
                .map(|&a| if a { net.psi_ambient } else { 0.0 })
                .collect(),
            residual: vec![0.0; n],
            residual_mass: 0.0,
            diagonal,
            local: Neighbourhood::new(n),
            gas_count: 0,
            scratch: vec![u32::MAX; n],
            emptied: None,
            centres: Vec::new(),
            kept: None,
            added: Vec::new(),
            psi_change: vec![0.0; n],
            changed_pores: Vec::new(),
            field_rate: Vec::new(),
            used_rate: Vec::new(),
            used_total: 0.0,
            touched: Vec::new(),
            touched_flag: Vec::new(),
            forced: Vec::new(),
            refresh_next: true,
            refreshed: false,
            stats: SolverStats {
                rows,
                ..SolverStats::default()
            },
        }
    }

    fn ensure(&mut self, capacity: usize) {
        if self.field_rate.len() < capacity {
            self.field_rate.resize(capacity, 0.0);
            self.used_rate.resize(capacity, 0.0);
            self.touched_flag.resize(capacity, false);
        }
    }

    /// Flux of the menisci of liquid pore `p`: sum over its throats to gas of g psi.
    fn meniscus_flux(&self, net: &VapourNetwork, p: usize) -> f64 {
        net.adjacency
            .neighbours(p)
            .iter()
            .map(|&(t, q)| net.conductance[t as usize] * self.psi[q as usize])
            .sum()
    }

    fn force(&mut self, c: ClusterId) {
        if !self.forced.contains(&c) {
            self.forced.push(c);
        }
    }

    /// Sets r_i of gas pore `i`, keeping the residual mass.
    #[inline]
    fn set_residual(&mut self, i: usize, r: f64) {
        self.residual_mass += r.abs() - self.residual[i].abs();
        self.residual[i] = r;
    }

    /// Solves the residual away on the neighbourhood of `pore` (module docs): the gas pores
    /// within `LOCAL_HOPS` throats of it (at most `LOCAL_PORES`), the field outside held fixed;
    /// what crosses the neighbourhood's border stays in r.
    fn solve_locally(&mut self, net: &VapourNetwork, pore: usize) {
        let ball = &mut self.local.pores;
        ball.clear();
        ball.push(pore as u32);
        self.local.index[pore] = Some(0);
        let mut layer = 0..1;
        for _ in 0..LOCAL_HOPS {
            for i in layer.clone() {
                let p = ball[i] as usize;
                for &(_, q) in net.adjacency.neighbours(p) {
                    let q = q as usize;
                    if self.gas[q] && self.local.index[q].is_none() && ball.len() < LOCAL_PORES {
                        self.local.index[q] = Some(ball.len() as u32);
                        ball.push(q as u32);
                    }
                }
            }
            layer = layer.end..ball.len();
            if layer.is_empty() {
                break;
            }
        }
        let iterations = self.local.solve(net, &self.diagonal, &self.residual);
        self.stats.relaxations += self.local.pores.len() as u64;
        self.stats.local_iterations += iterations as u64;
        let pores = std::mem::take(&mut self.local.pores);
        let correction = std::mem::take(&mut self.local.correction);
        self.apply_correction(net, &pores, &correction);
        self.local.pores = pores;
        self.local.correction = correction;
    }

    /// Solves the residual away on the ball of the `cap` gas pores nearest to the pores emptied
    /// since the last refresh (`centres`, breadth-first from all of them), the field outside
    /// held fixed, by the refresh's multigrid-preconditioned conjugate gradients; what crosses
    /// the ball's border stays in r. False, and nothing solved, when the residual outside the
    /// ball is too large (`BALL_OUTSIDE_SHARE`); false too when the ball is the whole gas
    /// region reachable from them (a larger one would be the same).
    fn solve_ball(&mut self, net: &VapourNetwork, cap: usize) -> bool {
        let mut ball = std::mem::take(&mut self.local.pores);
        ball.clear();
        for &c in &self.centres {
            if self.local.index[c as usize].is_none() {
                self.local.index[c as usize] = Some(ball.len() as u32);
                ball.push(c);
            }
        }
        let mut head = 0;
        while head < ball.len() && ball.len() < cap {
            let p = ball[head] as usize;
            head += 1;
            for &(_, q) in net.adjacency.neighbours(p) {
                let q = q as usize;
                if self.gas[q] && self.local.index[q].is_none() && ball.len() < cap {
                    self.local.index[q] = Some(ball.len() as u32);
                    ball.push(q as u32);
                }
            }
        }
        let larger_possible = ball.len() >= cap;
        let trigger = self.tolerance * self.used_total;
        let inside: f64 = ball.iter().map(|&p| self.residual[p as usize].abs()).sum();
        if self.residual_mass - inside > BALL_OUTSIDE_SHARE * trigger {
            for &p in &ball {
                self.local.index[p as usize] = None;
            }
            self.local.pores = ball;
            return false;
        }
        let rows = ball.iter().map(|&p| p as usize).collect();
        let mut system = GasSystem::on_rows(net, rows, &mut self.scratch, &self.diagonal);
        let (correction, iterations) = system.solve(
            &self.residual,
            REFRESH_RELATIVE_RESIDUAL,
            BALL_TARGET * trigger,
        );
        self.stats.ball_solves += 1;
        self.stats.ball_iterations += iterations as u64;
        self.apply_correction(net, &ball, &correction);
        self.local.pores = ball;
        larger_possible
    }

    /// psi += e on `pores` (marked in `local.index`, unmarked here); r recomputed on them and
    /// the border's share moved onto the gas pores beside them.
    fn apply_correction(&mut self, net: &VapourNetwork, pores: &[u32], correction: &[f64]) {
        for (&p, &e) in pores.iter().zip(correction) {
            let p = p as usize;
            if e == 0.0 {
                continue;
            }
            self.psi[p] += e;
            if self.psi_change[p] == 0.0 {
                self.changed_pores.push(p as u32);
            }
            self.psi_change[p] += e;
            for &(t, q) in net.adjacency.neighbours(p) {
                let q = q as usize;
                if self.gas[q] && self.local.index[q].is_none() {
                    let r = self.residual[q] + net.conductance[t as usize] * e;
                    self.set_residual(q, r);
                }
            }
        }
        for &p in pores {
            let p = p as usize;
            let r = self.exact_residual(net, p);
            self.set_residual(p, r);
        }
        for &p in pores {
            self.local.index[p as usize] = None;
        }
    }

    /// r_p = b_p - A_p psi from the field (psi holds psi_inf at ambient pores, 0 at liquid ones).
    fn exact_residual(&self, net: &VapourNetwork, p: usize) -> f64 {
        let mut r = -self.diagonal[p] * self.psi[p];
        for &(t, q) in net.adjacency.neighbours(p) {
            r += net.conductance[t as usize] * self.psi[q as usize];
        }
        r
    }

    /// Solves A e = r on the whole gas region, psi += e, and recomputes r and its mass from
    /// scratch (module docs). The last refresh's hierarchy is reused while the rows added since
    /// it was built are at most `hierarchy_reuse` of its rows.
    fn refresh(&mut self, net: &VapourNetwork) {
        let mut system = match self.kept.take() {
            Some(kept)
                if (kept.rows() + self.added.len() - kept.hierarchy_rows()) as f64
                    <= self.hierarchy_reuse * kept.hierarchy_rows() as f64 =>
            {
                kept.extended(net, &self.added, &mut self.scratch, &self.diagonal)
            }
            _ => {
                self.stats.hierarchy_builds += 1;
                GasSystem::new(net, &self.gas, &self.diagonal)
            }
        };
        self.added.clear();
        let iterations = system.correct(
            &self.residual,
            &mut self.psi,
            REFRESH_RELATIVE_RESIDUAL,
            REFRESH_TARGET * self.tolerance * self.used_total,
        );
        self.kept = Some(system);
        self.stats.refreshes += 1;
        self.centres.clear();
        self.stats.refresh_iterations += iterations as u64;
        self.residual_mass = 0.0;
        for p in 0..self.gas.len() {
            if !self.gas[p] {
                continue;
            }
            let mut r = -self.diagonal[p] * self.psi[p];
            for &(t, q) in net.adjacency.neighbours(p) {
                r += net.conductance[t as usize] * self.psi[q as usize];
            }
            self.residual[p] = r;
            self.residual_mass += r.abs();
        }
        for &p in &self.changed_pores {
            self.psi_change[p as usize] = 0.0;
        }
        self.changed_pores.clear();
        self.refreshed = true;
    }

    /// Hands over the rate of cluster `c` (live) when it is forced or moved by more than tau.
    fn hand_over(&mut self, c: ClusterId, forced: bool, updates: &mut Vec<(ClusterId, f64)>) {
        let i = c.index();
        // Evaporation never condenses: a rate the approximate field puts below zero is zero.
        let (field, used) = (self.field_rate[i].max(0.0), self.used_rate[i]);
        if forced || (field - used).abs() > self.tolerance * used.abs() {
            self.used_total += field - used;
            self.used_rate[i] = field;
            self.stats.rate_updates += 1;
            updates.push((c, field));
        }
    }
}

impl VapourSolver for Approximate {
    fn set_gas(&mut self, pore: usize, net: &VapourNetwork) {
        debug_assert!(!self.gas[pore] && !net.ambient[pore]);
        self.gas[pore] = true;
        self.gas_count += 1;
        self.psi[pore] = 0.0;
        self.added.push(pore);
        // r_k = b_k - A_k psi with psi_k = 0: the flux the pore's menisci carried.
        let r = self.meniscus_flux(net, pore);
        self.set_residual(pore, r);
        self.emptied = Some(pore);
    }

    fn solve(&mut self, net: &VapourNetwork) -> Result<(), DiffusionError> {
        self.stats.solves += 1;
        if self.refresh_next || self.tolerance == 0.0 {
            self.refresh_next = false;
            self.emptied = None;
            self.refresh(net);
            return Ok(());
        }
        if let Some(pore) = self.emptied.take() {
            self.centres.push(pore as u32);
            self.solve_locally(net, pore);
            // Larger balls before the whole field (`Balls`).
            let mut cap = self.balls.first;
            while self.residual_mass > self.tolerance * self.used_total {
                if cap as f64 > self.balls.share * self.gas_count as f64
                    || !self.solve_ball(net, cap)
                {
                    break;
                }
                cap *= BALL_GROWTH;
            }
        }
        if self.residual_mass > self.tolerance * self.used_total {
            self.refresh(net);
        }
        Ok(())
    }

    fn psi(&self, pore: usize) -> f64 {
        self.psi[pore]
    }

    fn cluster_rates(&mut self, clusters: &Clusters, net: &VapourNetwork, rates: &mut Vec<f64>) {
        // The rates the dryer uses: take the updates, then report every used rate.
        let mut updates = Vec::new();
        self.rate_updates(clusters, net, &mut updates);
        rates.clear();
        rates.resize(clusters.capacity(), 0.0);
        for c in clusters.ids() {
            rates[c.index()] = self.used_rate[c.index()];
        }
    }

    fn rate_updates(
        &mut self,
        clusters: &Clusters,
        net: &VapourNetwork,
        updates: &mut Vec<(ClusterId, f64)>,
    ) {
        updates.clear();
        self.ensure(clusters.capacity());
        let forced = std::mem::take(&mut self.forced);
        for &c in &forced {
            if !clusters.is_live(c) {
                self.used_total -= self.used_rate[c.index()];
                self.used_rate[c.index()] = 0.0;
                self.field_rate[c.index()] = 0.0;
            }
        }
        if self.refreshed {
            self.refreshed = false;
            let psi = &self.psi;
            rates_by_throat_pass(|q| psi[q], clusters, net, &mut self.field_rate);
            self.ensure(clusters.capacity());
            let ids: Vec<ClusterId> = clusters.ids().collect();
            for c in ids {
                self.hand_over(c, forced.contains(&c), updates);
            }
            // Refresh the running total too: it only scales the refresh criterion.
            self.used_total = clusters.ids().map(|c| self.used_rate[c.index()]).sum();
            return;
        }
        // Fold the psi changes into the rates of the clusters beside them.
        for i in 0..self.changed_pores.len() {
            let p = self.changed_pores[i] as usize;
            let d = std::mem::take(&mut self.psi_change[p]);
            for &(t, q) in net.adjacency.neighbours(p) {
                if let Some(c) = clusters.label(q as usize) {
                    self.field_rate[c.index()] += net.conductance[t as usize] * d;
                    if !self.touched_flag[c.index()] {
                        self.touched_flag[c.index()] = true;
                        self.touched.push(c);
                    }
                }
            }
        }
        self.changed_pores.clear();
        for &c in &forced {
            if clusters.is_live(c) {
                self.hand_over(c, true, updates);
            }
        }
        let touched = std::mem::take(&mut self.touched);
        for &c in &touched {
            self.touched_flag[c.index()] = false;
            if clusters.is_live(c) && !forced.contains(&c) {
                self.hand_over(c, false, updates);
            }
        }
        self.touched = touched;
        self.touched.clear();
        self.forced = forced;
        self.forced.clear();
    }

    fn pore_emptying(
        &mut self,
        clusters: &Clusters,
        net: &VapourNetwork,
        pore: usize,
        cluster: ClusterId,
    ) {
        self.ensure(clusters.capacity());
        // Its menisci disappear from its cluster's rate.
        let flux = self.meniscus_flux(net, pore);
        self.field_rate[cluster.index()] -= flux;
        self.force(cluster);
    }

    fn part_moved(
        &mut self,
        clusters: &Clusters,
        net: &VapourNetwork,
        part: &[usize],
        from: ClusterId,
        to: ClusterId,
    ) {
        self.ensure(clusters.capacity());
        let flux: f64 = part.iter().map(|&p| self.meniscus_flux(net, p)).sum();
        self.field_rate[from.index()] -= flux;
        self.field_rate[to.index()] = flux;
        // A reused label starts from nothing used.
        self.used_total -= self.used_rate[to.index()];
        self.used_rate[to.index()] = 0.0;
        self.force(from);
        self.force(to);
    }

    fn stats(&self) -> SolverStats {
        self.stats
    }
}
