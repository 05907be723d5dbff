//! The checkpoint of a two-way run's PNM side (docs/restart.md, "Two-way runs").
//!
//! In two-way coupling every network update ends with the dryer rebuilt from the updated
//! network and the carried-over liquid state (`Dryer::carry_over`, a pure function of its
//! inputs). So the followed state *as of the last network update* is enough to continue: the
//! updater with its triangulation and cell identities, the network, and what the dryer was
//! rebuilt from then (pore states, liquid, cluster labels unless they were made afresh, clock
//! and mass books). A resumed side rebuilds the dryer from it exactly as the update did, then
//! drains again the drying steps done since, and the result is checked bit for bit against
//! the saved state, as in one-way runs (where the last "update" is the start of the run).

use super::follow::{Follow, UpdateTotals};
use super::{CouplingError, PnmSide};
use crate::drying::{
    from_pore_network, ClusterId, Dryer, PatternChoice, PoreState, ProfileRecorder, Progress,
    Slices, StartState, Transfer,
};
use crate::network::update::NetworkUpdater;
use crate::network::PoreNetwork;
use serde::{Deserialize, Serialize};

/// What the dryer of the last network update was built from: the start state
/// `Dryer::carry_over` handed to the dryer's constructor, and the profiles recorded by then.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(super) struct LastUpdate {
    state: Vec<PoreState>,
    liquid: Vec<f64>,
    /// The cluster labels kept by the transfer; `None` when it labelled them afresh (the
    /// rebuild then labels them afresh too: labels given and labels found sum the cluster
    /// volumes in different orders).
    labels: Option<Vec<Option<u32>>>,
    time: f64,
    steps: usize,
    evaporated_mass: f64,
    initial_volume: f64,
    adjustment_mass: f64,
    profiles: ProfileRecorder,
}

impl LastUpdate {
    /// The start state of `dryer`, just rebuilt by a transfer that did `transfer`, with the
    /// `profiles` so far.
    pub(super) fn of(dryer: &Dryer, transfer: &Transfer, profiles: &ProfileRecorder) -> Self {
        let p = dryer.progress();
        Self {
            state: dryer.pore_states().to_vec(),
            liquid: dryer.liquid_volumes().into_owned(),
            labels: (!transfer.relabelled).then(|| {
                dryer
                    .cluster_labels()
                    .iter()
                    .map(|c| c.map(|c| c.index() as u32))
                    .collect()
            }),
            time: p.time,
            steps: p.steps,
            evaporated_mass: p.evaporated_mass,
            initial_volume: p.initial_volume,
            adjustment_mass: p.adjustment_mass,
            profiles: profiles.clone(),
        }
    }
}

/// The two-way part of [`super::PnmSideState`].
#[derive(Clone, Serialize, Deserialize)]
pub(super) struct FollowedState {
    updater: NetworkUpdater,
    /// The network now (it changes only in updates: the network of the last one).
    network: PoreNetwork,
    /// `None` before the first update: the dryer is then the run's first one.
    last_update: Option<LastUpdate>,
    totals: UpdateTotals,
    unreported: u64,
    positions: Vec<[f64; 3]>,
    largest_displacement: f64,
}

impl FollowedState {
    /// Drying steps done at the last update (0 before the first).
    pub(super) fn steps_at_last_update(&self) -> usize {
        self.last_update.as_ref().map_or(0, |l| l.steps)
    }
}

impl PnmSide {
    /// The followed state to save; `None` in one-way runs.
    pub(super) fn followed_state(&self) -> Option<FollowedState> {
        let f = self.follow.as_ref()?;
        Some(FollowedState {
            updater: f.updater.clone(),
            network: self.network.clone(),
            last_update: f.last_update.clone(),
            totals: f.totals.clone(),
            unreported: f.unreported,
            positions: self.positions.clone(),
            largest_displacement: self.largest_displacement,
        })
    }

    /// Puts the side back to the last update of `saved` (see the module docs): updater,
    /// network, positions, totals, and the dryer rebuilt as the update built it. The caller
    /// then drains again to the saved drying step.
    pub(super) fn restore_followed(&mut self, saved: &FollowedState) -> Result<(), CouplingError> {
        let steps = self.dryer.steps();
        let Some(follow) = self.follow.as_mut() else {
            return Err(CouplingError::ResumeDiverged { steps });
        };
        // Everything the next update indexes with, before anything is taken from the file.
        saved.updater.check_structure(&saved.network)?;
        follow.updater = saved.updater.clone();
        follow.totals = saved.totals.clone();
        follow.unreported = saved.unreported;
        follow.last_update = saved.last_update.clone();
        self.network = saved.network.clone();
        self.positions = saved.positions.clone();
        self.largest_displacement = saved.largest_displacement;
        let Some(last) = &saved.last_update else {
            return Ok(());
        };
        let labels = last.labels.as_ref().map(|l| {
            l.iter()
                .map(|c| c.map(|c| ClusterId::new(c as usize)))
                .collect()
        });
        let start = StartState {
            state: last.state.clone(),
            liquid: last.liquid.clone(),
            labels,
            progress: Some(Progress {
                time: last.time,
                steps: last.steps,
                evaporated_mass: last.evaporated_mass,
                initial_volume: last.initial_volume,
                adjustment_mass: last.adjustment_mass,
            }),
        };
        let n = self.network.pores.len();
        if start.state.len() != n || start.liquid.len() != n {
            return Err(CouplingError::ResumeDiverged { steps: last.steps });
        }
        let options = self.dryer.solver_options();
        // As `Dryer::carry_over_rebuilt` builds it: a fresh pattern, with the carried-over
        // dryer's ordering and prefetch (bit for bit the in-place transfer's dryer).
        self.dryer = Dryer::from_state(
            from_pore_network(&self.network),
            &self.drying,
            options,
            start,
            PatternChoice {
                reuse: None,
                carried_over: true,
            },
        )
        .map_err(CouplingError::Transfer)?;
        self.slices = Slices::bottom_up(self.dryer.network(), self.drying.profile_slices);
        self.profiles = last.profiles.clone();
        Ok(())
    }
}

impl Follow {
    /// Records the dryer just rebuilt by an update (what a checkpoint restores from).
    pub(super) fn record_update(
        &mut self,
        dryer: &Dryer,
        transfer: &Transfer,
        profiles: &ProfileRecorder,
    ) {
        self.last_update = Some(LastUpdate::of(dryer, transfer, profiles));
    }
}

#[cfg(test)]
mod tests {
    use super::super::PnmSideState;
    use super::*;
    use crate::forces::ForceOptions;
    use crate::network::fixtures::relaxed_random_packing;
    use crate::network::update::RestoredStateError;
    use geometry::random::SplitMix64;
    use run_config::{DryingConfig, NetworkConfig};

    /// The state of `s` without the wall-clock seconds of its updates.
    fn untimed(s: &PnmSide) -> PnmSideState {
        let mut state = s.checkpoint().unwrap();
        if let Some(f) = state.followed.as_mut() {
            f.totals.seconds = Default::default();
        }
        state
    }

    /// A two-way side resumed from a checkpoint taken at any coupling step (before the first
    /// update, right after one, drying steps after one) continues bit for bit like the side
    /// it was taken from, through further updates with flips: drying steps, forces, reports,
    /// totals and the next checkpoints.
    #[test]
    fn a_resumed_two_way_side_continues_bit_for_bit() {
        let cfg = NetworkConfig {
            displacement_threshold_m: 0.0,
            ..NetworkConfig::default()
        };
        let packing = relaxed_random_packing(40, [1.5e-3, 1.5e-3, 2.0e-3], 0.5, 23, 2000);
        let drying = DryingConfig::default();
        let new_side = || {
            let net = PoreNetwork::build(&packing, &cfg, None).unwrap();
            let mut s = PnmSide::new(net, &drying, ForceOptions::default()).unwrap();
            s.follow_positions(&cfg).unwrap();
            s
        };
        let mut original = new_side();
        let start: Vec<f64> = original.positions().iter().flatten().copied().collect();
        let radius = original.network().spheres[0].radius;
        let (lo, hi) = (original.network().box_min, original.network().box_max);
        let mut rng = SplitMix64::new(5);
        let dir: Vec<f64> = start.iter().map(|_| rng.uniform(-1.0, 1.0)).collect();
        // From coupling step 3 on, every sphere drifts along its own direction, by up to 0.15
        // of a radius at step 60; unmoved steps in between (every fourth) keep the network.
        let positions = |k: u64| -> Vec<f64> {
            let share = 0.15 * (k.saturating_sub(3).min(60) / 4 * 4) as f64 / 60.0;
            start
                .iter()
                .zip(&dir)
                .enumerate()
                .map(|(i, (x, d))| (x + share * radius * d).clamp(lo[i % 3], hi[i % 3]))
                .collect()
        };
        // One coupling step k > 0 as pnm-proc serve runs it: positions of k - 1, two pores.
        let step = |s: &mut PnmSide, k: u64| {
            s.set_positions(&positions(k - 1)).unwrap();
            let mut done = s.drain(0.0).unwrap();
            done.extend(s.drain(0.0).unwrap());
            let f = s.forces().unwrap();
            (done, s.report(k, &f), f, s.take_topology_changes())
        };
        let mut k = 1;
        let mut resumed = 0;
        while !original.dryer().is_dry() && k < 70 {
            if k % 3 == 1 {
                let saved = original
                    .checkpoint()
                    .expect("two-way exact mode checkpoints");
                let bytes = saved.encode().unwrap();
                let (back, _): (PnmSideState, _) =
                    bincode::serde::decode_from_slice(&bytes, bincode::config::standard()).unwrap();
                assert_eq!(back, saved);
                let mut copy = new_side();
                copy.resume_to(&back).unwrap();
                assert_eq!(copy.checkpoint().unwrap(), saved, "resumed at step {k}");
                assert_eq!(copy.forces().unwrap(), original.forces().unwrap());
                for j in k..k + 4 {
                    let (a, b) = (step(&mut original, j), step(&mut copy, j));
                    assert_eq!(a, b, "coupling step {j} after resuming at {k}");
                    assert_eq!(untimed(&original), untimed(&copy), "step {j}");
                }
                k += 4;
                resumed += 1;
            } else {
                step(&mut original, k);
                k += 1;
            }
        }
        let t = original.update_totals().unwrap();
        assert!(t.updates > 10 && t.flips + t.rebuilds > 0, "{t:?}");
        assert!(resumed > 5);
        // A one-way state does not resume a two-way side, nor the other way round.
        let one_way = PnmSide::new(
            PoreNetwork::build(&packing, &cfg, None).unwrap(),
            &drying,
            ForceOptions::default(),
        )
        .unwrap();
        let err = new_side().resume_to(&one_way.checkpoint().unwrap()).err();
        assert!(matches!(err, Some(CouplingError::ResumeDiverged { .. })));
        let mut plain = PnmSide::new(
            PoreNetwork::build(&packing, &cfg, None).unwrap(),
            &drying,
            ForceOptions::default(),
        )
        .unwrap();
        assert!(plain.resume_to(&original.checkpoint().unwrap()).is_err());
        // A state whose network names a pore it does not have (its file's digest would hold if
        // it was written so) is refused before anything indexes with it, not a panic.
        let mut corrupt = original.checkpoint().unwrap();
        let f = corrupt.followed.as_mut().expect("two-way state");
        let pores = f.network.pores.len() as u32;
        f.network.throats[0].pores[1] = pores + 5;
        let err = new_side().resume_to(&corrupt).err();
        assert!(
            matches!(
                err,
                Some(CouplingError::RestoredState(RestoredStateError::Network(_)))
            ),
            "{err:?}"
        );
    }
}
